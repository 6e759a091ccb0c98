//! The shipped experiment files validate and expand to the grids they
//! promise; the paper's files hold the paper's values.

mod common;
use std::path::Path;

use common::*;
use serde_json::Value;

fn plan(file: &str) -> Value {
    plan_with(file, &[])
}

fn plan_with(file: &str, extra: &[&str]) -> Value {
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
        .args(extra)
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
        "experiments/online-smoke.yaml",
        "experiments/online-mini.yaml",
        "experiments/paper/online.yaml",
        "experiments/ablations/online-sampling-schedule.yaml",
    ] {
        let p = plan(file);
        assert!(p["totals"]["jobs"].as_u64().unwrap() > 0, "{file}");
    }
}

#[test]
fn the_paper_files_follow_the_paper_and_switch_to_the_code_with_one_flag() {
    for file in [
        "experiments/paper/offline.yaml",
        "experiments/paper/online.yaml",
        "experiments/paper/human.yaml",
    ] {
        for (p, protocol) in [
            (plan(file), "paper"),
            (
                plan_with(file, &["--set", "params.protocol=reference"]),
                "reference",
            ),
        ] {
            for j in p["jobs"].as_array().unwrap() {
                assert_eq!(j["params"]["protocol"], protocol, "{file} {}", j["id"]);
            }
        }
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
            assert_eq!(j["params"]["sac"]["total_episodes"], episodes);
        }
    }
}

#[test]
fn paper_online_matches_the_papers_tables() {
    let p = plan("experiments/paper/online.yaml");
    // 6 tasks x (5 methods + env_reward) x 5 seeds: the paper's 180 runs.
    assert_eq!(p["totals"]["jobs"], 180);
    let learners = ["r4_online", "pebble", "surf", "qpa", "rbrl_online"];
    // (task, SAC steps, actor/critic learning rate, feedback budget)
    let tasks = [
        ("walker_walk", 1_000_000, 5e-4, 100),
        ("walker_stand", 1_000_000, 1e-4, 100),
        ("cheetah_run", 1_000_000, 5e-4, 100),
        ("quadruped_walk", 2_000_000, 1e-4, 100),
        ("quadruped_run", 2_000_000, 1e-4, 100),
        ("humanoid_stand", 2_000_000, 1e-4, 1000),
    ];
    for (env, steps, lr, budget) in tasks {
        for method in learners.iter().copied().chain(["env_reward"]) {
            let js = jobs(&p, "train", env, Some(method));
            assert_eq!(js.len(), 5, "{env} {method}: five seeds");
            for j in js {
                let at = format!("{env} {method}");
                let params = &j["params"];
                // PEBBLE's SAC for every method (Table "Hyperparameters of PEBBLE SAC").
                let sac = &params["sac"];
                assert_eq!(sac["total_steps"], steps, "{at}");
                assert_eq!(sac["learning_rate"], lr, "{at}");
                assert_eq!(sac["net_arch"], serde_json::json!([1024, 1024]), "{at}");
                assert_eq!(sac["batch_size"], 1024, "{at}");
                assert_eq!(sac["init_temperature"], 0.1, "{at}");
                assert_eq!(sac["alpha_learning_rate"], 1e-4, "{at}");
                assert_eq!(sac["target_update_interval"], 2, "{at}");
                assert_eq!(sac["tau"], 0.005, "{at}");
                assert_eq!(sac["gamma"], 0.99, "{at}");
                if method == "env_reward" {
                    continue;
                }
                assert_eq!(params["segment"], 50, "{at}: δ");
                assert_eq!(params["schedule"]["budget"], budget, "{at}");
                let kind = if method == "r4_online" {
                    "dynamic"
                } else {
                    "uniform"
                };
                assert_eq!(params["schedule"]["kind"], kind, "{at}");
            }
        }
        // R4 (Table "Online Hyperparameters").
        let humanoid = env == "humanoid_stand";
        for j in jobs(&p, "train", env, Some("r4_online")) {
            let params = &j["params"];
            assert_eq!(params["max_updates"], if humanoid { 500 } else { 1000 });
            assert_eq!(
                params["schedule"]["per_query"],
                if humanoid { 20 } else { 10 }
            );
            assert_eq!(params["train"]["l2"], if humanoid { 0.005 } else { 0.01 });
            // B = 64 by `protocol: paper` (the R4 code's 10 by `reference`),
            // so the file leaves the batch to the protocol.
            assert_eq!(params["protocol"], "paper");
            assert!(params["train"].get("batch").is_none());
            assert_eq!(params["train"]["learning_rate"], 3e-4);
            assert_eq!(params["strength"], 1.0);
            assert_eq!(params["pool"], 50, "the 50 newest trajectories");
            assert_eq!(params["selection"]["how"], "stratified");
            assert_eq!(params["selection"]["top_fraction"], 0.3);
            assert_eq!(params["selection"]["best_window"], 0.5);
            let net = &params["reward_net"];
            assert_eq!(
                (&net["architecture"], &net["members"], &net["tanh_output"]),
                (&"large".into(), &3.into(), &true.into())
            );
        }
    }
    // The paper's class edges (Appendix "Online Setting").
    let edges = |env: &str| {
        let j = jobs(&p, "train", env, Some("r4_online"))[0];
        let t = &j["params"]["teacher"];
        (t["start_edges"].clone(), t["end_edges"].clone())
    };
    let coarse = serde_json::json!([0, 30, 60, 100, 200, 300, 400, 500, 600, 800, 1000]);
    assert_eq!(
        edges("walker_walk"),
        (
            serde_json::json!([
                0, 10, 20, 30, 40, 50, 60, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000
            ]),
            coarse.clone()
        )
    );
    assert_eq!(
        edges("walker_stand"),
        (
            serde_json::json!([
                0, 100, 130, 140, 150, 160, 170, 200, 300, 400, 500, 600, 800, 1000
            ]),
            serde_json::json!([0, 100, 140, 160, 200, 300, 400, 500, 600, 800, 1000])
        )
    );
    let cheetah = serde_json::json!([
        0, 5, 10, 20, 30, 40, 50, 60, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000
    ]);
    for env in ["cheetah_run", "quadruped_walk", "quadruped_run"] {
        assert_eq!(edges(env), (cheetah.clone(), coarse.clone()), "{env}");
    }
    assert_eq!(
        edges("humanoid_stand"),
        (
            serde_json::json!([
                0, 0.01, 10, 30, 50, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000
            ]),
            serde_json::json!([])
        )
    );
}

