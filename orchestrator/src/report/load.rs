//! Reading what a report needs from a store: the current plan's runs of
//! one stage, their state, their per-episode curves (each complete run's
//! `metrics.parquet`), the worker and params of each run, and the
//! provenance recorded in the manifests.
//!
//! Runs are read one per task on every core. A run's `metrics.parquet`
//! holds that run's rows only, so it is read on its own and its rows go
//! straight into its curve, on the thread that read them: no `job_id`
//! column to decode and match row by row, as one polars scan over many
//! files needed, and one file's columns held per thread instead of a
//! scan's worth of rows.

use std::collections::BTreeMap;
use std::path::PathBuf;

use polars::prelude::*;
use serde_json::Value as Json;

use crate::store::{Condition, PlanEntry, Store, StoreError, Superseded};

#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{0}: no plan.json; is this a store `sweep run` wrote?")]
    NoPlan(PathBuf),
    #[error("the plan has no stage `{stage}` with methods; its stages: {known}")]
    NoStage { stage: String, known: String },
    #[error("{}: {source}", path.display())]
    Metrics { path: PathBuf, source: PolarsError },
}

/// One episode of a run's learning curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode {
    /// The env steps done when the episode ended (if the worker said).
    pub step: Option<f64>,
    pub env_return: f64,
    /// The learned reward's return of the same episode, for reward-learning methods.
    pub learned_return: Option<f64>,
}

/// A job of the plan, with what the store holds for it.
#[derive(Debug, Clone)]
pub struct Run {
    pub id: String,
    pub env: String,
    pub method: String,
    pub seed: u64,
    pub condition: Condition,
    /// Why the last attempt of a failed run ended.
    pub failure: Option<String>,
    /// In episode order; empty unless the run is done.
    pub episodes: Vec<Episode>,
    /// The TAC the worker computed with its final reward model (its `tac`
    /// metric), if it logged one.
    pub final_tac: Option<f64>,
    /// The worker method it ran and its resolved params (from `job.json`).
    pub worker_method: Option<String>,
    pub params: Json,
}

impl Run {
    pub fn is_done(&self) -> bool {
        self.condition == Condition::Done
    }
}

/// What the manifests of the loaded runs say produced them.
#[derive(Debug, Clone, Default)]
pub struct Provenance {
    /// Commit → number of runs (with `-dirty` when the tree was).
    pub commits: BTreeMap<String, usize>,
    pub lock_hashes: BTreeMap<String, usize>,
    pub sweep_versions: BTreeMap<String, usize>,
    pub hosts: BTreeMap<String, usize>,
    /// `package version` → runs, from the workers' start events.
    pub packages: BTreeMap<String, usize>,
    pub threads: BTreeMap<String, usize>,
}

pub struct Loaded {
    pub experiment: String,
    pub stage: String,
    pub sweep_active: bool,
    pub runs: Vec<Run>,
    pub superseded: Vec<Superseded>,
    pub provenance: Provenance,
}

/// The stage a report is about: `wanted`, else `train` if it has methods,
/// else the last stage of the plan with methods.
fn pick_stage(jobs: &[PlanEntry], wanted: Option<&str>) -> Result<String, LoadError> {
    let mut with_methods: Vec<&str> = Vec::new();
    for j in jobs.iter().filter(|j| j.method.is_some()) {
        if !with_methods.contains(&j.stage.as_str()) {
            with_methods.push(&j.stage);
        }
    }
    let choice = match wanted {
        Some(w) => with_methods.iter().find(|s| **s == w).copied(),
        None if with_methods.contains(&"train") => Some("train"),
        None => with_methods.last().copied(),
    };
    choice
        .map(str::to_string)
        .ok_or_else(|| LoadError::NoStage {
            stage: wanted.unwrap_or("train").to_string(),
            known: with_methods.join(", "),
        })
}

