//! Running one job to completion: attempts, retries, time limit, cancel,
//! status and manifest writes, ingestion. Every executor runs jobs through
//! [`run_job`], so a run's files look the same however it was scheduled.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, watch};

use super::process::{self, Exit};
use super::slurm::client::SlurmTask;
use super::{Cancel, RunEvent};
use crate::plan::Job;
use crate::provenance::{self, SweepProvenance};
use crate::store::{
    self, Attempt, EndReason, JobState, OutputFile, Retry, RunClaim, State, Status, Store,
    StoreError,
};
use crate::worker::{self, EventTail, exit};

/// The program a worker starts as (`job.json` is appended) and the
/// environment it needs beyond its job's own.
#[derive(Debug, Clone, Default)]
pub struct WorkerCommand {
    pub argv: Vec<String>,
    pub env: Vec<(String, String)>,
}

/// What every job of one sweep shares.
pub struct Context {
    pub store: Store,
    pub experiment: String,
    pub provenance: SweepProvenance,
    /// The worker program and its fixed arguments; `job.json` is appended.
    pub argv: Vec<String>,
    /// Extra environment for every worker (e.g. `PYTHONPATH`).
    pub env: Vec<(String, String)>,
    /// Time between SIGTERM and SIGKILL when stopping a worker.
    pub grace: Duration,
    /// Overrides every job's `retry.retries`.
    pub retries: Option<u32>,
    /// Bytes of each worker output stream kept in its log file.
    pub log_limit: super::logs::LogLimit,
    /// Where jobs run: recorded in manifests, and deciding what a
    /// checkpointed worker's exit 85 leads to.
    pub placement: Placement,
}

#[derive(Debug, Clone)]
pub enum Placement {
    /// This machine: a worker that checkpointed is restarted at once.
    Local,
    /// A Slurm task: a worker that checkpointed ends the task, to be requeued.
    Slurm(SlurmTask),
}

/// The last word on one job in this sweep.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Succeeded,
    Failed,
    Interrupted,
    /// The worker checkpointed and asked to continue in a new allocation.
    Requeue,
    /// Another runner holds the run's claim (named here); left alone.
    Busy(String),
}

/// Where a slot's worker runs: its slot number and the GPUs it may use.
#[derive(Debug, Clone, Default)]
pub struct Slot {
    pub index: usize,
    pub gpus: Vec<String>,
}

/// A slot held by one runner, handed back to its executor when dropped:
/// by [`run_job`] as soon as the worker is gone and the run's files are
/// written, so the next job starts while the final status is made
/// durable, or on any other way out (an error, a panic).
pub struct SlotLease {
    index: usize,
    back: Option<mpsc::UnboundedSender<usize>>,
}

impl SlotLease {
    pub fn new(index: usize, back: mpsc::UnboundedSender<usize>) -> SlotLease {
        SlotLease {
            index,
            back: Some(back),
        }
    }

    /// For a runner that owns its machine (a Slurm task): nobody waits.
    pub fn unshared() -> SlotLease {
        SlotLease {
            index: 0,
            back: None,
        }
    }
}

impl Drop for SlotLease {
    fn drop(&mut self) {
        if let Some(back) = self.back.take() {
            let _ = back.send(self.index);
        }
    }
}