/// The human study: every participant a variant of r4 and of rbrl (the
/// paper: five reward models per participant), each reading its own
/// participant's ratings and nothing else differing between them.
#[test]
fn paper_human_runs_every_participant_as_a_variant() {
    let p = plan("experiments/paper/human.yaml");
    // 2 envs × (8 participants × 2 methods + env_reward) × 5 seeds.
    assert_eq!(p["totals"]["jobs"], 170);
    for env in ["reacher", "hopper"] {
        for method in ["r4", "rbrl"] {
            let mut others: Option<Value> = None;
            for participant in 1..=8 {
                let variant = format!("{method}-p{participant}");
                let js = jobs(&p, "train", env, Some(&variant));
                assert_eq!(js.len(), 5, "{variant} on {env}");
                for j in js {
                    assert_eq!(j["uses"]["method"], method);
                    assert_eq!(j["params"]["rater"]["source"], "human");
                    assert_eq!(j["params"]["rater"]["participant"], participant);
                    assert!(
                        j["needs"].as_array().unwrap().is_empty(),
                        "no collect stage: the data is the human dataset"
                    );
                    let mut rest = j["params"].clone();
                    rest["rater"].as_object_mut().unwrap().remove("participant");
                    match &others {
                        None => others = Some(rest),
                        Some(o) => assert_eq!(o, &rest, "{variant}: only the participant differs"),
                    }
                }
            }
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

#[test]
fn the_online_ablations_full_variant_is_online_minis_r4() {
    let mini = plan("experiments/online-mini.yaml");
    let ablation = plan("experiments/ablations/online-sampling-schedule.yaml");
    for env in ["walker_stand", "walker_walk"] {
        let r4 = jobs(&mini, "train", env, Some("r4_online"));
        let full = jobs(&ablation, "train", env, Some("r4-stratified-dynamic"));
        assert_eq!(r4.len(), 3);
        assert_eq!(r4.len(), full.len());
        for (a, b) in r4.iter().zip(&full) {
            let (mut pa, pb) = (a["params"].clone(), &b["params"]);
            // The ablation's uniform-schedule settings sit unused beside the
            // dynamic schedule.
            let schedule = pa["schedule"].as_object_mut().unwrap();
            schedule.insert("first".into(), pb["schedule"]["first"].clone());
            schedule.insert("interval".into(), pb["schedule"]["interval"].clone());
            assert_eq!(&pa, pb, "{env}");
        }
    }
}

/// YAML's merge key is syntax only: a file that shares a method's mapping
/// with `<<: *anchor` plans the very jobs (ids, params) of the file that
/// writes each mapping out. A key written beside `<<` replaces the merged
/// one whole (`params` is not merged deeper, as in every YAML reader), so
/// `r4-short` has no `gamma: 0.9`.
#[test]
fn a_merge_key_plans_what_the_written_out_file_plans() {
    let head = "name: t\nenvs: [reacher]\nseeds: [0]\nmethods:\n";
    let merged = "  r4: &common\n    params: {sac: {total_steps: 500, gamma: 0.9}}\n  rbrl:\n    <<: *common\n  r4-short:\n    params: {sac: {total_steps: 200}}\n    <<: *common\n    use: r4\n";
    let written = "  r4:\n    params: {sac: {total_steps: 500, gamma: 0.9}}\n  rbrl:\n    params: {sac: {total_steps: 500, gamma: 0.9}}\n  r4-short:\n    params: {sac: {total_steps: 200}}\n    use: r4\n";
    let jobs = |methods: &str| {
        let sb = Sandbox::new();
        sb.experiment(&format!("{head}{methods}"));
        let out = sb.run(&["plan", "exp.yaml", "--json"]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        let plan: Value = serde_json::from_slice(&out.stdout).unwrap();
        plan["jobs"].clone()
    };
    let (merged, written) = (jobs(merged), jobs(written));
    assert_eq!(merged, written);
    let short = merged
        .as_array()
        .unwrap()
        .iter()
        .find(|j| j["method"] == "r4-short")
        .unwrap();
    assert_eq!(short["uses"]["method"], "r4");
    assert_eq!(
        short["params"],
        serde_json::json!({"sac": {"total_steps": 200}})
    );
}
