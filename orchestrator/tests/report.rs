//! `sweep report` on stores the tests build with the fixture worker, whose
//! episode returns are given in the experiment file. The expected numbers
//! were computed with scipy 1.17 (`stats.ttest_ind(..., equal_var=False)`,
//! `stats.kendalltau`, `numpy.trapezoid`) from the same returns.

mod common;
use common::*;
use serde_json::Value;

/// r4, rbrl and env_reward × seeds 0–2, four episodes each.
const EXPERIMENT: &str = "name: rep
seeds: [0, 1, 2]
envs: [a]
methods: [r4, rbrl, env_reward]
retry: {retries: 0}
overrides:
  - {when: {method: r4, seed: 0}, params: {returns: [0, 1, 2, 4], learned: [3, 2, 1, 0], tac: 0.5}}
  - {when: {method: r4, seed: 1}, params: {returns: [0, 2, 3, 5], learned: [0, 1, 2, 3], tac: 0.25}}
  - {when: {method: r4, seed: 2}, params: {returns: [1, 1, 4, 4], learned: [0, 1, 2, 3], tac: -0.125}}
  - {when: {method: rbrl, seed: 0}, params: {returns: [0, 0, 1, 1]}}
  - {when: {method: rbrl, seed: 1}, params: {returns: [0, 1, 1, 2]}}
  - {when: {method: rbrl, seed: 2}, params: {returns: [1, 0, 2, 2]}}
  - {when: {method: env_reward, seed: 0}, params: {returns: [2, 4, 6, 8]}}
  - {when: {method: env_reward, seed: 1}, params: {returns: [3, 5, 7, 9]}}
  - {when: {method: env_reward, seed: 2}, params: {returns: [1, 5, 6, 9]}}
{extra}
{worker}
";

fn store_with(extra: &str) -> Sandbox {
    let sb = Sandbox::new();
    sb.experiment(&EXPERIMENT.replace("{extra}", extra));
    let out = sb.sweep_run(&["--jobs", "2"]);
    assert!(out.status.code().is_some(), "{}", stderr(&out));
    sb
}

fn report(sb: &Sandbox, extra: &[&str]) -> (std::process::Output, Value) {
    let store = sb.store();
    let mut args = vec!["report", store.to_str().unwrap(), "--last", "2", "--quiet"];
    args.extend_from_slice(extra);
    let out = sb.run(&args);
    let summary = std::fs::read(store.join("report/summary.json"))
        .ok()
        .map(|b| serde_json::from_slice(&b).unwrap())
        .unwrap_or(Value::Null);
    (out, summary)
}

fn method<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["envs"][0]["methods"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["method"] == name)
        .unwrap()
}

fn comparison<'a>(summary: &'a Value, metric: &str, name: &str) -> &'a Value {
    summary["envs"][0]["comparisons"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["metric"] == metric && c["method"] == name)
        .unwrap()
}

fn close(v: &Value, want: f64) {
    let got = v.as_f64().unwrap_or(f64::NAN);
    assert!(
        (got - want).abs() < 1e-9 * want.abs().max(1.0),
        "got {got}, want {want}"
    );
}

