//! Kendall's τ-b in O(n log n) (Knight's algorithm): TAC, the trajectory
//! alignment coefficient, is τ-b between true and learned returns.

/// Kendall's τ-b of the paired values, tie-aware:
///
/// τ_b = (n_c − n_d) / √((n₀ − n₁)(n₀ − n₂)), n₀ = n(n−1)/2, n₁ and n₂ the
/// pairs tied in x and in y. Sorting by (x, y) and counting the swaps a
/// merge sort by y needs gives n_c − n_d = n₀ − n₁ − n₂ + n₃ − 2·swaps,
/// n₃ the pairs tied in both.
///
/// `NaN` for fewer than two pairs, mismatched lengths, any `NaN`, or when
/// either side is constant (scipy's `kendalltau` agrees).
pub fn tau_b(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len();
    if n != y.len() || n < 2 || x.iter().chain(y).any(|v| v.is_nan()) {
        return f64::NAN;
    }
    // total_cmp orders −0.0 before 0.0, but they are a tie: adding 0.0
    // turns −0.0 into 0.0.
    let mut pairs: Vec<(f64, f64)> = x.iter().zip(y).map(|(a, b)| (a + 0.0, b + 0.0)).collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let tied_x = tied_pairs(&pairs, |a, b| a.0 == b.0);
    let tied_xy = tied_pairs(&pairs, |a, b| a == b);
    let mut ys: Vec<f64> = pairs.iter().map(|p| p.1).collect();
    let mut buf = vec![0.0; n];
    let swaps = merge_count(&mut ys, &mut buf);
    let tied_y = tied_pairs(&ys, |a, b| a == b);
    let n0 = (n * (n - 1) / 2) as f64;
    let (n1, n2, n3) = (tied_x as f64, tied_y as f64, tied_xy as f64);
    let denominator = ((n0 - n1) * (n0 - n2)).sqrt();
    if denominator == 0.0 {
        return f64::NAN;
    }
    (n0 - n1 - n2 + n3 - 2.0 * swaps as f64) / denominator
}

/// Σ t(t−1)/2 over the runs of equal neighbours in a sorted slice.
fn tied_pairs<T>(sorted: &[T], same: impl Fn(&T, &T) -> bool) -> u64 {
    let mut total = 0u64;
    let mut run = 1u64;
    for w in sorted.windows(2) {
        if same(&w[0], &w[1]) {
            run += 1;
        } else {
            total += run * (run - 1) / 2;
            run = 1;
        }
    }
    total + run * (run - 1) / 2
}

/// Sorts `v` ascending and returns how many strictly inverted pairs it
/// had (equal values are not inversions).
fn merge_count(v: &mut [f64], buf: &mut [f64]) -> u64 {
    let n = v.len();
    if n < 2 {
        return 0;
    }
    let mid = n / 2;
    let mut swaps = merge_count(&mut v[..mid], &mut buf[..mid]);
    swaps += merge_count(&mut v[mid..], &mut buf[mid..]);
    let (mut i, mut j, mut k) = (0, mid, 0);
    while i < mid && j < n {
        if v[j] < v[i] {
            // v[j] jumps every remaining element of the left half.
            swaps += (mid - i) as u64;
            buf[k] = v[j];
            j += 1;
        } else {
            buf[k] = v[i];
            i += 1;
        }
        k += 1;
    }
    buf[k..k + mid - i].copy_from_slice(&v[i..mid]);
    k += mid - i;
    buf[k..].copy_from_slice(&v[j..]);
    v.copy_from_slice(&buf[..n]);
    swaps
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The O(n²) definition, for cross-checking.
    fn naive(x: &[f64], y: &[f64]) -> f64 {
        let (mut s, mut n1, mut n2, n) = (0.0, 0.0, 0.0, x.len());
        for i in 0..n {
            for j in i + 1..n {
                let (dx, dy) = (x[i] - x[j], y[i] - y[j]);
                s += (dx * dy).signum() * if dx * dy == 0.0 { 0.0 } else { 1.0 };
                n1 += f64::from(dx == 0.0);
                n2 += f64::from(dy == 0.0);
            }
        }
        let n0 = (n * (n - 1) / 2) as f64;
        s / ((n0 - n1) * (n0 - n2)).sqrt()
    }

    #[test]
    fn matches_the_definition_with_and_without_ties() {
        let x = [1.0, 2.0, 2.0, 3.0, 5.0, 5.0, 4.0, 0.0];
        let y = [2.0, 1.0, 1.0, 3.0, 3.0, 6.0, 0.0, 0.0];
        assert!((tau_b(&x, &y) - naive(&x, &y)).abs() < 1e-12);
        assert_eq!(tau_b(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]), 1.0);
        assert_eq!(tau_b(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]), -1.0);
        assert!(tau_b(&[1.0, 1.0], &[1.0, 2.0]).is_nan());
        assert!(tau_b(&[1.0], &[1.0]).is_nan());
        // −0.0 and 0.0 are one value.
        let (x, y) = ([-0.0, 0.0, 1.0, -0.0], [2.0, 1.0, 0.0, 3.0]);
        assert!((tau_b(&x, &y) - naive(&x, &y)).abs() < 1e-12);
    }
}
