//! Checking printed comparisons against their own summary statistics.
//!
//! The statcheck idea, with the rounding of what was printed taken into
//! account: from each group's printed mean, SD and n, which t statistics
//! and p-values are possible — under Welch's or Student's test, reading the
//! SD as a sample SD (ddof = 1) or a population SD (ddof = 0) — and are the
//! printed ones among them? Plus GRIM and GRIMMER: whether a printed mean
//! (and SD) is possible at all for n integers.
//!
//! A printed number with d decimals stands for the interval
//! [v − ½·10⁻ᵈ, v + ½·10⁻ᵈ], ends included (so both rounding conventions
//! at a tie pass).

use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::ttest::{Variance, se_and_df};

/// A number as printed, with how many decimals it was printed with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Printed {
    /// The printed value.
    pub value: f64,
    /// Decimals after the point.
    pub decimals: u32,
}

impl Printed {
    /// The values that print as this one.
    pub fn interval(self) -> (f64, f64) {
        let half = 0.5 * 10f64.powi(-(self.decimals as i32));
        // A relative slack for the binary representation of the printed value.
        let slack = 1e-12 * self.value.abs().max(1.0);
        (self.value - half - slack, self.value + half + slack)
    }
}

/// One group as printed: mean, SD and size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupStats {
    /// The printed mean.
    pub mean: Printed,
    /// The printed standard deviation.
    pub sd: Printed,
    /// The group's size (seeds, runs).
    pub n: u32,
}

/// How the printed SD was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdConvention {
    /// ddof = 1 (the unbiased variance's root).
    Sample,
    /// ddof = 0 (NumPy's default `np.std`).
    Population,
}

/// One way of reading a printed comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reading {
    /// Welch's or Student's test.
    pub variance: Variance,
    /// The SD convention of the printed SDs.
    pub sd: SdConvention,
}

/// The four readings, Welch with sample SDs first.
pub const READINGS: [Reading; 4] = [
    Reading {
        variance: Variance::Unequal,
        sd: SdConvention::Sample,
    },
    Reading {
        variance: Variance::Unequal,
        sd: SdConvention::Population,
    },
    Reading {
        variance: Variance::Pooled,
        sd: SdConvention::Sample,
    },
    Reading {
        variance: Variance::Pooled,
        sd: SdConvention::Population,
    },
];

/// Ranges (low, high) of what the printed groups allow under one reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Possible {
    /// |t|.
    pub abs_t: (f64, f64),
    /// Degrees of freedom.
    pub df: (f64, f64),
    /// Two-sided p.
    pub p: (f64, f64),
}

/// Points per SD interval (ends included): t is monotone in each SD, so its
/// range is exact; Welch's df is not, so it and p are sampled this finely.
const GRID: usize = 17;

/// What t, df and p the printed groups allow under `reading`, over every
/// mean and SD that prints as the printed ones.
pub fn possible(a: &GroupStats, b: &GroupStats, reading: Reading) -> Possible {
    let (na, nb) = (a.n as f64, b.n as f64);
    let (a_lo, a_hi) = a.mean.interval();
    let (b_lo, b_hi) = b.mean.interval();
    let (diff_lo, diff_hi) = (a_lo - b_hi, a_hi - b_lo);
    // The smallest and largest |difference| the means allow.
    let abs_diff_lo = if diff_lo <= 0.0 && diff_hi >= 0.0 {
        0.0
    } else {
        diff_lo.abs().min(diff_hi.abs())
    };
    let abs_diff_hi = diff_lo.abs().max(diff_hi.abs());
    let to_sample = |sd: f64, n: f64| match reading.sd {
        SdConvention::Sample => sd,
        SdConvention::Population => sd * (n / (n - 1.0)).sqrt(),
    };
    let grid = |p: Printed| {
        let (lo, hi) = p.interval();
        let lo = lo.max(0.0);
        (0..GRID).map(move |i| lo + (hi - lo) * i as f64 / (GRID - 1) as f64)
    };
    let mut out = Possible {
        abs_t: (f64::INFINITY, 0.0),
        df: (f64::INFINITY, 0.0),
        p: (f64::INFINITY, 0.0),
    };
    let widen = |range: &mut (f64, f64), v: f64| {
        range.0 = range.0.min(v);
        range.1 = range.1.max(v);
    };
    for sa in grid(a.sd) {
        for sb in grid(b.sd) {
            let (va, vb) = (to_sample(sa, na).powi(2), to_sample(sb, nb).powi(2));
            let (se, df) = se_and_df(va, na, vb, nb, reading.variance);
            if se <= 0.0 || !df.is_finite() || df <= 0.0 {
                continue;
            }
            widen(&mut out.df, df);
            let dist = StudentsT::new(0.0, 1.0, df).expect("df > 0");
            for abs_diff in [abs_diff_lo, abs_diff_hi] {
                let t = abs_diff / se;
                widen(&mut out.abs_t, t);
                widen(&mut out.p, (2.0 * dist.sf(t)).min(1.0));
            }
        }
    }
    out
}

