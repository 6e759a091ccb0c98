//! The determinism check of `sweep audit STORE --rerun K`: K complete runs
//! are re-executed in a scratch store — the same job spec, worker command
//! and thread count — for their whole length or their first `--steps N`
//! environment steps, and their per-episode values compared with the
//! stored ones bit for bit. Where they differ it says by how much, from
//! which episode, and what differs in the two workers' `start` events
//! (versions, platform, threads).

use std::path::Path;
use std::time::Duration;

use serde_json::Value as Json;

use super::store::{Check, Level};
use crate::exec::logs::LogLimit;
use crate::exec::process;
use crate::exec::runner::{Slot, WorkerCommand, worker_env};
use crate::plan::{Job, Plan};
use crate::store::{self, Store, StoreError};
use crate::worker;

/// (step, env_return, learned_return) of each `episode` event.
type Episode = (Option<i64>, Option<f64>, Option<f64>);

fn read_events(path: &Path) -> Vec<Json> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn episodes(events: &[Json], steps: Option<u64>) -> Vec<Episode> {
    events
        .iter()
        .filter(|e| e["event"] == "episode")
        .map(|e| {
            (
                e["step"].as_i64(),
                e["env_return"].as_f64(),
                e["learned_return"].as_f64(),
            )
        })
        .filter(|(step, ..)| steps.is_none_or(|n| step.is_some_and(|s| s as u64 <= n)))
        .collect()
}

/// Evenly spaced over the plan's complete runs, so the sample is the same
/// every time and spans stages, environments and methods.
pub fn sample<'a>(store: &Store, plan: &'a Plan, k: usize) -> Result<Vec<&'a Job>, StoreError> {
    let mut complete = Vec::new();
    for job in &plan.jobs {
        if let Some(s) = store
            .read_status(&job.id)
            .or_else(crate::store::no_damage)?
            && store.is_complete(&job.id, &s)?
        {
            complete.push(job);
        }
    }
    if k == 0 || complete.is_empty() {
        return Ok(Vec::new());
    }
    let k = k.min(complete.len());
    Ok((0..k).map(|i| complete[i * complete.len() / k]).collect())
}

/// Re-runs `jobs` under `scratch` and compares them with the store's runs.
pub fn check(
    store: &Store,
    plan: &Plan,
    jobs: &[&Job],
    worker: &WorkerCommand,
    experiment: &str,
    steps: Option<u64>,
    scratch: &Path,
) -> Result<Check, StoreError> {
    let mut c = Check::new("determinism");
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    for job in jobs {
        let dir = scratch.join("runs").join(&job.id);
        std::fs::create_dir_all(dir.join("artifacts")).map_err(store::io_err(&dir))?;
        // What it needs, as the original saw it.
        let mut needs = Vec::new();
        for id in &job.needs {
            let from = store.run_dir(id);
            copy_tree(&from, &scratch.join("runs").join(id)).map_err(store::io_err(&from))?;
            needs.push((
                plan.jobs.iter().find(|j| &j.id == id).expect("in plan"),
                format!("../{id}"),
            ));
        }
        store::write_json(
            &dir.join("job.json"),
            &worker::job_file(job, experiment, 1, &needs),
            false,
        )?;
        let ran = runtime.block_on(rerun(job, &dir, &worker.argv, &worker.env, steps));
        let original = read_events(&store.run_dir(&job.id).join("events.jsonl"));
        let again = read_events(&dir.join("events.jsonl"));
        if let Err(e) = ran {
            c.note(
                Level::Fail,
                format!("{}: the rerun did not run: {e}", job.id),
            );
            continue;
        }
        let (a, b) = (episodes(&original, steps), episodes(&again, steps));
        let compared = a.len().min(b.len());
        let first_end = episodes(&original, None).first().and_then(|e| e.0);
        if compared == 0
            && let (Some(n), Some(end)) = (steps, first_end)
            && end as u64 > n
        {
            c.note(
                Level::Fail,
                format!(
                    "{}: no episode ends within its first {n} steps (its first ends at step {end}); give --steps {end} or more",
                    job.id
                ),
            );
            continue;
        }
        if compared == 0 {
            c.note(
                Level::Fail,
                format!(
                    "{}: no episodes to compare ({} stored, {} rerun)",
                    job.id,
                    a.len(),
                    b.len()
                ),
            );
            continue;
        }
        let first_diff = (0..compared).find(|&i| a[i] != b[i]);
        match first_diff {
            None if steps.is_none() && a.len() != b.len() => c.note(
                Level::Fail,
                format!(
                    "{}: {} episodes stored, {} in the rerun",
                    job.id,
                    a.len(),
                    b.len()
                ),
            ),
            None => c.evidence.push(format!(
                "{}: {compared} episodes identical bit for bit",
                job.id
            )),
            Some(i) => {
                let worst = (i..compared)
                    .filter_map(|j| Some((a[j].1? - b[j].1?).abs()))
                    .fold(0.0f64, f64::max);
                c.note(
                    Level::Fail,
                    format!(
                        "{}: episodes differ from episode {} on (of {compared}); largest |Δ return| {worst:.6e}{}",
                        job.id,
                        i + 1,
                        start_differences(&original, &again)
                    ),
                );
            }
        }
    }
    c.evidence.insert(
        0,
        format!(
            "{} run(s) re-executed{} in {}",
            jobs.len(),
            steps
                .map(|n| format!(" for their first {n} steps"))
                .unwrap_or_default(),
            scratch.display()
        ),
    );
    Ok(c)
}

