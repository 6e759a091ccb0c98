//! `sweep audit STORE` on a store of fixture runs: untouched it passes;
//! each kind of damage fails the check that should catch it, with evidence.

mod common;
use std::path::Path;

use common::*;
use serde_json::Value;

fn fresh_store() -> Sandbox {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0, 1]\nenvs: [a]\nmethods: [m1, m2]\n{worker}\n");
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    sb
}

/// The audit's exit code and its checks by name.
fn audit(sb: &Sandbox) -> (Option<i32>, Value) {
    let out = sb.run(&["audit", sb.store().to_str().unwrap(), "--json"]);
    let checks: Value = serde_json::from_slice(&out.stdout).unwrap();
    (out.status.code(), checks)
}

fn check<'a>(checks: &'a Value, name: &str) -> &'a Value {
    checks
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap()
}

fn evidence(c: &Value) -> String {
    c["evidence"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap())
        .collect::<Vec<_>>()
        .join("\n")
}

fn edit_json(path: &Path, f: impl FnOnce(&mut Value)) {
    let mut v: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

#[test]
fn an_untouched_store_passes_and_the_report_is_written() {
    let sb = fresh_store();
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(0), "{checks:#}");
    for c in checks.as_array().unwrap() {
        assert_ne!(c["level"], "fail", "{c:#}");
    }
    assert!(
        evidence(check(&checks, "integrity")).contains("4 runs' metrics re-ingested byte for byte")
    );
    let md = std::fs::read_to_string(sb.store().join("audit/audit.md")).unwrap();
    assert!(md.contains("| completeness | Pass |"), "{md}");
}

#[test]
fn a_deleted_run_fails_completeness() {
    let sb = fresh_store();
    let victim = sb.run_dirs().remove(0);
    std::fs::remove_dir_all(&victim).unwrap();
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(1));
    let c = check(&checks, "completeness");
    assert_eq!(c["level"], "fail");
    let name = victim.file_name().unwrap().to_str().unwrap();
    assert!(evidence(c).contains(&format!("missing: {name}")), "{c:#}");
}

#[test]
fn a_tampered_metrics_file_fails_integrity() {
    let sb = fresh_store();
    let run = sb.run_dirs().remove(1);
    let path = run.join("metrics.parquet");
    let mut bytes = std::fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xff;
    std::fs::write(&path, bytes).unwrap();
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(1));
    let c = check(&checks, "integrity");
    assert_eq!(c["level"], "fail");
    assert!(
        evidence(c).contains("metrics.parquet changed since it was written"),
        "{c:#}"
    );
}

#[test]
fn a_changed_lock_hash_or_another_commit_fails_provenance() {
    for (field, value, words) in [
        ("lock_file_sha256", "0000", "lock-file sha256"),
        (
            "git",
            r#"{"commit": "abc123", "dirty": false}"#,
            "commit abc123",
        ),
    ] {
        let sb = fresh_store();
        let run = sb.run_dirs().remove(0);
        edit_json(&run.join("manifest.json"), |m| {
            m["sweep"][field] = serde_json::from_str(value).unwrap_or(Value::from(value));
        });
        let (code, checks) = audit(&sb);
        assert_eq!(code, Some(1), "{field}");
        let c = check(&checks, "provenance");
        assert_eq!(c["level"], "fail", "{field}: {c:#}");
        assert!(evidence(c).contains(words), "{field}: {c:#}");
    }
}

#[test]
fn a_run_of_another_spec_under_an_id_fails_identity() {
    let sb = fresh_store();
    let run = sb.run_dirs().remove(0);
    edit_json(&run.join("job.json"), |j| {
        j["spec"]["params"] = serde_json::json!({"episodes": 7});
    });
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(1));
    let c = check(&checks, "identity");
    assert_eq!(c["level"], "fail");
    assert!(
        evidence(c).contains("a run of another spec sits under this id"),
        "{c:#}"
    );
}

