//! The shipped experiment files validate and expand to the grids they
//! promise; the paper's files hold the paper's values.

mod common;
use std::path::Path;

use common::*;
use serde_json::Value;

fn plan(file: &str) -> Value {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let store = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(sweep_bin())
        .args([
            "plan",
            file,
            "--json",
            "--store",
            store.path().to_str().unwrap(),
        ])
        .current_dir(root)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{file}: {}", stderr(&out));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn jobs<'a>(plan: &'a Value, stage: &str, env: &str, method: Option<&str>) -> Vec<&'a Value> {
    plan["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|j| {
            j["stage"] == stage && j["env"] == env && method.is_none_or(|m| j["method"] == m)
        })
        .collect()
}

#[test]
fn every_shipped_experiment_file_validates() {
    for file in [
        "experiments/smoke.yaml",
        "experiments/quickstart.yaml",
        "experiments/paper/offline.yaml",
    ] {
        let p = plan(file);
        assert!(p["totals"]["jobs"].as_u64().unwrap() > 0, "{file}");
    }
}

#[test]
fn paper_offline_matches_the_papers_tables() {
    let p = plan("experiments/paper/offline.yaml");
    // 3 envs x 3 methods x 5 seeds, plus one collect job per env.
    assert_eq!(p["totals"]["jobs"], 48);
    // (env, reward updates, model, number of bins, SAC episodes)
    let table = [
        ("reacher", 15000, "medium", 4, 5000),
        ("inverted_double_pendulum", 3000, "medium", 4, 650),
        ("half_cheetah", 1000, "large", 6, 1000),
    ];
    for (env, updates, model, _bins, episodes) in table {
        assert_eq!(jobs(&p, "collect", env, None).len(), 1);
        for method in ["r4", "rbrl"] {
            let js = jobs(&p, "train", env, Some(method));
            let seeds: Vec<u64> = js.iter().map(|j| j["seed"].as_u64().unwrap()).collect();
            assert_eq!(seeds, vec![0, 1, 2, 3, 4], "{env} {method}");
            for j in js {
                let params = &j["params"];
                assert_eq!(params["reward"]["updates"], updates, "{env} {method}");
                assert_eq!(params["reward"]["model"], model);
                assert_eq!(params["reward"]["batch"], 64);
                assert_eq!(params["rater"]["bins"], "paper");
                assert_eq!(params["sac"]["total_episodes"], episodes);
                if method == "r4" {
                    assert_eq!(params["strength"], 1.0);
                }
                assert_eq!(j["needs"].as_array().unwrap().len(), 1);
            }
        }
        for j in jobs(&p, "train", env, Some("env_reward")) {
            assert_eq!(j["params"]["total_episodes"], episodes);
        }
    }
}

#[test]
fn paper_human_reads_one_participant_per_run() {
    let p = plan("experiments/paper/human.yaml");
    assert_eq!(p["totals"]["jobs"], 30); // 2 envs x 3 methods x 5 seeds
    for env in ["reacher", "hopper"] {
        for j in jobs(&p, "train", env, Some("r4")) {
            assert_eq!(j["params"]["rater"]["source"], "human");
            assert!(
                j["needs"].as_array().unwrap().is_empty(),
                "no collect stage: the data is the human dataset"
            );
        }
        for j in jobs(&p, "train", env, Some("env_reward")) {
            assert!(j["params"].get("rater").is_none());
        }
    }
}
