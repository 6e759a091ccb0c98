//! Multiple-comparison corrections of a family of p-values.

/// How a family of p-values is corrected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Correction {
    /// No correction.
    None,
    /// Bonferroni: pᵢ · m.
    Bonferroni,
    /// Holm's step-down: uniformly more powerful than Bonferroni, same
    /// family-wise error guarantee.
    Holm,
}

impl Correction {
    /// The name reports print.
    pub fn name(self) -> &'static str {
        match self {
            Correction::None => "none",
            Correction::Bonferroni => "Bonferroni",
            Correction::Holm => "Holm",
        }
    }
}

/// Adjusted p-values of the family `ps` (in the same order).
pub fn adjust(ps: &[f64], how: Correction) -> Vec<f64> {
    match how {
        Correction::None => ps.to_vec(),
        Correction::Bonferroni => bonferroni(ps),
        Correction::Holm => holm(ps),
    }
}

/// Bonferroni-adjusted p-values: min(1, m·pᵢ), m = the family size.
/// A `NaN` p stays `NaN` but still counts in m: an undefined comparison
/// is still one of the comparisons made.
pub fn bonferroni(ps: &[f64]) -> Vec<f64> {
    let m = ps.len() as f64;
    // f64::min would turn a NaN into 1.
    ps.iter()
        .map(|&p| if p.is_nan() { p } else { (p * m).min(1.0) })
        .collect()
}

/// Holm-adjusted p-values: with p₍₁₎ ≤ … ≤ p₍ₘ₎ sorted ascending,
/// p̃₍ᵢ₎ = min(1, max_{j ≤ i} (m − j + 1) · p₍ⱼ₎). `NaN`s sort last and
/// stay `NaN`; they count in m.
pub fn holm(ps: &[f64]) -> Vec<f64> {
    let m = ps.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| ps[a].total_cmp(&ps[b]));
    let mut out = vec![f64::NAN; m];
    let mut running = 0.0_f64;
    for (rank, &i) in order.iter().enumerate() {
        if ps[i].is_nan() {
            continue;
        }
        running = running.max(((m - rank) as f64 * ps[i]).min(1.0));
        out[i] = running;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holms_worked_example() {
        // Four tests at p = 0.01, 0.04, 0.03, 0.005: sorted 0.005, 0.01,
        // 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04 -> running
        // max 0.02, 0.03, 0.06, 0.06.
        let h = holm(&[0.01, 0.04, 0.03, 0.005]);
        let want = [0.03, 0.06, 0.06, 0.02];
        for (a, b) in h.iter().zip(want) {
            assert!((a - b).abs() < 1e-15, "{h:?}");
        }
        assert_eq!(bonferroni(&[0.01, 0.5]), vec![0.02, 1.0]);
    }

    #[test]
    fn nan_counts_in_the_family_but_stays_nan() {
        let h = holm(&[f64::NAN, 0.01]);
        assert!(h[0].is_nan());
        assert!((h[1] - 0.02).abs() < 1e-15);
        assert!(bonferroni(&[f64::NAN, 0.01])[0].is_nan());
    }
}
