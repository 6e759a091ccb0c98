//! `sweep status STORE`: what a store holds, read from its files, and for
//! what it submitted to Slurm, what `squeue` says is still queued.

use std::collections::BTreeMap;

use serde_json::json;

use super::{EXIT_OK, Error, existing_store};
use crate::cli::StatusArgs;
use crate::exec::slurm::{client, records};
use crate::store::{Condition, Store, StoreError};

pub fn status(args: StatusArgs) -> Result<i32, Error> {
    let plan_of = |store: &Store| match store.read_plan() {
        Ok(Some(plan)) => Ok(Some(plan)),
        Ok(None) => Ok(None),
        Err(StoreError::Json { path, source }) => {
            eprintln!(
                "sweep: {} is damaged ({source}); showing the runs on disk\n  hint: `sweep run` or `sweep plan` with the experiment file rewrites it",
                path.display()
            );
            Ok(None)
        }
        Err(e) => Err(e),
    };
    // plan.json is derived data: a store whose plan.json is damaged or gone
    // still shows its runs.
    let (store, plan) = match existing_store(args.store_pos.as_deref(), args.store.as_deref()) {
        Ok(store) => {
            let plan = plan_of(&store)?;
            (store, plan)
        }
        Err(e) => match args.store_pos.as_deref().or(args.store.as_deref()) {
            Some(dir) if Store::new(dir).runs_dir().is_dir() => {
                eprintln!(
                    "sweep: {}/plan.json is gone; showing the runs on disk\n  hint: `sweep run` or `sweep plan` with the experiment file rewrites it",
                    dir.display()
                );
                (Store::new(dir), None)
            }
            _ => return Err(e),
        },
    };
    let plan = match plan {
        Some(plan) => plan,
        None => store.plan_of_runs_on_disk()?,
    };
    let active = store.is_locked();
    let mut counts: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut failed = Vec::new();
    let mut running = Vec::new();
    // What each running job's worker last said of its steps.
    let mut progress_of = Vec::new();
    // Only for what is queued: a damaged record costs that column, not
    // the whole status (run and cancel, which act on it, refuse).
    let submitted = match records::Submitted::read(&store) {
        Err(StoreError::Json { path, source }) => {
            eprintln!(
                "sweep: {} is damaged ({source}); not asking Slurm what is queued",
                path.display()
            );
            records::Submitted::default()
        }
        other => other?,
    };
    let queue = if submitted.arrays.is_empty() {
        Ok(Vec::new())
    } else {
        client::queued(&submitted.job_ids())
    };
    let queued: &[client::QueuedTask] = queue.as_deref().unwrap_or(&[]);
    let mut damaged = Vec::new();
    for job in &plan.jobs {
        let status = match store.read_status(&job.id) {
            Err(StoreError::Damaged { path, problem }) => {
                *counts.entry(Condition::Damaged.word()).or_default() += 1;
                damaged.push(json!({"id": job.id, "file": path, "problem": problem}));
                continue;
            }
            other => other?,
        };
        // A run a detached Slurm task works on holds its claim.
        let live = active || store.run_is_claimed(&job.id);
        let mut word = store.condition(&job.id, status.as_ref(), live)?;
        if matches!(word, Condition::Pending | Condition::Interrupted) {
            let waiting = submitted.task_of(&job.id).is_some_and(|(array, index)| {
                queued
                    .iter()
                    .any(|q| q.array_job_id == array.job_id && q.index == Some(index))
            });
            if waiting {
                word = Condition::Queued;
            }
        }
        *counts.entry(word.word()).or_default() += 1;
        if word == Condition::Running {
            running.push(job.id.clone());
            let attempt = status.as_ref().and_then(|s| s.attempts.last());
            let progress = crate::worker::last_progress(
                &store.run_dir(&job.id).join("events.jsonl"),
                64 << 10,
            );
            progress_of.push(json!({
                "id": job.id,
                "attempt": attempt.map(|a| a.number),
                "started": attempt.map(|a| a.started.clone()),
                "step": progress.map(|p| p.0),
                "total": progress.and_then(|p| p.1),
            }));
        }
        if word == Condition::Failed {
            let s = status.as_ref().expect("failed has a status");
            let last = s.attempts.last();
            failed.push(json!({
                "id": job.id,
                "attempts": s.attempts.len(),
                "reason": last.and_then(|a| a.reason),
                "message": last.and_then(|a| a.message.clone()),
                "exit_code": last.and_then(|a| a.exit_code),
                "signal": last.and_then(|a| a.signal),
                "stderr_tail": tail(&store, &job.id, args.tail),
            }));
        }
    }
    let ids: Vec<&str> = plan.jobs.iter().map(|j| j.id.as_str()).collect();
    let superseded = store.superseded(&ids)?;

    if args.json {
        let out = json!({
            "experiment": plan.experiment,
            "store": store.root,
            "sweep_active": active,
            "jobs": plan.jobs.len(),
            "counts": counts,
            "running": running,
            "progress": progress_of,
            "failed": failed,
            "damaged": damaged,
            "superseded": superseded,
            "slurm": slurm_json(&submitted, &queue),
        });
        println!("{}", serde_json::to_string_pretty(&out).expect("json"));
        return Ok(EXIT_OK);
    }
    println!(
        "experiment {}  store {}",
        plan.experiment,
        store.root.display()
    );
    let line: Vec<String> = counts.iter().map(|(k, v)| format!("{v} {k}")).collect();
    println!(
        "{}: {}{}",
        crate::progress::count(plan.jobs.len(), "job"),
        line.join(", "),
        if active {
            "  (a sweep is running on this store)"
        } else {
            ""
        }
    );
    for line in slurm_lines(&submitted, &queue) {
        println!("{line}");
    }
    if !progress_of.is_empty() {
        println!();
    }
    for p in &progress_of {
        println!("running {}", running_line(p));
    }
    for f in &failed {
        println!(
            "\nfailed {} after {} attempt(s): {}",
            f["id"].as_str().unwrap_or(""),
            f["attempts"],
            f["message"].as_str().unwrap_or("")
        );
        for l in f["stderr_tail"].as_array().into_iter().flatten() {
            println!("    | {}", l.as_str().unwrap_or(""));
        }
    }
    for d in &damaged {
        println!(
            "\ndamaged {}: {} does not parse ({}); the next `sweep run` moves its files aside under attempts/ and reruns it",
            d["id"].as_str().unwrap_or(""),
            d["file"].as_str().unwrap_or(""),
            d["problem"].as_str().unwrap_or("")
        );
    }
    if !superseded.is_empty() {
        println!(
            "\n{} superseded runs (kept, never reported; `sweep clean --superseded` removes them):",
            superseded.len()
        );
        for s in &superseded {
            println!("  {}", s.id);
        }
    }
    Ok(EXIT_OK)
}