pub fn load(store: &Store, stage: Option<&str>) -> Result<Loaded, LoadError> {
    let plan = store
        .read_plan()?
        .ok_or_else(|| LoadError::NoPlan(store.root.clone()))?;
    let stage = pick_stage(&plan.jobs, stage)?;
    let live = store.is_locked();
    // Each run's files are read on their own, on every core (most of a
    // report's time on a large store); what they add up to, in plan order.
    use rayon::prelude::*;
    let read: Vec<(Run, Option<Option<crate::store::Manifest>>)> = plan
        .jobs
        .par_iter()
        .filter(|j| j.stage == stage)
        .filter_map(|job| match (&job.env, &job.method) {
            (Some(env), Some(method)) => Some(read_run(store, job, env, method, live)),
            _ => None,
        })
        .collect::<Result<_, _>>()?;
    let mut provenance = Provenance::default();
    let mut runs = Vec::with_capacity(read.len());
    for (run, manifest) in read {
        if let Some(m) = manifest {
            provenance.add(m.as_ref());
        }
        runs.push(run);
    }
    let ids: Vec<&str> = plan.jobs.iter().map(|j| j.id.as_str()).collect();
    Ok(Loaded {
        experiment: plan.experiment,
        stage,
        sweep_active: live,
        runs,
        superseded: store.superseded(&ids)?,
        provenance,
    })
}

/// One run of the plan as the store holds it: its state, why it failed,
/// its method and params, and when it is done its curve, TAC and manifest
/// (`Some(None)`: done, no readable manifest).
fn read_run(
    store: &Store,
    job: &PlanEntry,
    env: &str,
    method: &str,
    live: bool,
) -> Result<(Run, Option<Option<crate::store::Manifest>>), LoadError> {
    // One damaged run is one incomplete run, never a failed report.
    let (status, condition) = match store.read_status(&job.id) {
        Err(crate::store::StoreError::Damaged { .. }) => (None, Condition::Incomplete),
        other => {
            let status = other?;
            let condition = store.condition(&job.id, status.as_ref(), live)?;
            (status, condition)
        }
    };
    let failure = (condition == Condition::Failed)
        .then(|| status.as_ref().and_then(|s| s.last_attempt()))
        .flatten()
        .map(|a| {
            let reason = a.reason.map(|r| r.word().to_string());
            match (&a.message, reason) {
                (Some(m), Some(r)) => format!("{r}: {m}"),
                (None, Some(r)) => r,
                (m, None) => m.clone().unwrap_or_default(),
            }
        });
    // A record off its type counts as unknown here (`sweep audit` names
    // it); a later layout or an unreadable file stops the report.
    use crate::store::off_type_is_none;
    let spec = crate::store::JobFile::read(store, &job.id).or_else(off_type_is_none)?;
    let mut run = Run {
        id: job.id.clone(),
        env: env.to_string(),
        method: method.to_string(),
        seed: job.seed,
        condition,
        failure,
        episodes: Vec::new(),
        final_tac: None,
        worker_method: spec.as_ref().and_then(|s| s.method.clone()),
        params: spec.map_or(Json::Null, |s| Json::Object(s.params)),
    };
    if condition != Condition::Done {
        return Ok((run, None));
    }
    let manifest = crate::store::Manifest::read(store, &job.id).or_else(off_type_is_none)?;
    let path = store.run_dir(&job.id).join("metrics.parquet");
    (run.episodes, run.final_tac) =
        read_curve(&path).map_err(|source| LoadError::Metrics { path, source })?;
    Ok((run, Some(manifest)))
}

