//! The Slurm executor: the jobs to run become job arrays (`scripts`), whose
//! tasks each run one job through `sweep task` — the same runner the local
//! executor uses, so a run's files are the same however it ran. The
//! submitting sweep either returns (`--detach`) or follows the arrays to
//! the end, reading progress from the store and `squeue` (`client`).
//!
//! Later stages are submitted at once with an `afterany` dependency on the
//! arrays holding what they need; a task whose needs did not succeed
//! records nothing and exits 1 (the local executor's "skipped").

pub mod client;
pub mod records;
pub mod scripts;

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;
use std::time::Duration;

use tokio::sync::mpsc;

use super::RunEvent;
use super::local::Summary;
use super::runner::Context;
use crate::plan::{Job, Plan};
use crate::store::{self, EndReason, Retry, State, Store, StoreError};
use crate::worker::EventTail;
use client::SlurmError;
use records::{Submitted, SubmittedArray, TaskSpec};
use scripts::{ArrayScript, ScriptError, SlurmOptions};

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Script(#[from] ScriptError),
    #[error("{0}")]
    Slurm(#[from] SlurmError),
    #[error("{0}")]
    Store(#[from] StoreError),
}

/// An array ready to submit: its script and the spec its tasks read.
pub struct Prepared {
    pub array: ArrayScript,
    pub spec: TaskSpec,
}

/// Scripts and task specs for `to_run` (ids in plan order); writes nothing.
pub fn prepare(
    ctx: &Context,
    plan: &Plan,
    to_run: &[String],
    sweep_bin: &Path,
    opts: &SlurmOptions,
) -> Result<Vec<Prepared>, ScriptError> {
    let by_id: HashMap<&str, &Job> = plan.jobs.iter().map(|j| (j.id.as_str(), j)).collect();
    let jobs: Vec<&Job> = to_run.iter().map(|id| by_id[id.as_str()]).collect();
    let store = ctx.store.root.clone();
    let arrays = scripts::arrays(&ctx.experiment, &jobs, sweep_bin, &store, opts)?;
    Ok(arrays
        .into_iter()
        .map(|array| {
            let tasks: Vec<Job> = array
                .tasks
                .iter()
                .map(|id| by_id[id.as_str()].clone())
                .collect();
            let needs = tasks
                .iter()
                .flat_map(|j| &j.needs)
                .map(|n| (n.clone(), by_id[n.as_str()].clone()))
                .collect();
            let spec = TaskSpec {
                store: store.clone(),
                experiment: ctx.experiment.clone(),
                array: array.name.clone(),
                provenance: ctx.provenance.clone(),
                argv: ctx.argv.clone(),
                env: ctx.env.clone(),
                grace_seconds: ctx.grace.as_secs_f64(),
                retries: ctx.retries,
                log_limit: Some(ctx.log_limit.0),
                jobs: tasks,
                needs,
            };
            Prepared { array, spec }
        })
        .collect())
}

/// Writes each array's spec and script and submits it, after the arrays
/// holding what it needs. `submitted.json` is updated after every
/// `sbatch`, so a failure part-way leaves a record of what is queued.
pub fn submit(store: &Store, prepared: &[Prepared]) -> Result<Vec<SubmittedArray>, Error> {
    let dir = records::dir(store);
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(store::io_err(&logs))?;
    let cancelled = records::cancelled_path(store);
    if cancelled.exists() {
        std::fs::remove_file(&cancelled).map_err(store::io_err(&cancelled))?;
    }
    let mut record = Submitted::read(store)?;
    let mut done: Vec<SubmittedArray> = Vec::new();
    for p in prepared {
        store::write_json(&p.array.spec_file, &p.spec, true)?;
        store::atomic_write(&p.array.script_file, p.array.script.as_bytes(), true)?;
        let needs: BTreeSet<&str> = p
            .spec
            .jobs
            .iter()
            .flat_map(|j| j.needs.iter().map(String::as_str))
            .collect();
        let after: Vec<String> = done
            .iter()
            .filter(|a| a.tasks.iter().any(|t| needs.contains(t.as_str())))
            .map(|a| a.job_id.clone())
            .collect();
        let job_id = client::sbatch(&p.array.script_file, &after)?;
        let submitted = SubmittedArray {
            name: p.array.name.clone(),
            stage: p.array.stage.clone(),
            job_id,
            tasks: p.array.tasks.clone(),
            submitted: crate::provenance::now(),
            after,
        };
        record.arrays.push(submitted.clone());
        record.write(store)?;
        done.push(submitted);
    }
    Ok(done)
}

/// Follows submitted arrays until Slurm holds none of their tasks,
/// reporting what the tasks write to the store. `stop` is set once the
/// user asked to stop (the caller cancels the arrays); the arrays are then
/// followed until their tasks have recorded how they ended.
pub async fn follow(
    store: &Store,
    plan: &Plan,
    arrays: &[SubmittedArray],
    already_done: usize,
    // `--retries`, which the tasks apply: said here when they retry.
    retries: Option<u32>,
    events: mpsc::UnboundedSender<RunEvent>,
    mut stop: tokio::sync::watch::Receiver<bool>,
) -> Result<Summary, Error> {
    let by_id: HashMap<&str, &Job> = plan.jobs.iter().map(|j| (j.id.as_str(), j)).collect();
    let ids: Vec<String> = arrays.iter().flat_map(|a| a.tasks.clone()).collect();
    let job_ids: Vec<String> = arrays.iter().map(|a| a.job_id.clone()).collect();
    let _ = events.send(RunEvent::Plan {
        total: plan.jobs.len(),
        to_run: ids.len(),
        already_done,
        slots: ids.len(),
    });
    let mut seen: BTreeMap<String, Seen> = BTreeMap::new();
    let mut tails: BTreeMap<String, EventTail> = BTreeMap::new();
    let mut stopped = false;
    let mut squeue_failures = 0;
    loop {
        for (i, id) in ids.iter().enumerate() {
            // A damaged status is the task's to move aside; until then the
            // run just shows no progress.
            let Some(status) = store.read_status(id).or_else(store::no_damage)? else {
                continue;
            };
            let job = by_id[id.as_str()];
            let before = seen.entry(id.clone()).or_default();
            report_changes(id, i, job, retries, &status, before, &events);
            if status.state == State::Running {
                let tail = tails.entry(id.clone()).or_default();
                if tail.poll(&store.run_dir(id).join("events.jsonl"))
                    && let Some((step, total)) = tail.progress
                {
                    let _ = events.send(RunEvent::Progress {
                        id: id.clone(),
                        step,
                        total,
                    });
                }
            }
        }
        // A busy controller can fail a query now and then; only a
        // minute of failures in a row ends the following (not the tasks).
        match blocking(&job_ids, client::queued).await {
            Ok(queued) if queued.is_empty() => break,
            Ok(_) => squeue_failures = 0,
            Err(e) => {
                squeue_failures += 1;
                if squeue_failures >= 30 {
                    return Err(e.into());
                }
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_secs(2)) => {}
            changed = stop.changed(), if !stopped => {
                if changed.is_ok() && *stop.borrow() {
                    stopped = true;
                }
            }
        }
    }
    // Tasks write their status before they exit, so what the store holds
    // now is how each ended, except where Slurm ended the task itself.
    let states = blocking(&job_ids, client::final_states).await;
    for id in settle_with_slurm(store, arrays, &states)? {
        if let (Some(i), Some(status)) = (
            ids.iter().position(|x| *x == id),
            store.read_status(&id).or_else(store::no_damage)?,
        ) {
            let before = seen.entry(id.clone()).or_default();
            report_changes(
                &id,
                i,
                by_id[id.as_str()],
                retries,
                &status,
                before,
                &events,
            );
        }
    }
    let mut summary = Summary {
        already_done,
        stopped,
        ..Summary::default()
    };
    let mut bad: BTreeSet<&str> = BTreeSet::new();
    for id in &ids {
        let job = by_id[id.as_str()];
        match store
            .read_status(id)
            .or_else(store::no_damage)?
            .map(|s| s.state)
        {
            Some(State::Succeeded) => summary.succeeded.push(id.clone()),
            Some(State::Failed) => {
                summary.failed.push(id.clone());
                bad.insert(id);
            }
            Some(_) => summary.interrupted.push(id.clone()),
            None if job.needs.iter().any(|n| bad.contains(n.as_str())) => {
                summary.skipped.push(id.clone());
                bad.insert(id);
            }
            // Its task found another runner's claim and left it.
            None if store.run_is_claimed(id) => summary.busy.push((
                id.clone(),
                "another runner (see the task's log in STORE/slurm/logs)".into(),
            )),
            None => summary.not_started += 1,
        }
    }
    Ok(summary)
}

/// Records why Slurm ended a task where the task could not say: killed
/// with its node (no end recorded at all), by Slurm's memory enforcement
/// or at the allocation's time limit (recorded as a SIGKILL or as sweep's
/// own shutdown), or preempted. `states` is [`client::final_states`]; a
/// run's last attempt is rewritten only while the follower holds its
/// claim, and only if its recorded end is open, `interrupted`, or a
/// signal's `error`. Returns the runs rewritten.
pub fn settle_with_slurm(
    store: &Store,
    arrays: &[SubmittedArray],
    states: &BTreeMap<String, String>,
) -> Result<Vec<String>, StoreError> {
    let mut settled = Vec::new();
    for array in arrays {
        for (index, id) in array.tasks.iter().enumerate() {
            let task = format!("{}_{index}", array.job_id);
            let Some((state, reason)) = states
                .get(&task)
                .and_then(|s| client::end_reason_of(s).map(|r| (s, r)))
            else {
                continue;
            };
            // A task that never started (never claimed its run) has
            // nothing to settle.
            if !store.run_dir(id).join("claim").exists() {
                continue;
            }
            let Ok(_claim) = store.claim_run(id, "the Slurm follower")? else {
                continue;
            };
            let Some(mut status) = store.read_status(id).or_else(store::no_damage)? else {
                continue;
            };
            let Some(last) = status.attempts.last_mut() else {
                continue;
            };
            let open = last.ended.is_none();
            let signalled = last.reason == Some(EndReason::Interrupted)
                || last.reason == Some(EndReason::Error) && last.signal.is_some();
            if !open && !signalled {
                continue;
            }
            last.ended.get_or_insert_with(crate::provenance::now);
            last.reason = Some(reason);
            last.message = Some(format!(
                "Slurm ended task {task}: {state}{}",
                if open {
                    " (the task recorded no end of its own)"
                } else {
                    ""
                }
            ));
            status.state = if reason.counts_as_failure() {
                State::Failed
            } else {
                State::Interrupted
            };
            store::write_json(&store.run_dir(id).join("status.json"), &status, true)?;
            settled.push(id.clone());
        }
    }
    Ok(settled)
}

/// A Slurm query (a child process sweep waits for) on the blocking pool,
/// off the async threads the progress and signals run on.
async fn blocking<T: Send + 'static>(job_ids: &[String], query: fn(&[String]) -> T) -> T {
    let job_ids = job_ids.to_vec();
    tokio::task::spawn_blocking(move || query(&job_ids))
        .await
        .expect("a Slurm query panicked")
}

/// What was last reported about one run.
#[derive(Default)]
struct Seen {
    started: usize,
    ended: usize,
}

fn report_changes(
    id: &str,
    index: usize,
    job: &Job,
    retries: Option<u32>,
    status: &store::Status,
    seen: &mut Seen,
    events: &mpsc::UnboundedSender<RunEvent>,
) {
    for a in &status.attempts {
        let n = a.number as usize;
        if n > seen.started {
            seen.started = n;
            let _ = events.send(RunEvent::Started {
                id: id.to_string(),
                label: job.label(),
                attempt: a.number,
                slot: index,
            });
        }
        if let (Some(reason), true) = (a.reason, n > seen.ended) {
            seen.ended = n;
            let last = n == status.attempts.len();
            // A checkpointed attempt (the allocation's warning, a time
            // limit) is requeued by Slurm: its run goes on, as the local
            // runner counts it.
            let retrying = !last
                || status.state == State::Running
                || super::runner::requeued(reason, status)
                || status.state == State::Failed
                    && reason.counts_as_failure()
                    && status.retry(retries.unwrap_or(job.retry.retries)) == Retry::Again;
            let _ = events.send(RunEvent::Finished {
                id: id.to_string(),
                attempt: a.number,
                reason,
                message: a.message.clone(),
                seconds: a.seconds.unwrap_or(0.0),
                retrying,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::{Attempt, Status};

    fn attempt(reason: Option<EndReason>, signal: Option<i32>) -> Attempt {
        Attempt {
            number: 1,
            started: "2026-12-16T10:00:01Z".into(),
            ended: reason.map(|_| "2026-12-16T10:00:08Z".into()),
            host: "node01".into(),
            pid: Some(4242),
            exit_code: None,
            signal,
            reason,
            message: None,
            seconds: None,
        }
    }

    /// A task's checkpointed attempt (Slurm's warning, or the job's time
    /// limit) is requeued: the follower reports it as retrying, as the
    /// local runner does, until the requeues that keep the budget are spent.
    #[test]
    fn a_requeued_attempt_is_reported_as_retrying() {
        let job: Job = serde_json::from_value(serde_json::json!({
            "id": "j", "stage": "train", "env": null, "method": null, "worker_env": null,
            "worker_method": null, "seed": 0, "params": {}, "needs": [], "shared": false, "spec": {},
            "resources": {"threads": 1, "memory_mb": null, "time_limit": 60, "gpus": 0},
            "retry": {"retries": 0, "backoff": 1},
        }))
        .unwrap();
        let retrying = |preempted: usize| {
            let mut status = Status::new("j");
            status.state = State::Interrupted;
            for n in 1..=preempted {
                let mut a = attempt(Some(EndReason::Preempted), None);
                a.number = n as u32;
                status.attempts.push(a);
            }
            let (tx, mut rx) = mpsc::unbounded_channel();
            report_changes("j", 0, &job, None, &status, &mut Seen::default(), &tx);
            let mut last = None;
            while let Ok(event) = rx.try_recv() {
                if let RunEvent::Finished { retrying, .. } = event {
                    last = Some(retrying);
                }
            }
            last.expect("a finished attempt")
        };
        assert!(retrying(1));
        assert!(retrying(super::super::runner::MAX_REQUEUES));
        assert!(!retrying(super::super::runner::MAX_REQUEUES + 1));
    }

    /// The recorded sacct output of tests/fixtures/slurm/sacct.txt
    /// (array 4711) against the records its tasks could have left.
    #[test]
    fn slurms_record_settles_what_the_tasks_could_not_record() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::new(dir.path());
        let states = client::parse_sacct(include_str!("../../../tests/fixtures/slurm/sacct.txt"));
        // (run, its last attempt as the task left it, the reason after).
        let cases = [
            ("ok", attempt(Some(EndReason::Ok), None), EndReason::Ok),
            (
                "oom",
                attempt(Some(EndReason::Error), Some(9)),
                EndReason::Oom,
            ),
            ("node", attempt(None, None), EndReason::NodeFail),
            (
                "time",
                attempt(Some(EndReason::Interrupted), None),
                EndReason::Timeout,
            ),
            (
                "preempt",
                attempt(Some(EndReason::Interrupted), None),
                EndReason::Preempted,
            ),
            // Cancelled by the user: the task's own record stands.
            (
                "cancel",
                attempt(Some(EndReason::Interrupted), None),
                EndReason::Interrupted,
            ),
            // A failure the task saw itself is not Slurm's to rename.
            (
                "failed",
                attempt(Some(EndReason::Error), None),
                EndReason::Error,
            ),
        ];
        // As each task left its run: an attempt that ended is in
        // status.json; one whose end the task never recorded is only in
        // the run's claim, which the task held.
        for (id, last, _) in &cases {
            let mut claim = store
                .claim_run(id, &format!("Slurm task 4711 (pid 1 on node01) for {id}"))
                .unwrap()
                .unwrap();
            if last.ended.is_none() {
                claim.record_attempt(last).unwrap();
                continue;
            }
            let mut status = Status::new(id);
            status.state = match last.reason {
                Some(EndReason::Ok) => State::Succeeded,
                Some(EndReason::Error) => State::Failed,
                _ => State::Interrupted,
            };
            status.attempts.push(last.clone());
            store::write_json(&store.run_dir(id).join("status.json"), &status, false).unwrap();
        }
        let array = SubmittedArray {
            name: "train".into(),
            stage: "train".into(),
            job_id: "4711".into(),
            tasks: cases.iter().map(|(id, _, _)| id.to_string()).collect(),
            submitted: String::new(),
            after: Vec::new(),
        };
        let settled = settle_with_slurm(&store, &[array], &states).unwrap();
        assert_eq!(settled, ["oom", "node", "time", "preempt"]);
        for (id, _, want) in &cases {
            let status = store.read_status(id).unwrap().unwrap();
            let last = status.attempts.last().unwrap();
            assert_eq!(last.reason, Some(*want), "{id}");
            assert!(last.ended.is_some(), "{id}");
        }
        let node = store.read_status("node").unwrap().unwrap();
        assert_eq!(node.state, State::Failed);
        assert_eq!(
            node.attempts[0].message.as_deref(),
            Some("Slurm ended task 4711_2: NODE_FAIL (the task recorded no end of its own)")
        );
        assert_eq!(
            store.read_status("preempt").unwrap().unwrap().state,
            State::Interrupted
        );
    }
}