/// A printed p-value: `p = 0.03` or `p < 0.001`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PrintedP {
    /// `p = value`.
    Equals(Printed),
    /// `p < bound`.
    Below(f64),
}

/// One comparison as a paper prints it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Claim {
    /// The first group.
    pub a: GroupStats,
    /// The second group.
    pub b: GroupStats,
    /// The printed t (its sign is not compared).
    pub t: Option<Printed>,
    /// The printed degrees of freedom.
    pub df: Option<Printed>,
    /// The printed p.
    pub p: Option<PrintedP>,
}

/// The verdict on one claim.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The readings under which every printed number is possible.
    pub consistent_under: Vec<Reading>,
    /// When none is: the smallest group size (the same for both groups, up
    /// to 10,000) under which some reading reproduces the printed numbers —
    /// e.g. a test over pooled episodes rather than seeds — and that reading.
    pub reproduced_with_n: Option<(u32, Reading)>,
}

fn overlaps((lo, hi): (f64, f64), (a, b): (f64, f64)) -> bool {
    lo <= b && a <= hi
}

fn fits(claim: &Claim, reading: Reading) -> bool {
    let got = possible(&claim.a, &claim.b, reading);
    let t_ok = claim.t.is_none_or(|t| {
        let (lo, hi) = t.interval();
        overlaps(got.abs_t, (lo.abs().min(hi.abs()), lo.abs().max(hi.abs())))
    });
    let df_ok = claim.df.is_none_or(|df| overlaps(got.df, df.interval()));
    let p_ok = claim.p.is_none_or(|p| match p {
        PrintedP::Equals(p) => overlaps(got.p, p.interval()),
        PrintedP::Below(bound) => got.p.0 < bound,
    });
    t_ok && df_ok && p_ok
}

/// Which readings make the claim's printed numbers possible; if none, what
/// group size would.
pub fn check(claim: &Claim) -> Verdict {
    let consistent_under: Vec<Reading> = READINGS
        .iter()
        .copied()
        .filter(|r| fits(claim, *r))
        .collect();
    let reproduced_with_n = if consistent_under.is_empty() {
        (2..=10_000u32).find_map(|n| {
            let other = Claim {
                a: GroupStats { n, ..claim.a },
                b: GroupStats { n, ..claim.b },
                // A df printed for the original n says nothing about another.
                df: None,
                ..*claim
            };
            READINGS
                .iter()
                .copied()
                .find(|r| fits(&other, *r))
                .map(|r| (n, r))
        })
    } else {
        None
    };
    Verdict {
        consistent_under,
        reproduced_with_n,
    }
}

/// The integer sums S whose mean S/n prints as `mean`.
fn grim_sums(mean: Printed, n: u32) -> std::ops::RangeInclusive<i64> {
    let (lo, hi) = mean.interval();
    let n = n as f64;
    ((lo * n).ceil() as i64)..=((hi * n).floor() as i64)
}

/// GRIM: whether `mean` is possible as the mean of `n` integers.
pub fn grim(mean: Printed, n: u32) -> bool {
    n > 0 && !grim_sums(mean, n).is_empty()
}

