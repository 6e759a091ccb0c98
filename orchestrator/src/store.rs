//! The run store: plain files under `results/<experiment>/`, the truth about
//! every run.
//!
//! ```text
//! experiment.yaml  plan.json  sweep.lock
//! runs/<job-id>/job.json status.json manifest.json events.jsonl
//!               stdout.log stderr.log metrics.parquet artifacts/ attempts/<n>/
//! ```
//!
//! Files that mark progress are replaced atomically (temp file in the same
//! directory, then rename), so a reader never sees half a file and a killed
//! `sweep` leaves every file either old or new. Only the transition resume
//! depends on (a run's final status, which records its outputs' hashes)
//! is fsynced; the rest is recreated by the next run if a crash loses it:
//! `metrics.parquet` from the run's events (fsynced by the worker at
//! `done`) without running the worker again, anything else by rerunning.
//! A run's `status.json` is written once per attempt, at its end; the
//! attempt running meanwhile is a line of the run's `claim`, rewritten in
//! place ([`RunClaim`]), and [`Store::read_status`] joins the two.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::{self, Read, Seek, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use crate::plan::{Job, Plan, spec_diff};
use crate::report::analysis::{AucAxis, Metric, TacDefinition};
use stats::{Correction, Variance};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {source}\n  hint: {}", io_hint(source))]
    Io { path: PathBuf, source: io::Error },
    #[error("{path}: invalid JSON: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error(
        "the store {path} is in use by another sweep ({holder})\n  hint: wait for it to finish, or pass another --store"
    )]
    Locked { path: PathBuf, holder: String },
    #[error(
        "the store {path} holds the experiment `{found}`, not `{wanted}`\n  hint: pass another --store"
    )]
    OtherExperiment {
        path: PathBuf,
        found: String,
        wanted: String,
    },
    #[error(
        "the store {path} is a file, not a directory\n  hint: pass another --store: a new directory or one `sweep run` made"
    )]
    NotADirectory { path: PathBuf },
    #[error(
        "the store {path} cannot be made: {file} is a file\n  hint: pass another --store: a new directory or one `sweep run` made"
    )]
    UnderAFile { path: PathBuf, file: PathBuf },
    /// An index file that does not parse (truncated, garbled): that run
    /// alone is treated as incomplete, never the whole store.
    #[error("{path} is damaged ({problem})")]
    Damaged { path: PathBuf, problem: String },
    /// A file of a later store layout: only a newer sweep reads it right.
    #[error(
        "{path} was written by a newer sweep (store schema {schema}; this sweep reads up to {STORE_SCHEMA})\n  hint: use that sweep's version, or pass another --store"
    )]
    Newer { path: PathBuf, schema: u32 },
    /// A job's runner panicked: a bug in sweep, not in the store, but it
    /// ends the sweep the same way.
    #[error("internal error: a job runner failed ({0}); please report it")]
    Runner(String),
}

/// For readers that treat a damaged status like a missing one (the run is
/// incomplete either way): `read_status(id).or_else(no_damage)`.
pub fn no_damage<T>(e: StoreError) -> Result<Option<T>, StoreError> {
    match e {
        StoreError::Damaged { .. } => Ok(None),
        other => Err(other),
    }
}

/// For readers that take a record off its type for a missing one (the
/// audit names it): `JobFile::read(..).or_else(off_type_is_none)`. A
/// later layout, or a file that cannot be read, is still an error.
pub fn off_type_is_none<T>(e: StoreError) -> Result<Option<T>, StoreError> {
    match e {
        StoreError::Json { .. } => Ok(None),
        other => Err(other),
    }
}

/// What to do about a failed file operation, in the user's terms.
fn io_hint(e: &io::Error) -> &'static str {
    match e.kind() {
        io::ErrorKind::StorageFull | io::ErrorKind::QuotaExceeded => {
            "free space on that file system (or pass another --store), then run the same command: finished runs are kept"
        }
        io::ErrorKind::PermissionDenied | io::ErrorKind::ReadOnlyFilesystem => {
            "make the store writable (or pass another --store), then run the same command: finished runs are kept"
        }
        _ => "fix the file system, then run the same command: finished runs are kept",
    }
}

