//! Writes a synthetic run store for benchmarking `sweep report`:
//! 2 envs × 5 methods × (runs / 10) seeds, each run `episodes` episodes
//! of made-up learning curves, ingested by sweep's own `metrics.parquet`
//! writer so the files are exactly what real runs leave. A reward-learning
//! run ends with its `tac` metric, as the offline worker logs it (τ-b of
//! true against learned return over its episodes), so a report has a TAC.
//!
//!     cargo run --release --example synthetic_store -- DIR [RUNS] [EPISODES]

use std::io::Write;
use std::path::PathBuf;

use serde_json::json;
use sweep::config::Resources;
use sweep::plan::Job;
use sweep::store::{self, OutputFile, PlanEntry, PlanFile, State, Status, Store};

const ENVS: [&str; 2] = ["reacher", "inverted_double_pendulum"];
const METHODS: [&str; 5] = ["r4", "rbrl", "pebble", "surf", "env_reward"];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = PathBuf::from(
        args.first()
            .ok_or("usage: synthetic_store DIR [RUNS] [EPISODES]")?,
    );
    let runs: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(1000);
    let episodes: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(5000);
    let seeds = (runs / (ENVS.len() * METHODS.len())).max(1);
    let store = Store::new(&dir);
    std::fs::create_dir_all(store.runs_dir())?;
    let mut rng = stats::Rng::new(7);
    let mut uniform = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let provenance = sweep::provenance::SweepProvenance::gather(None, None, &[]);
    let mut entries = Vec::new();
    for seed in 0..seeds as u64 {
        for (e, env) in ENVS.iter().enumerate() {
            for (m, method) in METHODS.iter().enumerate() {
                let id = format!(
                    "train.{env}.{method}.s{seed}-{:010x}",
                    (seed * 100 + (e * 10 + m) as u64) * 7919
                );
                let job = Job {
                    id: id.clone(),
                    stage: "train".into(),
                    env: Some(env.to_string()),
                    method: Some(method.to_string()),
                    worker_env: Some(env.to_string()),
                    worker_method: Some(method.to_string()),
                    seed,
                    params: Default::default(),
                    resources: Resources {
                        threads: 1,
                        memory_mb: None,
                        time_limit: None,
                        gpus: 0,
                    },
                    retry: Default::default(),
                    needs: vec![],
                    shared: false,
                    spec: json!({}),
                };
                let run_dir = store.run_dir(&id);
                std::fs::create_dir_all(&run_dir)?;
                let mut events =
                    std::io::BufWriter::new(std::fs::File::create(run_dir.join("events.jsonl"))?);
                // A saturating curve whose ceiling depends on the method.
                let ceiling = 100.0 - 12.0 * m as f64;
                let (mut trues, mut learneds) = (Vec::new(), Vec::new());
                for i in 0..episodes {
                    let progress = 1.0 - (-(i as f64) / (episodes as f64 / 4.0)).exp();
                    let ret = ceiling * progress + 10.0 * (uniform() - 0.5);
                    let learned = ret * 0.8 + 15.0 * (uniform() - 0.5);
                    let learned = if *method == "env_reward" {
                        json!(null)
                    } else {
                        trues.push(ret);
                        learneds.push(learned);
                        json!(learned)
                    };
                    writeln!(
                        events,
                        "{}",
                        json!({"event": "episode", "step": (i + 1) * 50, "episode": i + 1, "length": 50,
                               "env_return": ret, "learned_return": learned, "t": 0.0})
                    )?;
                }
                if !learneds.is_empty() {
                    let tac = stats::tau_b(&trues, &learneds);
                    writeln!(
                        events,
                        "{}",
                        json!({"event": "metric", "name": "tac", "value": tac, "t": 0.0})
                    )?;
                }
                events.flush()?;
                drop(events);
                let bytes = sweep::ingest::metrics_parquet(&job, &run_dir.join("events.jsonl"))?;
                store::atomic_write(&run_dir.join("metrics.parquet"), &bytes, false)?;
                let mut status = Status::new(&id);
                status.state = State::Succeeded;
                status.outputs.insert(
                    "metrics.parquet".into(),
                    OutputFile::of(&run_dir.join("metrics.parquet"), &bytes),
                );
                // A finished run holds its records (the store counts it
                // incomplete without them).
                let manifest = store::Manifest {
                    schema: store::STORE_SCHEMA,
                    id: id.clone(),
                    experiment: "synthetic".into(),
                    attempt: Some(1),
                    started: None,
                    ended: None,
                    sweep: provenance.clone(),
                    worker_argv: vec![],
                    worker: None,
                    threads: 1,
                    device: "cpu".into(),
                    gpus: vec![],
                    seed,
                    executor: store::Executor::Local { slot: 0 },
                };
                store::write_json(&run_dir.join("manifest.json"), &manifest, false)?;
                store::write_json(&run_dir.join("status.json"), &status, false)?;
                store::write_json(
                    &run_dir.join("job.json"),
                    &sweep::worker::job_file(&job, "synthetic", 1, &[]),
                    false,
                )?;
                entries.push(PlanEntry::of(&job));
            }
        }
    }
    let plan = PlanFile {
        schema: store::STORE_SCHEMA,
        experiment: "synthetic".into(),
        protocol: 1,
        sets: vec![],
        jobs: entries,
    };
    store::write_json(&dir.join("plan.json"), &plan, false)?;
    println!(
        "{} runs × {episodes} episodes in {}",
        plan.jobs.len(),
        dir.display()
    );
    Ok(())
}