/// Fields of the two `start` events that differ, e.g. package versions.
fn start_differences(a: &[Json], b: &[Json]) -> String {
    let start = |evs: &[Json]| {
        evs.iter()
            .find(|e| e["event"] == "start")
            .cloned()
            .unwrap_or(Json::Null)
    };
    let (sa, sb) = (start(a), start(b));
    let mut diffs = Vec::new();
    for key in [
        "python", "platform", "threads", "device", "packages", "worker",
    ] {
        if sa[key] != sb[key] {
            diffs.push(format!("{key}: {} vs {}", sa[key], sb[key]));
        }
    }
    if diffs.is_empty() {
        "; the workers' versions, platform and threads are the same".into()
    } else {
        format!("; differs: {}", diffs.join("; "))
    }
}

async fn rerun(
    job: &Job,
    dir: &Path,
    argv: &[String],
    env: &[(String, String)],
    steps: Option<u64>,
) -> std::io::Result<()> {
    let mut argv = argv.to_vec();
    argv.push(dir.join("job.json").display().to_string());
    let env = worker_env(env, job, dir, &Slot::default());
    let out = std::fs::File::create(dir.join("stdout.log"))?;
    let err = std::fs::File::create(dir.join("stderr.log"))?;
    let mut spawned = process::spawn(
        &argv,
        dir,
        &env,
        out,
        err,
        LogLimit::default(),
        job.resources.memory_mb,
    )?;
    let events = dir.join("events.jsonl");
    // A rerun gets the job's own time limit, like the run it repeats.
    let deadline = job
        .resources
        .time_limit
        .map(|d| tokio::time::Instant::now() + d);
    loop {
        tokio::select! {
            _ = spawned.child.wait() => break,
            _ = async { match deadline { Some(d) => tokio::time::sleep_until(d).await, None => std::future::pending().await } } => break,
            _ = tokio::time::sleep(Duration::from_millis(200)) => {
                let past = steps.is_some_and(|n| {
                    read_events(&events).iter().any(|e| e["event"] == "episode" && e["step"].as_u64().is_some_and(|s| s > n))
                });
                if past {
                    break;
                }
            }
        }
    }
    process::kill_group(&mut spawned).await;
    spawned.finish_logs().await;
    Ok(())
}

fn copy_tree(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        let target = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_tree(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), target)?;
        }
    }
    Ok(())
}