/// One run's episodes (in episode order) and the TAC of its final reward
/// model from its `metrics.parquet`: the rows of `episode` events with a
/// return, and the last `metric` row named `tac`.
fn read_curve(path: &std::path::Path) -> Result<(Vec<Episode>, Option<f64>), PolarsError> {
    // One thread per file: the files are what is read in parallel.
    let df = ParquetReader::new(std::fs::File::open(path)?)
        .with_columns(Some(
            [
                "event",
                "name",
                "episode",
                "step",
                "env_return",
                "learned_return",
                "value",
            ]
            .map(String::from)
            .to_vec(),
        ))
        .read_parallel(ParallelStrategy::None)
        .finish()?;
    // No rows, no chunk to take the arrays of.
    if df.height() == 0 {
        return Ok((Vec::new(), None));
    }
    // Row by row over the columns' arrays (a file is one row group, so
    // each column is one chunk after a no-op rechunk): zipping seven
    // nullable iterators, or polars' `get`, cost more than the decoding.
    use polars_arrow::array::Array as _;
    let mut df = df;
    df.rechunk_mut();
    let kinds = df.column("event")?.str()?.downcast_as_array();
    let names = df.column("name")?.str()?.downcast_as_array();
    let values = df.column("value")?.f64()?.downcast_as_array();
    let numbers = df.column("episode")?.i64()?.downcast_as_array();
    let steps = df.column("step")?.cast(&DataType::Float64)?;
    let steps = steps.f64()?.downcast_as_array();
    let env_returns = df.column("env_return")?.f64()?.downcast_as_array();
    let learned = df.column("learned_return")?.f64()?.downcast_as_array();
    let at =
        |a: &polars_arrow::array::PrimitiveArray<f64>, i: usize| a.is_valid(i).then(|| a.value(i));
    let mut tac = None;
    let mut order = Vec::with_capacity(df.height());
    let mut episodes = Vec::with_capacity(df.height());
    for i in 0..df.height() {
        if !kinds.is_valid(i) {
            continue;
        }
        match kinds.value(i) {
            "episode" if env_returns.is_valid(i) => {
                order.push(if numbers.is_valid(i) {
                    numbers.value(i)
                } else {
                    0
                });
                episodes.push(Episode {
                    step: at(steps, i),
                    env_return: env_returns.value(i),
                    learned_return: at(learned, i),
                });
            }
            "metric" if names.is_valid(i) && names.value(i) == "tac" => tac = at(values, i),
            _ => {}
        }
    }
    // Each file is in event order, so this is nearly always a no-op; a
    // hand-made file out of order is sorted, stably, by episode number.
    if !order.is_sorted() {
        let mut by_number: Vec<usize> = (0..order.len()).collect();
        by_number.sort_by_key(|&k| order[k]);
        episodes = by_number.into_iter().map(|k| episodes[k]).collect();
    }
    Ok((episodes, tac))
}

impl Provenance {
    fn add(&mut self, m: Option<&crate::store::Manifest>) {
        let unknown = || "unknown".to_string();
        let git = m.and_then(|m| m.sweep.git.as_ref());
        let commit: String = git
            .map(|g| g.commit.chars().take(12).collect())
            .unwrap_or_else(unknown);
        let dirty = git.is_some_and(|g| g.dirty);
        *self
            .commits
            .entry(if dirty {
                format!("{commit}-dirty")
            } else {
                commit
            })
            .or_default() += 1;
        let lock = m
            .and_then(|m| m.sweep.lock_file_sha256.as_ref())
            .map(|h| h.chars().take(12).collect())
            .unwrap_or_else(unknown);
        *self.lock_hashes.entry(lock).or_default() += 1;
        let Some(m) = m else {
            return;
        };
        *self
            .sweep_versions
            .entry(m.sweep.sweep_version.clone())
            .or_default() += 1;
        *self.hosts.entry(m.sweep.host.clone()).or_default() += 1;
        *self.threads.entry(m.threads.to_string()).or_default() += 1;
        if let Some(py) = m.worker_python() {
            *self.packages.entry(format!("python {py}")).or_default() += 1;
        }
        for (name, version) in m.worker_packages().into_iter().flatten() {
            if let Some(v) = version.as_str() {
                *self.packages.entry(format!("{name} {v}")).or_default() += 1;
            }
        }
    }
}