pub async fn run_job(
    ctx: Arc<Context>,
    job: Job,
    needs: Vec<Job>,
    slot: Slot,
    lease: SlotLease,
    mut cancel: watch::Receiver<Cancel>,
    events: mpsc::UnboundedSender<RunEvent>,
) -> Result<Outcome, StoreError> {
    let run_dir = ctx.store.run_dir(&job.id);
    // One runner per run, however it was scheduled: a duplicated or
    // requeued Slurm task, or a local sweep beside a detached one, finds
    // the claim held, or the run already finished, and leaves it alone.
    let holder = match &ctx.placement {
        Placement::Local => store::lock_holder(&ctx.provenance.host),
        Placement::Slurm(t) => format!(
            "Slurm task {} ({})",
            t.name(),
            store::lock_holder(&ctx.provenance.host)
        ),
    };
    let mut claim = match ctx.store.claim_run(&job.id, &holder)? {
        Ok(claim) => claim,
        Err(other) => return Ok(Outcome::Busy(other)),
    };
    let status = match ctx.store.read_status(&job.id) {
        Err(StoreError::Damaged { path, problem }) => {
            let to = ctx.store.quarantine_run_files(&job.id, &mut claim)?;
            eprintln!(
                "sweep: {} is damaged ({problem}); moved the run's files to {} and running it afresh",
                path.display(),
                to.display()
            );
            None
        }
        other => other?,
    };
    let mut status = status.unwrap_or_else(|| Status::new(&job.id));
    fs::create_dir_all(run_dir.join("artifacts")).map_err(store::io_err(&run_dir))?;
    if restore_table(&ctx.store, &job, &status)? {
        eprintln!(
            "sweep: {}: metrics.parquet was cut or lost; rebuilt it from the run's intact events (the worker did not run again)",
            job.id
        );
        return Ok(Outcome::Succeeded);
    }
    match ctx.store.state_of(&job, &status, ctx.retries)? {
        JobState::Done => return Ok(Outcome::Succeeded),
        // Only a duplicated task gets here: executors never hand over a
        // run whose retry budget is spent.
        JobState::Failed(_) => return Ok(Outcome::Failed),
        _ => {}
    }
    // A run left `running` belongs to a sweep that died: close its attempt.
    // Recorded now, so that the claim's next attempt follows it on disk.
    if let Some(last) = status.attempts.last_mut()
        && last.ended.is_none()
    {
        last.ended = Some(provenance::now());
        last.reason = Some(EndReason::Interrupted);
        last.message = Some("sweep stopped before the attempt ended".into());
        status.state = State::Interrupted;
        store::write_json(&run_dir.join("status.json"), &status, false)?;
        claim.clear_attempt()?;
    }
    let mut record = Record {
        status,
        open: false,
        uncommitted: false,
        claim,
    };
    let result = attempts(&ctx, &job, &needs, &slot, &mut record, &mut cancel, &events).await;
    // The worker is gone and the run's files are written: the slot takes
    // the next job while this run's last status is made durable. Its
    // outcome (what dependents and the summary go by) waits for that.
    drop(lease);
    let Record {
        mut status,
        open,
        uncommitted,
        // Held to the end: the run is this runner's until its last write.
        claim: _claim,
    } = record;
    let result = match result {
        Ok(outcome) if uncommitted => commit(run_dir.join("status.json")).await.map(|()| outcome),
        other => other,
    };
    if let Err(e) = &result {
        // An attempt whose end could not be recorded ended for the store's
        // fault, whatever the worker did (it may have failed for the same
        // full disk). Say so where the store still takes a write; if it
        // does not, the next sweep closes the open attempt itself.
        if let Some(last) = status.attempts.last_mut().filter(|_| open) {
            // The hint is for the person at the terminal, not the record.
            let text = e.to_string();
            let message = text.split("\n  hint:").next().unwrap_or(&text).to_string();
            last.ended.get_or_insert_with(provenance::now);
            last.reason = Some(EndReason::StoreError);
            last.message = Some(message.clone());
            let number = last.number;
            status.state = State::Interrupted;
            let _ = store::write_json(&run_dir.join("status.json"), &status, true);
            let _ = events.send(RunEvent::Finished {
                id: job.id.clone(),
                attempt: number,
                reason: EndReason::StoreError,
                message: Some(message),
                seconds: 0.0,
                retrying: false,
            });
        }
    }
    result
}

/// A run's status as the runner holds it.
struct Record {
    status: Status,
    /// Whether the last attempt started but its end is not yet recorded.
    open: bool,
    /// Whether `status.json` holds the last attempt's end but is not yet
    /// durable (see [`store::commit`]).
    uncommitted: bool,
    /// The run's claim, which records the attempt running.
    claim: RunClaim,
}

