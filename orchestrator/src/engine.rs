//! The sweep pipeline behind `sweep run`, whatever runs the jobs.
//!
//! In order: take the store (its lock; what a sweep that died left behind
//! is settled), decide each job's state (done, to run, failed before), give
//! `--retry-failed` runs a fresh budget, record the experiment and its
//! plan, reuse shared runs from sibling stores, then hand the jobs left to
//! an [`Executor`] — this machine's slots ([`LocalExecutor`]) or Slurm
//! arrays ([`SlurmExecutor`]) — and summarize how each ended. The commands
//! only turn arguments into [`RunOptions`].

use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;

use crate::commands::{EXIT_INTERRUPTED, EXIT_JOBS_FAILED, EXIT_OK, Error, Loaded};
use crate::config::Worker;
use crate::exec::local::{LocalExecutor, Summary};
use crate::exec::runner::{Context, Placement, WorkerCommand};
use crate::exec::signals::{self, Signals};
use crate::exec::slurm::{self, client, records, scripts::SlurmOptions};
use crate::exec::{Cancel, RunEvent};
use crate::plan::{PROTOCOL, Plan};
use crate::progress;
use crate::progress::ProgressMode;
use crate::provenance::SweepProvenance;
use crate::python_env;
use crate::store::{self, JobState, PlanEntry, PlanFile, State, StoreLock};

/// How to run a sweep: `sweep run`'s flags, checked.
pub struct RunOptions {
    /// Local slots [default: cores / threads per job].
    pub jobs: Option<usize>,
    /// Overrides every job's `retry.retries`, on either executor.
    pub retries: Option<u32>,
    pub retry_failed: bool,
    pub progress: ProgressMode,
    /// Between SIGTERM and SIGKILL when stopping a worker.
    pub grace: Duration,
    pub log_limit: crate::exec::logs::LogLimit,
    pub on: On,
}

/// Where the jobs run.
pub enum On {
    Local,
    /// `detach`: submit and return.
    Slurm {
        options: SlurmOptions,
        detach: bool,
    },
}

/// The jobs a sweep hands its executor, and what it knows of the others.
pub struct Work<'a> {
    pub plan: &'a Plan,
    /// Ids of the jobs to run, in plan order.
    pub to_run: Vec<String>,
    /// Jobs of the plan that failed in an earlier sweep: what needs them is
    /// skipped.
    pub failed_before: BTreeSet<String>,
    /// Whether one of the jobs asked for (`--only`) is among them: then
    /// the sweep cannot end well, even with nothing left to run.
    pub asked_failed_before: bool,
    pub already_done: usize,
}

/// How an executor's part ended.
pub enum Ended {
    /// Every job ran to its end, or the sweep was stopped.
    Ran(Summary),
    /// The jobs were handed on and run without this sweep (Slurm's
    /// `--detach`), or nothing was left to hand on: the exit code.
    HandedOn(i32),
}

/// What runs a sweep's jobs. An executor only reports what happens, as
/// [`RunEvent`]s to the progress display it starts (with [`showing`]) once
/// jobs run, and stops on Ctrl-C/SIGTERM within the grace period.
// Executors run on the engine's own runtime, never spawned, so their
// futures need no `Send` bound.
#[allow(async_fn_in_trait)]
pub trait Executor {
    async fn execute(
        self,
        ctx: Arc<Context>,
        work: Work<'_>,
        progress: ProgressMode,
    ) -> Result<Ended, Error>;
}

/// Runs `body` with a progress display of `mode` fed by the sender it
/// gets, and returns once the display has shown all it was sent.
async fn showing<T>(
    mode: ProgressMode,
    body: impl AsyncFnOnce(mpsc::UnboundedSender<RunEvent>) -> T,
) -> T {
    let (tx, rx) = mpsc::unbounded_channel();
    let display = tokio::spawn(progress::report(mode, rx));
    // `body` owns the only sender: the display ends when it returns.
    let out = body(tx).await;
    let _ = display.await;
    out
}

impl Executor for LocalExecutor {
    async fn execute(
        self,
        ctx: Arc<Context>,
        work: Work<'_>,
        progress: ProgressMode,
    ) -> Result<Ended, Error> {
        let summary = showing(progress, async |events| {
            self.run(
                ctx,
                work.plan,
                work.to_run,
                work.failed_before,
                work.already_done,
                events,
            )
            .await
        })
        .await?;
        Ok(Ended::Ran(summary))
    }
}