/// GRIMMER: whether `mean` and the sample SD `sd` (ddof = 1) are possible
/// together for `n` ≥ 2 integers: for some sum S the mean allows, the sum
/// of squares Q = (n − 1)·s² + S²/n must be an integer with Q ≡ S (mod 2),
/// since x² ≡ x (mod 2) for every integer x.
pub fn grimmer(mean: Printed, sd: Printed, n: u32) -> bool {
    if n < 2 {
        return false;
    }
    let (sd_lo, sd_hi) = sd.interval();
    let nf = n as f64;
    grim_sums(mean, n).any(|s| {
        let base = (s as f64).powi(2) / nf;
        let q_lo = ((nf - 1.0) * sd_lo.max(0.0).powi(2) + base - 1e-9).ceil() as i64;
        let q_hi = ((nf - 1.0) * sd_hi.powi(2) + base + 1e-9).floor() as i64;
        (q_lo..=q_hi).any(|q| (q - s).rem_euclid(2) == 0)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(value: f64, decimals: u32) -> Printed {
        Printed { value, decimals }
    }

    fn groups(n: u32) -> (GroupStats, GroupStats) {
        (
            GroupStats {
                mean: p(10.0, 1),
                sd: p(2.0, 1),
                n,
            },
            GroupStats {
                mean: p(7.0, 1),
                sd: p(1.5, 1),
                n,
            },
        )
    }

    const WELCH_SAMPLE: Reading = READINGS[0];
    const WELCH_POPULATION: Reading = READINGS[1];

    // Reference values from scipy.stats.ttest_ind_from_stats:
    //   (10, 2, 5) vs (7, 1.5, 5), Welch: t = 2.6833, p = 0.02975
    //   the same with the SDs as ddof = 0 (× √(5/4)): t = 2.4000, p = 0.04552
    //   n = 10 each, Welch: t = 3.7947, p = 0.001489

    #[test]
    fn a_row_computed_with_sample_sds_fits_welch_sample_and_not_population() {
        let (a, b) = groups(5);
        let claim = Claim {
            a,
            b,
            t: Some(p(2.68, 2)),
            df: None,
            p: Some(PrintedP::Equals(p(0.030, 3))),
        };
        let v = check(&claim);
        assert!(v.consistent_under.contains(&WELCH_SAMPLE), "{v:?}");
        assert!(!v.consistent_under.contains(&WELCH_POPULATION), "{v:?}");
        assert_eq!(v.reproduced_with_n, None);
    }

    #[test]
    fn a_row_computed_with_population_sds_fits_only_that_reading() {
        let (a, b) = groups(5);
        let claim = Claim {
            a,
            b,
            t: Some(p(2.40, 2)),
            df: None,
            p: Some(PrintedP::Equals(p(0.046, 3))),
        };
        let v = check(&claim);
        assert!(v.consistent_under.contains(&WELCH_POPULATION), "{v:?}");
        assert!(!v.consistent_under.contains(&WELCH_SAMPLE), "{v:?}");
    }

    #[test]
    fn a_p_from_another_n_is_inconsistent_and_the_n_that_gives_it_is_found() {
        let (a, b) = groups(5);
        let claim = Claim {
            a,
            b,
            t: Some(p(3.79, 2)),
            df: None,
            p: Some(PrintedP::Equals(p(0.0015, 4))),
        };
        let v = check(&claim);
        assert!(v.consistent_under.is_empty(), "{v:?}");
        let (n, _) = v.reproduced_with_n.expect("some n reproduces it");
        assert!((9..=10).contains(&n), "n = {n}");
    }

    #[test]
    fn p_below_a_bound_and_a_printed_df() {
        let (a, b) = groups(10);
        let below = Claim {
            a,
            b,
            t: None,
            df: None,
            p: Some(PrintedP::Below(0.01)),
        };
        assert!(check(&below).consistent_under.contains(&WELCH_SAMPLE));
        let too_strong = Claim {
            p: Some(PrintedP::Below(0.0001)),
            ..below
        };
        assert!(!check(&too_strong).consistent_under.contains(&WELCH_SAMPLE));
        // Student's df is n₁ + n₂ − 2 = 18 exactly; Welch's is below it.
        let student_df = Claim {
            df: Some(p(18.0, 0)),
            ..below
        };
        let v = check(&student_df);
        assert!(
            v.consistent_under
                .iter()
                .all(|r| r.variance == Variance::Pooled),
            "{v:?}"
        );
    }

    #[test]
    fn rounding_edges_count_as_printed() {
        // 2.5 prints as 3 (half up) or 2 (half even): both pass.
        assert!(grim(p(3.0, 0), 2) && grim(p(2.0, 0), 2));
        // 24/7 = 3.4286 prints as 3.43; nothing over 7 prints as 3.44.
        assert!(grim(p(3.43, 2), 7));
        assert!(!grim(p(3.44, 2), 7));
    }

    #[test]
    fn grimmer_checks_the_sum_of_squares_and_its_parity() {
        // 1..=5: mean 3, SD 1.5811.
        assert!(grimmer(p(3.0, 1), p(1.58, 2), 5));
        assert!(!grimmer(p(3.0, 1), p(1.60, 2), 5));
        // n = 3, sum 6: Q = 2s² + 12 = 13 would be needed, but Q must be even.
        assert!(!grimmer(p(2.0, 1), p(0.71, 2), 3));
        assert!(grimmer(p(2.0, 1), p(1.0, 1), 3)); // 1, 2, 3
    }
}
