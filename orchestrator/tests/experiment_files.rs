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
        "experiments/offline-mini.yaml",
        "experiments/ablations/noise.yaml",
        "experiments/ablations/classes.yaml",
        "experiments/ablations/strength.yaml",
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
                assert_eq!(
                    params["reward"]["normalize"], false,
                    "the reference's raw r̂"
                );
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

/// (method name, the worker it uses, one parameter's value) per train job.
fn variants(p: &Value, pointer: &str) -> Vec<(String, String, Value)> {
    let mut out: Vec<(String, String, Value)> = p["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|j| j["stage"] == "train" && j["seed"] == 0)
        .map(|j| {
            (
                j["method"].as_str().unwrap().to_string(),
                j["uses"]["method"].as_str().unwrap().to_string(),
                j["params"].pointer(pointer).cloned().unwrap_or(Value::Null),
            )
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

#[test]
fn ablations_sweep_the_papers_axes_and_share_offline_minis_datasets() {
    let collect_ids = |p: &Value| -> Vec<Value> {
        p["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|j| j["stage"] == "collect")
            .map(|j| j["id"].clone())
            .collect()
    };
    let mini = collect_ids(&plan("experiments/offline-mini.yaml"));
    assert_eq!(mini.len(), 2);

    let noise = plan("experiments/ablations/noise.yaml");
    assert_eq!(noise["totals"]["jobs"], 18 * 5 + 1);
    let levels: Vec<f64> = (0..=8).map(|i| i as f64 / 10.0).collect();
    for method in ["r4", "rbrl"] {
        let got: Vec<f64> = variants(&noise, "/rater/noise")
            .into_iter()
            .filter(|(_, uses, _)| uses == method)
            .map(|(_, _, v)| v.as_f64().unwrap())
            .collect();
        let mut sorted = got.clone();
        sorted.sort_by(f64::total_cmp);
        assert_eq!(sorted, levels, "{method}");
    }
    assert!(
        mini.contains(&collect_ids(&noise)[0]),
        "noise reuses offline-mini's IDP data"
    );

    let classes = plan("experiments/ablations/classes.yaml");
    for (name, uses, n) in variants(&classes, "/rater/n_classes") {
        assert!(name.starts_with(&uses), "{name} uses {uses}");
        assert!([2, 3, 4, 6, 8].contains(&n.as_u64().unwrap()), "{name}");
    }
    assert!(mini.contains(&collect_ids(&classes)[0]));

    let strength = plan("experiments/ablations/strength.yaml");
    let eps: Vec<f64> = variants(&strength, "/strength")
        .into_iter()
        .map(|(_, uses, v)| {
            assert_eq!(uses, "r4");
            v.as_f64().unwrap()
        })
        .collect();
    assert_eq!(eps.len(), 5);
    assert_eq!(eps.iter().cloned().fold(f64::INFINITY, f64::min), 0.065);
    assert_eq!(eps.iter().cloned().fold(0.0, f64::max), 1.0);
}