/// Submits the jobs as Slurm arrays and, unless detached, follows them to
/// the end: a first Ctrl-C cancels them and waits for their tasks to
/// record how they stopped, a second leaves them.
pub struct SlurmExecutor {
    pub options: SlurmOptions,
    pub detach: bool,
}

impl Executor for SlurmExecutor {
    async fn execute(
        self,
        ctx: Arc<Context>,
        work: Work<'_>,
        progress: ProgressMode,
    ) -> Result<Ended, Error> {
        let store = ctx.store.clone();
        let failed_earlier = work.asked_failed_before;
        // sbatch and squeue are blocking commands: this thread leaves the
        // async pool while they run (nothing else runs yet to need it).
        let (submitted, to_run) =
            tokio::task::block_in_place(|| submit(&ctx, work.plan, work.to_run, &self.options))?;
        let Some(arrays) = submitted else {
            eprintln!(
                "sweep: nothing to submit; {} job(s) already done",
                work.already_done
            );
            return Ok(Ended::HandedOn(if failed_earlier {
                EXIT_JOBS_FAILED
            } else {
                EXIT_OK
            }));
        };
        let ids: Vec<String> = arrays.iter().map(|a| a.job_id.clone()).collect();
        eprintln!(
            "sweep: submitted {} job(s) as {} Slurm array(s): {}",
            to_run,
            arrays.len(),
            ids.join(", ")
        );
        if self.detach {
            eprintln!(
                "  follow with `sweep status {0}`, stop with `sweep cancel {0}`",
                store.root.display()
            );
            return Ok(Ended::HandedOn(EXIT_OK));
        }
        let signals = Signals::install(signals::Options {
            grace: ctx.grace,
            usr1: false,
            events: None,
            deadline: false,
        });
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let (cancel_store, cancel_ids) = (store.clone(), ids.clone());
        let mut cancel = signals.subscribe();
        // First stop: cancel the arrays and follow their tasks to the end;
        // a second: leave them and exit.
        let canceller = tokio::spawn(async move {
            if cancel.wait_for(|c| *c != Cancel::None).await.is_err() {
                return;
            }
            eprintln!(
                "sweep: cancelling the Slurm arrays; waiting for their tasks to stop (again: leave them)"
            );
            let _ = store::atomic_write(&records::cancelled_path(&cancel_store), b"", true);
            let scancel = tokio::task::spawn_blocking(move || client::scancel(&cancel_ids));
            if let Ok(Err(e)) = scancel.await {
                eprintln!("sweep: {e}");
            }
            stop_tx.send_replace(true);
            if cancel.wait_for(|c| *c == Cancel::Now).await.is_ok() {
                std::process::exit(EXIT_INTERRUPTED);
            }
        });
        // The display starts once the submission's own lines are out.
        let result = showing(progress, async |events| {
            slurm::follow(
                &store,
                work.plan,
                &arrays,
                work.already_done,
                ctx.retries,
                events,
                stop_rx,
            )
            .await
        })
        .await;
        canceller.abort();
        drop(signals);
        Ok(Ended::Ran(result?))
    }
}

/// Submits what an earlier submission does not still hold: the arrays and
/// how many jobs they run, or `None` when nothing is left to submit.
fn submit(
    ctx: &Context,
    plan: &Plan,
    to_run: Vec<String>,
    options: &SlurmOptions,
) -> Result<(Option<Vec<records::SubmittedArray>>, usize), Error> {
    let store = &ctx.store;
    let earlier = records::Submitted::read(store)?;
    let queued = client::queued(&earlier.job_ids()).map_err(slurm::Error::from)?;
    let still_queued = |id: &String| {
        earlier.task_of(id).is_some_and(|(array, index)| {
            queued
                .iter()
                .any(|q| q.array_job_id == array.job_id && q.index == Some(index))
        })
    };
    let (waiting, to_run): (Vec<String>, Vec<String>) =
        to_run.into_iter().partition(|id| still_queued(id));
    if !waiting.is_empty() {
        eprintln!(
            "sweep: {} job(s) still queued or running from an earlier submission; not submitted again",
            waiting.len()
        );
    }
    if to_run.is_empty() {
        return Ok((None, 0));
    }
    let prepared =
        slurm::prepare(ctx, plan, &to_run, &this_binary()?, options).map_err(slurm::Error::from)?;
    Ok((Some(slurm::submit(store, &prepared)?), to_run.len()))
}

