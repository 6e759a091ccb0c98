//! The real thing: `experiments/smoke.yaml` with the project's Python
//! workers (SB3 SAC on MuJoCo), end to end. Builds the workers' Python
//! environment on first use unless SWEEP_PYTHON names one.

mod common;
use std::path::Path;

use common::*;
use serde_json::Value;

#[test]
fn smoke_experiment_runs_real_workers_end_to_end() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let sb = Sandbox::new();
    let store = sb.store();
    let out = std::process::Command::new(sweep_bin())
        .args([
            "run",
            "experiments/smoke.yaml",
            "--store",
            store.to_str().unwrap(),
            "--progress",
            "plain",
        ])
        .current_dir(root)
        .output()
        .unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("TAC of each learned reward against the true return"),
        "{err}"
    );

    let plan: Value =
        serde_json::from_slice(&std::fs::read(store.join("plan.json")).unwrap()).unwrap();
    let jobs = plan["jobs"].as_array().unwrap();
    assert!(jobs.len() >= 4);
    let envs: std::collections::BTreeSet<&str> =
        jobs.iter().filter_map(|j| j["env"].as_str()).collect();
    let seeds: std::collections::BTreeSet<u64> =
        jobs.iter().filter_map(|j| j["seed"].as_u64()).collect();
    assert!(envs.len() >= 2 && seeds.len() >= 2, "{envs:?} {seeds:?}");

    for job in jobs {
        let dir = store.join("runs").join(job["id"].as_str().unwrap());
        let status = sb.status(&dir);
        assert_eq!(status["state"], "succeeded", "{}", dir.display());
        let events = std::fs::read_to_string(dir.join("events.jsonl")).unwrap();
        let events: Vec<Value> = events
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let done = events.iter().find(|e| e["event"] == "done").unwrap();
        let updates = done["summary"]["gradient_updates"].as_u64().unwrap();
        assert!(
            updates >= 200,
            "{}: only {updates} SAC updates",
            dir.display()
        );
        let episodes = events.iter().filter(|e| e["event"] == "episode").count();
        assert!(episodes >= 2, "{}: {episodes} episodes", dir.display());
        assert!(
            events
                .iter()
                .all(|e| e["event"] != "episode" || e["env_return"].is_f64())
        );

        let start = events.iter().find(|e| e["event"] == "start").unwrap();
        assert_eq!(start["threads"], 1);
        assert!(start["packages"]["torch"].is_string());
        assert!(start["packages"]["stable-baselines3"].is_string());
        let manifest: Value =
            serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
        assert_eq!(manifest["worker"]["packages"], start["packages"]);
        assert!(manifest["sweep"]["lock_file_sha256"].is_string());
        assert!(dir.join("metrics.parquet").is_file());

        match (job["stage"].as_str(), job["method"].as_str()) {
            (Some("collect"), _) => assert!(dir.join("artifacts/dataset.npz").is_file()),
            (Some("train"), Some("r4" | "rbrl")) => {
                // SAC trained on the learned reward, and logged both returns.
                assert!(
                    events
                        .iter()
                        .any(|e| e["event"] == "episode" && e["learned_return"].is_f64())
                );
                assert!(done["summary"]["tac"].is_f64() || done["summary"]["tac"].is_null());
                assert!(dir.join("artifacts/tac_pairs.npz").is_file());
                assert!(dir.join("artifacts/reward_model.pt").is_file());
            }
            _ => {}
        }
    }
    let stages: std::collections::BTreeSet<&str> =
        jobs.iter().filter_map(|j| j["stage"].as_str()).collect();
    assert_eq!(stages, ["collect", "train"].into_iter().collect());
}
