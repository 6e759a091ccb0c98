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
                // The worker's TAC is Kendall's τ-b of the episodes it
                // played on the fixed learned reward: recomputed here by
                // the plain O(n²) definition, apart from the stats crate.
                let pairs: Vec<(f64, f64)> = events
                    .iter()
                    .filter(|e| e["event"] == "episode")
                    .map(|e| {
                        (
                            e["env_return"].as_f64().unwrap(),
                            e["learned_return"].as_f64().unwrap(),
                        )
                    })
                    .collect();
                let tac = done["summary"]["tac"]
                    .as_f64()
                    .unwrap_or_else(|| panic!("{}: no TAC in {}", dir.display(), done["summary"]));
                let want = tau_b_by_definition(&pairs);
                assert!(
                    (tac - want).abs() < 1e-9,
                    "{}: TAC {tac}, τ-b of its episodes {want}",
                    dir.display()
                );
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

/// τ-b = (C − D) / √((n₀ − n₁)(n₀ − n₂)) over all pairs, n₁ and n₂ the
/// pairs tied in the first and in the second value.
fn tau_b_by_definition(pairs: &[(f64, f64)]) -> f64 {
    let (mut concordant, mut discordant) = (0.0f64, 0.0f64);
    let (mut ties_x, mut ties_y, mut n0) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..pairs.len() {
        for j in i + 1..pairs.len() {
            let dx = pairs[i].0 - pairs[j].0;
            let dy = pairs[i].1 - pairs[j].1;
            n0 += 1.0;
            if dx == 0.0 {
                ties_x += 1.0;
            }
            if dy == 0.0 {
                ties_y += 1.0;
            }
            if dx * dy > 0.0 {
                concordant += 1.0;
            } else if dx * dy < 0.0 {
                discordant += 1.0;
            }
        }
    }
    (concordant - discordant) / ((n0 - ties_x) * (n0 - ties_y)).sqrt()
}