/// Runs what `loaded` (`--only` applied) still needs, as `opts` says: the
/// sweep's exit code.
pub fn run(loaded: &Loaded, opts: RunOptions) -> Result<i32, Error> {
    let (exp, plan, store) = (&loaded.exp, &loaded.plan, &loaded.store);
    let selected = plan.select(&loaded.only);
    let gpus_needed = selected.iter().map(|j| j.resources.gpus).max().unwrap_or(0) as usize;
    let gpus = if gpus_needed > 0 {
        detect_gpus()
    } else {
        Vec::new()
    };
    let max_threads = selected
        .iter()
        .map(|j| j.resources.threads)
        .max()
        .unwrap_or(1) as usize;
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let mut slots = opts.jobs.unwrap_or((cores / max_threads).max(1));
    if gpus_needed > 0 {
        if gpus.len() < gpus_needed {
            return Err(Error::Usage(format!(
                "a job needs {gpus_needed} GPU(s) and {} were found\n  hint: set CUDA_VISIBLE_DEVICES, or set resources.gpus: 0 to run on CPU",
                gpus.len()
            )));
        }
        slots = slots.min(gpus.len() / gpus_needed);
    }

    // Everything above only read; from here on the store is ours.
    store.check_experiment(&exp.name)?;
    let _lock = StoreLock::acquire(store)?;
    reap_leftovers(store)?;
    settle_detached(store)?;
    let mut states = store.job_states(plan, false, opts.retries)?;
    if opts.retry_failed {
        for (job, state) in plan.jobs.iter().zip(states.iter_mut()) {
            if let JobState::Failed(why) = state
                && let Some(mut status) = store.read_status(&job.id)?
            {
                status.budget_from = status.attempts.len();
                store::write_json(&store.run_dir(&job.id).join("status.json"), &status, true)?;
                *state = JobState::Rerun(format!("--retry-failed: {why}"));
            }
        }
    }
    store::atomic_write(
        &store.root.join("experiment.yaml"),
        exp.text.as_bytes(),
        false,
    )?;
    let plan_file = PlanFile {
        schema: store::STORE_SCHEMA,
        experiment: exp.name.clone(),
        protocol: PROTOCOL,
        sets: exp.sets.clone(),
        jobs: plan.jobs.iter().map(PlanEntry::of).collect(),
    };
    store::write_json(&store.root.join("plan.json"), &plan_file, true)?;

    // Shared stages (e.g. an environment's dataset) reuse what a sibling
    // store already finished under the same id.
    for (job, state) in plan.jobs.iter().zip(states.iter_mut()) {
        if job.shared
            && matches!(state, JobState::Pending | JobState::Changed(_))
            && let Some(from) = store.find_in_siblings(&job.id)
        {
            store.adopt(&job.id, &from)?;
            eprintln!("sweep: reused {} from {}", job.id, from.display());
            *state = JobState::Done;
        }
    }
    let index: std::collections::HashMap<&str, usize> = plan
        .jobs
        .iter()
        .enumerate()
        .map(|(i, j)| (j.id.as_str(), i))
        .collect();
    let state_of = |id: &str| &states[index[id]];
    let to_run: Vec<String> = selected
        .iter()
        .filter(|j| state_of(&j.id).needs_run())
        .map(|j| j.id.clone())
        .collect();
    let failed_before: BTreeSet<String> = plan
        .jobs
        .iter()
        .filter(|j| matches!(state_of(&j.id), JobState::Failed(_)))
        .map(|j| j.id.clone())
        .collect();
    // Of those, the ones asked for: they count against this sweep's result.
    let failed_earlier: Vec<String> = selected
        .iter()
        .filter(|j| matches!(state_of(&j.id), JobState::Failed(_)))
        .map(|j| j.id.clone())
        .collect();
    let already_done = selected
        .iter()
        .filter(|j| *state_of(&j.id) == JobState::Done)
        .count();
    for id in &failed_earlier {
        if let JobState::Failed(why) = state_of(id) {
            eprintln!(
                "sweep: not rerunning {id}: {why}\n  hint: --retry-failed grants a fresh retry budget"
            );
        }
    }

    let WorkerCommand { argv, env } = worker_command(loaded, !to_run.is_empty())?;
    let ctx = Arc::new(Context {
        store: store.clone(),
        experiment: exp.name.clone(),
        provenance: SweepProvenance::gather(
            loaded.project.as_ref().map(|p| p.root.as_path()),
            loaded.project.as_ref().map(|p| p.lock_file()).as_deref(),
            &exp.sets,
        ),
        argv,
        env,
        grace: opts.grace,
        retries: opts.retries,
        log_limit: opts.log_limit,
        placement: Placement::Local,
    });
    let work = Work {
        plan,
        to_run,
        failed_before,
        asked_failed_before: !failed_earlier.is_empty(),
        already_done,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime");
    let started = Instant::now();
    let ended = runtime.block_on(async {
        match opts.on {
            On::Local => {
                LocalExecutor { slots, gpus }
                    .execute(ctx, work, opts.progress)
                    .await
            }
            On::Slurm { options, detach } => {
                SlurmExecutor { options, detach }
                    .execute(ctx, work, opts.progress)
                    .await
            }
        }
    })?;
    let mut summary = match ended {
        Ended::Ran(summary) => summary,
        Ended::HandedOn(code) => return Ok(code),
    };
    summary.failed_earlier = failed_earlier;
    print_summary(&summary, store, started.elapsed());
    Ok(exit_code(&summary))
}

fn exit_code(summary: &Summary) -> i32 {
    if summary.stopped || !summary.interrupted.is_empty() {
        EXIT_INTERRUPTED
    } else if summary.all_ok() {
        EXIT_OK
    } else {
        EXIT_JOBS_FAILED
    }
}

/// The sweep binary tasks call: this one, so that tasks run the code that
/// submitted them.
pub fn this_binary() -> Result<std::path::PathBuf, Error> {
    std::env::current_exe()
        .map_err(|e| Error::Usage(format!("cannot find this sweep binary's path: {e}")))
}

/// Kills processes that workers of a SIGKILLed sweep left behind on this
/// host, in any run of the store (superseded ones too).
fn reap_leftovers(store: &store::Store) -> Result<(), Error> {
    // A sweep killed in the middle of an atomic write leaves its temporary.
    store.remove_stale_temp_files()?;
    #[cfg(target_os = "linux")]
    {
        let killed = crate::exec::cgroup::remove_stale();
        if killed > 0 {
            eprintln!("sweep: killed {killed} process(es) left in the cgroups of sweeps that died");
        }
    }
    let host = crate::provenance::hostname();
    for id in store.run_ids()? {
        let status = match store.read_status(&id) {
            // Its runner moves the files aside under the run's claim.
            Err(store::StoreError::Damaged { .. }) => continue,
            other => other?,
        };
        let Some(status) = status else {
            continue;
        };
        let Some(last) = status.attempts.last() else {
            continue;
        };
        if status.state != State::Running || last.ended.is_some() || last.host != host {
            continue;
        }
        // A live runner (e.g. a Slurm task on this host) holds the claim.
        if store.run_is_claimed(&id) {
            continue;
        }
        if let Some(pid) = last.pid {
            let killed = crate::exec::process::reap_stale_group(pid, &id);
            if killed > 0 {
                eprintln!(
                    "sweep: killed {killed} leftover process(es) of {id} from a sweep that died"
                );
            }
        }
    }
    Ok(())
}

/// Records how Slurm ended the tasks of earlier submissions that ended
/// without recording it themselves (a time limit, an out-of-memory kill, a
/// node failure), before the plan decides what to rerun: a `--detach`ed
/// submission has no follower to do it. Tasks still running hold their
/// run's claim and are left alone; without Slurm's commands nothing is
/// known and nothing changes.
fn settle_detached(store: &store::Store) -> Result<(), Error> {
    let submitted = match records::Submitted::read(store) {
        Ok(submitted) => submitted,
        // A record of what was submitted is needed only for this, and a
        // run it cannot settle is rerun like any other interrupted one.
        Err(store::StoreError::Json { path, source }) => {
            eprintln!(
                "sweep: {} is damaged ({source}); runs Slurm ended on its own are not settled from it",
                path.display()
            );
            return Ok(());
        }
        Err(e) => return Err(e.into()),
    };
    if submitted.arrays.is_empty() {
        return Ok(());
    }
    let states = client::final_states(&submitted.job_ids());
    for id in slurm::settle_with_slurm(store, &submitted.arrays, &states)? {
        let how = store
            .read_status(&id)
            .ok()
            .flatten()
            .and_then(|s| s.last_attempt().and_then(|a| a.message.clone()))
            .unwrap_or_default();
        eprintln!("sweep: {id}: {how}");
    }
    Ok(())
}

/// The argv jobs start with and the environment it needs.
pub fn worker_command(loaded: &Loaded, needed: bool) -> Result<WorkerCommand, Error> {
    match &loaded.exp.worker {
        Worker::Command(argv) => {
            // `./x` and `../x` are relative to the experiment file, not to
            // the run directory the worker starts in.
            let base = std::path::absolute(loaded.exp.base_dir())
                .unwrap_or_else(|_| loaded.exp.base_dir());
            let argv = argv
                .iter()
                .map(|a| {
                    if a.starts_with("./") || a.starts_with("../") {
                        base.join(a).display().to_string()
                    } else {
                        a.clone()
                    }
                })
                .collect();
            Ok(WorkerCommand {
                argv,
                env: Vec::new(),
            })
        }
        Worker::Default => {
            let project = loaded
                .project
                .as_ref()
                .expect("the default worker was validated against the project");
            if !needed {
                return Ok(WorkerCommand::default());
            }
            let python = python_env::interpreter(project)?;
            let mut pythonpath = project.python_dir().display().to_string();
            if let Ok(existing) = std::env::var("PYTHONPATH")
                && !existing.is_empty()
            {
                pythonpath = format!("{pythonpath}:{existing}");
            }
            let argv = vec![
                python.display().to_string(),
                "-m".into(),
                "sweep_workers".into(),
                "run".into(),
            ];
            Ok(WorkerCommand {
                argv,
                env: vec![("PYTHONPATH".into(), pythonpath)],
            })
        }
    }
}

/// GPU ids from `CUDA_VISIBLE_DEVICES`, else from `nvidia-smi -L`.
fn detect_gpus() -> Vec<String> {
    if let Ok(list) = std::env::var("CUDA_VISIBLE_DEVICES") {
        return list
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .collect();
    }
    std::process::Command::new("nvidia-smi")
        .arg("-L")
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| {
            (0..String::from_utf8_lossy(&o.stdout).lines().count())
                .map(|i| i.to_string())
                .collect()
        })
        .unwrap_or_default()
}

