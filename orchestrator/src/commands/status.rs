//! `sweep status STORE`: what a store holds, read from its files only.

use std::collections::BTreeMap;

use serde_json::json;

use super::{EXIT_OK, Error, existing_store};
use crate::cli::StatusArgs;
use crate::store::Store;

pub fn status(args: StatusArgs) -> Result<i32, Error> {
    let store = existing_store(args.store_pos.as_deref(), args.store.as_deref())?;
    let plan = store
        .read_plan()?
        .expect("existing_store checked plan.json");
    let active = store.is_locked();
    let mut counts: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut failed = Vec::new();
    let mut running = Vec::new();
    for job in &plan.jobs {
        let status = store.read_status(&job.id)?;
        let word = store.condition(&job.id, status.as_ref(), active);
        *counts.entry(word).or_default() += 1;
        if word == "running" {
            running.push(job.id.clone());
        }
        if word == "failed" {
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
            "failed": failed,
            "superseded": superseded,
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
        "{} jobs: {}{}",
        plan.jobs.len(),
        line.join(", "),
        if active {
            "  (a sweep is running on this store)"
        } else {
            ""
        }
    );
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

fn tail(store: &Store, id: &str, n: usize) -> Vec<String> {
    let text = std::fs::read_to_string(store.run_dir(id).join("stderr.log")).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..]
        .iter()
        .map(|s| s.to_string())
        .collect()
}
