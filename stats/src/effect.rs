//! Effect sizes and power: how large a difference is, and how large one
//! this many seeds could have detected.

use statrs::distribution::{ContinuousCDF, Normal, StudentsT};
use statrs::function::gamma::ln_gamma;

use crate::describe::{mean, sample_sd};

/// A standardized effect with its approximate 95% interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EffectSize {
    /// The point estimate.
    pub value: f64,
    /// Lower end of the interval.
    pub ci_low: f64,
    /// Upper end of the interval.
    pub ci_high: f64,
}

/// Hedges' g of a against b: Cohen's d on the pooled SD (ddof = 1),
/// times the small-sample correction J = 1 − 3/(4(n_a + n_b) − 9). The
/// interval is g ± 1.96·SE with SE = √((n_a+n_b)/(n_a n_b) + g²/(2(n_a+n_b)))
/// (Hedges & Olkin's normal approximation). `NaN` for n < 2 in a group or
/// a zero pooled SD.
pub fn hedges_g(a: &[f64], b: &[f64]) -> EffectSize {
    let nan = EffectSize {
        value: f64::NAN,
        ci_low: f64::NAN,
        ci_high: f64::NAN,
    };
    if a.len() < 2 || b.len() < 2 {
        return nan;
    }
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let pooled = (((na - 1.0) * sample_sd(a).powi(2) + (nb - 1.0) * sample_sd(b).powi(2))
        / (na + nb - 2.0))
        .sqrt();
    if pooled == 0.0 || pooled.is_nan() {
        return nan;
    }
    let g = (1.0 - 3.0 / (4.0 * (na + nb) - 9.0)) * (mean(a) - mean(b)) / pooled;
    let se = ((na + nb) / (na * nb) + g * g / (2.0 * (na + nb))).sqrt();
    EffectSize {
        value: g,
        ci_low: g - 1.96 * se,
        ci_high: g + 1.96 * se,
    }
}

/// Probability of improvement P(A > B) + ½ P(A = B) over all pairs of one
/// run of a and one of b: the Mann–Whitney U of a over n_a·n_b (rliable's
/// "probability of improvement"). `NaN` if either is empty.
pub fn probability_of_improvement(a: &[f64], b: &[f64]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return f64::NAN;
    }
    let mut wins = 0.0;
    for x in a {
        for y in b {
            wins += if x > y {
                1.0
            } else if x == y {
                0.5
            } else {
                0.0
            };
        }
    }
    wins / (a.len() * b.len()) as f64
}

