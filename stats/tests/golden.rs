//! Every statistic against values scipy and numpy computed
//! (`golden/make_golden.py` wrote `golden/golden.json`), plus properties
//! that must hold for any input.

use serde_json::Value;
use stats::*;

fn golden() -> Value {
    serde_json::from_str(include_str!("golden/golden.json")).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn close(what: &str, got: f64, want: f64, rel: f64) {
    let tol = rel * want.abs().max(1e-300);
    assert!(
        (got - want).abs() <= tol || (got - want).abs() < 1e-300,
        "{what}: got {got:e}, scipy {want:e} (rel diff {:e})",
        ((got - want) / want).abs()
    );
}

/// A case's `welch` flag as the test's variance assumption.
fn variance_of(case: &Value) -> Variance {
    if case["welch"].as_bool().unwrap() {
        Variance::Unequal
    } else {
        Variance::Pooled
    }
}

#[test]
fn t_tests_match_scipy() {
    for case in golden()["t_tests"].as_array().unwrap() {
        let (a, b) = (floats(&case["a"]), floats(&case["b"]));
        let variance = variance_of(case);
        let r = t_test(&a, &b, variance);
        let f = |k: &str| case[k].as_f64().unwrap();
        close("t", r.t, f("t"), 1e-12);
        close("df", r.df, f("df"), 1e-12);
        // p down to 1e-20 comes from the regularized incomplete beta; 1e-9
        // relative is far below any printed digit.
        close("p", r.p, f("p"), 1e-9);
        close("p_greater", r.p_greater, f("p_greater"), 1e-9);
        close("p_less", r.p_less, f("p_less"), 1e-9);
        close("ci_low", r.ci_low, f("ci_low"), 1e-9);
        close("ci_high", r.ci_high, f("ci_high"), 1e-9);
    }
}

#[test]
fn tost_matches_scipy_one_sided_tests() {
    let (mut shown, mut scipy_shown) = (0, 0);
    for case in golden()["tost"].as_array().unwrap() {
        let (a, b) = (floats(&case["a"]), floats(&case["b"]));
        let variance = variance_of(case);
        let f = |k: &str| case[k].as_f64().unwrap();
        let r = tost(&a, &b, f("margin"), variance, f("alpha"));
        close("p_lower", r.p_lower, f("p_lower"), 1e-9);
        close("p_upper", r.p_upper, f("p_upper"), 1e-9);
        close("p", r.p, f("p_lower").max(f("p_upper")), 1e-9);
        close("ci_low", r.ci_low, f("ci_low"), 1e-9);
        close("ci_high", r.ci_high, f("ci_high"), 1e-9);
        shown += usize::from(r.equivalent());
        scipy_shown += usize::from(f("p_lower").max(f("p_upper")) < f("alpha"));
    }
    assert_eq!(shown, scipy_shown);
    // The margins were chosen so that the cases go both ways.
    assert!((1..20).contains(&scipy_shown), "{scipy_shown} of 20");
}

#[test]
fn descriptive_statistics_match_numpy() {
    for case in golden()["describe"].as_array().unwrap() {
        let s = summarize(&floats(&case["x"]));
        let f = |k: &str| case[k].as_f64().unwrap();
        close("mean", s.mean, f("mean"), 1e-13);
        close("sd", s.sd, f("sd"), 1e-13);
        close("se", s.se, f("se"), 1e-13);
        close("median", s.median, f("median"), 1e-15);
        close("iqm", s.iqm, f("iqm"), 1e-13);
        close("ci_low", s.ci_low, f("ci_low"), 1e-10);
        close("ci_high", s.ci_high, f("ci_high"), 1e-10);
    }
}

#[test]
fn corrections_match_the_textbook_definitions() {
    for case in golden()["corrections"].as_array().unwrap() {
        let p = floats(&case["p"]);
        for (got, want) in holm(&p).iter().zip(floats(&case["holm"])) {
            close("holm", *got, want, 1e-15);
        }
        for (got, want) in bonferroni(&p).iter().zip(floats(&case["bonferroni"])) {
            close("bonferroni", *got, want, 1e-15);
        }
    }
}

#[test]
fn kendall_tau_b_matches_scipy_with_ties() {
    for case in golden()["kendall"].as_array().unwrap() {
        close(
            "tau_b",
            tau_b(&floats(&case["x"]), &floats(&case["y"])),
            case["tau_b"].as_f64().unwrap(),
            1e-12,
        );
    }
}

#[test]
fn effect_sizes_match() {
    let g = golden();
    for case in g["improvement"].as_array().unwrap() {
        let p = probability_of_improvement(&floats(&case["a"]), &floats(&case["b"]));
        close(
            "P(improvement)",
            p,
            case["p_improvement"].as_f64().unwrap(),
            1e-15,
        );
    }
    for case in g["hedges"].as_array().unwrap() {
        let e = hedges_g(&floats(&case["a"]), &floats(&case["b"]));
        close("hedges g", e.value, case["g"].as_f64().unwrap(), 1e-12);
        assert!(e.ci_low < e.value && e.value < e.ci_high);
    }
    for case in g["mde"].as_array().unwrap() {
        let n = |k: &str| case[k].as_u64().unwrap() as usize;
        let d = min_detectable_effect(n("na"), n("nb"), case["alpha"].as_f64().unwrap(), 0.8);
        close(
            "minimum detectable effect",
            d,
            case["d"].as_f64().unwrap(),
            1e-6,
        );
    }
}

#[test]
fn curve_metrics_match_numpy() {
    for case in golden()["curves"].as_array().unwrap() {
        let (x, y) = (floats(&case["x"]), floats(&case["y"]));
        close("auc", auc(&x, &y), case["auc"].as_f64().unwrap(), 1e-12);
        close(
            "auc episodes",
            auc_episodes(&y),
            case["auc_episodes"].as_f64().unwrap(),
            1e-12,
        );
        close(
            "final",
            final_return(&y, 3),
            case["final_3"].as_f64().unwrap(),
            1e-13,
        );
    }
}

/// Random groups of 2–12 values, some with ties, some constant.
fn random_groups(seed: u64, count: usize) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut rng = Rng::new(seed);
    let value = |rng: &mut Rng, ties: bool| {
        let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        if ties {
            (u * 4.0).floor()
        } else {
            u * 100.0 - 50.0
        }
    };
    (0..count)
        .map(|i| {
            let (na, nb) = (2 + rng.below(11), 2 + rng.below(11));
            let ties = i % 3 == 0;
            let a = (0..na).map(|_| value(&mut rng, ties)).collect();
            let b = (0..nb).map(|_| value(&mut rng, ties)).collect();
            (a, b)
        })
        .collect()
}

