//! Two-sample t-tests: Welch's (the paper's) and Student's, for a
//! difference and, as two one-sided tests, for equivalence.

use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::describe::{mean, sample_sd};

/// Which variance assumption the test makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variance {
    /// Welch: unequal variances, Welch–Satterthwaite degrees of freedom.
    Unequal,
    /// Student: one pooled variance, n₁ + n₂ − 2 degrees of freedom.
    Pooled,
}

/// The result of comparing group a against group b (difference = a − b).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TTest {
    /// x̄_a − x̄_b.
    pub diff: f64,
    /// The t statistic.
    pub t: f64,
    /// Degrees of freedom.
    pub df: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// One-sided p-value for H₁: mean a > mean b.
    pub p_greater: f64,
    /// One-sided p-value for H₁: mean a < mean b.
    pub p_less: f64,
    /// Lower end of the 95% interval of the difference.
    pub ci_low: f64,
    /// Upper end of the 95% interval of the difference.
    pub ci_high: f64,
}

impl TTest {
    fn undefined(diff: f64) -> TTest {
        TTest {
            diff,
            t: f64::NAN,
            df: f64::NAN,
            p: f64::NAN,
            p_greater: f64::NAN,
            p_less: f64::NAN,
            ci_low: f64::NAN,
            ci_high: f64::NAN,
        }
    }
}

/// The standard error of x̄_a − x̄_b and the degrees of freedom, from the
/// sample variances and sizes (formulas at [`t_test`]).
pub(crate) fn se_and_df(va: f64, na: f64, vb: f64, nb: f64, variance: Variance) -> (f64, f64) {
    match variance {
        Variance::Unequal => {
            let (qa, qb) = (va / na, vb / nb);
            let se2 = qa + qb;
            (
                se2.sqrt(),
                se2 * se2 / (qa * qa / (na - 1.0) + qb * qb / (nb - 1.0)),
            )
        }
        Variance::Pooled => {
            let df = na + nb - 2.0;
            let sp2 = ((na - 1.0) * va + (nb - 1.0) * vb) / df;
            ((sp2 * (1.0 / na + 1.0 / nb)).sqrt(), df)
        }
    }
}

/// Welch's t-test of a against b (scipy's `ttest_ind(a, b, equal_var=False)`).
pub fn welch(a: &[f64], b: &[f64]) -> TTest {
    t_test(a, b, Variance::Unequal)
}

/// A two-sample t-test of a against b.
///
/// Welch: se² = s_a²/n_a + s_b²/n_b, t = (x̄_a − x̄_b)/se,
/// ν = se⁴ / ((s_a²/n_a)²/(n_a−1) + (s_b²/n_b)²/(n_b−1)).
/// Student: s_p² = ((n_a−1)s_a² + (n_b−1)s_b²)/(n_a+n_b−2),
/// se = s_p √(1/n_a + 1/n_b), ν = n_a + n_b − 2.
///
/// Defined edge cases: fewer than two values in a group or any `NaN`
/// value → every field `NaN` (the difference too, if it is undefined).
/// Both groups constant: the difference is exact, so the interval is the
/// difference itself and t = ±∞, p = 0 when the means differ; when they
/// are equal, t and p are `NaN` (no evidence either way).
pub fn t_test(a: &[f64], b: &[f64], variance: Variance) -> TTest {
    let diff = mean(a) - mean(b);
    let (na, nb) = (a.len() as f64, b.len() as f64);
    if a.len() < 2 || b.len() < 2 || diff.is_nan() {
        return TTest::undefined(diff);
    }
    let (va, vb) = (sample_sd(a).powi(2), sample_sd(b).powi(2));
    let (se, df) = se_and_df(va, na, vb, nb, variance);
    if se == 0.0 {
        let (t, p, greater, less) = if diff == 0.0 {
            (f64::NAN, f64::NAN, f64::NAN, f64::NAN)
        } else if diff > 0.0 {
            (f64::INFINITY, 0.0, 0.0, 1.0)
        } else {
            (f64::NEG_INFINITY, 0.0, 1.0, 0.0)
        };
        return TTest {
            diff,
            t,
            df: if variance == Variance::Pooled {
                df
            } else {
                f64::NAN
            },
            p,
            p_greater: greater,
            p_less: less,
            ci_low: diff,
            ci_high: diff,
        };
    }
    // An infinite value makes the variance (so se and df) NaN: undefined,
    // as promised, rather than a panic in the distribution's constructor.
    let Ok(dist) = StudentsT::new(0.0, 1.0, df) else {
        return TTest::undefined(diff);
    };
    if se.is_nan() {
        return TTest::undefined(diff);
    }
    let t = diff / se;
    let half = dist.inverse_cdf(0.975) * se;
    TTest {
        diff,
        t,
        df,
        p: (2.0 * dist.sf(t.abs())).min(1.0),
        p_greater: dist.sf(t),
        p_less: dist.cdf(t),
        ci_low: diff - half,
        ci_high: diff + half,
    }
}