/// The value at a dotted `key` of a run's params (`rater.participant`), as
/// text: a string as it is, anything else as JSON.
fn param_at(params: &Json, key: &str) -> Option<String> {
    let value = key.split('.').try_fold(params, |v, k| v.get(k))?;
    Some(match value {
        Json::String(s) => s.clone(),
        other => other.to_string(),
    })
}

/// Leaf values of nested params, keyed by their dotted path.
pub(super) fn leaves(prefix: &str, v: &Json, out: &mut BTreeMap<String, Json>) {
    match v {
        Json::Object(map) => {
            for (k, v) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                leaves(&key, v, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), other.clone());
        }
    }
}

fn without(params: &Json, key: &str) -> Json {
    let mut p = params.clone();
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or_default();
    let mut node = &mut p;
    for k in parts {
        match node.get_mut(k) {
            Some(n) => node = n,
            None => return p,
        }
    }
    if let Some(map) = node.as_object_mut() {
        map.remove(last);
    }
    p
}

/// `sweep report --per KEY`: each method's runs averaged per value of a
/// parameter first, so that every number after is across those values —
/// the paper's human study: five SAC seeds per participant, averaged per
/// participant, then across participants (`--per rater.participant`).
///
/// The runs of variants that differ only in `key` (`r4-p1`, `r4-p2`, … with
/// `use: r4`) become one method named after the worker method; a unit is
/// done when all its runs are, and its curve is theirs averaged episode by
/// episode (up to the shortest), its TAC their mean. Runs without `key`
/// (the true-reward baseline) stay one unit each.
pub fn per_unit(loaded: Loaded, key: &str) -> Result<Loaded, String> {
    struct Unit {
        name: String,
        env: String,
        value: Option<String>,
        members: Vec<Run>,
    }
    // A key no run has (a typo) would make every run a unit of its own and
    // the report look averaged per value when it is not.
    if !loaded
        .runs
        .iter()
        .any(|r| param_at(&r.params, key).is_some())
    {
        let mut keys = BTreeMap::new();
        for run in &loaded.runs {
            leaves("", &run.params, &mut keys);
        }
        let hint = crate::config::did_you_mean(key, keys.keys().map(String::as_str))
            .map(|k| format!("\n  hint: did you mean `{k}`?"))
            .unwrap_or_default();
        return Err(format!(
            "--per {key}: no run of stage `{}` has this parameter{hint}",
            loaded.stage
        ));
    }
    let mut units: Vec<Unit> = Vec::new();
    for run in loaded.runs {
        let Some(value) = param_at(&run.params, key) else {
            units.push(Unit {
                name: run.method.clone(),
                env: run.env.clone(),
                value: None,
                members: vec![run],
            });
            continue;
        };
        let name = run
            .worker_method
            .clone()
            .unwrap_or_else(|| run.method.clone());
        match units
            .iter_mut()
            .find(|u| u.env == run.env && u.name == name && u.value.as_ref() == Some(&value))
        {
            Some(u) => u.members.push(run),
            None => units.push(Unit {
                name,
                env: run.env.clone(),
                value: Some(value),
                members: vec![run],
            }),
        }
    }
    // One name, one method: its units may differ in `key` alone, and no
    // run without `key` may carry the same name. Each unit is held against
    // the first of its (env, name).
    let mut first: BTreeMap<(&str, &str), &Unit> = BTreeMap::new();
    for u in &units {
        let Some(other) = first.get(&(u.env.as_str(), u.name.as_str())) else {
            first.insert((&u.env, &u.name), u);
            continue;
        };
        let (a, b) = (&other.members[0], &u.members[0]);
        match (&other.value, &u.value) {
            (None, None) => {}
            (Some(_), Some(_)) if without(&a.params, key) == without(&b.params, key) => {}
            (Some(_), Some(_)) => {
                return Err(format!(
                    "--per {key}: on `{}`, the runs of `{}` differ in more than `{key}` (`{}` and `{}`); \
                     report them without --per, or make `{key}` their only difference",
                    u.env, u.name, a.method, b.method
                ));
            }
            _ => {
                return Err(format!(
                    "--per {key}: on `{}`, `{}` has runs with `{key}` and runs without it",
                    u.env, u.name
                ));
            }
        }
    }
    let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len() as f64;
    let runs = units
        .into_iter()
        .enumerate()
        .map(|(i, u)| {
            let Some(value) = u.value else {
                return u.members.into_iter().next().expect("one member");
            };
            let first = &u.members[0];
            let pending = u.members.iter().find(|r| !r.is_done());
            let failures: Vec<String> = u
                .members
                .iter()
                .filter(|r| r.condition == Condition::Failed)
                .map(|r| {
                    format!(
                        "seed {} (`{}`): {}",
                        r.seed,
                        r.id,
                        r.failure.as_deref().unwrap_or("failed")
                    )
                })
                .collect();
            let (episodes, final_tac) = if pending.is_none() {
                let len = u
                    .members
                    .iter()
                    .map(|r| r.episodes.len())
                    .min()
                    .unwrap_or(0);
                let episodes = (0..len)
                    .map(|k| {
                        let at: Vec<&Episode> = u.members.iter().map(|r| &r.episodes[k]).collect();
                        let all = |f: fn(&Episode) -> Option<f64>| -> Option<f64> {
                            let xs: Option<Vec<f64>> = at.iter().map(|e| f(e)).collect();
                            xs.map(|xs| mean(&xs))
                        };
                        Episode {
                            step: all(|e| e.step),
                            env_return: mean(&at.iter().map(|e| e.env_return).collect::<Vec<_>>()),
                            learned_return: all(|e| e.learned_return),
                        }
                    })
                    .collect();
                let tacs: Option<Vec<f64>> = u.members.iter().map(|r| r.final_tac).collect();
                (episodes, tacs.map(|t| mean(&t)))
            } else {
                (Vec::new(), None)
            };
            Run {
                id: format!("{}[{key}={value}]", u.name),
                env: u.env,
                method: u.name,
                seed: i as u64,
                condition: pending.map_or(Condition::Done, |r| r.condition),
                failure: (!failures.is_empty()).then(|| failures.join("; ")),
                episodes,
                final_tac,
                worker_method: first.worker_method.clone(),
                params: without(&first.params, key),
            }
        })
        .collect();
    Ok(Loaded { runs, ..loaded })
}

