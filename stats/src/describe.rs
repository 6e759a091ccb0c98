//! Descriptive statistics of one group of runs.

use statrs::distribution::{ContinuousCDF, StudentsT};

/// Arithmetic mean; `NaN` for an empty slice.
///
/// x̄ = (1/n) Σ xᵢ
pub fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.iter().sum::<f64>() / xs.len() as f64
}

/// Sample standard deviation (ddof = 1); `NaN` for fewer than two values.
///
/// s = √( Σ (xᵢ − x̄)² / (n − 1) ), computed in two passes for accuracy.
pub fn sample_sd(xs: &[f64]) -> f64 {
    if xs.len() < 2 {
        return f64::NAN;
    }
    let m = mean(xs);
    let ss: f64 = xs.iter().map(|x| (x - m) * (x - m)).sum();
    (ss / (xs.len() - 1) as f64).sqrt()
}

fn sorted(xs: &[f64]) -> Vec<f64> {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

/// Median (the mean of the two middle values for even n); `NaN` if empty.
pub fn median(xs: &[f64]) -> f64 {
    let v = sorted(xs);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// Interquartile mean: the mean of the middle 50% of the values, cutting
/// ⌊n/4⌋ from each end (scipy's `trim_mean(x, 0.25)`; rliable's IQM
/// recommends it over the mean for few runs). `NaN` if empty.
pub fn iqm(xs: &[f64]) -> f64 {
    let v = sorted(xs);
    let cut = v.len() / 4;
    mean(&v[cut..v.len() - cut])
}

/// The `level` (e.g. 0.95) t-interval of the mean:
/// x̄ ± t_{(1+level)/2, n−1} · s/√n. `(NaN, NaN)` for n < 2.
pub fn t_interval(xs: &[f64], level: f64) -> (f64, f64) {
    let n = xs.len();
    if n < 2 {
        return (f64::NAN, f64::NAN);
    }
    let se = sample_sd(xs) / (n as f64).sqrt();
    let m = mean(xs);
    if se == 0.0 {
        return (m, m);
    }
    let t = StudentsT::new(0.0, 1.0, (n - 1) as f64)
        .expect("n ≥ 2")
        .inverse_cdf((1.0 + level) / 2.0);
    (m - t * se, m + t * se)
}

/// What a report prints for one group of runs.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Summary {
    /// Number of values (runs).
    pub n: usize,
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample standard deviation (ddof = 1).
    pub sd: f64,
    /// Standard error of the mean, s/√n.
    pub se: f64,
    /// Median.
    pub median: f64,
    /// Interquartile mean.
    pub iqm: f64,
    /// Lower end of the 95% t-interval of the mean.
    pub ci_low: f64,
    /// Upper end of the 95% t-interval of the mean.
    pub ci_high: f64,
}

/// n, mean, SD, SE, median, IQM and the 95% t-interval of `xs`.
pub fn summarize(xs: &[f64]) -> Summary {
    let sd = sample_sd(xs);
    let (ci_low, ci_high) = t_interval(xs, 0.95);
    Summary {
        n: xs.len(),
        mean: mean(xs),
        sd,
        se: sd / (xs.len() as f64).sqrt(),
        median: median(xs),
        iqm: iqm(xs),
        ci_low,
        ci_high,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sd_match_a_worked_example() {
        // numpy: np.mean([2,4,4,4,5,5,7,9]) = 5, np.std(..., ddof=1) = 2.138089935299395
        let xs = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
        assert_eq!(mean(&xs), 5.0);
        assert!((sample_sd(&xs) - 2.138089935299395).abs() < 1e-15);
        assert_eq!(median(&xs), 4.5);
        // middle four: 4, 4, 5, 5
        assert_eq!(iqm(&xs), 4.5);
    }

    #[test]
    fn degenerate_inputs_are_nan_not_panics() {
        assert!(mean(&[]).is_nan());
        assert!(sample_sd(&[1.0]).is_nan());
        assert!(median(&[]).is_nan());
        assert!(iqm(&[]).is_nan());
        let s = summarize(&[3.0]);
        assert_eq!((s.n, s.mean, s.median), (1, 3.0, 3.0));
        assert!(s.sd.is_nan() && s.ci_low.is_nan());
        assert_eq!(t_interval(&[2.0, 2.0, 2.0], 0.95), (2.0, 2.0));
    }
}
