//! `sweep audit claims`: the shipped example's verdicts, and a bad file's
//! errors naming line and key.

mod common;
use std::path::Path;

use common::*;
use serde_json::Value;

#[test]
fn the_example_file_flags_the_constructed_rows_only() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let sb = Sandbox::new();
    let out_dir = sb.path().join("out");
    let out = sb.run(&[
        "audit",
        "claims",
        root.join("experiments/claims/example.yaml")
            .to_str()
            .unwrap(),
        "--json",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let rows: Value = serde_json::from_slice(&out.stdout).unwrap();
    let consistent: Vec<bool> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["consistent"].as_bool().unwrap())
        .collect();
    assert_eq!(consistent, [true, true, false, false]);
    assert!(
        rows[0]["consistent_under"]
            .as_array()
            .unwrap()
            .contains(&Value::from("Welch, SD ddof=1"))
    );
    assert!(rows[2]["reproduced_with_n"]["n"].as_u64().unwrap() >= 9);
    assert_eq!(rows[3]["grim"][0]["mean"], false);
    let table = std::fs::read_to_string(out_dir.join("claims.md")).unwrap();
    assert!(table.starts_with("| # | comparison |"), "{table}");
    assert_eq!(table.lines().count(), 2 + 4);
}

#[test]
fn a_bad_claims_file_names_line_and_key_and_writes_nothing() {
    let sb = Sandbox::new();
    let file = sb.path().join("claims.yaml");
    std::fs::write(
        &file,
        "comparisons:\n  - a: {mean: 1, sd: 1, n: 1}\n    b: {mean: x, sd: 1, n: 5}\n    p: 0.5\n    decimals: {mean: 0, sd: 0}\n",
    )
    .unwrap();
    let out_dir = sb.path().join("out");
    let out = sb.run(&[
        "audit",
        "claims",
        file.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.contains("claims.yaml:2:") && err.contains("comparisons[0].a.n"),
        "{err}"
    );
    assert!(
        err.contains("claims.yaml:3:") && err.contains("comparisons[0].b.mean"),
        "{err}"
    );
    assert!(err.contains("comparisons[0].decimals.p"), "{err}");
    assert!(!out_dir.exists());
}

/// Issue 14: a typo'd key used to be dropped silently, so a row checked
/// other numbers than the ones printed.
#[test]
fn a_typo_in_a_claims_key_is_an_error_with_a_suggestion() {
    let sb = Sandbox::new();
    let file = sb.path().join("claims.yaml");
    std::fs::write(
        &file,
        "comparisons:\n  - a: {mean: 1, sd: 1, n: 5}\n    b: {mean: 2, sdev: 1, n: 5}\n    p: 0.5\n    tset: welch\n    decimals: {mean: 0, sd: 0, p: 1, dof: 1}\n",
    )
    .unwrap();
    let out = sb.run(&["audit", "claims", file.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.contains("claims.yaml:3:")
            && err.contains("comparisons[0].b.sdev")
            && err.contains("did you mean `sd`?"),
        "{err}"
    );
    assert!(
        err.contains("claims.yaml:5:")
            && err.contains("comparisons[0].tset")
            && err.contains("did you mean `test`?"),
        "{err}"
    );
    assert!(err.contains("comparisons[0].decimals.dof"), "{err}");
}

/// A number no printed statistic can be (a negative SD, a p above 1, df
/// of 0 or less, a bound `< 0`) is bad input at its key, not a row found
/// "inconsistent"; a missing `decimals` is one error, not one per number.
#[test]
fn an_impossible_statistic_is_bad_input() {
    let sb = Sandbox::new();
    let file = sb.path().join("claims.yaml");
    std::fs::write(
        &file,
        "comparisons:\n  - a: {mean: 1, sd: -1, n: 5}\n    b: {mean: 2, sd: 1, n: 5}\n    t: 1\n    df: 0\n    p: 1.5\n    decimals: {mean: 0, sd: 0, t: 0, df: 0, p: 1}\n  - a: {mean: 1, sd: 1, n: 5}\n    b: {mean: 2, sd: 1, n: 5}\n    p: \"< 0\"\n  - a: {mean: 1, sd: 1, n: 5}\n    b: {mean: 2, sd: 1, n: 5}\n    t: 2\n",
    )
    .unwrap();
    let out = sb.run(&["audit", "claims", file.to_str().unwrap()]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    for expected in [
        "claims.yaml:2:22: key `comparisons[0].a.sd`: -1 is not a standard deviation",
        "claims.yaml:5:9: key `comparisons[0].df`: 0 is not degrees of freedom",
        "claims.yaml:6:8: key `comparisons[0].p`: 1.5 is not a p-value",
        "claims.yaml:10:8: key `comparisons[1].p`: `< 0`: give a number",
    ] {
        assert!(err.contains(expected), "expected {expected:?} in:\n{err}");
    }
    // Rows 2 and 3 lack `decimals`: once each.
    assert_eq!(err.matches("missing `decimals`").count(), 2, "{err}");
    assert!(!err.contains("inconsistent"), "{err}");
}