#[test]
fn a_complete_store_gives_the_scipy_numbers_tables_and_figures() {
    let sb = store_with("");
    let (out, s) = report(&sb, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));

    let r4 = method(&s, "r4");
    assert_eq!(r4["counts"]["done"], 3);
    close(&r4["final_return"]["mean"], 3.6666666666666665);
    close(&r4["final_return"]["sd"], 0.5773502691896258);
    close(&r4["auc"]["mean"], 6.666666666666667);
    // TAC is the final model's, as the worker logged it (issue 13), not
    // the per-episode learned returns' τ-b.
    close(&r4["tac"]["mean"], (0.5 + 0.25 - 0.125) / 3.0);
    assert_eq!(s["report_version"], 3);
    assert_eq!(s["options"]["test"], "welch");
    assert_eq!(s["options"]["tac"], "final_model");
    let md = std::fs::read_to_string(sb.store().join("report/report.md")).unwrap();
    assert!(md.contains("under a run's final reward model"), "{md}");
    assert!(
        method(&s, "rbrl")["tac"].is_null(),
        "no learned returns logged"
    );
    assert_eq!(s["envs"][0]["auc_axis"], "episode");

    let final_rbrl = comparison(&s, "final", "rbrl");
    close(&final_rbrl["t"], 4.913538149119954);
    close(&final_rbrl["df"], 3.9199999999999995);
    close(&final_rbrl["p"], 0.008388273377536658);
    // The family is r4 against rbrl only: the oracle is outside it.
    assert_eq!(final_rbrl["family"], 1);
    close(&final_rbrl["p_adjusted"], 0.008388273377536658);
    assert_eq!(final_rbrl["significant"], true);
    let oracle = comparison(&s, "final", "env_reward");
    close(&oracle["t"], -8.693182879212227);
    assert!(oracle["p_adjusted"].is_null());
    let auc_rbrl = comparison(&s, "auc", "rbrl");
    close(&auc_rbrl["t"], 3.8933141071383015);
    close(&auc_rbrl["df"], 3.6372795969773297);
    close(&auc_rbrl["p"], 0.021100828849131347);

    let dir = sb.store().join("report");
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("| r4 | 3 | 3.667 ± 0.5774 |"), "{md}");
    assert!(md.contains("0.0084 (m = 1)"), "{md}");
    assert!(md.contains("not in family"));
    assert!(md.contains("sample SD (ddof = 1)"));
    assert!(md.contains("## Provenance"));
    let tex = std::fs::read_to_string(dir.join("tables.tex")).unwrap();
    assert!(tex.contains("\\toprule") && tex.contains("\\textbf{r4}"));
    assert!(tex.contains("env\\_reward"));
    let csv = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    let width = csv.lines().next().unwrap().split(',').count();
    assert!(csv.lines().all(|l| l.split(',').count() == width), "{csv}");
    assert!(csv.contains("comparison,a,rbrl,final,"));
    assert!(csv.contains("summary,a,r4,auc_episode,3,"), "{csv}");

    for name in ["curves-a", "final-a", "learned-vs-true-a"] {
        let png = std::fs::read(dir.join(format!("figures/{name}.png"))).unwrap();
        assert!(
            png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 5000,
            "{name}.png"
        );
        let svg = std::fs::read_to_string(dir.join(format!("figures/{name}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("</svg>") && svg.contains("<text"),
            "{name}.svg"
        );
        assert!(md.contains(&format!("figures/{name}.png")));
    }
}

/// `--equivalence 8`: the margin is 8 SDs of r4's final returns, 3, 4, 4
/// (last 2 episodes); expected values from scipy 1.17, each one-sided test
/// a `ttest_ind(..., equal_var=False, alternative=...)` of the shifted r4
/// returns, the interval `confidence_interval(0.90)`.
#[test]
fn equivalence_is_tested_within_k_sds_of_the_baseline() {
    let sb = store_with("");
    let (out, s) = report(&sb, &["--equivalence", "8", "--metric", "final"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert_eq!(s["options"]["equivalence"], 8.0);
    let rbrl = &comparison(&s, "final", "rbrl")["equivalence"];
    close(&rbrl["margin"], 4.618802153517007);
    close(&rbrl["p_lower"], 5.9472682996942595e-05);
    close(&rbrl["p_upper"], 0.0027168691273714318);
    close(&rbrl["p"], 0.0027168691273714318);
    close(&rbrl["ci_low"], 1.221071215994765);
    close(&rbrl["ci_high"], 3.112262117338567);
    assert_eq!(rbrl["equivalent"], true);
    let oracle = &comparison(&s, "final", "env_reward")["equivalence"];
    close(&oracle["p"], 0.07546154106688051);
    close(&oracle["ci_low"], -4.778928784005235);
    assert_eq!(oracle["equivalent"], false);

    let dir = sb.store().join("report");
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("margin ±8 SD of `r4`"), "{md}");
    assert!(md.contains("| rbrl | 2.167 | [1.221, 3.112] |"), "{md}");
    assert!(
        md.contains("| 0.0027 | yes |") && md.contains("| 0.0755 | no |"),
        "{md}"
    );
    let csv = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    let width = csv.lines().next().unwrap().split(',').count();
    assert!(csv.lines().all(|l| l.split(',').count() == width), "{csv}");
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let row: Vec<&str> = csv
        .lines()
        .find(|l| l.starts_with("equivalence,a,rbrl,final,"))
        .expect("an equivalence row")
        .split(',')
        .collect();
    let field = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
    let number = |name: &str| field(name).parse::<f64>().unwrap();
    assert!((number("margin") - 4.618802153517007).abs() < 1e-9, "{csv}");
    assert!((number("p") - 0.0027168691273714318).abs() < 1e-9, "{csv}");
    assert!((number("ci_low") - 1.221071215994765).abs() < 1e-9, "{csv}");
    assert_eq!(field("significant"), "true", "{csv}");
    assert_eq!(field("baseline"), "r4", "{csv}");

    // Without the flag nothing of it is written; a margin that is no
    // margin is refused before anything is.
    let (_, plain) = report(&sb, &["--metric", "final"]);
    assert!(plain["options"].get("equivalence").is_none());
    assert!(
        comparison(&plain, "final", "rbrl")
            .get("equivalence")
            .is_none()
    );
    // The true reward as the baseline (two SAC backends compared, say):
    // no oracle to set aside.
    let (out, _) = report(&sb, &["--baseline", "env_reward", "--equivalence", "1"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(
        md.contains("the family of those comparisons, and its size m"),
        "{md}"
    );
    let (out, _) = report(&sb, &["--equivalence", "1", "--alpha", "0.5"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("below 0.5"), "{}", stderr(&out));
    for bad in ["0", "-1", "inf", "NaN"] {
        let (out, _) = report(&sb, &[&format!("--equivalence={bad}")]);
        assert_eq!(out.status.code(), Some(2), "{bad}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("must be a positive number"),
            "{}",
            stderr(&out)
        );
    }
}

#[test]
fn holm_over_a_family_with_the_oracle() {
    let sb = store_with("");
    let (out, s) = report(
        &sb,
        &[
            "--oracle-in-family",
            "--correction",
            "holm",
            "--metric",
            "final",
        ],
    );
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    // p = 0.008388 (rbrl), 0.001055 (env_reward): Holm gives 2·0.001055
    // and max(that, 1·0.008388).
    let rbrl = comparison(&s, "final", "rbrl");
    let oracle = comparison(&s, "final", "env_reward");
    assert_eq!(rbrl["family"], 2);
    close(&oracle["p_adjusted"], 2.0 * 0.001055178140450592);
    close(&rbrl["p_adjusted"], 0.008388273377536658);
    assert!(
        s["envs"][0]["comparisons"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["metric"] == "final")
    );
}

#[test]
fn failed_runs_are_counted_and_listed_not_dropped() {
    let sb = store_with("  - {when: {method: rbrl, seed: 2}, params: {fail: [2]}}");
    let (out, s) = report(&sb, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let rbrl = method(&s, "rbrl");
    assert_eq!(rbrl["counts"]["planned"], 3);
    assert_eq!(rbrl["counts"]["done"], 2);
    assert_eq!(rbrl["counts"]["failed"], 1);
    let c = comparison(&s, "final", "rbrl");
    close(&c["t"], 5.8);
    close(&c["df"], 2.9904306220095696);
    close(&c["p"], 0.010289387863814363);
    let md = std::fs::read_to_string(sb.store().join("report/report.md")).unwrap();
    assert!(md.contains("rbrl: 2 of 3 runs done (1 failed"), "{md}");
    assert!(md.contains("train.a.rbrl.s2-"), "{md}");
    assert_eq!(s["failed"].as_array().unwrap().len(), 1);
}

#[test]
fn superseded_runs_are_listed_and_never_mixed_in() {
    let sb = store_with("");
    // Change r4 seed 0: its old run is superseded, the new one not yet run.
    sb.experiment(
        &EXPERIMENT
            .replace("{extra}", "")
            .replace("returns: [0, 1, 2, 4]", "returns: [9, 9, 9, 9]"),
    );
    let out = sb.sweep_run(&["--only", "method=rbrl"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let (out, s) = report(&sb, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let r4 = method(&s, "r4");
    assert_eq!(r4["counts"]["done"], 2);
    assert_eq!(r4["counts"]["missing"], 1);
    close(&r4["final_return"]["mean"], 4.0); // seeds 1 and 2 only
    let superseded = s["superseded"].as_array().unwrap();
    assert_eq!(superseded.len(), 1);
    assert!(
        superseded[0]["id"]
            .as_str()
            .unwrap()
            .starts_with("train.a.r4.s0-")
    );
}

#[test]
fn bad_options_are_clear_errors_and_write_nothing() {
    let sb = store_with("");
    for (args, msg) in [
        (vec!["--baseline", "r5"], "--baseline r5: no such method"),
        (vec!["--alpha", "1.5"], "--alpha 1.5"),
        (vec!["--format", "md,pdf"], "--format pdf"),
        (
            vec!["--correction", "sidak"],
            "'sidak' for '--correction <CORRECTION>': `sidak` is not one of: bonferroni, holm, none",
        ),
        (
            vec!["--test", "mann-whitney"],
            "`mann-whitney` is not one of: welch, student",
        ),
        (
            vec!["--metric", "mean"],
            "--metric `mean` is not one of: final, auc, both",
        ),
        (vec!["--smooth", "0"], "--smooth 0: a moving average needs"),
        (vec!["--bootstrap", "0"], "--bootstrap 0: an interval needs"),
    ] {
        let (out, _) = report(&sb, &args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(stderr(&out).contains(msg), "{args:?}: {}", stderr(&out));
        assert!(
            !sb.store().join("report").exists(),
            "{args:?} wrote a report"
        );
    }
    let out = sb.run(&["report", sb.path().join("nowhere").to_str().unwrap()]);
    assert_ne!(out.status.code(), Some(0));
}

#[test]
fn without_baseline_r4_is_the_baseline_in_its_online_form_too() {
    let sb = Sandbox::new();
    sb.experiment("name: on\nseeds: [0, 1]\nenvs: [a]\nmethods: [r4_online, surf]\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let (out, s) = report(&sb, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert_eq!(comparison(&s, "final", "surf")["baseline"], "r4_online");

    // Neither form: the error lists the stage's methods and names the flag.
    let sb = Sandbox::new();
    sb.experiment("name: pb\nseeds: [0, 1]\nenvs: [a]\nmethods: [pebble, surf]\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let (out, _) = report(&sb, &[]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(
            "stage `train` has neither r4 nor r4_online, the default baselines; its methods: pebble, surf\n  hint: name one with --baseline METHOD"
        ),
        "{}",
        stderr(&out)
    );
    assert!(!sb.store().join("report").exists());
}

#[test]
fn a_sweep_of_variants_gets_its_table_and_figure() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: abl
seeds: [0, 1]
envs: [a]
methods:
  r4-x1: {use: r4, params: {x: 0.1}}
  r4-x2: {use: r4, params: {x: 0.2}}
  r4-x4: {use: r4, params: {x: 0.4}}
{worker}
",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let (out, s) = report(&sb, &["--baseline", "r4-x1"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let a = &s["ablations"][0];
    assert_eq!(a["parameter"], "x");
    assert_eq!(a["worker_method"], "r4");
    let points: Vec<(f64, f64)> = a["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_f64().unwrap(), p[2]["mean"].as_f64().unwrap()))
        .collect();
    // The fixture's default returns: seed·100 + episode, the same for every variant.
    assert_eq!(points, vec![(0.1, 51.5), (0.2, 51.5), (0.4, 51.5)]);
    let png = sb.store().join("report/figures/sweep-a-r4.png");
    assert!(std::fs::read(png).unwrap().starts_with(b"\x89PNG"));
    let md = std::fs::read_to_string(sb.store().join("report/report.md")).unwrap();
    assert!(md.contains("## Sweep: r4 `x` in a"), "{md}");
}

/// Report version 1's TAC, over each episode's logged learned return,
/// stays available for recomputing old stores (scipy's kendalltau of the
/// overrides' returns and learned returns: -1, 1, 0.8165).
#[test]
fn the_version_1_tac_over_logged_episodes_is_kept_for_old_stores() {
    let sb = store_with("");
    let (out, s) = report(&sb, &["--tac", "episodes"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    close(
        &method(&s, "r4")["tac"]["mean"],
        (-1.0 + 1.0 + 0.8164965809277261) / 3.0,
    );
    assert_eq!(s["options"]["tac"], "episodes");
}

/// `--per rater.participant`, the paper's human-study aggregation: each
/// participant's seeds averaged first, then the test across participants.
/// Expected numbers: numpy/scipy 1.17 on the per-participant means of the
/// overrides' final returns (last 2 episodes): r4 [3.5, 4.75, 4.0], rbrl
/// [1.25, 1.0, 2.0]; AUC (numpy.trapezoid) per participant [6.25, 9.0, 7.5].
#[test]
fn per_participant_then_across_participants() {
    let experiment = "name: human
seeds: [0, 1]
envs: [a]
methods:
  r4-p1: {use: r4, params: {rater: {participant: 1}}}
  r4-p2: {use: r4, params: {rater: {participant: 2}}}
  r4-p3: {use: r4, params: {rater: {participant: 3}}}
  rbrl-p1: {use: rbrl, params: {rater: {participant: 1}}}
  rbrl-p2: {use: rbrl, params: {rater: {participant: 2}}}
  rbrl-p3: {use: rbrl, params: {rater: {participant: 3}}}
  env_reward: {}
retry: {retries: 0}
params:
  returns_by_participant:
    # participant: [seed 0's returns, seed 1's]
    '1': [[0, 1, 2, 4], [0, 2, 3, 5]]
    '2': [[1, 1, 4, 4], [1, 2, 5, 6]]
    '3': [[0, 0, 2, 2], [2, 2, 6, 6]]
overrides:
  - when: {method: [rbrl-p1, rbrl-p2, rbrl-p3]}
    params:
      returns_by_participant:
        '1': [[0, 0, 1, 1], [0, 1, 1, 2]]
        '2': [[1, 0, 2, 2], [0, 0, 0, 0]]
        '3': [[1, 1, 1, 3], [2, 2, 2, 2]]
  - {when: {method: env_reward}, params: {episodes: 4, returns_by_participant: null}}
{worker}
";
    let sb = Sandbox::new();
    sb.experiment(experiment);
    assert_eq!(sb.sweep_run(&["--jobs", "2"]).status.code(), Some(0));
    let (out, s) = report(&sb, &["--per", "rater.participant", "--baseline", "r4"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert_eq!(s["options"]["per"], "rater.participant");
    let names: Vec<&str> = s["envs"][0]["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["method"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["r4", "rbrl", "env_reward"]);
    let r4 = method(&s, "r4");
    assert_eq!(r4["counts"]["done"], 3, "three participants, not six runs");
    close(&r4["final_return"]["mean"], 4.083333333333333);
    close(&r4["final_return"]["sd"], 0.6291528696058959);
    close(&r4["auc"]["mean"], 7.583333333333333);
    assert_eq!(method(&s, "env_reward")["counts"]["done"], 2, "its runs");
    let c = comparison(&s, "final", "rbrl");
    close(&c["t"], 5.656854249492379);
    close(&c["p"], 0.005336226054554427);
    let md = std::fs::read_to_string(sb.store().join("report/report.md")).unwrap();
    assert!(
        md.contains("averaged per value of `rater.participant`"),
        "{md}"
    );
    assert!(md.contains("thin lines: the mean of its seeds"), "{md}");

    // A key no run has is a typo, not one unit per run.
    let (out, _) = report(&sb, &["--per", "rater.participnt", "--baseline", "r4"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains(
            "--per rater.participnt: no run of stage `train` has this parameter\n  hint: did you mean `rater.participant`?"
        ),
        "{}",
        stderr(&out)
    );

    // Variants that differ in more than the participant are not one method.
    let sb = Sandbox::new();
    sb.experiment(
        "name: mixed
seeds: [0]
envs: [a]
methods:
  r4-p1: {use: r4, params: {rater: {participant: 1}}}
  r4-p2: {use: r4, params: {rater: {participant: 2}, strength: 0.5}}
{worker}
",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let (out, _) = report(&sb, &["--per", "rater.participant", "--baseline", "r4"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("differ in more than `rater.participant` (`r4-p1` and `r4-p2`)"),
        "{}",
        stderr(&out)
    );
}

/// `--last` larger than the runs: the table says "mean of last K
/// episodes", so the report notes that each final return is the mean of
/// all the run has (the default 100 against online runs of 30 episodes).
#[test]
fn a_last_longer_than_the_runs_is_noted() {
    let sb = store_with("");
    let store = sb.store();
    let notes = |last: &str| {
        let out = sb.run(&["report", store.to_str().unwrap(), "--last", last, "--quiet"]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        let summary: Value =
            serde_json::from_slice(&std::fs::read(store.join("report/summary.json")).unwrap())
                .unwrap();
        summary["envs"][0]["notes"].clone()
    };
    assert_eq!(
        notes("9"),
        serde_json::json!([
            "runs have 4 episodes, fewer than --last 9: each final return is the mean of all 4"
        ])
    );
    let md = std::fs::read_to_string(store.join("report/report.md")).unwrap();
    assert!(
        md.contains("> runs have 4 episodes, fewer than --last 9"),
        "{md}"
    );
    // As many as the runs have: nothing to note.
    assert_eq!(notes("4"), serde_json::json!([]));
}

/// A method with one finished run has no SD, t-interval or test: the
/// report says why its cells are `—` (and its test is neither significant
/// nor not), and the methods text names the fewest runs of a group, not
/// the paper's five.
#[test]
fn a_method_with_one_run_is_noted_and_its_test_is_undefined() {
    let sb = store_with("exclude:\n  - {method: rbrl, seed: [1, 2]}");
    let (out, summary) = report(&sb, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert_eq!(
        summary["envs"][0]["notes"],
        serde_json::json!([
            "fewer than 2 finished runs: `rbrl` (1); their SDs, t-intervals and tests are undefined (`—`)"
        ])
    );
    let md = std::fs::read_to_string(sb.store().join("report/report.md")).unwrap();
    let row = md
        .lines()
        .find(|l| l.starts_with("| rbrl | ") && l.contains("(m = "))
        .unwrap_or_else(|| panic!("{md}"));
    let cells: Vec<&str> = row.split(" | ").collect();
    assert_eq!(cells[7], "—", "{row}");
    // r4 and env_reward have 3 runs, rbrl the one without a t-interval.
    assert!(
        md.contains("at n = 3, the fewest runs of a group here"),
        "{md}"
    );

    // Three runs each: no note, and the test is a plain yes or no.
    let sb = store_with("");
    let (_, summary) = report(&sb, &[]);
    assert_eq!(summary["envs"][0]["notes"], serde_json::json!([]));
    let md = std::fs::read_to_string(sb.store().join("report/report.md")).unwrap();
    assert!(md.contains("at n = 3, the fewest runs"), "{md}");

    // One run a method: no t-interval anywhere, so no advice to read it.
    let sb = store_with("exclude:\n  - {seed: [1, 2]}");
    let (out, _) = report(&sb, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let md = std::fs::read_to_string(sb.store().join("report/report.md")).unwrap();
    assert!(md.contains("(10000 resamples, seeded)"), "{md}");
}