type Queue = Result<Vec<client::QueuedTask>, client::SlurmError>;

/// Per submitted array still known to Slurm: tasks per Slurm state.
fn array_counts(
    submitted: &records::Submitted,
    queued: &[client::QueuedTask],
) -> Vec<(String, String, usize, BTreeMap<String, usize>)> {
    submitted
        .arrays
        .iter()
        .map(|a| {
            let mut states: BTreeMap<String, usize> = BTreeMap::new();
            for q in queued.iter().filter(|q| q.array_job_id == a.job_id) {
                *states.entry(q.state.to_lowercase()).or_default() += 1;
            }
            (a.name.clone(), a.job_id.clone(), a.tasks.len(), states)
        })
        .collect()
}

fn slurm_json(submitted: &records::Submitted, queue: &Queue) -> serde_json::Value {
    if submitted.arrays.is_empty() {
        return serde_json::Value::Null;
    }
    let arrays: Vec<_> = array_counts(submitted, queue.as_deref().unwrap_or(&[]))
        .into_iter()
        .map(|(name, job_id, tasks, states)| json!({"name": name, "job_id": job_id, "tasks": tasks, "queued": states}))
        .collect();
    json!({"arrays": arrays, "squeue_error": queue.as_ref().err().map(|e| e.to_string())})
}

fn slurm_lines(submitted: &records::Submitted, queue: &Queue) -> Vec<String> {
    if submitted.arrays.is_empty() {
        return Vec::new();
    }
    let mut lines = vec![String::new()];
    if let Err(e) = queue {
        lines.push(format!(
            "Slurm: cannot ask squeue ({e}); states above are the store's alone"
        ));
        return lines;
    }
    for (name, job_id, tasks, states) in array_counts(submitted, queue.as_deref().unwrap_or(&[])) {
        let now = if states.is_empty() {
            "none queued".to_string()
        } else {
            states
                .iter()
                .map(|(s, n)| format!("{n} {s}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        lines.push(format!("Slurm job {job_id} ({name}, {tasks} tasks): {now}"));
    }
    lines
}

/// `ID  STEP/TOTAL steps (P%), attempt N for ELAPSED`, each part only
/// when known (a worker that has not reported progress yet, a start time
/// ahead of this clock).
fn running_line(p: &serde_json::Value) -> String {
    let mut line = p["id"].as_str().unwrap_or("").to_string();
    match (p["step"].as_u64(), p["total"].as_u64()) {
        (Some(step), Some(total)) if total > 0 => {
            let percent = (100 * step / total).min(100);
            line += &format!("  {step}/{total} steps ({percent}%)");
        }
        (Some(step), _) => line += &format!("  {step} steps"),
        _ => line += "  no progress reported yet",
    }
    if let Some(n) = p["attempt"].as_u64() {
        line += &format!(", attempt {n}");
        let since = p["started"]
            .as_str()
            .and_then(|t| humantime::parse_rfc3339(t).ok());
        if let Some(elapsed) =
            since.and_then(|t| std::time::SystemTime::now().duration_since(t).ok())
        {
            let whole = std::time::Duration::from_secs(elapsed.as_secs());
            line += &format!(" for {}", humantime::format_duration(whole));
        }
    }
    line
}

fn tail(store: &Store, id: &str, n: usize) -> Vec<String> {
    let text = std::fs::read_to_string(store.run_dir(id).join("stderr.log")).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..]
        .iter()
        .map(|s| s.to_string())
        .collect()
}