pub fn io_err(path: &Path) -> impl FnOnce(io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The records of the files a finished run left under `artifacts/`, keyed
/// by their path in the run's directory (`artifacts/dataset.npz`). The
/// checkpoint directory is a resumable state, not an output; symbolic
/// links are left out, as what they point to is not the run's own.
pub fn artifact_outputs(run_dir: &Path) -> Result<Vec<(String, OutputFile)>, StoreError> {
    fn walk(dir: &Path, key: &str, out: &mut Vec<(String, OutputFile)>) -> Result<(), StoreError> {
        let entries = match fs::read_dir(dir) {
            Ok(entries) => entries,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(io_err(dir)(e)),
        };
        for entry in entries {
            let entry = entry.map_err(io_err(dir))?;
            let path = entry.path();
            // A name that is not UTF-8 could not be looked up again from
            // status.json's key: such a file is left out, not recorded.
            let Some(name) = entry.file_name().to_str().map(|n| format!("{key}/{n}")) else {
                continue;
            };
            let kind = entry.file_type().map_err(io_err(&path))?;
            if kind.is_dir() && name != "artifacts/checkpoint" {
                walk(&path, &name, out)?;
            } else if kind.is_file() {
                out.push((name, OutputFile::read(&path).map_err(io_err(&path))?));
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(&run_dir.join("artifacts"), "artifacts", &mut out)?;
    Ok(out)
}

/// Writes `bytes` to `path` atomically; `durable` also fsyncs the file, for
/// the writes a resume relies on.
pub fn atomic_write(path: &Path, bytes: &[u8], durable: bool) -> Result<(), StoreError> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        if durable {
            f.sync_all()?;
        }
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.map_err(io_err(path))
}

/// Makes a file [`atomic_write`] wrote durable after the fact: its content,
/// then its directory entry. After the rename, so a runner can hand back
/// its slot between the two (see `runner::run_job`); on ext4 the file's
/// fsync commits the rename with it and the directory's finds nothing
/// left to write. A crash before it leaves the old file or the new one
/// (or, on file systems that do not order data before the rename, an
/// empty one, which the next sweep reads as damaged and reruns).
pub fn commit(path: &Path) -> Result<(), StoreError> {
    let sync = |p: &Path| File::open(p).and_then(|f| f.sync_all()).map_err(io_err(p));
    sync(path)?;
    match path.parent() {
        Some(dir) => sync(dir),
        None => Ok(()),
    }
}

/// Whether `name` is an [`atomic_write`] temporary: `.NAME.tmp-PID`.
fn is_temp_name(name: &str) -> bool {
    name.starts_with('.')
        && name
            .rsplit_once(".tmp-")
            .is_some_and(|(_, pid)| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

pub fn write_json<T: Serialize>(path: &Path, value: &T, durable: bool) -> Result<(), StoreError> {
    let mut bytes = serde_json::to_vec_pretty(value).expect("store types serialize");
    bytes.push(b'\n');
    atomic_write(path, &bytes, durable)
}

/// The layout of the store's own files (`status.json`, `manifest.json`,
/// `plan.json`), written into each as `schema`; files from before the field
/// are 1. Raise it when a change would make an older sweep misread a file:
/// that sweep then stops with [`StoreError::Newer`] instead of calling the
/// file damaged and rerunning the run.
pub const STORE_SCHEMA: u32 = 1;

fn first_schema() -> u32 {
    1
}

/// Just the schema of a file, whatever else it holds.
#[derive(Deserialize)]
struct SchemaOf {
    #[serde(default = "first_schema")]
    schema: u32,
}

/// [`StoreError::Newer`] where a file that parsed as its type says it is
/// of a later layout (a later sweep may have added fields this one reads
/// past).
fn check_schema(path: &Path, schema: Option<u32>) -> Result<(), StoreError> {
    match schema {
        Some(schema) if schema > STORE_SCHEMA => Err(StoreError::Newer {
            path: path.to_path_buf(),
            schema,
        }),
        _ => Ok(()),
    }
}

pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<Option<T>, StoreError> {
    match fs::read(path) {
        Ok(bytes) => serde_json::from_slice(&bytes).map(Some).map_err(|source| {
            // A later layout the type does not match is not damage: one
            // more parse, on this path only, tells them apart.
            match serde_json::from_slice(&bytes) {
                Ok(SchemaOf { schema }) if schema > STORE_SCHEMA => StoreError::Newer {
                    path: path.to_path_buf(),
                    schema,
                },
                _ => StoreError::Json {
                    path: path.to_path_buf(),
                    source,
                },
            }
        }),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io_err(path)(e)),
    }
}

/// How a run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, PartialOrd, Ord, Hash)]
#[serde(rename_all = "snake_case")]
pub enum State {
    Pending,
    Running,
    Succeeded,
    Failed,
    Interrupted,
}

/// Why an attempt ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    Ok,
    Error,
    BadSpec,
    /// The worker broke the event protocol (a line that is not a JSON
    /// event, or exit 0 without `done`): deterministic, so never retried.
    ProtocolError,
    Timeout,
    Interrupted,
    Preempted,
    /// sweep could not write the run's files (disk full, read-only,
    /// EIO): not the job's fault, and it ends the sweep.
    StoreError,
    Oom,
    NodeFail,
}

impl EndReason {
    /// Whether the attempt spends the retry budget: the one retry policy,
    /// with [`EndReason::is_deterministic`] (local runner and Slurm tasks
    /// both decide through these two). Interruptions, preemptions and the
    /// store's own faults are not the job's fault: retried without
    /// spending it. A node failure is retried too, but spends it: most
    /// are the node's fault, yet a job can take its node down (local disk
    /// or memory outside its cgroup filled), and the budget keeps such a
    /// job from taking down one node after another. OOM and timeout spend
    /// it as any failure does (a time limit the worker checkpointed at is
    /// recorded as a preemption: `exec::runner`).
    pub fn counts_as_failure(self) -> bool {
        !matches!(
            self,
            EndReason::Ok | EndReason::Interrupted | EndReason::Preempted | EndReason::StoreError
        )
    }

    /// Whether retrying can never help: the same spec or worker fails the
    /// same way every time.
    pub fn is_deterministic(self) -> bool {
        matches!(self, EndReason::BadSpec | EndReason::ProtocolError)
    }

    /// The reason as the store spells it (`bad_spec`), for every message.
    pub fn word(self) -> &'static str {
        match self {
            EndReason::Ok => "ok",
            EndReason::Error => "error",
            EndReason::BadSpec => "bad_spec",
            EndReason::ProtocolError => "protocol_error",
            EndReason::Timeout => "timeout",
            EndReason::Interrupted => "interrupted",
            EndReason::Preempted => "preempted",
            EndReason::StoreError => "store_error",
            EndReason::Oom => "oom",
            EndReason::NodeFail => "node_fail",
        }
    }
}

impl std::fmt::Display for EndReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.word())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attempt {
    pub number: u32,
    pub started: String,
    pub ended: Option<String>,
    pub host: String,
    /// Process id (and process group id) of the worker.
    pub pid: Option<u32>,
    pub exit_code: Option<i32>,
    pub signal: Option<i32>,
    pub reason: Option<EndReason>,
    pub message: Option<String>,
    pub seconds: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputFile {
    pub bytes: u64,
    pub sha256: String,
    /// Its modification time when recorded, in nanoseconds since the
    /// epoch (absent in older stores: their files are checked by size).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modified_ns: Option<u64>,
}

impl OutputFile {
    /// The record of `path`, just written with `bytes`.
    pub fn of(path: &Path, bytes: &[u8]) -> OutputFile {
        OutputFile {
            bytes: bytes.len() as u64,
            sha256: crate::provenance::sha256_hex(bytes),
            modified_ns: fs::metadata(path).ok().and_then(|m| modified_ns(&m)),
        }
    }

    /// The record of `path` as it is on disk, read in pieces (an artifact
    /// may be a large dataset).
    pub fn read(path: &Path) -> io::Result<OutputFile> {
        let file = File::open(path)?;
        let (bytes, sha256) = crate::provenance::sha256_hex_of(&file)?;
        Ok(OutputFile {
            bytes,
            sha256,
            modified_ns: file.metadata().ok().and_then(|m| modified_ns(&m)),
        })
    }

    /// Whether `path` still holds what was recorded. Size first (a cut
    /// or deleted file); then the modification time, and only where that
    /// moved (a rewrite in place, or a copy of the store that did not keep
    /// times) the content's hash, so a sweep's start reads no file whole
    /// that nobody touched.
    pub fn intact(&self, path: &Path) -> bool {
        let Ok(meta) = fs::metadata(path) else {
            return false;
        };
        if meta.len() != self.bytes {
            return false;
        }
        match self.modified_ns {
            None => true,
            Some(ns) if modified_ns(&meta) == Some(ns) => true,
            Some(_) => fs::read(path)
                .is_ok_and(|bytes| crate::provenance::sha256_hex(&bytes) == self.sha256),
        }
    }
}

fn modified_ns(meta: &fs::Metadata) -> Option<u64> {
    let since = meta
        .modified()
        .ok()?
        .duration_since(std::time::UNIX_EPOCH)
        .ok()?;
    u64::try_from(since.as_nanos()).ok()
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// [`STORE_SCHEMA`] of the sweep that wrote it.
    #[serde(default = "first_schema")]
    pub schema: u32,
    pub id: String,
    pub state: State,
    pub attempts: Vec<Attempt>,
    /// Failed attempts before this index no longer count against the retry
    /// budget (`--retry-failed` moves it).
    #[serde(default)]
    pub budget_from: usize,
    /// Files whose presence and size make the run complete, by path in
    /// the run's directory: its events, its table and what it left under
    /// `artifacts/` (a later stage's input, such as a collect job's
    /// dataset), so a file a scratch purge deleted reruns the job that
    /// made it instead of failing every job that reads it.
    #[serde(default)]
    pub outputs: BTreeMap<String, OutputFile>,
}

impl Status {
    pub fn new(id: &str) -> Status {
        Status {
            schema: STORE_SCHEMA,
            id: id.to_string(),
            state: State::Pending,
            attempts: Vec::new(),
            budget_from: 0,
            outputs: BTreeMap::new(),
        }
    }

    /// Failed attempts that count against the budget.
    pub fn failures(&self) -> usize {
        self.attempts[self.budget_from.min(self.attempts.len())..]
            .iter()
            .filter(|a| a.reason.is_some_and(EndReason::counts_as_failure))
            .count()
    }

    /// Whether the last attempt failed in a way retrying cannot mend (a
    /// bad spec, a protocol error) since the budget was last reset.
    pub fn last_deterministic_failure(&self) -> Option<EndReason> {
        self.attempts
            .last()
            .and_then(|a| a.reason)
            .filter(|r| r.is_deterministic() && self.attempts.len() > self.budget_from)
    }

    pub fn last_attempt(&self) -> Option<&Attempt> {
        self.attempts.last()
    }

    /// The one retry rule, which the runner (after an attempt), the
    /// planner (before a sweep) and the Slurm follower (reporting a task)
    /// all apply, with `retries` from `--retries` else the job's
    /// `retry.retries`: a failed run is attempted again unless its last
    /// failure cannot be mended by trying again, or its failed attempts
    /// since the budget was last reset are more than `retries`.
    pub fn retry(&self, retries: u32) -> Retry {
        if let Some(reason) = self.last_deterministic_failure() {
            return Retry::Never(reason);
        }
        match self.failures() {
            n if n > retries as usize => Retry::Spent(n),
            _ => Retry::Again,
        }
    }
}

/// What [`Status::retry`] decides of a failed run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Retry {
    Again,
    /// A bad spec or a protocol error: the same again, whatever the budget.
    Never(EndReason),
    /// This many failed attempts spent the budget.
    Spent(usize),
}

/// What a job of the plan needs next, given the store.
#[derive(Debug, Clone, PartialEq)]
pub enum JobState {
    Done,
    /// Never started (and no older version explains why).
    Pending,
    /// A live sweep is running it now.
    Running,
    /// Started before but not complete; will run again.
    Rerun(String),
    /// An older version of this cell exists; these fields changed.
    Changed(Vec<String>),
    /// Failed with its retry budget spent; `--retry-failed` reruns it.
    Failed(String),
}

/// Where a run stands, as `sweep status` and `sweep report` count it:
/// derived from its [`State`] (what `status.json` records), its files and
/// whether a sweep is live; [`JobState`] is what the next sweep does of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Condition {
    Done,
    /// A live sweep (or a Slurm task holding its claim) runs it now.
    Running,
    /// Started, and stopped before its end; runs again.
    Interrupted,
    Failed,
    Pending,
    /// Succeeded, but its outputs or records are not as recorded.
    Incomplete,
    /// Its `status.json` does not parse.
    Damaged,
    /// Waiting in Slurm's queue (`sweep status` asks Slurm).
    Queued,
}