/// Makes a written `status.json` durable, off the runtime's threads.
async fn commit(path: PathBuf) -> Result<(), StoreError> {
    match tokio::task::spawn_blocking(move || store::commit(&path)).await {
        Ok(result) => result,
        Err(e) => Err(StoreError::Runner(e.to_string())),
    }
}

/// Attempts until one succeeds, the retry budget is spent, or the sweep
/// stops.
async fn attempts(
    ctx: &Arc<Context>,
    job: &Job,
    needs: &[Job],
    slot: &Slot,
    record: &mut Record,
    cancel: &mut watch::Receiver<Cancel>,
    events: &mpsc::UnboundedSender<RunEvent>,
) -> Result<Outcome, StoreError> {
    let Record {
        status,
        open,
        uncommitted,
        claim,
    } = record;
    let run_dir = ctx.store.run_dir(&job.id);
    let retries = ctx.retries.unwrap_or(job.retry.retries);
    let needs: Vec<(&Job, String)> = needs.iter().map(|d| (d, format!("../{}", d.id))).collect();

    loop {
        if *cancel.borrow() != Cancel::None {
            return Ok(Outcome::Interrupted);
        }
        let number = status.attempts.len() as u32 + 1;
        archive_previous_attempt(&run_dir, number)?;
        store::write_json(
            &run_dir.join("job.json"),
            &worker::job_file(job, &ctx.experiment, number, &needs),
            false,
        )?;
        status.state = State::Running;
        status.outputs.clear();
        status.attempts.push(Attempt {
            number,
            started: provenance::now(),
            ended: None,
            host: ctx.provenance.host.clone(),
            pid: None,
            exit_code: None,
            signal: None,
            reason: None,
            message: None,
            seconds: None,
        });
        *open = true;

        let started = Instant::now();
        let result = attempt(ctx, job, slot, status, claim, cancel, events).await?;
        let seconds = started.elapsed().as_secs_f64();
        let (reason, message, tail) = result;

        let a = status.attempts.last_mut().expect("pushed above");
        a.ended = Some(provenance::now());
        a.seconds = Some(seconds);
        a.reason = Some(reason);
        a.message = message.clone();
        status.state = match reason {
            EndReason::Ok => State::Succeeded,
            EndReason::Interrupted | EndReason::Preempted => State::Interrupted,
            _ => State::Failed,
        };
        write_manifest(ctx, job, &run_dir, status, &tail, slot)?;
        let path = run_dir.join("status.json");
        store::write_json(&path, &*status, false)?;
        *open = false;
        *uncommitted = true;
        claim.clear_attempt()?;

        let requeue = requeued(reason, status);
        let retrying =
            status.state == State::Failed && status.retry(retries) == Retry::Again || requeue;
        let _ = events.send(RunEvent::Finished {
            id: job.id.clone(),
            attempt: number,
            reason,
            message,
            seconds,
            retrying,
        });
        if requeue && matches!(ctx.placement, Placement::Slurm(_)) {
            return Ok(Outcome::Requeue);
        }
        match status.state {
            State::Succeeded => return Ok(Outcome::Succeeded),
            // A checkpointed worker (interrupted, resumable) goes on at once.
            _ if retrying => {
                commit(path).await?;
                *uncommitted = false;
            }
            State::Interrupted => return Ok(Outcome::Interrupted),
            _ => return Ok(Outcome::Failed),
        }
        if reason != EndReason::Preempted {
            tokio::select! {
                _ = tokio::time::sleep(job.retry.backoff) => {}
                _ = cancel.changed() => return Ok(Outcome::Interrupted),
            }
        }
    }
}

/// Requeues of a checkpointing worker that don't spend the retry budget.
pub const MAX_REQUEUES: usize = 20;

/// Whether an attempt that ended for `reason`, recorded last in `status`,
/// goes on in a requeued attempt (the local runner's and the Slurm
/// follower's one answer).
pub fn requeued(reason: EndReason, status: &Status) -> bool {
    reason == EndReason::Preempted && preemptions(status) <= MAX_REQUEUES
}

pub fn preemptions(status: &Status) -> usize {
    status
        .attempts
        .iter()
        .filter(|a| a.reason == Some(EndReason::Preempted))
        .count()
}

