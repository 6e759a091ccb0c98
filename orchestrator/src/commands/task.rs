//! `sweep task SPEC --index I`: one array task of a Slurm submission — the
//! job at index I of the spec, run by the same runner as a local sweep.
//!
//! Exit codes: 0 the job succeeded (now or before, or another runner has
//! it); 1 it failed, or a job it needs did not succeed; 85 it stopped at
//! Slurm's end-of-allocation warning (USR1) or the worker checkpointed, and
//! wants to be requeued (the site's `RequeueExit=85`); 130 it was stopped
//! (cancelled, or killed by a requeue Slurm itself resubmits).

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::mpsc;

use super::{EXIT_INTERRUPTED, EXIT_JOBS_FAILED, EXIT_OK, Error};
use crate::cli::TaskArgs;
use crate::exec::runner::{self, Context, Outcome, Placement, Slot};
use crate::exec::signals::{self, Signals};
use crate::exec::slurm::client::SlurmTask;
use crate::exec::slurm::records::{self, TaskSpec};
use crate::progress::{self, ProgressMode};
use crate::provenance;
use crate::store::Store;
use crate::worker::exit::REQUEUE;

pub fn task(args: TaskArgs) -> Result<i32, Error> {
    let spec = TaskSpec::read(&args.spec).map_err(Error::Usage)?;
    let Some(job) = spec.jobs.get(args.index).cloned() else {
        return Err(Error::Usage(format!(
            "{}: no task {} (the array has {})",
            args.spec.display(),
            args.index,
            spec.jobs.len()
        )));
    };
    let store = Store::new(&spec.store);
    for need in &job.needs {
        let ok = match store.read_status(need).or_else(crate::store::no_damage)? {
            Some(s) => store.is_complete(need, &s)?,
            None => false,
        };
        if !ok {
            eprintln!(
                "sweep task: skipping {}: it needs {need}, which did not succeed",
                job.id
            );
            return Ok(EXIT_JOBS_FAILED);
        }
    }
    let needs = job.needs.iter().map(|n| spec.needs[n].clone()).collect();

    // The submitting sweep's commit and lock hash; this node's host and CPU.
    let mut provenance = spec.provenance.clone();
    let here = provenance::SweepProvenance::gather(None, None, &[]);
    provenance.host = here.host;
    provenance.cpu = here.cpu;
    let placement = match SlurmTask::from_env() {
        Some(t) => Placement::Slurm(t),
        None => Placement::Local,
    };
    let ctx = Arc::new(Context {
        store: store.clone(),
        experiment: spec.experiment.clone(),
        provenance,
        argv: spec.argv.clone(),
        env: spec.env.clone(),
        grace: Duration::from_secs_f64(spec.grace_seconds),
        retries: spec.retries,
        log_limit: spec
            .log_limit
            .map_or_else(Default::default, crate::exec::logs::LogLimit),
        placement,
    });
    let slot = Slot {
        index: args.index,
        gpus: gpus_given(),
    };

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime");
    let (outcome, warned) = runtime.block_on(async {
        // USR1 is Slurm's end-of-allocation warning: the worker stops like
        // on SIGTERM, and the stop is one to be requeued.
        let signals = Signals::install(signals::Options {
            grace: ctx.grace,
            usr1: true,
            events: None,
            deadline: true,
        });
        let cancel_rx = signals.subscribe();
        let (tx, rx) = mpsc::unbounded_channel();
        let reporter = tokio::spawn(progress::report(ProgressMode::Plain, rx));
        let _ = tx.send(crate::exec::RunEvent::Plan {
            total: 1,
            to_run: 1,
            already_done: 0,
            slots: 1,
        });
        let outcome = runner::run_job(
            ctx,
            job.clone(),
            needs,
            slot,
            runner::SlotLease::unshared(),
            cancel_rx,
            tx,
        )
        .await;
        let _ = reporter.await;
        (outcome, signals.warned())
    });
    let outcome = outcome?;
    Ok(match outcome {
        Outcome::Succeeded => EXIT_OK,
        Outcome::Busy(holder) => {
            eprintln!(
                "sweep task: {} is being run by {holder}; leaving it",
                job.id
            );
            EXIT_OK
        }
        Outcome::Failed => EXIT_JOBS_FAILED,
        // `sweep cancel` marks the store first: a cancelled task must not
        // ask to be requeued.
        _ if records::cancelled_path(&store).exists() => EXIT_INTERRUPTED,
        Outcome::Requeue => REQUEUE,
        Outcome::Interrupted => {
            let requeues = store
                .read_status(&job.id)?
                .map(|s| runner::preemptions(&s) + interruptions(&s))
                .unwrap_or(0);
            if warned && requeues <= runner::MAX_REQUEUES {
                REQUEUE
            } else {
                EXIT_INTERRUPTED
            }
        }
    })
}

fn interruptions(status: &crate::store::Status) -> usize {
    status
        .attempts
        .iter()
        .filter(|a| a.reason == Some(crate::store::EndReason::Interrupted))
        .count()
}

/// The GPUs Slurm gave this task, as it tells CUDA.
fn gpus_given() -> Vec<String> {
    std::env::var("CUDA_VISIBLE_DEVICES")
        .map(|v| {
            v.split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(str::to_string)
                .collect()
        })
        .unwrap_or_default()
}