/// An equivalence test of a against b within ±margin (difference = a − b).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tost {
    /// x̄_a − x̄_b.
    pub diff: f64,
    /// The margin δ: equivalence means |μ_a − μ_b| < δ.
    pub margin: f64,
    /// The level of each one-sided test.
    pub alpha: f64,
    /// Degrees of freedom of both one-sided tests.
    pub df: f64,
    /// p of H₀: μ_a − μ_b ≤ −δ against H₁: μ_a − μ_b > −δ.
    pub p_lower: f64,
    /// p of H₀: μ_a − μ_b ≥ δ against H₁: μ_a − μ_b < δ.
    pub p_upper: f64,
    /// The larger of the two: equivalence is shown at level α when p < α.
    pub p: f64,
    /// Lower end of the 1 − 2α interval of the difference.
    pub ci_low: f64,
    /// Upper end of the 1 − 2α interval of the difference.
    pub ci_high: f64,
}

impl Tost {
    /// Whether equivalence is shown: p < α, which is when the 1 − 2α
    /// interval lies inside ±δ.
    pub fn equivalent(&self) -> bool {
        self.p < self.alpha
    }
}

/// Schuirmann's two one-sided tests (TOST) of equivalence of a and b
/// within ±`margin`, each at level `alpha`, with the same se and ν as
/// [`t_test`]: t_lower = (x̄_a − x̄_b + δ)/se against the upper tail,
/// t_upper = (x̄_a − x̄_b − δ)/se against the lower tail, p = max of the two.
/// p < α exactly when the 1 − 2α interval (90% at α = 0.05) lies inside
/// (−δ, δ). Equivalence is the alternative, so an undefined input — fewer
/// than two values, `NaN` or infinite values, a margin not positive and
/// finite — gives p = `NaN`, which shows nothing. Both groups constant: the
/// difference is exact, p = 0 when it lies strictly inside the margin,
/// else 1.
pub fn tost(a: &[f64], b: &[f64], margin: f64, variance: Variance, alpha: f64) -> Tost {
    let diff = mean(a) - mean(b);
    let sized = a.len() >= 2 && b.len() >= 2;
    let (se, df) = if sized {
        let (na, nb) = (a.len() as f64, b.len() as f64);
        se_and_df(sample_sd(a).powi(2), na, sample_sd(b).powi(2), nb, variance)
    } else {
        (f64::NAN, f64::NAN)
    };
    let undefined = Tost {
        diff,
        margin,
        alpha,
        df,
        p_lower: f64::NAN,
        p_upper: f64::NAN,
        p: f64::NAN,
        ci_low: f64::NAN,
        ci_high: f64::NAN,
    };
    if !(margin > 0.0 && margin.is_finite()) || diff.is_nan() || !sized {
        return undefined;
    }
    if se == 0.0 {
        let (lower, upper) = (
            if diff > -margin { 0.0 } else { 1.0 },
            if diff < margin { 0.0 } else { 1.0 },
        );
        return Tost {
            p_lower: lower,
            p_upper: upper,
            p: f64::max(lower, upper),
            ci_low: diff,
            ci_high: diff,
            ..undefined
        };
    }
    let Ok(dist) = StudentsT::new(0.0, 1.0, df) else {
        return undefined;
    };
    if se.is_nan() {
        return undefined;
    }
    let (lower, upper) = (
        dist.sf((diff + margin) / se),
        dist.cdf((diff - margin) / se),
    );
    let half = dist.inverse_cdf(1.0 - alpha) * se;
    Tost {
        p_lower: lower,
        p_upper: upper,
        p: lower.max(upper),
        ci_low: diff - half,
        ci_high: diff + half,
        ..undefined
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_cases_are_defined() {
        let small = welch(&[1.0], &[1.0, 2.0]);
        assert!(small.t.is_nan() && small.p.is_nan());
        let nan = welch(&[1.0, f64::NAN], &[1.0, 2.0]);
        assert!(nan.p.is_nan());
        // Issue 14: an infinite value made df NaN and panicked.
        for variance in [Variance::Unequal, Variance::Pooled] {
            let inf = t_test(&[1.0, f64::INFINITY], &[1.0, 2.0], variance);
            assert!(inf.p.is_nan() && inf.t.is_nan(), "{variance:?}: {inf:?}");
        }
        let exact = welch(&[2.0, 2.0], &[1.0, 1.0, 1.0]);
        assert_eq!(
            (exact.t, exact.p, exact.ci_low, exact.ci_high),
            (f64::INFINITY, 0.0, 1.0, 1.0)
        );
        let same = t_test(&[2.0, 2.0], &[2.0, 2.0], Variance::Pooled);
        assert!(same.p.is_nan());
        assert_eq!(same.df, 2.0);
    }

    #[test]
    fn tost_edge_cases_show_nothing_or_the_exact_answer() {
        let a = [1.0, 2.0, 3.0];
        for margin in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let r = tost(&a, &a, margin, Variance::Unequal, 0.05);
            assert!(r.p.is_nan() && !r.equivalent(), "margin {margin}: {r:?}");
        }
        assert!(tost(&[1.0], &a, 1.0, Variance::Unequal, 0.05).p.is_nan());
        assert!(
            tost(&[1.0, f64::INFINITY], &a, 1.0, Variance::Unequal, 0.05)
                .p
                .is_nan()
        );
        // Constant groups: the difference (0.5) is exact.
        let exact = |m| tost(&[2.0, 2.0], &[1.5, 1.5], m, Variance::Unequal, 0.05);
        assert_eq!((exact(0.6).p, exact(0.6).ci_low), (0.0, 0.5));
        assert_eq!(exact(0.5).p, 1.0, "on the margin is not inside it");
    }

    #[test]
    fn tost_p_is_below_alpha_exactly_when_the_interval_is_inside_the_margin() {
        let a = [10.2, 9.1, 11.4, 10.0, 9.7, 10.9];
        let b = [9.8, 10.5, 10.1, 9.0, 11.2, 10.4, 9.9];
        for margin in [0.2, 0.5, 0.8, 0.9, 1.0, 1.1, 1.5, 3.0] {
            for alpha in [0.01, 0.05, 0.1] {
                let r = tost(&a, &b, margin, Variance::Unequal, alpha);
                let inside = -margin < r.ci_low && r.ci_high < margin;
                assert_eq!(r.equivalent(), inside, "δ {margin}, α {alpha}: {r:?}");
            }
        }
    }

    #[test]
    fn welch_and_student_agree_for_equal_sizes_and_variances() {
        let a = [1.0, 2.0, 3.0, 4.0];
        let b = [2.0, 3.0, 4.0, 5.0];
        let (w, s) = (welch(&a, &b), t_test(&a, &b, Variance::Pooled));
        assert!((w.t - s.t).abs() < 1e-12 && (w.df - s.df).abs() < 1e-12);
        assert!((w.p_greater + w.p_less - 1.0).abs() < 1e-12);
    }
}