type AttemptResult = (EndReason, Option<String>, EventTail);

/// Runs the worker once and classifies how it ended.
async fn attempt(
    ctx: &Context,
    job: &Job,
    slot: &Slot,
    status: &mut Status,
    claim: &mut RunClaim,
    cancel: &mut watch::Receiver<Cancel>,
    events: &mpsc::UnboundedSender<RunEvent>,
) -> Result<AttemptResult, StoreError> {
    let run_dir = &ctx.store.run_dir(&job.id);
    let events_path = run_dir.join("events.jsonl");
    let mut tail = EventTail::default();
    let open = |name: &str| {
        let p = run_dir.join(name);
        fs::File::create(&p).map_err(store::io_err(&p))
    };
    let (stdout, stderr) = (open("stdout.log")?, open("stderr.log")?);
    let mut argv = ctx.argv.clone();
    argv.push(run_dir.join("job.json").display().to_string());
    let env = worker_env(&ctx.env, job, run_dir, slot);

    let mut spawned = match process::spawn(
        &argv,
        run_dir,
        &env,
        stdout,
        stderr,
        ctx.log_limit,
        job.resources.memory_mb,
    ) {
        Ok(s) => s,
        // Its end is recorded at once, by the caller.
        Err(e) => {
            let msg = format!("cannot start the worker `{}`: {e}", argv[0]);
            return Ok((EndReason::Error, Some(msg), tail));
        }
    };
    let running = status.attempts.last_mut().expect("pushed");
    running.pid = Some(spawned.pid);
    claim.record_attempt(running)?;
    let number = status.attempts.len() as u32;
    let _ = events.send(RunEvent::Started {
        id: job.id.clone(),
        label: job.label(),
        attempt: number,
        slot: slot.index,
    });

    let deadline = job
        .resources
        .time_limit
        .map(|d| tokio::time::Instant::now() + d);
    let mut tick = tokio::time::interval(Duration::from_millis(200));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut stopped_for: Option<EndReason> = None;
    let exit_status = loop {
        tokio::select! {
            status = spawned.child.wait() => {
                process::kill_group(&mut spawned).await;
                break status.ok();
            }
            _ = sleep_until(deadline), if stopped_for.is_none() => {
                stopped_for = Some(EndReason::Timeout);
                break process::stop_group(&mut spawned, ctx.grace).await;
            }
            _ = cancel.changed() => {
                stopped_for = Some(EndReason::Interrupted);
                let level = *cancel.borrow();
                if level == Cancel::Now {
                    process::kill_group(&mut spawned).await;
                    break spawned.child.wait().await.ok();
                }
                // A second Ctrl-C during the grace period escalates.
                let grace = ctx.grace;
                let stopped = tokio::select! {
                    s = process::stop_group(&mut spawned, grace) => s,
                    _ = wait_for(cancel, Cancel::Now) => {
                        process::kill_group(&mut spawned).await;
                        spawned.child.wait().await.ok()
                    }
                };
                break stopped;
            }
            _ = tick.tick() => {
                if tail.poll(&events_path)
                    && let Some((step, total)) = tail.progress {
                        let _ = events.send(RunEvent::Progress { id: job.id.clone(), step, total });
                    }
            }
        }
    };
    tail.poll(&events_path);
    spawned.finish_logs().await;
    let exit = exit_status.map(process::exit_of);
    // Slurm signals every process of a job at once (scancel, requeue, time
    // limit): a worker can die of that SIGTERM a moment before the runner
    // sees its own, which must not count as the worker's failure.
    if stopped_for.is_none() && matches!(exit, Some(Exit::Signal(2 | 15))) {
        let _ =
            tokio::time::timeout(Duration::from_secs(1), wait_for(cancel, Cancel::Graceful)).await;
        if *cancel.borrow() != Cancel::None {
            stopped_for = Some(EndReason::Interrupted);
        }
    }
    {
        let a = status.attempts.last_mut().expect("pushed");
        match exit {
            Some(Exit::Code(c)) => a.exit_code = Some(c),
            Some(Exit::Signal(s)) => a.signal = Some(s),
            None => {}
        }
    }
    if stopped_for == Some(EndReason::Interrupted) && exit == Some(Exit::Code(exit::REQUEUE)) {
        return Ok((
            EndReason::Preempted,
            Some("stopped; the worker checkpointed (exit 85) and resumes from it".into()),
            tail,
        ));
    }
    let limit = humantime::format_duration(job.resources.time_limit.unwrap_or_default());
    // A time limit the worker checkpointed at is an end of allocation, as
    // Slurm's warning before its own limit is: the next attempt resumes,
    // and the budget is kept for failures. Past MAX_REQUEUES such
    // attempts, a job that cannot finish times out like any other, so it
    // ends failed rather than interrupted for good. A worker that does not
    // checkpoint, or hangs past the grace, times out below.
    if stopped_for == Some(EndReason::Timeout)
        && exit == Some(Exit::Code(exit::REQUEUE))
        && preemptions(status) < MAX_REQUEUES
    {
        return Ok((
            EndReason::Preempted,
            Some(format!(
                "time limit of {limit} reached; the worker checkpointed (exit 85) and resumes from it"
            )),
            tail,
        ));
    }
    if let Some(reason) = stopped_for {
        let msg = match reason {
            EndReason::Timeout if exit == Some(Exit::Code(exit::REQUEUE)) => format!(
                "time limit of {limit} reached; the worker checkpointed (exit 85), but its {MAX_REQUEUES} requeues are spent, so this counts as a timeout"
            ),
            EndReason::Timeout => {
                format!("time limit of {limit} reached; the process group was stopped")
            }
            _ => "interrupted by sweep's shutdown".to_string(),
        };
        return Ok((reason, Some(msg), tail));
    }
    Ok(match exit {
        Some(Exit::Code(exit::OK)) => match (&tail.done, &tail.bad_line) {
            (_, Some((line, problem))) => (
                EndReason::ProtocolError,
                Some(format!(
                    "events.jsonl line {line}, {problem} (a protocol error: not retried)"
                )),
                tail,
            ),
            (None, None) => (
                EndReason::ProtocolError,
                Some("exited 0 without a `done` event (a protocol error: not retried)".into()),
                tail,
            ),
            (Some(_), None) => match ingest(job, run_dir, status)? {
                Ok(()) => (EndReason::Ok, None, tail),
                Err(msg) => (EndReason::Error, Some(msg), tail),
            },
        },
        Some(Exit::Code(exit::BAD_SPEC)) => (
            EndReason::BadSpec,
            Some(stderr_hint(run_dir, "bad job spec (exit 2)")),
            tail,
        ),
        // The worker says why on stderr (a checkpoint that did not load,
        // a busy file system): the attempt's message carries it.
        Some(Exit::Code(exit::TEMPFAIL)) => (
            EndReason::Error,
            Some(stderr_hint(run_dir, "temporary failure (exit 75)")),
            tail,
        ),
        Some(Exit::Code(exit::REQUEUE)) => (
            EndReason::Preempted,
            Some("checkpointed and asked to be requeued (exit 85)".into()),
            tail,
        ),
        Some(Exit::Code(code)) => (
            EndReason::Error,
            Some(stderr_hint(run_dir, &format!("exit code {code}"))),
            tail,
        ),
        Some(Exit::Signal(9)) if spawned.oom_killed() => (
            EndReason::Oom,
            Some(match job.resources.memory_mb {
                Some(mb) => format!(
                    "out of memory: the kernel killed the worker at its limit of {mb} MB (resources.memory)"
                ),
                None => "out of memory: the kernel killed the worker".to_string(),
            }),
            tail,
        ),
        Some(Exit::Signal(sig)) => {
            let reason = if sig == 9 {
                "killed by SIGKILL"
            } else {
                "killed by a signal"
            };
            (
                EndReason::Error,
                Some(format!("{reason} (signal {sig})")),
                tail,
            )
        }
        None => (
            EndReason::Error,
            Some("lost track of the worker process".into()),
            tail,
        ),
    })
}

