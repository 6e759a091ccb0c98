//! The local executor: N slots on this machine, DAG order, seed-major.
//!
//! Jobs are taken in plan order (stages in dependency order, seed-major
//! within a stage); a job starts once every job it needs has succeeded, and
//! is skipped when one of them failed. Ctrl-C and SIGTERM stop launching and
//! stop the running workers; a second one kills them at once.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;

use super::runner::{Context, Outcome, Slot, run_job};
use super::{Cancel, RunEvent};
use crate::plan::{Job, Plan};
use crate::store::StoreError;

/// How a sweep ended, job by job.
#[derive(Debug, Default, Clone)]
pub struct Summary {
    pub already_done: usize,
    /// Asked-for jobs that failed in an earlier sweep and were not rerun
    /// (retry budget spent, or a bad spec).
    pub failed_earlier: Vec<String>,
    pub succeeded: Vec<String>,
    pub failed: Vec<String>,
    pub skipped: Vec<String>,
    pub interrupted: Vec<String>,
    /// Jobs another runner had claimed (id, who), left to it.
    pub busy: Vec<(String, String)>,
    /// Jobs never started because the sweep was stopped.
    pub not_started: usize,
    pub stopped: bool,
}

impl Summary {
    pub fn all_ok(&self) -> bool {
        self.failed.is_empty()
            && self.failed_earlier.is_empty()
            && self.skipped.is_empty()
            && self.interrupted.is_empty()
            && self.busy.is_empty()
            && self.not_started == 0
            && !self.stopped
    }
}

pub struct LocalExecutor {
    pub slots: usize,
    /// GPU ids to hand out, `gpus_per_slot` to each slot.
    pub gpus: Vec<String>,
}

impl LocalExecutor {
    /// Runs `to_run` (ids of jobs in `plan`; the others count as done or as
    /// failed according to `failed_before`).
    pub async fn run(
        &self,
        ctx: Arc<Context>,
        plan: &Plan,
        to_run: Vec<String>,
        failed_before: BTreeSet<String>,
        already_done: usize,
        events: mpsc::UnboundedSender<RunEvent>,
    ) -> Result<Summary, StoreError> {
        let (cancel_tx, cancel_rx) = watch::channel(Cancel::None);
        let signals = tokio::spawn(watch_signals(cancel_tx, events.clone()));

        let jobs: BTreeMap<&str, &Job> = plan.jobs.iter().map(|j| (j.id.as_str(), j)).collect();
        let mut queue: Vec<&Job> = to_run.iter().map(|id| jobs[id.as_str()]).collect();
        let queued: BTreeSet<&str> = queue.iter().map(|j| j.id.as_str()).collect();
        // Everything not queued is either done or failed before this sweep.
        let mut finished_ok: BTreeSet<String> = plan
            .jobs
            .iter()
            .filter(|j| !queued.contains(j.id.as_str()) && !failed_before.contains(&j.id))
            .map(|j| j.id.clone())
            .collect();
        let mut finished_bad: BTreeSet<String> = failed_before;

        let mut summary = Summary {
            already_done,
            ..Summary::default()
        };
        let mut free: Vec<usize> = (0..self.slots).rev().collect();
        let mut running: JoinSet<(usize, String, Result<Outcome, StoreError>)> = JoinSet::new();
        let _ = events.send(RunEvent::Plan {
            total: plan.jobs.len(),
            to_run: queue.len(),
            already_done,
            slots: self.slots,
        });

        loop {
            let stopping = *cancel_rx.borrow() != Cancel::None;
            if !stopping {
                // Skip what can never run, then fill free slots in order.
                let mut i = 0;
                while i < queue.len() {
                    let job = queue[i];
                    if let Some(bad) = job.needs.iter().find(|n| finished_bad.contains(*n)) {
                        let _ = events.send(RunEvent::Skipped {
                            id: job.id.clone(),
                            because: bad.clone(),
                        });
                        summary.skipped.push(job.id.clone());
                        finished_bad.insert(job.id.clone());
                        queue.remove(i);
                        i = 0;
                        continue;
                    }
                    i += 1;
                }
                while !free.is_empty() {
                    let Some(pos) = queue
                        .iter()
                        .position(|j| j.needs.iter().all(|n| finished_ok.contains(n)))
                    else {
                        break;
                    };
                    let job = queue.remove(pos);
                    let slot_index = free.pop().expect("checked non-empty");
                    let per_slot = job.resources.gpus as usize;
                    let slot = Slot {
                        index: slot_index,
                        gpus: self
                            .gpus
                            .iter()
                            .skip(slot_index * per_slot)
                            .take(per_slot)
                            .cloned()
                            .collect(),
                    };
                    let needs: Vec<Job> =
                        job.needs.iter().map(|n| jobs[n.as_str()].clone()).collect();
                    let (ctx, job, rx, ev) =
                        (ctx.clone(), job.clone(), cancel_rx.clone(), events.clone());
                    running.spawn(async move {
                        let id = job.id.clone();
                        (slot_index, id, run_job(ctx, job, needs, slot, rx, ev).await)
                    });
                }
            }
            if running.is_empty() {
                break;
            }
            let Some(joined) = running.join_next().await else {
                break;
            };
            let (slot_index, id, result) = joined.expect("runner tasks do not panic");
            free.push(slot_index);
            match result? {
                Outcome::Succeeded => {
                    summary.succeeded.push(id.clone());
                    finished_ok.insert(id);
                }
                Outcome::Failed => {
                    summary.failed.push(id.clone());
                    finished_bad.insert(id);
                }
                Outcome::Interrupted | Outcome::Requeue => summary.interrupted.push(id),
                Outcome::Busy(holder) => summary.busy.push((id, holder)),
            }
        }
        summary.stopped = *cancel_rx.borrow() != Cancel::None;
        summary.not_started = queue.len();
        signals.abort();
        Ok(summary)
    }
}

async fn watch_signals(cancel: watch::Sender<Cancel>, events: mpsc::UnboundedSender<RunEvent>) {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let (Ok(mut int), Ok(mut term)) = (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
        ) else {
            return;
        };
        loop {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
            }
            escalate(&cancel, &events);
        }
    }
    #[cfg(not(unix))]
    {
        while tokio::signal::ctrl_c().await.is_ok() {
            escalate(&cancel, &events);
        }
    }
}

/// The first signal stops gracefully, any later one at once.
fn escalate(cancel: &watch::Sender<Cancel>, events: &mpsc::UnboundedSender<RunEvent>) {
    let next = if *cancel.borrow() == Cancel::None {
        Cancel::Graceful
    } else {
        Cancel::Now
    };
    let _ = events.send(RunEvent::Stopping(next));
    cancel.send_replace(next);
}