#[test]
fn properties_hold_for_random_inputs() {
    for (a, b) in random_groups(1, 2000) {
        for variance in [Variance::Unequal, Variance::Pooled] {
            let r = t_test(&a, &b, variance);
            if !r.p.is_nan() {
                assert!((0.0..=1.0).contains(&r.p), "{a:?} {b:?}");
                assert!(r.ci_low <= r.diff && r.diff <= r.ci_high);
                // Swapping the groups negates t and keeps p.
                let s = t_test(&b, &a, variance);
                assert!((s.t + r.t).abs() < 1e-9 && (s.p - r.p).abs() < 1e-12);
                assert!((r.p - 2.0 * r.p_greater.min(r.p_less)).abs() < 1e-12);
            }
        }
        let n = a.len().min(b.len());
        let (x, y) = (&a[..n], &b[..n]);
        let t = tau_b(x, y);
        if !t.is_nan() {
            assert!((-1.0 - 1e-12..=1.0 + 1e-12).contains(&t));
            assert!((t - tau_b(y, x)).abs() < 1e-12, "tau-b is symmetric");
        }
        let pi = probability_of_improvement(&a, &b);
        assert!((pi + probability_of_improvement(&b, &a) - 1.0).abs() < 1e-12);
    }
    for (a, _) in random_groups(2, 300) {
        let ps: Vec<f64> = a.iter().map(|v| (v.abs() / 60.0).min(1.0)).collect();
        let (h, bf) = (holm(&ps), bonferroni(&ps));
        for ((h, bf), p) in h.iter().zip(&bf).zip(&ps) {
            // Holm never rejects less than Bonferroni and never adjusts below p.
            assert!(h <= bf && h >= p && *h <= 1.0);
        }
    }
}