async fn sleep_until(deadline: Option<tokio::time::Instant>) {
    match deadline {
        Some(d) => tokio::time::sleep_until(d).await,
        None => std::future::pending().await,
    }
}

async fn wait_for(cancel: &mut watch::Receiver<Cancel>, level: Cancel) {
    while *cancel.borrow() < level {
        if cancel.changed().await.is_err() {
            std::future::pending::<()>().await;
        }
    }
}

/// The last non-empty stderr line, to make "exit code 1" say something.
fn stderr_hint(run_dir: &Path, what: &str) -> String {
    let last = fs::read_to_string(run_dir.join("stderr.log"))
        .ok()
        .and_then(|s| {
            s.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(|l| l.trim().to_string())
        });
    match last {
        Some(line) => format!("{what}: {}", truncate(&line, 300)),
        None => what.to_string(),
    }
}

fn truncate(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        format!("{}…", s.chars().take(n).collect::<String>())
    }
}

/// Turns the events into `metrics.parquet`: `Ok(Err(why))` when the
/// events do not make a table (the attempt failed), `Err` when the store
/// does not take the file (the sweep stops).
fn ingest(
    job: &Job,
    run_dir: &Path,
    status: &mut Status,
) -> Result<Result<(), String>, StoreError> {
    let bytes = match crate::ingest::metrics_parquet(job, &run_dir.join("events.jsonl")) {
        Ok(bytes) => bytes,
        Err(e) => return Ok(Err(e.to_string())),
    };
    let parquet = run_dir.join("metrics.parquet");
    // Not fsynced: the table is derived from the events, which the worker
    // fsyncs with its `done`, and the status written (and fsynced) after
    // it records the table's hash. A table a crash cuts is rebuilt from
    // the events by the next sweep ([`restore_table`]), so the fsync bought
    // no durability and cost a third of the dispatch time per job.
    store::atomic_write(&parquet, &bytes, false)?;
    status
        .outputs
        .insert("metrics.parquet".into(), OutputFile::of(&parquet, &bytes));
    // The events are the run's raw data: recorded too, so a cut or
    // rewritten events.jsonl makes the run incomplete instead of silently
    // disagreeing with its table.
    let events = run_dir.join("events.jsonl");
    let raw = fs::read(&events).map_err(store::io_err(&events))?;
    status
        .outputs
        .insert("events.jsonl".into(), OutputFile::of(&events, &raw));
    status.outputs.extend(store::artifact_outputs(run_dir)?);
    Ok(Ok(()))
}