#[test]
fn runs_kept_from_an_older_plan_are_listed() {
    let sb = fresh_store();
    let out = sb.sweep_run(&["--set", "params.episodes=4"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(0));
    let c = check(&checks, "completeness");
    assert_eq!(c["level"], "warn");
    assert_eq!(
        evidence(c).matches("kept from an older plan").count(),
        4,
        "{c:#}"
    );
}

#[test]
fn reruns_are_compared_bit_for_bit_and_a_noisy_worker_fails_determinism() {
    let sb = fresh_store();
    let out = sb.run(&[
        "audit",
        sb.store().to_str().unwrap(),
        "--json",
        "--rerun",
        "2",
    ]);
    let checks: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(out.status.code(), Some(0), "{checks:#}");
    let c = check(&checks, "determinism");
    assert_eq!(c["level"], "pass", "{c:#}");
    assert_eq!(
        evidence(c).matches("identical bit for bit").count(),
        2,
        "{c:#}"
    );

    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {noisy: true}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let out = sb.run(&[
        "audit",
        sb.store().to_str().unwrap(),
        "--json",
        "--rerun",
        "1",
        "--steps",
        "20",
    ]);
    let checks: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(out.status.code(), Some(1));
    let c = check(&checks, "determinism");
    assert_eq!(c["level"], "fail", "{c:#}");
    let e = evidence(c);
    assert!(
        e.contains("episodes differ from episode 1 on (of 2)") && e.contains("largest |Δ return|"),
        "{e}"
    );
    assert!(e.contains("first 20 steps"), "{e}");

    // Fewer steps than one episode compare nothing: said as such, with the
    // --steps that would compare one.
    let out = sb.run(&["audit", "store", "--json", "--rerun", "1", "--steps", "5"]);
    assert_eq!(out.status.code(), Some(1));
    let checks: Value = serde_json::from_slice(&out.stdout).unwrap();
    let e = evidence(check(&checks, "determinism"));
    assert!(
        e.contains("no episode ends within its first 5 steps (its first ends at step 10); give --steps 10 or more"),
        "{e}"
    );
    // --steps 0, or without --rerun (where it would do nothing): usage errors.
    for args in [
        &["--rerun", "1", "--steps", "0"][..],
        &["--steps", "20"],
        &["--rerun", "0", "--steps", "20"],
    ] {
        let out = sb.run(&[&["audit", "store"][..], args].concat());
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
    }
}

/// A store audited while its sweep runs: a run in its first attempt has
/// no manifest yet, which is not damage; a finished run without one is.
#[test]
fn only_a_finished_run_without_its_manifest_fails_provenance() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods:\n  m1: {}\n  m2: {params: {sleep: 60}}\n{worker}\n",
    );
    let mut sweep = sb
        .cmd(&["run", "exp.yaml", "--store", "store", "--progress", "none"])
        .spawn()
        .unwrap();
    let run_of = |sb: &Sandbox, method: &str| {
        sb.run_dirs()
            .into_iter()
            .find(|d| d.to_string_lossy().contains(&format!(".{method}.")))
    };
    wait_until(
        "m1 to finish and m2 to run",
        std::time::Duration::from_secs(20),
        || {
            run_of(&sb, "m1").is_some_and(|d| {
                std::fs::read_to_string(d.join("status.json"))
                    .is_ok_and(|s| s.contains("\"succeeded\""))
            }) && run_of(&sb, "m2").is_some_and(|d| read_pid(&d.join("pid")).is_some())
        },
    );
    let (_, checks) = audit(&sb);
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(sweep.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    sweep.wait().unwrap();
    // (A fixture worker records no packages: a warning, not a failure.)
    let c = check(&checks, "provenance");
    assert_ne!(c["level"], "fail", "{c:#}");
    assert!(!evidence(c).contains("no manifest.json"), "{c:#}");
    assert_eq!(check(&checks, "completeness")["level"], "fail");

    let m1 = run_of(&sb, "m1").unwrap();
    std::fs::remove_file(m1.join("manifest.json")).unwrap();
    let (_, checks) = audit(&sb);
    let c = check(&checks, "provenance");
    assert_eq!(c["level"], "fail", "{c:#}");
    let e = evidence(c);
    let missing: Vec<&str> = e
        .lines()
        .filter(|l| l.contains("no manifest.json"))
        .collect();
    assert!(missing.len() == 1 && missing[0].contains(".m1."), "{e}");
}

