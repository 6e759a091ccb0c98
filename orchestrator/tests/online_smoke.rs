//! The online methods for real: `experiments/online-smoke.yaml` runs every
//! online method and `env_reward` on walker_stand (dm_control) through
//! `sweep run`, and each reward-learning run's events must show the whole
//! feedback cycle — queries, reward updates, relabelling — more than once.

mod common;
use std::path::Path;

use common::*;
use serde_json::Value;

fn events(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn count(events: &[Value], kind: &str) -> usize {
    events.iter().filter(|e| e["event"] == kind).count()
}

#[test]
fn every_online_method_runs_the_feedback_cycle_through_sweep_run() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let sb = Sandbox::new();
    let store = sb.store();
    let out = std::process::Command::new(sweep_bin())
        .args(["run", "experiments/online-smoke.yaml", "--store"])
        .arg(&store)
        .args(["--progress", "plain"])
        .current_dir(root)
        .output()
        .unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");

    let plan: Value =
        serde_json::from_slice(&std::fs::read(store.join("plan.json")).unwrap()).unwrap();
    let methods: std::collections::BTreeSet<&str> = plan["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|j| j["method"].as_str())
        .collect();
    let expected = [
        "env_reward",
        "pebble",
        "qpa",
        "r4_online",
        "rbrl_online",
        "surf",
    ];
    assert_eq!(methods, expected.into_iter().collect());

    for job in plan["jobs"].as_array().unwrap() {
        let dir = store.join("runs").join(job["id"].as_str().unwrap());
        assert_eq!(sb.status(&dir)["state"], "succeeded", "{}", dir.display());
        let events = events(&dir);
        let episodes: Vec<&Value> = events.iter().filter(|e| e["event"] == "episode").collect();
        assert!(episodes.len() >= 2, "{}", dir.display());
        assert!(episodes.iter().all(|e| e["env_return"].is_f64()));
        if job["method"] == "env_reward" {
            continue;
        }
        let at = dir.display();
        assert!(count(&events, "query") >= 2, "{at}: fewer than two queries");
        assert!(count(&events, "reward_update") >= 2, "{at}");
        assert!(count(&events, "relabel") >= 2, "{at}");
        // Each relabelling rewrote every transition stored by then; only
        // R4 (set so in the file) rescales the reward to unit SD.
        for relabel in events.iter().filter(|e| e["event"] == "relabel") {
            assert_eq!(relabel["transitions"], relabel["step"], "{at}");
            let scale = relabel["scale"].as_f64().unwrap();
            if job["method"] == "r4_online" {
                assert!(scale > 0.0 && scale != 1.0, "{at}: scale {scale}");
            } else {
                assert_eq!(scale, 1.0, "{at}");
            }
        }
        let done = events.iter().find(|e| e["event"] == "done").unwrap();
        let summary = &done["summary"];
        assert_eq!(summary["feedback"], 18, "{at}: the budget is 18");
        // Episodes carry the learned return and the feedback used so far,
        // which never decreases.
        assert!(episodes.iter().all(|e| e["learned_return"].is_f64()));
        let feedback: Vec<u64> = episodes
            .iter()
            .map(|e| e["feedback"].as_u64().unwrap())
            .collect();
        assert!(feedback.windows(2).all(|w| w[0] <= w[1]), "{at}");
        assert!(dir.join("artifacts/tac_pairs.npz").is_file(), "{at}");
        assert!(dir.join("artifacts/reward_model.pt").is_file(), "{at}");
    }
}