impl Condition {
    pub fn word(self) -> &'static str {
        match self {
            Condition::Done => "done",
            Condition::Running => "running",
            Condition::Interrupted => "interrupted",
            Condition::Failed => "failed",
            Condition::Pending => "pending",
            Condition::Incomplete => "incomplete",
            Condition::Damaged => "damaged",
            Condition::Queued => "queued on Slurm",
        }
    }
}

impl JobState {
    pub fn word(&self) -> &'static str {
        match self {
            JobState::Done => "done",
            JobState::Pending => "pending",
            JobState::Running => "running",
            JobState::Rerun(_) | JobState::Changed(_) => "will rerun",
            JobState::Failed(_) => "failed",
        }
    }

    pub fn detail(&self) -> String {
        match self {
            JobState::Done | JobState::Pending | JobState::Running => String::new(),
            JobState::Rerun(why) | JobState::Failed(why) => why.clone(),
            JobState::Changed(fields) => format!("spec changed: {}", fields.join("; ")),
        }
    }

    pub fn needs_run(&self) -> bool {
        !matches!(
            self,
            JobState::Done | JobState::Failed(_) | JobState::Running
        )
    }
}

/// `job.json`: what a worker is given (`python_workers/PROTOCOL.md`), and
/// under `spec` the spec whose hash is the run's id. Paths are relative
/// to the run directory, so a store can be moved or shared.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JobFile {
    pub protocol: u32,
    pub id: String,
    pub experiment: String,
    pub stage: String,
    /// The worker's environment and method (a variant's `use:`).
    pub env: Option<String>,
    pub method: Option<String>,
    /// The names the experiment file gave them (absent in the first stores).
    #[serde(default)]
    pub names: JobNames,
    pub seed: u64,
    pub params: crate::config::Params,
    pub threads: u32,
    pub device: String,
    pub gpus: u32,
    pub memory_mb: Option<u64>,
    pub time_limit_s: Option<f64>,
    pub attempt: u32,
    /// Finished runs this one reads, by their stage.
    pub needs: BTreeMap<String, Vec<JobNeed>>,
    pub paths: JobPaths,
    /// Hashed as it is: kept as JSON, never rebuilt from the fields above.
    pub spec: Json,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct JobNames {
    pub env: Option<String>,
    pub method: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JobNeed {
    pub id: String,
    pub env: Option<String>,
    pub method: Option<String>,
    pub seed: u64,
    pub dir: String,
    pub artifacts: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JobPaths {
    pub events: String,
    pub artifacts: String,
}

impl JobFile {
    /// A run's `job.json`: `Ok(None)` when it has none.
    pub fn read(store: &Store, id: &str) -> Result<Option<JobFile>, StoreError> {
        read_json(&store.run_dir(id).join("job.json"))
    }

    /// A coordinate of the hashed spec (`stage`, `env`, `method`): the
    /// experiment's own names, which the fields above give as the worker's.
    pub fn spec_text(&self, key: &str) -> Option<String> {
        self.spec
            .get(key)
            .and_then(Json::as_str)
            .map(str::to_string)
    }
}

/// `manifest.json`: where, how and from what a run's last attempt ran.
/// The runner writes it at each attempt's end; the report's provenance
/// table and the audit read it. Fields added after the first stores are
/// optional, so an older store reads the same.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    /// [`STORE_SCHEMA`] of the sweep that wrote it.
    #[serde(default = "first_schema")]
    pub schema: u32,
    pub id: String,
    pub experiment: String,
    pub attempt: Option<u32>,
    pub started: Option<String>,
    pub ended: Option<String>,
    /// The sweep that ran it: version, command line, git, lock hash, host.
    pub sweep: crate::provenance::SweepProvenance,
    pub worker_argv: Vec<String>,
    /// The worker's `start` event as it sent it (None: it sent none).
    /// Kept whole: a worker may put anything in it (the protocol names a
    /// few fields), so only the accessors below give it meaning.
    pub worker: Option<Json>,
    pub threads: u32,
    pub device: String,
    #[serde(default)]
    pub gpus: Vec<String>,
    pub seed: u64,
    pub executor: Executor,
}

/// Where an attempt ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Executor {
    Local {
        slot: usize,
    },
    Slurm {
        job_id: String,
        array_job_id: Option<String>,
        array_task_id: Option<String>,
        node: Option<String>,
        #[serde(default)]
        restart_count: u32,
    },
}

impl Manifest {
    /// A run's manifest: `Ok(None)` when it has none, `Err` when it does
    /// not parse or does not match this type (the field and position).
    pub fn read(store: &Store, id: &str) -> Result<Option<Manifest>, StoreError> {
        let path = store.run_dir(id).join("manifest.json");
        let manifest: Option<Manifest> = read_json(&path)?;
        check_schema(&path, manifest.as_ref().map(|m| m.schema))?;
        Ok(manifest)
    }

    /// The worker's Python version, where its start event says one.
    pub fn worker_python(&self) -> Option<&str> {
        self.worker.as_ref()?.get("python")?.as_str()
    }

    /// Package name to version, of the worker's environment.
    pub fn worker_packages(&self) -> Option<&serde_json::Map<String, Json>> {
        self.worker.as_ref()?.get("packages")?.as_object()
    }

    /// The hash the worker program takes of its own files.
    pub fn worker_source_sha256(&self) -> Option<&str> {
        self.worker
            .as_ref()?
            .get("worker")?
            .get("source_sha256")?
            .as_str()
    }
}

