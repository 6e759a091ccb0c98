//! Statistics for reinforcement-learning reports: pure functions over
//! slices, no I/O, each documented with its formula.
//!
//! This crate knows nothing of files or runs; `sweep report` hands it
//! numbers. It starts with the descriptive statistics every later test
//! builds on.
#![deny(missing_docs)]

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sd_match_a_worked_example() {
        // numpy: np.mean([2,4,4,4,5,5,7,9]) = 5, np.std(..., ddof=1) = 2.138089935299395
        let xs = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
        assert_eq!(mean(&xs), 5.0);
        assert!((sample_sd(&xs) - 2.138089935299395).abs() < 1e-15);
    }

    #[test]
    fn degenerate_inputs_are_nan() {
        assert!(mean(&[]).is_nan());
        assert!(sample_sd(&[1.0]).is_nan());
    }
}
