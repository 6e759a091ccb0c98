//! The local executor: N slots on this machine, DAG order, seed-major.
//!
//! Jobs are taken in plan order (stages in dependency order, seed-major
//! within a stage); a job starts once every job it needs has succeeded, and
//! is skipped when one of them failed. Ctrl-C and SIGTERM stop launching and
//! stop the running workers; a second one kills them at once (see
//! `signals`). A store that cannot be written stops the sweep the same way.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use tokio::sync::mpsc;
use tokio::task::JoinSet;

use super::runner::{Context, Outcome, Slot, SlotLease, run_job};
use super::signals::{self, Signals};
use super::{Cancel, RunEvent};
use crate::commands::EXIT_STORE;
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
    ///
    /// A store error in one runner stops the sweep: no new jobs start, the
    /// other runners stop their workers the usual way (SIGTERM, grace,
    /// SIGKILL) and record how they ended, and then the first error is
    /// returned. A runner that panics is handled the same way.
    pub async fn run(
        &self,
        ctx: Arc<Context>,
        plan: &Plan,
        to_run: Vec<String>,
        failed_before: BTreeSet<String>,
        already_done: usize,
        events: mpsc::UnboundedSender<RunEvent>,
    ) -> Result<Summary, StoreError> {
        let signals = Signals::install(signals::Options {
            grace: ctx.grace,
            usr1: false,
            events: Some(events.clone()),
            deadline: true,
        });
        let cancel_rx = signals.subscribe();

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
        // The largest GPU count any queued job asks for: each slot owns
        // that many GPUs, so jobs of different sizes never share one.
        let gpus_per_slot = queue
            .iter()
            .map(|j| j.resources.gpus as usize)
            .max()
            .unwrap_or(0);
        let mut free: Vec<usize> = (0..self.slots).rev().collect();
        // Runners hand their slot back before their run's outcome is final
        // (see `SlotLease`), so slots come back on their own channel.
        let (slot_back, mut slots_back) = mpsc::unbounded_channel();
        let mut running: JoinSet<(String, Result<Outcome, StoreError>)> = JoinSet::new();
        let mut fault: Option<StoreError> = None;
        let _ = events.send(RunEvent::Plan {
            total: plan.jobs.len(),
            to_run: queue.len(),
            already_done,
            slots: self.slots,
        });

        loop {
            let stopping = *cancel_rx.borrow() != Cancel::None || fault.is_some();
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
                    let slot = Slot {
                        index: slot_index,
                        gpus: self
                            .gpus
                            .iter()
                            .skip(slot_index * gpus_per_slot)
                            .take(job.resources.gpus as usize)
                            .cloned()
                            .collect(),
                    };
                    let needs: Vec<Job> =
                        job.needs.iter().map(|n| jobs[n.as_str()].clone()).collect();
                    let lease = SlotLease::new(slot_index, slot_back.clone());
                    let (ctx, job, rx, ev) =
                        (ctx.clone(), job.clone(), cancel_rx.clone(), events.clone());
                    running.spawn(async move {
                        let id = job.id.clone();
                        (id, run_job(ctx, job, needs, slot, lease, rx, ev).await)
                    });
                }
            }
            let joined = tokio::select! {
                Some(slot_index) = slots_back.recv() => {
                    free.push(slot_index);
                    continue;
                }
                joined = running.join_next() => joined,
            };
            let Some(joined) = joined else {
                // Every runner has ended, but slots they handed back may
                // still wait in the channel: `select!` picks among ready
                // branches at random, and an empty set is always ready.
                // Ending here left the rest of the queue "not started"
                // (seen with many short jobs on a fast disk).
                let before = free.len();
                while let Ok(slot_index) = slots_back.try_recv() {
                    free.push(slot_index);
                }
                if free.len() > before && !queue.is_empty() {
                    continue;
                }
                break;
            };
            let (id, result) = match joined {
                Ok(done) => done,
                Err(panic) => {
                    // The runner's worker group died with its task (see
                    // `process::Spawned`); its status stays `running` and the
                    // next sweep closes that attempt.
                    let e = StoreError::Runner(panic.to_string());
                    eprintln!("sweep: {e}; stopping the sweep");
                    if fault.is_none() {
                        signals.stop(Cancel::Graceful, EXIT_STORE);
                        fault = Some(e);
                    }
                    continue;
                }
            };
            let outcome = match result {
                Ok(outcome) => outcome,
                Err(e) => {
                    // The error itself is the command's last word.
                    if fault.is_none() {
                        signals.stop(Cancel::Graceful, EXIT_STORE);
                        fault = Some(e);
                    }
                    summary.interrupted.push(id);
                    continue;
                }
            };
            match outcome {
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
        if let Some(e) = fault {
            return Err(e);
        }
        summary.stopped = signals.level() != Cancel::None;
        summary.not_started = queue.len();
        Ok(summary)
    }
}