/// `report/summary.json` as `sweep audit` reads it back: the report's
/// version and the options it was made with, to recompute it by them.
#[derive(Debug, Clone, Deserialize)]
pub struct ReportSummary {
    /// Absent before version 2 (see `report::analysis::REPORT_VERSION`).
    #[serde(default = "first_report_version")]
    pub report_version: u32,
    pub stage: Option<String>,
    pub options: ReportOptions,
    #[serde(default)]
    pub envs: Vec<ReportEnv>,
}

fn first_report_version() -> u32 {
    1
}

#[derive(Debug, Clone, Deserialize)]
pub struct ReportEnv {
    pub env: String,
    /// The AUC axis this environment's numbers used.
    pub auc_axis: String,
}

/// The options a report was made with, recorded in the words of `sweep
/// report`'s flags (`welch`, `holm`, `final`; the one table is
/// [`report::analysis::Word`]). Reports before version 3 wrote `test`
/// and `correction` as display text (`Welch's`, `Holm`) and did not record
/// `auc_axis`; they read the same, by those words.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReportOptions {
    pub baseline: String,
    pub oracle: String,
    pub oracle_in_family: bool,
    pub metrics: Vec<Metric>,
    pub alpha: f64,
    #[serde(with = "display_word")]
    pub correction: Correction,
    #[serde(with = "display_word")]
    pub test: Variance,
    /// Episodes of the final return.
    pub last: usize,
    /// As asked; None in reports before version 3, whose environments'
    /// `auc_axis` say what was used.
    #[serde(default)]
    pub auc_axis: Option<AucAxis>,
    /// How SDs are computed (display text: nothing reads it back).
    pub sd: String,
    pub bootstrap_resamples: usize,
    pub seed: u64,
    /// None before version 2 (`episodes`).
    #[serde(default)]
    pub tac: Option<TacDefinition>,
    /// `--per KEY`.
    #[serde(default)]
    pub per: Option<String>,
    /// `--equivalence K`: the margin in SDs of the baseline's runs; absent
    /// when no equivalence was tested.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub equivalence: Option<f64>,
}

/// An option's word, read also from the display text older reports
/// wrote: `Welch's` is `welch`, `Holm` is `holm`.
mod display_word {
    use crate::report::analysis::{Word, word};

    pub use word::serialize;