fn print_summary(s: &Summary, store: &store::Store, elapsed: Duration) {
    let mut parts = vec![format!("{} succeeded", s.succeeded.len())];
    for (n, word) in [
        (s.failed.len(), "failed"),
        (s.failed_earlier.len(), "failed earlier and not rerun"),
        (s.skipped.len(), "skipped (a needed job failed)"),
        (s.interrupted.len(), "interrupted"),
        (s.busy.len(), "left to another runner"),
        (s.not_started, "not started"),
    ] {
        if n > 0 {
            parts.push(format!("{n} {word}"));
        }
    }
    if s.already_done > 0 {
        parts.push(format!("{} already done", s.already_done));
    }
    eprintln!(
        "sweep: {} in {:.1}s; store {}",
        parts.join(", "),
        elapsed.as_secs_f64(),
        store.root.display()
    );
    for id in &s.failed {
        let last = store.read_status(id).ok().flatten().and_then(|st| {
            debug_assert!(st.state == State::Failed);
            st.attempts.last().and_then(|a| a.message.clone())
        });
        eprintln!("  failed {id}: {}", last.unwrap_or_default());
        eprintln!(
            "    logs: {}",
            store.run_dir(id).join("stderr.log").display()
        );
    }
    for (id, holder) in &s.busy {
        eprintln!("  {id} is being run by {holder}");
    }
    if s.stopped || !s.interrupted.is_empty() {
        eprintln!("  run the same command again to resume");
    }
    // Reward-learning workers report how well their learned reward ranks the
    // trajectories SAC played against the true reward (TAC, Kendall's tau-b).
    let tacs: Vec<(String, f64)> = s
        .succeeded
        .iter()
        .filter_map(|id| Some((id.clone(), store.done_summary(id)?.get("tac")?.as_f64()?)))
        .collect();
    if !tacs.is_empty() {
        eprintln!(
            "TAC of each learned reward against the true return (Kendall's tau-b over the episodes SAC played):"
        );
        for (id, tac) in tacs {
            eprintln!("  {id}  {tac:+.3}");
        }
    }
}
