//! `sweep task SPEC --index I`: one array task of a Slurm submission — the
//! job at index I of the spec, run by the same runner as a local sweep.
//!
//! Exit codes: 0 the job succeeded (now or before, or another runner has
//! it); 1 it failed, or a job it needs did not succeed; 85 it stopped at
//! Slurm's end-of-allocation warning (USR1) or the worker checkpointed, and
//! wants to be requeued (the site's `RequeueExit=85`); 130 it was stopped
//! (cancelled, or killed by a requeue Slurm itself resubmits).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tokio::sync::{mpsc, watch};

use super::{EXIT_INTERRUPTED, EXIT_JOBS_FAILED, EXIT_OK, Error};
use crate::cli::TaskArgs;
use crate::exec::Cancel;
use crate::exec::runner::{self, Context, Outcome, Placement, Slot};
use crate::exec::slurm::client::SlurmTask;
use crate::exec::slurm::records::{self, TaskSpec};
use crate::progress::{self, ProgressMode};
use crate::provenance;
use crate::store::{State, Store};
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
        let ok = store
            .read_status(need)?
            .is_some_and(|s| s.state == State::Succeeded && store.is_complete(need, &s));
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
    let warned = Arc::new(AtomicBool::new(false));
    let outcome = runtime.block_on(async {
        let (cancel_tx, cancel_rx) = watch::channel(Cancel::None);
        let signals = tokio::spawn(watch_signals(cancel_tx, warned.clone()));
        let (tx, rx) = mpsc::unbounded_channel();
        let reporter = tokio::spawn(progress::report(ProgressMode::Plain, rx));
        let _ = tx.send(crate::exec::RunEvent::Plan {
            total: 1,
            to_run: 1,
            already_done: 0,
            slots: 1,
        });
        let outcome = runner::run_job(ctx, job.clone(), needs, slot, cancel_rx, tx).await;
        let _ = reporter.await;
        signals.abort();
        outcome
    })?;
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
            if warned.load(Ordering::SeqCst) && requeues <= runner::MAX_REQUEUES {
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

/// USR1 (Slurm's warning before the allocation ends, `--signal=B:USR1@S`)
/// stops the worker like SIGTERM does, and marks the stop as one to be
/// requeued; a second signal of any kind kills the worker at once.
async fn watch_signals(cancel: watch::Sender<Cancel>, warned: Arc<AtomicBool>) {
    use tokio::signal::unix::{SignalKind, signal};
    let (Ok(mut usr1), Ok(mut term), Ok(mut int)) = (
        signal(SignalKind::user_defined1()),
        signal(SignalKind::terminate()),
        signal(SignalKind::interrupt()),
    ) else {
        return;
    };
    loop {
        tokio::select! {
            _ = usr1.recv() => {
                eprintln!("sweep task: Slurm's end-of-allocation warning; stopping the worker to be requeued");
                warned.store(true, Ordering::SeqCst);
            }
            _ = term.recv() => {}
            _ = int.recv() => {}
        }
        let next = if *cancel.borrow() == Cancel::None {
            Cancel::Graceful
        } else {
            Cancel::Now
        };
        cancel.send_replace(next);
    }
}