/// Rebuilds the `metrics.parquet` of a finished run from its events when
/// the table is cut or gone but the events are as recorded: ingestion is
/// deterministic, so the rebuilt file is the recorded one (same hash; its
/// recorded modification time is restored too, so later checks stay
/// cheap). True when that made the run complete again; false leaves the
/// run to the usual rerun (e.g. a sweep whose ingestion writes other
/// bytes than the one that ran it).
fn restore_table(store: &Store, job: &Job, status: &Status) -> Result<bool, StoreError> {
    let dir = store.run_dir(&job.id);
    let (parquet, events) = (dir.join("metrics.parquet"), dir.join("events.jsonl"));
    let (Some(table), Some(raw)) = (
        status.outputs.get("metrics.parquet"),
        status.outputs.get("events.jsonl"),
    ) else {
        return Ok(false);
    };
    if status.state != State::Succeeded || table.intact(&parquet) || !raw.intact(&events) {
        return Ok(false);
    }
    let Ok(bytes) = crate::ingest::metrics_parquet(job, &events) else {
        return Ok(false);
    };
    if provenance::sha256_hex(&bytes) != table.sha256 {
        return Ok(false);
    }
    store::atomic_write(&parquet, &bytes, true)?;
    if let Some(ns) = table.modified_ns {
        let at = std::time::UNIX_EPOCH + Duration::from_nanos(ns);
        let _ = fs::File::options()
            .write(true)
            .open(&parquet)
            .and_then(|f| f.set_modified(at));
    }
    store.is_complete(&job.id, status)
}