/// P(T ≤ t) for T noncentral-t with ν degrees of freedom and
/// noncentrality δ: ∫₀^∞ Φ(t·√(u/ν) − δ) f_{χ²_ν}(u) du. Substituting
/// u = w² makes the integrand smooth at 0, so Simpson's rule on the bulk
/// of the χ² density is accurate to ~1e-12.
fn noncentral_t_cdf(t: f64, df: f64, delta: f64) -> f64 {
    let normal = Normal::standard();
    let hi = (df + 40.0 * (2.0 * df).sqrt() + 40.0).sqrt();
    let steps = 4000;
    let h = hi / steps as f64;
    // The χ² density at w² times 2w is 2·w^(ν−1)·e^(−w²/2) / (2^(ν/2)·Γ(ν/2)):
    // its log's constant once, then a log and an exp a point (statrs'
    // density recomputes Γ at every point: most of a report's statistics).
    let log_c = std::f64::consts::LN_2 * (1.0 - df / 2.0) - ln_gamma(df / 2.0);
    let f = |w: f64| {
        normal.cdf(t * w / df.sqrt() - delta) * (log_c + (df - 1.0) * w.ln() - w * w / 2.0).exp()
    };
    // At w = 0, ln w is −∞ (and ν = 1 makes (ν−1)·ln w NaN); the limit of
    // f there is Φ(−δ)·2/√(2π) for ν = 1 and 0 for ν > 1.
    let at_zero = if df == 1.0 {
        normal.cdf(-delta) * 2.0 / (2.0 * std::f64::consts::PI).sqrt()
    } else {
        0.0
    };
    let mut sum = at_zero + f(hi);
    for i in 1..steps {
        sum += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    sum * h / 3.0
}

/// Power of the two-sided Student t-test at level α to detect a true
/// standardized difference d with n_a and n_b runs.
fn power(d: f64, na: f64, nb: f64, alpha: f64) -> f64 {
    let df = na + nb - 2.0;
    let crit = StudentsT::new(0.0, 1.0, df)
        .expect("df > 0")
        .inverse_cdf(1.0 - alpha / 2.0);
    let delta = d / (1.0 / na + 1.0 / nb).sqrt();
    1.0 - noncentral_t_cdf(crit, df, delta) + noncentral_t_cdf(-crit, df, delta)
}

/// The smallest standardized difference (in pooled SDs) a two-sided
/// two-sample t-test at level `alpha` detects with probability `power`
/// given n_a and n_b runs — what a reader needs to judge a "no
/// significant difference" (statsmodels' `TTestIndPower.solve_power`).
/// Found by bisection on the exact noncentral-t power. `NaN` if
/// n_a + n_b < 3.
pub fn min_detectable_effect(na: usize, nb: usize, alpha: f64, target_power: f64) -> f64 {
    if na == 0 || nb == 0 || na + nb < 3 {
        return f64::NAN;
    }
    let (na, nb) = (na as f64, nb as f64);
    let (mut lo, mut hi) = (0.0, 1.0);
    while power(hi, na, nb, alpha) < target_power {
        hi *= 2.0;
        if hi > 1e6 {
            return f64::INFINITY;
        }
    }
    // 50 halvings of a bracket below 2^20 leave it under 1e-9 wide.
    for _ in 0..50 {
        let mid = (lo + hi) / 2.0;
        if power(mid, na, nb, alpha) < target_power {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (lo + hi) / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probability_of_improvement_counts_ties_half() {
        assert_eq!(probability_of_improvement(&[2.0, 3.0], &[1.0, 2.0]), 0.875);
        assert!(probability_of_improvement(&[], &[1.0]).is_nan());
    }

    /// One degree of freedom (n_a + n_b = 3): the integrand's first point
    /// was NaN and the MDE came out 4.4e-16. References from scipy 1.17.1:
    /// `stats.nct.cdf(x, 1, δ)`, and the MDE by `optimize.brentq` on
    /// `1 - nct.cdf(c, 1, δ) + nct.cdf(-c, 1, δ) - 0.8`, c = `t.ppf(1 - α/2, 1)`
    /// (a simulation of 400,000 tests at that d gave power 0.7995).
    #[test]
    fn one_degree_of_freedom_has_a_defined_power() {
        for (x, delta, want) in [
            (1.5, 0.7, 0.627999468608105),
            (-2.0, 1.0, 0.03184888155829535),
            (12.7, 3.0, 0.813803218007604),
        ] {
            let got = noncentral_t_cdf(x, 1.0, delta);
            assert!((got - want).abs() < 1e-9, "{x}, {delta}: {got} vs {want}");
        }
        let d = min_detectable_effect(2, 1, 0.05 / 3.0, 0.8);
        assert!((d / 59.96014848119404 - 1.0).abs() < 1e-6, "{d}");
    }

    #[test]
    fn noncentral_t_reduces_to_central_at_zero() {
        let t = StudentsT::new(0.0, 1.0, 8.0).unwrap();
        for x in [-2.0, 0.0, 0.7, 3.0] {
            let (got, want) = (noncentral_t_cdf(x, 8.0, 0.0), t.cdf(x));
            assert!((got - want).abs() < 1e-9, "{x}: {got} vs {want}");
        }
        // Power at d = 0 is α.
        assert!((power(0.0, 5.0, 5.0, 0.05) - 0.05).abs() < 1e-9);
    }
}