#[test]
fn methods_with_different_budgets_fail_protocol_parity() {
    let sb = Sandbox::new();
    // m1's budget at the top of params, as collect's and env_reward's were
    // in stores written before every SAC setting went under `sac:`.
    sb.experiment(
        "name: t\nseeds: [0, 1]\nenvs: [a]\nmethods:\n  m1: {params: {total_steps: 300}}\n  m2: {params: {sac: {total_steps: 400}}}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(1));
    let c = check(&checks, "protocol parity");
    assert_eq!(c["level"], "fail");
    let e = evidence(c);
    assert!(
        e.contains("300 steps for m1") && e.contains("400 steps for m2"),
        "{e}"
    );
}

/// One comparison on two SAC implementations is not like for like
/// (issue 16): the audit names each backend with its methods.
#[test]
fn methods_on_different_sac_backends_fail_protocol_parity() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods:\n  m1: {params: {sac: {backend: lean, precision: bf16}}}\n  m2: {params: {sac: {backend: sb3}}}\n  m3: {}\n  m4: {params: {sac: {backend: lean, matmul: onednn}}}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(1));
    let c = check(&checks, "protocol parity");
    assert_eq!(c["level"], "fail");
    let e = evidence(c);
    assert!(
        e.contains("SAC backend lean (bf16) for m1")
            && e.contains("SAC backend sb3 (fp32) for m2, m3")
            && e.contains("SAC backend lean (fp32, matmul onednn) for m4"),
        "{e}"
    );
}

/// Where the backend is the treatment (issue 16's equivalence runs: one
/// method and its variant on the other backend), nothing is mixed; a
/// second method on one backend only mixes again.
#[test]
fn a_method_run_on_each_backend_as_variants_passes_protocol_parity() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods:\n  m: {}\n  m-lean: {use: m, params: {sac: {backend: lean}}}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(0), "{checks:#}");
    let c = check(&checks, "protocol parity");
    assert_eq!(c["level"], "pass", "{c:#}");
    let e = evidence(c);
    assert!(
        e.contains("the backend is what is compared, not mixed: m each ran on SAC backend lean (fp32) and SAC backend sb3 (fp32)"),
        "{e}"
    );

    // Two lean variants that differ in the matmul library alone are two
    // backends too.
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods:\n  m: {}\n  m-lean: {use: m, params: {sac: {backend: lean}}}\n  m-dnn: {use: m, params: {sac: {backend: lean, matmul: onednn}}}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(0), "{checks:#}");
    let e = evidence(check(&checks, "protocol parity"));
    assert!(
        e.contains("m each ran on SAC backend lean (fp32) and SAC backend lean (fp32, matmul onednn) and SAC backend sb3 (fp32)"),
        "{e}"
    );

    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods:\n  m: {}\n  m-lean: {use: m, params: {sac: {backend: lean}}}\n  other: {}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(1));
    let e = evidence(check(&checks, "protocol parity"));
    assert!(e.contains("SAC backend sb3 (fp32) for m, other"), "{e}");
}

#[test]
fn a_report_number_that_is_not_what_the_runs_give_fails_recompute() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1, 2]\nenvs: [a]\nmethods: [r4, env_reward]\nparams: {episodes: 5}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let store = sb.store();
    let out = sb.run(&["report", store.to_str().unwrap(), "--quiet", "--no-figures"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(0), "{checks:#}");
    assert!(evidence(check(&checks, "recompute")).contains("recomputed to 1e-12"));

    // The notes beside the tables are prose a later sweep may word or add
    // to (the one on runs shorter than --last, here the default 100
    // against 5 episodes, came later): not numbers, so not compared.
    let path = store.join("report/summary.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["envs"][0]["notes"].as_array().unwrap().len(), 1, "{v:#}");
    v["envs"][0]["notes"] = Value::Array(Vec::new());
    std::fs::write(&path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(0), "{checks:#}");

    // A mean nudged in its 10th digit.
    let mean = &mut v["envs"][0]["methods"][0]["final_return"]["mean"];
    let nudged = mean.as_f64().unwrap() * (1.0 + 1e-10);
    *mean = Value::from(nudged);
    std::fs::write(&path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(1));
    let c = check(&checks, "recompute");
    assert_eq!(c["level"], "fail");
    assert!(
        evidence(c).contains(".envs[0].methods[0].final_return.mean: reported"),
        "{c:#}"
    );
}

/// A report made with `--equivalence` is recomputed with it: the option
/// reads back, and an equivalence number that is not what the runs give,
/// or one taken out, fails.
#[test]
fn an_equivalence_report_is_recomputed_with_its_margin() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1, 2]\nenvs: [a]\nmethods: [r4, env_reward]\nparams: {episodes: 5}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let store = sb.store();
    let args = ["report", store.to_str().unwrap(), "--quiet", "--no-figures"];
    let out = sb.run(&[&args[..], &["--equivalence", "1.5"]].concat());
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(0), "{checks:#}");
    assert!(evidence(check(&checks, "recompute")).contains("recomputed to 1e-12"));

    let path = store.join("report/summary.json");
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let comparison = &mut v["envs"][0]["comparisons"][0];
    assert_eq!(comparison["equivalence"]["margin_sd"], 1.5);
    comparison["equivalence"]["p"] = Value::from(0.5);
    std::fs::write(&path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(1));
    let c = check(&checks, "recompute");
    assert!(
        evidence(c).contains(".envs[0].comparisons[0].equivalence.p: reported"),
        "{c:#}"
    );

    // A test taken out of the report is a difference too.
    let comparison = &mut v["envs"][0]["comparisons"][0];
    comparison.as_object_mut().unwrap().remove("equivalence");
    std::fs::write(&path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(1));
    let c = check(&checks, "recompute");
    assert!(
        evidence(c).contains(".envs[0].comparisons[0].equivalence: not in the report"),
        "{c:#}"
    );
}