/// The environment a worker starts with: `extra` (e.g. `PYTHONPATH`),
/// thread counts, hash seed, and where it runs.
pub fn worker_env(
    extra: &[(String, String)],
    job: &Job,
    run_dir: &Path,
    slot: &Slot,
) -> Vec<(String, String)> {
    let threads = job.resources.threads.to_string();
    let mut env: Vec<(String, String)> = extra.to_vec();
    // Oversubscribed BLAS threads are the 12x slowdown measured in
    // research/: every worker gets exactly its thread count.
    for var in ["OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"] {
        env.push((var.into(), threads.clone()));
    }
    env.push(("PYTHONHASHSEED".into(), "0".into()));
    env.push(("PYTHONUNBUFFERED".into(), "1".into()));
    env.push(("SWEEP_JOB_ID".into(), job.id.clone()));
    env.push(("SWEEP_RUN_DIR".into(), run_dir.display().to_string()));
    env.push(("SWEEP_SLOT".into(), slot.index.to_string()));
    if job.resources.gpus > 0 {
        env.push(("CUDA_VISIBLE_DEVICES".into(), slot.gpus.join(",")));
        // Needed by cuBLAS for torch.use_deterministic_algorithms(True).
        env.push(("CUBLAS_WORKSPACE_CONFIG".into(), ":4096:8".into()));
    }
    env
}

/// Keeps the files of earlier attempts under `attempts/<n>/` so a retry
/// never erases the evidence of why the previous one failed.
fn archive_previous_attempt(run_dir: &Path, number: u32) -> Result<(), StoreError> {
    if number <= 1 {
        return Ok(());
    }
    let names = ["events.jsonl", "stdout.log", "stderr.log", "manifest.json"];
    if !names.iter().any(|n| run_dir.join(n).exists()) {
        return Ok(());
    }
    let dest: PathBuf = run_dir.join("attempts").join((number - 1).to_string());
    fs::create_dir_all(&dest).map_err(store::io_err(&dest))?;
    for name in names {
        let from = run_dir.join(name);
        if from.exists() {
            fs::rename(&from, dest.join(name)).map_err(store::io_err(&from))?;
        }
    }
    {
        let stale = "metrics.parquet";
        let _ = fs::remove_file(run_dir.join(stale));
    }
    // Artifacts of a failed attempt are partial; the checkpoint directory is
    // the one thing a retry may resume from.
    let artifacts = run_dir.join("artifacts");
    if let Ok(entries) = fs::read_dir(&artifacts) {
        for entry in entries.flatten() {
            if entry.file_name() != "checkpoint" {
                let p = entry.path();
                let _ = if p.is_dir() {
                    fs::remove_dir_all(&p)
                } else {
                    fs::remove_file(&p)
                };
            }
        }
    }
    Ok(())
}

fn write_manifest(
    ctx: &Context,
    job: &Job,
    run_dir: &Path,
    status: &Status,
    tail: &EventTail,
    slot: &Slot,
) -> Result<(), StoreError> {
    let attempt = status.attempts.last();
    let manifest = store::Manifest {
        schema: crate::store::STORE_SCHEMA,
        id: job.id.clone(),
        experiment: ctx.experiment.clone(),
        attempt: attempt.map(|a| a.number),
        started: attempt.map(|a| a.started.clone()),
        ended: attempt.and_then(|a| a.ended.clone()),
        sweep: ctx.provenance.clone(),
        worker_argv: ctx.argv.clone(),
        worker: tail.start.clone(),
        threads: job.resources.threads,
        device: job.device().into(),
        gpus: slot.gpus.clone(),
        seed: job.seed,
        executor: match &ctx.placement {
            Placement::Local => store::Executor::Local { slot: slot.index },
            Placement::Slurm(task) => store::Executor::Slurm {
                job_id: task.job_id.clone(),
                array_job_id: task.array_job_id.clone(),
                array_task_id: task.array_task_id.clone(),
                node: task.node.clone(),
                restart_count: task.restart_count,
            },
        },
    };
    store::write_json(&run_dir.join("manifest.json"), &manifest, false)
}