#[cfg(test)]
mod tests {
    use std::io::Write as _;

    use serde_json::json;

    use super::*;
    use crate::config::Resources;
    use crate::plan::Job;
    use crate::store::{self, OutputFile, PlanFile, State, Status};

    fn job(i: usize) -> Job {
        Job {
            id: format!("train.a.m{}.s{i}", i % 3),
            stage: "train".into(),
            env: Some("a".into()),
            method: Some(format!("m{}", i % 3)),
            worker_env: Some("a".into()),
            worker_method: Some(format!("m{}", i % 3)),
            seed: i as u64,
            params: Default::default(),
            resources: Resources {
                threads: 1,
                memory_mb: None,
                time_limit: None,
                gpus: 0,
            },
            retry: Default::default(),
            needs: vec![],
            shared: false,
            spec: json!({}),
        }
    }

    /// Run i's episode k returns 1000·i + k, so a row given to the wrong
    /// run, lost or repeated shows in its numbers.
    fn episode_return(i: usize, k: usize) -> f64 {
        (1000 * i + k) as f64
    }

    /// Many more runs than threads, one of them failed among them, one
    /// written out of order: every done run gets exactly its own episodes,
    /// in episode order, and its TAC.
    #[test]
    fn runs_read_in_parallel_get_their_own_rows() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::new(dir.path());
        let count = 133;
        let failed = 67;
        let mut entries = Vec::new();
        for i in 0..count {
            let job = job(i);
            let run_dir = store.run_dir(&job.id);
            std::fs::create_dir_all(&run_dir).unwrap();
            let mut status = Status::new(&job.id);
            if i == failed {
                status.state = State::Failed;
            } else {
                let mut events = std::fs::File::create(run_dir.join("events.jsonl")).unwrap();
                // Run 7's file is out of episode order (a hand-made file):
                // it must come back sorted.
                let order: Vec<usize> = if i == 7 {
                    (0..1 + i % 4).rev().collect()
                } else {
                    (0..1 + i % 4).collect()
                };
                for k in order {
                    let line = json!({"event": "episode", "step": 10 * (k + 1), "episode": k + 1,
                                      "env_return": episode_return(i, k), "t": 0.0});
                    writeln!(events, "{line}").unwrap();
                }
                if i % 2 == 0 {
                    let line = json!({"event": "metric", "name": "tac", "value": i as f64 / 1000.0, "t": 0.0});
                    writeln!(events, "{line}").unwrap();
                }
                drop(events);
                let bytes =
                    crate::ingest::metrics_parquet(&job, &run_dir.join("events.jsonl")).unwrap();
                store::atomic_write(&run_dir.join("metrics.parquet"), &bytes, false).unwrap();
                status.state = State::Succeeded;
                status.outputs.insert(
                    "metrics.parquet".into(),
                    OutputFile::of(&run_dir.join("metrics.parquet"), &bytes),
                );
                // A finished run holds its records (the store counts it
                // incomplete without them).
                let job_file = crate::worker::job_file(&job, "batches", 1, &[]);
                store::write_json(&run_dir.join("job.json"), &job_file, false).unwrap();
                let manifest = store::Manifest {
                    schema: crate::store::STORE_SCHEMA,
                    id: job.id.clone(),
                    experiment: "batches".into(),
                    attempt: Some(1),
                    started: None,
                    ended: None,
                    sweep: crate::provenance::SweepProvenance::gather(None, None, &[]),
                    worker_argv: vec![],
                    worker: None,
                    threads: 1,
                    device: "cpu".into(),
                    gpus: vec![],
                    seed: job.seed,
                    executor: store::Executor::Local { slot: 0 },
                };
                store::write_json(&run_dir.join("manifest.json"), &manifest, false).unwrap();
            }
            store::write_json(&run_dir.join("status.json"), &status, false).unwrap();
            entries.push(PlanEntry::of(&job));
        }
        let plan = PlanFile {
            schema: crate::store::STORE_SCHEMA,
            experiment: "batches".into(),
            protocol: 1,
            sets: vec![],
            jobs: entries,
        };
        store::write_json(&dir.path().join("plan.json"), &plan, false).unwrap();

        let loaded = load(&store, None).unwrap();
        assert_eq!(loaded.runs.len(), count);
        for (i, run) in loaded.runs.iter().enumerate() {
            assert_eq!(run.id, job(i).id);
            if i == failed {
                assert_eq!(run.condition, Condition::Failed);
                assert!(run.episodes.is_empty() && run.final_tac.is_none());
                continue;
            }
            let returns: Vec<f64> = run.episodes.iter().map(|e| e.env_return).collect();
            let want: Vec<f64> = (0..1 + i % 4).map(|k| episode_return(i, k)).collect();
            assert_eq!(returns, want, "run {i}");
            let steps: Vec<Option<f64>> = run.episodes.iter().map(|e| e.step).collect();
            let want: Vec<Option<f64>> = (0..1 + i % 4)
                .map(|k| Some(10.0 * (k + 1) as f64))
                .collect();
            assert_eq!(steps, want, "run {i}");
            let tac = (i % 2 == 0).then(|| i as f64 / 1000.0);
            assert_eq!(run.final_tac, tac, "run {i}");
        }
    }
}