#[test]
fn commits_that_differ_while_the_worker_source_is_the_same_are_flagged_not_failed() {
    let sb = fresh_store();
    for (i, run) in sb.run_dirs().iter().enumerate() {
        edit_json(&run.join("manifest.json"), |m| {
            m["worker"]["worker"] = serde_json::json!({"source_sha256": "same"});
            if i == 0 {
                m["sweep"]["git"] = serde_json::json!({"commit": "abc123", "dirty": false});
            }
        });
    }
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(0), "{checks:#}");
    let c = check(&checks, "provenance");
    assert_eq!(c["level"], "warn");
    assert!(
        evidence(c).contains("worker source hash is the same"),
        "{c:#}"
    );
}

#[test]
fn provenance_no_run_recorded_is_a_warning_and_a_manifest_off_its_schema_fails() {
    // Every run without a lock hash agrees with every other: that used to
    // pass as one value, "(none)".
    let sb = fresh_store();
    for run in sb.run_dirs() {
        edit_json(&run.join("manifest.json"), |m| {
            m["sweep"]["lock_file_sha256"] = Value::Null;
        });
    }
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(0), "{checks:#}");
    let c = check(&checks, "provenance");
    assert_eq!(c["level"], "warn", "{c:#}");
    assert!(
        evidence(c).contains("4 run(s) record no lock-file sha256"),
        "{c:#}"
    );

    let run = sb.run_dirs().remove(2);
    edit_json(&run.join("manifest.json"), |m| {
        m["threads"] = Value::from("two");
    });
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(1));
    let c = check(&checks, "provenance");
    assert_eq!(c["level"], "fail", "{c:#}");
    let name = run.file_name().unwrap().to_str().unwrap();
    let text = evidence(c);
    assert!(
        text.lines()
            .any(|l| l.contains(name) && l.contains("manifest.json") && l.contains("line")),
        "{c:#}"
    );
}

/// A report made before TAC meant the final model's (report version 1, no
/// `report_version` field) recomputes by its own definition: over the
/// episodes' logged learned returns (issue 13).
#[test]
fn a_version_1_report_is_recomputed_by_its_own_tac_definition() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1, 2]\nenvs: [a]\nmethods: [r4]\nparams: {returns: [0, 1, 3], learned: [2, 1, 0], tac: 0.5}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let store = sb.store();
    let out = sb.run(&[
        "report",
        store.to_str().unwrap(),
        "--quiet",
        "--no-figures",
        "--tac",
        "episodes",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let path = store.join("report/summary.json");
    edit_json(&path, |v| {
        // As version 1 wrote it: no version, no TAC option.
        v.as_object_mut().unwrap().remove("report_version");
        v["options"].as_object_mut().unwrap().remove("tac");
        assert_eq!(v["envs"][0]["methods"][0]["tac"]["mean"], -1.0);
    });
    let (code, checks) = audit(&sb);
    assert_eq!(code, Some(0), "{checks:#}");
    assert!(evidence(check(&checks, "recompute")).contains("recomputed to 1e-12"));
}