    pub fn deserialize<'de, T: Word, D: serde::Deserializer<'de>>(d: D) -> Result<T, D::Error> {
        let text = <String as serde::Deserialize>::deserialize(d)?;
        let first = text
            .split(|c: char| !c.is_ascii_alphanumeric())
            .next()
            .unwrap_or_default()
            .to_ascii_lowercase();
        T::from_word(&first).map_err(|_| {
            serde::de::Error::custom(format!(
                "`{text}` is not one of: {}",
                T::WORDS
                    .iter()
                    .map(|(w, _)| *w)
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })
    }
}

impl ReportSummary {
    /// The store's `report/summary.json`, if it has one.
    pub fn read(store: &Store) -> Result<Option<ReportSummary>, StoreError> {
        read_json(&store.root.join("report/summary.json"))
    }
}

/// What `plan.json` holds: enough to read the store without the YAML.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlanFile {
    /// [`STORE_SCHEMA`] of the sweep that wrote it.
    #[serde(default = "first_schema")]
    pub schema: u32,
    pub experiment: String,
    pub protocol: u32,
    pub sets: Vec<String>,
    pub jobs: Vec<PlanEntry>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlanEntry {
    pub id: String,
    pub stage: String,
    pub env: Option<String>,
    pub method: Option<String>,
    pub seed: u64,
    pub needs: Vec<String>,
}

impl PlanEntry {
    pub fn of(job: &Job) -> PlanEntry {
        PlanEntry {
            id: job.id.clone(),
            stage: job.stage.clone(),
            env: job.env.clone(),
            method: job.method.clone(),
            seed: job.seed,
            needs: job.needs.clone(),
        }
    }
}

/// A run directory that is not in the current plan.
#[derive(Debug, Clone, Serialize)]
pub struct Superseded {
    pub id: String,
    pub stage: Option<String>,
    pub env: Option<String>,
    pub method: Option<String>,
    pub seed: Option<u64>,
    pub state: Option<State>,
}

#[derive(Debug, Clone)]
pub struct Store {
    pub root: PathBuf,
}

impl Store {
    /// The root is made absolute: workers start in their run directory, so
    /// every path handed to them must not depend on sweep's working directory.
    pub fn new(root: impl Into<PathBuf>) -> Store {
        let root = root.into();
        Store {
            root: std::path::absolute(&root).unwrap_or(root),
        }
    }

    pub fn runs_dir(&self) -> PathBuf {
        self.root.join("runs")
    }

    pub fn run_dir(&self, id: &str) -> PathBuf {
        self.runs_dir().join(id)
    }

    pub fn exists(&self) -> bool {
        self.root.join("plan.json").is_file()
    }

    pub fn read_plan(&self) -> Result<Option<PlanFile>, StoreError> {
        let path = self.root.join("plan.json");
        let plan: Option<PlanFile> = read_json(&path)?;
        check_schema(&path, plan.as_ref().map(|p| p.schema))?;
        Ok(plan)
    }

    /// A stand-in for a damaged or missing `plan.json`: every run on disk,
    /// with its coordinates where its `job.json` gives them.
    pub fn plan_of_runs_on_disk(&self) -> Result<PlanFile, StoreError> {
        let jobs = self
            .run_ids()?
            .into_iter()
            .map(|id| {
                let job = JobFile::read(self, &id).ok().flatten();
                let text = |k: &str| job.as_ref().and_then(|j| j.spec_text(k));
                PlanEntry {
                    stage: text("stage").unwrap_or_default(),
                    env: text("env"),
                    method: text("method"),
                    seed: job.as_ref().map_or(0, |j| j.seed),
                    needs: Vec::new(),
                    id,
                }
            })
            .collect();
        Ok(PlanFile {
            schema: STORE_SCHEMA,
            experiment: self
                .root
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            protocol: 0,
            sets: Vec::new(),
            jobs,
        })
    }

    /// A run's status; [`StoreError::Damaged`] when the file is there but
    /// does not parse, which callers treat as "this run is incomplete".
    ///
    /// An attempt that is running (or whose sweep died while it ran) is
    /// recorded in the run's claim, not in `status.json`: its runner
    /// writes that file once per attempt, at the end. Read here, it is the
    /// status's last attempt, still open, with the state `running`.
    pub fn read_status(&self, id: &str) -> Result<Option<Status>, StoreError> {
        let dir = self.run_dir(id);
        let path = dir.join("status.json");
        let status = match read_json::<Status>(&path) {
            Err(StoreError::Json { path, source }) => {
                return Err(StoreError::Damaged {
                    path,
                    problem: source.to_string(),
                });
            }
            Ok(status) => {
                check_schema(&path, status.as_ref().map(|s| s.schema))?;
                status
            }
            Err(e) => return Err(e),
        };
        let recorded = status.as_ref().map_or(0, |s| s.attempts.len());
        match claimed_attempt(&dir.join("claim")) {
            Some(open) if open.number as usize == recorded + 1 => {
                let mut status = status.unwrap_or_else(|| Status::new(id));
                status.state = State::Running;
                status.outputs.clear();
                status.attempts.push(open);
                Ok(Some(status))
            }
            _ => Ok(status),
        }
    }

    /// Moves a damaged run's index files aside, under
    /// `attempts/damaged-<n>/`, so the run starts afresh and the evidence is
    /// kept. Only while holding the run's claim: on Slurm another node may
    /// be running it. Returns where they went.
    pub fn quarantine_run_files(
        &self,
        id: &str,
        claim: &mut RunClaim,
    ) -> Result<PathBuf, StoreError> {
        let run = self.run_dir(id);
        let attempts = run.join("attempts");
        let mut n = 1;
        let dest = loop {
            let d = attempts.join(format!("damaged-{n}"));
            if !d.exists() {
                break d;
            }
            n += 1;
        };
        fs::create_dir_all(&dest).map_err(io_err(&dest))?;
        // The earlier attempts' evidence goes along: the fresh status
        // numbers attempts from 1 again and would archive over them.
        if let Ok(entries) = fs::read_dir(&attempts) {
            for entry in entries.flatten() {
                let name = entry.file_name();
                if name.to_str().is_some_and(|n| n.parse::<u32>().is_ok()) {
                    let to = dest.join("attempts").join(&name);
                    fs::create_dir_all(dest.join("attempts")).map_err(io_err(&dest))?;
                    fs::rename(entry.path(), &to).map_err(io_err(&entry.path()))?;
                }
            }
        }
        // So do the artifacts; a checkpoint stays, to resume from.
        if let Ok(entries) = fs::read_dir(run.join("artifacts")) {
            for entry in entries.flatten() {
                if entry.file_name() != "checkpoint" {
                    let to = dest.join("artifacts").join(entry.file_name());
                    fs::create_dir_all(dest.join("artifacts")).map_err(io_err(&dest))?;
                    fs::rename(entry.path(), &to).map_err(io_err(&entry.path()))?;
                }
            }
        }
        for name in [
            "status.json",
            "job.json",
            "manifest.json",
            "events.jsonl",
            "metrics.parquet",
            "stdout.log",
            "stderr.log",
        ] {
            let from = run.join(name);
            if from.exists() {
                fs::rename(&from, dest.join(name)).map_err(io_err(&from))?;
            }
        }
        // An attempt it names belonged to the files moved aside.
        claim.clear_attempt()?;
        Ok(dest)
    }

    /// A store is a directory, or nothing yet below a directory: said
    /// before the first read meets a file there as "plan.json: Not a
    /// directory".
    pub fn check_root(&self) -> Result<(), StoreError> {
        match fs::metadata(&self.root) {
            Ok(meta) if !meta.is_dir() => Err(StoreError::NotADirectory {
                path: self.root.clone(),
            }),
            Ok(_) => Ok(()),
            Err(_) => {
                let file = self.root.ancestors().skip(1).find_map(|dir| {
                    let meta = fs::metadata(dir).ok()?;
                    Some((!meta.is_dir()).then(|| dir.to_path_buf()))
                });
                match file.flatten() {
                    Some(file) => Err(StoreError::UnderAFile {
                        path: self.root.clone(),
                        file,
                    }),
                    None => Ok(()),
                }
            }
        }
    }

    /// Refuses to mix two experiments in one store.
    pub fn check_experiment(&self, name: &str) -> Result<(), StoreError> {
        let plan = match self.read_plan() {
            // Derived data: the sweep that checks rewrites it from the file.
            Err(StoreError::Json { path, source }) => {
                eprintln!(
                    "sweep: {} is damaged ({source}); it is rewritten from the experiment file",
                    path.display()
                );
                None
            }
            other => other?,
        };
        match plan {
            Some(plan) if plan.experiment != name => Err(StoreError::OtherExperiment {
                path: self.root.clone(),
                found: plan.experiment,
                wanted: name.to_string(),
            }),
            _ => Ok(()),
        }
    }

    /// Ids of all run directories on disk.
    /// Removes the temporary files of atomic writes that a killed sweep
    /// left behind (`.NAME.tmp-PID`, see [`atomic_write`]) in the store's
    /// root and its run directories; returns how many. Call only while
    /// holding the store's lock, with no worker of it running.
    pub fn remove_stale_temp_files(&self) -> Result<usize, StoreError> {
        let mut dirs = vec![self.root.clone()];
        dirs.extend(self.run_ids()?.iter().map(|id| self.run_dir(id)));
        let mut removed = 0;
        for dir in dirs {
            let entries = match fs::read_dir(&dir) {
                Ok(e) => e,
                Err(e) if e.kind() == io::ErrorKind::NotFound => continue,
                Err(e) => return Err(io_err(&dir)(e)),
            };
            for entry in entries {
                let entry = entry.map_err(io_err(&dir))?;
                let name = entry.file_name();
                let Some(name) = name.to_str() else { continue };
                if is_temp_name(name) {
                    fs::remove_file(entry.path()).map_err(io_err(&entry.path()))?;
                    removed += 1;
                }
            }
        }
        Ok(removed)
    }

    pub fn run_ids(&self) -> Result<Vec<String>, StoreError> {
        let dir = self.runs_dir();
        let entries = match fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(io_err(&dir)(e)),
        };
        let mut ids = Vec::new();
        for entry in entries {
            let entry = entry.map_err(io_err(&dir))?;
            if entry.path().is_dir()
                && let Some(name) = entry.file_name().to_str()
                && !name.starts_with('.')
            {
                ids.push(name.to_string());
            }
        }
        ids.sort();
        Ok(ids)
    }

    /// Whether a run is complete: its status says so and its outputs are
    /// there with the sizes recorded when they were written.
    ///
    /// The run's own records (`job.json`, `manifest.json`), small and read
    /// by the report and the audit, must be there and match their types:
    /// one that is gone or damaged makes the run incomplete, rerun with the
    /// damaged one kept under attempts/. A record of a later store layout
    /// or one that cannot be read is an error, not "incomplete": rerunning
    /// would overwrite what a newer sweep wrote.
    pub fn is_complete(&self, id: &str, status: &Status) -> Result<bool, StoreError> {
        let dir = self.run_dir(id);
        if status.state != State::Succeeded
            || !status
                .outputs
                .iter()
                .all(|(name, out)| out.intact(&dir.join(name)))
        {
            return Ok(false);
        }
        fn there<T>(read: Result<Option<T>, StoreError>) -> Result<bool, StoreError> {
            match read {
                Ok(file) => Ok(file.is_some()),
                Err(StoreError::Json { .. } | StoreError::Damaged { .. }) => Ok(false),
                Err(other) => Err(other),
            }
        }
        Ok(there(JobFile::read(self, id))? && there(Manifest::read(self, id))?)
    }

    /// Where a run stands, from its status (read already) and its files.
    /// `live`: a sweep holds the store's lock.
    pub fn condition(
        &self,
        id: &str,
        status: Option<&Status>,
        live: bool,
    ) -> Result<Condition, StoreError> {
        let Some(s) = status else {
            return Ok(Condition::Pending);
        };
        if self.is_complete(id, s)? {
            return Ok(Condition::Done);
        }
        Ok(match s.state {
            State::Running if live => Condition::Running,
            State::Running | State::Interrupted => Condition::Interrupted,
            State::Failed => Condition::Failed,
            State::Pending => Condition::Pending,
            State::Succeeded => Condition::Incomplete,
        })
    }

    /// Runs on disk that are not in `plan`, with their coordinates.
    pub fn superseded(&self, plan_ids: &[&str]) -> Result<Vec<Superseded>, StoreError> {
        let mut out = Vec::new();
        let plan_ids: std::collections::HashSet<&str> = plan_ids.iter().copied().collect();
        for id in self.run_ids()? {
            if plan_ids.contains(id.as_str()) {
                continue;
            }
            let job = JobFile::read(self, &id).ok().flatten();
            let field = |k: &str| job.as_ref().and_then(|j| j.spec_text(k));
            out.push(Superseded {
                stage: field("stage"),
                env: field("env"),
                method: field("method"),
                seed: job.as_ref().map(|j| j.seed),
                state: self.read_status(&id).ok().flatten().map(|s| s.state),
                id,
            });
        }
        Ok(out)
    }

    /// The state of every job of `plan`, in plan order. `live` says whether
    /// another sweep drives the store now, so that an unfinished attempt is
    /// running rather than left behind by a sweep that died.
    /// `retries`: `--retries`, where given, for every job.
    pub fn job_states(
        &self,
        plan: &Plan,
        live: bool,
        retries: Option<u32>,
    ) -> Result<Vec<JobState>, StoreError> {
        let ids: Vec<&str> = plan.jobs.iter().map(|j| j.id.as_str()).collect();
        let superseded = self.superseded(&ids)?;
        let mut states = Vec::with_capacity(plan.jobs.len());
        for job in &plan.jobs {
            states.push(match self.read_status(&job.id) {
                Ok(Some(status)) if live && status.state == State::Running => JobState::Running,
                Ok(Some(status)) => self.state_of(job, &status, retries)?,
                Ok(None) => match self.changed_fields(job, &superseded) {
                    Some(fields) => JobState::Changed(fields),
                    None => JobState::Pending,
                },
                Err(StoreError::Damaged { problem, .. }) => JobState::Rerun(format!(
                    "status.json is damaged ({problem}); its files are moved aside under attempts/ when it runs"
                )),
                Err(e) => return Err(e),
            });
        }
        Ok(states)
    }

    pub fn state_of(
        &self,
        job: &Job,
        status: &Status,
        retries: Option<u32>,
    ) -> Result<JobState, StoreError> {
        if self.is_complete(&job.id, status)? {
            return Ok(JobState::Done);
        }
        let last = status.last_attempt();
        let why = last
            .map(|a| {
                let reason = a
                    .reason
                    .map(|r| r.word().to_string())
                    .unwrap_or_else(|| "died with sweep".into());
                format!(
                    "attempt {} ended: {}",
                    a.number,
                    a.message.clone().unwrap_or(reason)
                )
            })
            .unwrap_or_else(|| "never attempted".into());
        if status.state == State::Succeeded {
            let dir = self.run_dir(&job.id);
            let changed = status
                .outputs
                .iter()
                .find(|(name, out)| !out.intact(&dir.join(name)))
                .map_or("its records", |(name, _)| name.as_str());
            return Ok(JobState::Rerun(format!(
                "{changed} missing or changed since it succeeded"
            )));
        }
        Ok(match status.retry(retries.unwrap_or(job.retry.retries)) {
            Retry::Never(EndReason::BadSpec) => {
                JobState::Failed(format!("{why} (bad job spec: not retried)"))
            }
            Retry::Never(_) => JobState::Failed(format!("{why} (protocol error: not retried)")),
            Retry::Spent(failures) => JobState::Failed(format!(
                "{why}; {failures} failed attempts spent the retry budget"
            )),
            Retry::Again => JobState::Rerun(why),
        })
    }

    fn changed_fields(&self, job: &Job, superseded: &[Superseded]) -> Option<Vec<String>> {
        let same_slot = superseded.iter().filter(|s| {
            s.stage.as_deref() == Some(&job.stage)
                && s.env == job.env
                && s.method == job.method
                && s.seed == Some(job.seed)
        });
        // The most recently modified older version is the one the user
        // changed from.
        let newest = same_slot.max_by_key(|s| {
            fs::metadata(self.run_dir(&s.id).join("job.json"))
                .and_then(|m| m.modified())
                .ok()
        })?;
        let old = JobFile::read(self, &newest.id).ok().flatten()?;
        Some(spec_diff(&old.spec, &job.spec))
    }

    /// The `summary` of a run's `done` event, if it has one.
    pub fn done_summary(&self, id: &str) -> Option<Json> {
        let text = fs::read_to_string(self.run_dir(id).join("events.jsonl")).ok()?;
        text.lines().rev().find_map(|line| {
            let v: Json = serde_json::from_str(line).ok()?;
            (v.get("event")?.as_str()? == "done")
                .then(|| v.get("summary").cloned())
                .flatten()
        })
    }

    /// A complete run with this id in another store beside this one (under
    /// the same results root), if any.
    pub fn find_in_siblings(&self, id: &str) -> Option<PathBuf> {
        let parent = self.root.parent()?;
        let mut siblings: Vec<PathBuf> = fs::read_dir(parent)
            .ok()?
            .flatten()
            .map(|e| e.path())
            .collect();
        siblings.sort();
        siblings
            .into_iter()
            .filter(|p| *p != self.root)
            .find_map(|other| {
                let store = Store { root: other };
                let status = store.read_status(id).ok().flatten()?;
                // Another store's trouble only means this run is not
                // taken from there.
                (store.is_complete(id, &status).ok()?).then(|| store.run_dir(id))
            })
    }

    /// Copies a complete run from another store into this one, hard-linking
    /// files where the file system allows; the copy appears atomically and
    /// records where it came from in `reused.json`.
    pub fn adopt(&self, id: &str, from: &Path) -> Result<(), StoreError> {
        fn copy_tree(from: &Path, to: &Path) -> io::Result<()> {
            fs::create_dir_all(to)?;
            for entry in fs::read_dir(from)? {
                let entry = entry?;
                let (src, dst) = (entry.path(), to.join(entry.file_name()));
                if entry.file_type()?.is_dir() {
                    copy_tree(&src, &dst)?;
                } else if fs::hard_link(&src, &dst).is_err() {
                    fs::copy(&src, &dst)?;
                }
            }
            Ok(())
        }
        let runs = self.runs_dir();
        fs::create_dir_all(&runs).map_err(io_err(&runs))?;
        let tmp = runs.join(format!(".adopt-{id}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&tmp);
        copy_tree(from, &tmp).map_err(io_err(&tmp))?;
        let note = serde_json::json!({"from": from, "at": crate::provenance::now()});
        write_json(&tmp.join("reused.json"), &note, false)?;
        let dest = self.run_dir(id);
        if dest.exists() {
            fs::remove_dir_all(&dest).map_err(io_err(&dest))?;
        }
        fs::rename(&tmp, &dest).map_err(io_err(&dest))
    }

    /// Whether a `sweep run` in another process holds the store's lock now.
    pub fn is_locked(&self) -> bool {
        let Ok(file) = File::open(self.root.join("sweep.lock")) else {
            return false;
        };
        matches!(file.try_lock_shared(), Err(fs::TryLockError::WouldBlock))
    }

    /// Claims a run for this process: `Ok(Err(holder))` when another runner
    /// (a local sweep, a Slurm task, a duplicate of one) has it now.
    pub fn claim_run(
        &self,
        id: &str,
        holder: &str,
    ) -> Result<Result<RunClaim, String>, StoreError> {
        let dir = self.run_dir(id);
        fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        let path = dir.join("claim");
        Ok(try_lock_file(&path, holder, true)?.map(|file| RunClaim {
            file,
            path,
            holder: holder.to_string(),
        }))
    }

    /// Whether some process runs this run now.
    pub fn run_is_claimed(&self, id: &str) -> bool {
        let Ok(file) = File::open(self.run_dir(id).join("claim")) else {
            return false;
        };
        matches!(file.try_lock_shared(), Err(fs::TryLockError::WouldBlock))
    }
}

/// A run's claim, released when dropped or when its process dies.
///
/// The claim file's first line names the holder; a second line, while
/// an attempt runs, is that attempt as JSON ([`Store::read_status`] reads
/// it as the status's open attempt). Rewritten in place: an attempt's
/// start then costs no new file, no rename and no freed inode (ext4
/// without a journal steps around a freed inode at every allocation in
/// its group for a minute or more).
pub struct RunClaim {
    file: File,
    path: PathBuf,
    holder: String,
}

impl RunClaim {
    /// Records `attempt` as the one running now.
    pub fn record_attempt(&mut self, attempt: &Attempt) -> Result<(), StoreError> {
        rewrite_from_start(&mut self.file, &claim_text(&self.holder, attempt))
            .map_err(io_err(&self.path))
    }

    /// Clears the running attempt, once `status.json` records its end (or
    /// the run's files were moved aside).
    pub fn clear_attempt(&mut self) -> Result<(), StoreError> {
        rewrite_from_start(&mut self.file, &self.holder).map_err(io_err(&self.path))
    }
}

fn claim_text(holder: &str, attempt: &Attempt) -> String {
    let line = serde_json::to_string(attempt).expect("store types serialize");
    format!("{holder}\n{line}\n")
}

/// The attempt a run's claim file records as running, if it records one
/// that parses. Only informational: a damaged line reads as none.
fn claimed_attempt(path: &Path) -> Option<Attempt> {
    attempt_line(&fs::read_to_string(path).ok()?)
}

fn attempt_line(text: &str) -> Option<Attempt> {
    // The second line only: a reader may see a longer line's tail after
    // a shorter one being written over it.
    serde_json::from_str::<Attempt>(text.lines().nth(1)?)
        .ok()
        .filter(|a| a.ended.is_none())
}

/// An exclusive lock on `path`, whose first line then names `holder`;
/// `Ok(Err(who))` names the current holder when it is taken.
/// `keep_attempt`: a run's claim keeps the open attempt its last holder
/// recorded (see [`RunClaim`]), for this holder to close.
///
/// A lock whose holder was killed a moment ago can stay taken a little
/// longer: a worker it was starting, forked but not yet exec'd, shares the
/// lock's open file description (close-on-exec closes it only at exec) until
/// it exits on its parent-death check (`exec::process`). A holder that
/// names a process of this host that is gone is waited out, up to
/// [`DEAD_HOLDER_WAIT`].
fn try_lock_file(
    path: &Path,
    holder: &str,
    keep_attempt: bool,
) -> Result<Result<File, String>, StoreError> {
    let mut file = fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(io_err(path))?;
    let deadline = std::time::Instant::now() + DEAD_HOLDER_WAIT;
    loop {
        match file.try_lock() {
            Ok(()) => break,
            Err(fs::TryLockError::WouldBlock) => {
                let text = fs::read_to_string(path).unwrap_or_default();
                let who = text.lines().next().unwrap_or("").trim().to_string();
                if holder_is_gone(&who) && std::time::Instant::now() < deadline {
                    std::thread::sleep(std::time::Duration::from_millis(10));
                    continue;
                }
                return Ok(Err(who));
            }
            Err(fs::TryLockError::Error(e)) => return Err(io_err(path)(e)),
        }
    }
    let kept = if keep_attempt {
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(io_err(path))?;
        attempt_line(&String::from_utf8_lossy(&bytes))
    } else {
        None
    };
    let text = match kept {
        Some(open) => claim_text(holder, &open),
        None => holder.to_string(),
    };
    rewrite_from_start(&mut file, &text).map_err(io_err(path))?;
    Ok(Ok(file))
}

/// Overwrites a small file in place: no new inode, unlike
/// [`atomic_write`]. A reader may see it half written; only for files
/// whose readers tolerate that (lock holders, a claim's attempt line).
fn rewrite_from_start(file: &mut File, text: &str) -> io::Result<()> {
    file.seek(io::SeekFrom::Start(0))?;
    file.write_all(text.as_bytes())?;
    file.set_len(text.len() as u64)
}

/// How long a lock held on behalf of a process that is gone is waited for
/// (see [`try_lock_file`]); the child holding it exits within milliseconds.
const DEAD_HOLDER_WAIT: std::time::Duration = std::time::Duration::from_secs(5);

/// The holder text of this process, as lock files record it: `pid N on
/// HOST`, which [`holder_is_gone`] reads back.
pub fn lock_holder(host: &str) -> String {
    format!("pid {} on {host}", std::process::id())
}

/// Whether a lock's holder text (`… pid N on HOST …`) names a process of
/// this host that no longer exists.
fn holder_is_gone(holder: &str) -> bool {
    #[cfg(unix)]
    {
        let Some((_, rest)) = holder.split_once("pid ") else {
            return false;
        };
        let mut words = rest.split_whitespace();
        let (Some(pid), Some("on"), Some(host)) = (words.next(), words.next(), words.next()) else {
            return false;
        };
        let Ok(pid) = pid.parse::<i32>() else {
            return false;
        };
        host.trim_end_matches(')') == crate::provenance::hostname()
            && nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), None)
                == Err(nix::errno::Errno::ESRCH)
    }
    #[cfg(not(unix))]
    {
        let _ = holder;
        false
    }
}

/// An exclusive hold on a store, released when dropped (or when the process
/// dies: the kernel drops the lock with the file descriptor).
pub struct StoreLock {
    _file: File,
}

impl StoreLock {
    pub fn acquire(store: &Store) -> Result<StoreLock, StoreError> {
        fs::create_dir_all(&store.root).map_err(io_err(&store.root))?;
        let holder = format!(
            "{} since {}",
            lock_holder(&crate::provenance::hostname()),
            crate::provenance::now()
        );
        match try_lock_file(&store.root.join("sweep.lock"), &holder, false)? {
            Ok(file) => Ok(StoreLock { _file: file }),
            Err(holder) => Err(StoreError::Locked {
                path: store.root.clone(),
                holder,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The holder texts sweep writes, read back: a pid of this host that
    /// is gone, in a local sweep's and a Slurm task's wording; a live one,
    /// another host's and text without a pid are not "gone".
    #[cfg(unix)]
    #[test]
    fn a_holder_is_gone_only_when_it_names_a_dead_process_of_this_host() {
        let host = crate::provenance::hostname();
        let mut child = std::process::Command::new("true").spawn().unwrap();
        child.wait().unwrap();
        let dead = child.id();
        assert!(holder_is_gone(&format!(
            "pid {dead} on {host} since 2026-12-19T01:14:30Z"
        )));
        assert!(holder_is_gone(&format!(
            "Slurm task 7_3 (pid {dead} on {host})"
        )));
        assert!(!holder_is_gone(&lock_holder(&host)));
        assert!(!holder_is_gone(&format!(
            "pid {dead} on another-host-{host}"
        )));
        assert!(!holder_is_gone("the Slurm follower"));
        assert!(!holder_is_gone(""));
    }

    /// Report options as each report version wrote them read back to the
    /// same values; words outside the tables are refused with the list.
    #[test]
    fn report_options_read_back_from_flag_words_and_older_display_text() {
        let options = |test: &str, correction: &str, extra: &str| {
            serde_json::from_str::<ReportOptions>(&format!(
                r#"{{"baseline": "r4", "oracle": "env_reward", "oracle_in_family": false,
                    "metrics": ["final", "auc"], "alpha": 0.05, "test": "{test}",
                    "correction": "{correction}", "last": 10, "sd": "sample (ddof = 1)",
                    "bootstrap_resamples": 100, "seed": 0{extra}}}"#
            ))
        };
        // Version 2 (display text, no axis, TAC recorded).
        let v2 = options("Welch's", "Holm", r#", "tac": "final_model""#).unwrap();
        assert_eq!(
            (v2.test, v2.correction),
            (Variance::Unequal, Correction::Holm)
        );
        assert_eq!(v2.metrics, [Metric::Final, Metric::Auc]);
        assert_eq!(
            (v2.auc_axis, v2.tac),
            (None, Some(TacDefinition::FinalModel))
        );
        // Version 3 (the flags' words), and back out the same words.
        let v3 = options(
            "student",
            "none",
            r#", "auc_axis": "step", "tac": "episodes""#,
        )
        .unwrap();
        assert_eq!(
            (v3.test, v3.correction),
            (Variance::Pooled, Correction::None)
        );
        assert_eq!(
            (v3.auc_axis, v3.tac),
            (Some(AucAxis::Step), Some(TacDefinition::Episodes))
        );
        let back = serde_json::to_value(&v3).unwrap();
        assert_eq!(
            [
                &back["test"],
                &back["correction"],
                &back["auc_axis"],
                &back["tac"]
            ],
            ["student", "none", "step", "episodes"]
        );
        assert_eq!(back["metrics"], serde_json::json!(["final", "auc"]));
        let err = options("welch", "sidak", "").unwrap_err().to_string();
        assert!(
            err.contains("`sidak` is not one of: bonferroni, holm, none"),
            "{err}"
        );
        let err = options("welch", "holm", r#", "auc_axis": "time""#)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`time` is not one of: auto, episode, step"),
            "{err}"
        );
    }

    #[test]
    fn an_output_is_intact_until_its_size_or_its_content_changes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.jsonl");
        fs::write(&path, b"abcdef\n").unwrap();
        let record = OutputFile::of(&path, b"abcdef\n");
        assert_eq!(record.bytes, 7);
        // sha256("abcdef\n"), from `printf 'abcdef\n' | sha256sum`.
        assert_eq!(
            record.sha256,
            "ae0666f161fed1a5dde998bbd0e140550d2da0db27db1d0e31e370f2bd366a57"
        );
        assert!(record.intact(&path));
        // Rewritten with the same bytes (a copy that did not keep times):
        // the time moved, the hash says it is the same.
        std::thread::sleep(std::time::Duration::from_millis(20));
        fs::write(&path, b"abcdef\n").unwrap();
        assert!(record.intact(&path));
        // Same size, other bytes: the time moved and the hash differs.
        fs::write(&path, b"abcxef\n").unwrap();
        assert!(!record.intact(&path));
        fs::write(&path, b"abc").unwrap();
        assert!(!record.intact(&path));
        fs::remove_file(&path).unwrap();
        assert!(!record.intact(&path));
        // A record from before times were kept is checked by size alone.
        fs::write(&path, b"abcxef\n").unwrap();
        let old = OutputFile {
            modified_ns: None,
            ..record
        };
        assert!(old.intact(&path));
    }

    #[test]
    fn stale_temporaries_of_atomic_writes_are_removed_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::new(dir.path());
        let run = store.run_dir("train.a-1");
        fs::create_dir_all(&run).unwrap();
        for f in [".plan.json.tmp-41", ".status.json.tmp-7"] {
            let path = if f.starts_with(".plan") {
                dir.path().join(f)
            } else {
                run.join(f)
            };
            fs::write(path, b"half").unwrap();
        }
        for keep in [
            "status.json",
            ".hidden",
            ".x.tmp-",
            "notes.tmp-3",
            ".y.tmp-3a",
        ] {
            fs::write(run.join(keep), b"keep").unwrap();
        }
        assert_eq!(store.remove_stale_temp_files().unwrap(), 2);
        let mut left: Vec<String> = fs::read_dir(&run)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(
            left,
            [
                ".hidden",
                ".x.tmp-",
                ".y.tmp-3a",
                "notes.tmp-3",
                "status.json"
            ]
        );
        assert!(!dir.path().join(".plan.json.tmp-41").exists());
    }

    fn attempt(number: u32) -> Attempt {
        Attempt {
            number,
            started: "2026-12-21T23:00:00Z".into(),
            ended: None,
            host: "h".into(),
            pid: Some(4242),
            exit_code: None,
            signal: None,
            reason: None,
            message: None,
            seconds: None,
        }
    }

    /// An attempt's start lives in the run's claim until its end is in
    /// `status.json`: readers see it as the open last attempt of a
    /// `running` status, another holder's claim keeps it, and an end,
    /// a mismatched number or a damaged line hide it.
    #[test]
    fn the_claim_records_the_running_attempt_until_the_status_records_its_end() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::new(dir.path());
        let id = "train.a-1";
        let mut claim = store.claim_run(id, "pid 1 on h").unwrap().unwrap();
        assert_eq!(store.read_status(id).unwrap(), None);

        // The first attempt runs: no status.json yet.
        claim.record_attempt(&attempt(1)).unwrap();
        let running = store.read_status(id).unwrap().unwrap();
        assert_eq!(running.state, State::Running);
        assert_eq!(running.attempts, [attempt(1)]);
        assert!(!store.run_dir(id).join("status.json").exists());

        // Its end recorded: the claim's line no longer counts, cleared or not.
        let mut failed = running.clone();
        failed.state = State::Failed;
        failed.attempts[0].ended = Some("2026-12-21T23:00:09Z".into());
        failed.attempts[0].reason = Some(EndReason::Error);
        failed.outputs.insert(
            "events.jsonl".into(),
            OutputFile {
                bytes: 1,
                sha256: "00".into(),
                modified_ns: None,
            },
        );
        write_json(&store.run_dir(id).join("status.json"), &failed, false).unwrap();
        assert_eq!(store.read_status(id).unwrap().unwrap(), failed);
        claim.clear_attempt().unwrap();
        assert_eq!(store.read_status(id).unwrap().unwrap(), failed);

        // The retry runs: the recorded attempts and the open one, no outputs.
        claim.record_attempt(&attempt(2)).unwrap();
        let retry = store.read_status(id).unwrap().unwrap();
        assert_eq!(retry.state, State::Running);
        assert_eq!(retry.attempts, [failed.attempts[0].clone(), attempt(2)]);
        assert!(retry.outputs.is_empty());

        // Its holder dies: the next holder's claim keeps the line, so the
        // next runner (or the Slurm follower) finds the attempt open.
        drop(claim);
        let next = store.claim_run(id, "pid 2 on h").unwrap().unwrap();
        let text = fs::read_to_string(store.run_dir(id).join("claim")).unwrap();
        assert!(text.starts_with("pid 2 on h\n"), "{text}");
        assert_eq!(store.read_status(id).unwrap().unwrap(), retry);
        // And is named by its first line alone to whoever finds it taken.
        assert_eq!(
            store.claim_run(id, "pid 3 on h").unwrap().err(),
            Some("pid 2 on h".to_string())
        );
        drop(next);

        // A number that does not follow the recorded attempts, an ended
        // attempt, or a line that does not parse: the status as written.
        let claim_path = store.run_dir(id).join("claim");
        for line in [
            serde_json::to_string(&attempt(3)).unwrap(),
            serde_json::to_string(&Attempt {
                ended: Some("x".into()),
                ..attempt(2)
            })
            .unwrap(),
            r#"{"number": 2, "start"#.to_string(),
        ] {
            fs::write(&claim_path, format!("pid 2 on h\n{line}\n")).unwrap();
            assert_eq!(store.read_status(id).unwrap().unwrap(), failed, "{line}");
        }
    }
}
