//! Learning-curve metrics: final return and area under the curve.

use crate::describe::mean;

/// Mean of the last `k` values (all of them if there are fewer); the
/// paper's "final return" is this with k = 100 episodes. `NaN` if empty.
pub fn final_return(returns: &[f64], k: usize) -> f64 {
    let start = returns.len().saturating_sub(k);
    mean(&returns[start..])
}

/// Area under y(x) by the trapezoid rule: Σ (xᵢ₊₁ − xᵢ)(yᵢ + yᵢ₊₁)/2.
/// `x` must be non-decreasing; `NaN` for fewer than two points or
/// mismatched lengths.
pub fn auc(x: &[f64], y: &[f64]) -> f64 {
    if x.len() != y.len() || x.len() < 2 {
        return f64::NAN;
    }
    x.windows(2)
        .zip(y.windows(2))
        .map(|(xs, ys)| (xs[1] - xs[0]) * (ys[0] + ys[1]) / 2.0)
        .sum()
}

/// AUC on the episode axis: episode i at x = i (1, 2, …), so the area
/// is in return × episodes. Two curves of different lengths are not
/// comparable by it; a report checks lengths first.
pub fn auc_episodes(returns: &[f64]) -> f64 {
    let x: Vec<f64> = (1..=returns.len()).map(|i| i as f64).collect();
    auc(&x, returns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn final_return_uses_the_last_k() {
        let r: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(final_return(&r, 3), 9.0);
        assert_eq!(final_return(&r, 100), 5.5);
        assert!(final_return(&[], 3).is_nan());
    }

    #[test]
    fn trapezoids() {
        // y = x on [0, 2]: area 2; uneven spacing handled.
        assert_eq!(auc(&[0.0, 0.5, 2.0], &[0.0, 0.5, 2.0]), 2.0);
        assert_eq!(auc_episodes(&[1.0, 3.0, 5.0]), 6.0);
        assert!(auc(&[1.0], &[1.0]).is_nan());
        assert!(auc(&[1.0, 2.0], &[1.0]).is_nan());
    }
}
