//! `sweep audit STORE`: whether a results store is complete, traceable and
//! intact. Each check passes, warns or fails, with the evidence.
//!
//! - completeness: every job of the plan has a complete run; every group
//!   (stage, env, method) has the same seeds; runs kept from older plans
//!   are listed; every attempt recorded how it ended;
//! - identity: each run's `job.json` spec hashes to its directory's id, so
//!   no run was copied or edited in under another's name;
//! - provenance: within each stage, one commit (dirty trees flagged with
//!   their diff hash), one lock-file hash, one set of package versions, one
//!   worker source hash; thread counts listed; manifests present;
//! - integrity: the outputs' SHA-256 recorded when they were written still
//!   match, and `metrics.parquet` re-ingested from `events.jsonl` is the
//!   stored file byte for byte.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;

use serde::Serialize;
use serde_json::Value as Json;

use crate::ingest::metrics_parquet_of;
use crate::plan::short_hash;
use crate::provenance::sha256_hex;
use crate::store::{PlanEntry, PlanFile, State, Store, StoreError};

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    Pass,
    Warn,
    Fail,
}

#[derive(Debug, Clone, Serialize)]
pub struct Check {
    pub name: &'static str,
    pub level: Level,
    /// One line per finding; what was checked when it passes.
    pub evidence: Vec<String>,
}

impl Check {
    pub fn new(name: &'static str) -> Check {
        Check {
            name,
            level: Level::Pass,
            evidence: Vec::new(),
        }
    }

    pub fn note(&mut self, level: Level, line: String) {
        self.level = self.level.max(level);
        self.evidence.push(line);
    }
}

/// Every check of the store.
pub fn audit(store: &Store) -> Result<Vec<Check>, StoreError> {
    let plan = store.read_plan()?.expect("the caller checked plan.json");
    Ok(vec![
        completeness(store, &plan)?,
        identity(store, &plan)?,
        provenance(store, &plan)?,
        integrity(store, &plan)?,
        parity(store, &plan)?,
    ])
}

fn group_of(j: &PlanEntry) -> String {
    let mut parts = vec![j.stage.clone()];
    parts.extend(j.env.clone());
    parts.extend(j.method.clone());
    parts.join(" ")
}

fn completeness(store: &Store, plan: &PlanFile) -> Result<Check, StoreError> {
    let mut c = Check::new("completeness");
    let mut complete = 0;
    for job in &plan.jobs {
        let status = match store.read_status(&job.id) {
            Err(StoreError::Damaged { path, problem }) => {
                c.note(
                    Level::Fail,
                    format!("damaged: {} ({problem})", path.display()),
                );
                continue;
            }
            other => other?,
        };
        let done = match &status {
            Some(s) => store.is_complete(&job.id, s)?,
            None => false,
        };
        match status {
            None => c.note(Level::Fail, format!("missing: {} (no run)", job.id)),
            Some(s) if done => {
                complete += 1;
                for a in &s.attempts {
                    if a.ended.is_none() || a.reason.is_none() {
                        c.note(
                            Level::Warn,
                            format!("{}: attempt {} recorded no end", job.id, a.number),
                        );
                    }
                }
                if s.attempts.len() > 1 {
                    let reasons: Vec<String> = s
                        .attempts
                        .iter()
                        .map(|a| {
                            a.reason
                                .map(|r| r.word().to_string())
                                .unwrap_or_else(|| "open".into())
                        })
                        .collect();
                    c.evidence.push(format!(
                        "{}: {} attempts ({})",
                        job.id,
                        s.attempts.len(),
                        reasons.join(", ")
                    ));
                }
            }
            Some(s) if s.state == State::Succeeded => c.note(
                Level::Fail,
                format!(
                    "incomplete: {} succeeded, but its outputs are missing or changed",
                    job.id
                ),
            ),
            Some(s) => {
                let last = s.attempts.last();
                c.note(
                    Level::Fail,
                    format!(
                        "not done: {} is {:?} after {} attempt(s){}",
                        job.id,
                        s.state,
                        s.attempts.len(),
                        last.and_then(|a| a.message.clone())
                            .map(|m| format!(": {m}"))
                            .unwrap_or_default()
                    )
                    .to_lowercase(),
                );
            }
        }
    }
    // Every group of one stage should hold the same seeds.
    let mut seeds: BTreeMap<&str, BTreeMap<String, BTreeSet<u64>>> = BTreeMap::new();
    for job in &plan.jobs {
        seeds
            .entry(&job.stage)
            .or_default()
            .entry(group_of(job))
            .or_default()
            .insert(job.seed);
    }
    for (stage, groups) in &seeds {
        let distinct: BTreeSet<&BTreeSet<u64>> = groups.values().collect();
        if distinct.len() > 1 {
            for (group, s) in groups {
                c.note(
                    Level::Fail,
                    format!("stage {stage}: {group} has seeds {s:?}"),
                );
            }
        }
    }
    let ids: Vec<&str> = plan.jobs.iter().map(|j| j.id.as_str()).collect();
    for s in store.superseded(&ids)? {
        c.note(
            Level::Warn,
            format!("kept from an older plan (not reported): {}", s.id),
        );
    }
    c.evidence.insert(
        0,
        format!("{complete} of {} planned runs complete", plan.jobs.len()),
    );
    Ok(c)
}

fn identity(store: &Store, plan: &PlanFile) -> Result<Check, StoreError> {
    let mut c = Check::new("identity");
    let mut checked = 0;
    for job in &plan.jobs {
        let file = match crate::store::JobFile::read(store, &job.id) {
            Ok(file) => file,
            // Off its type: named here, and by `sweep status` as damaged.
            Err(e @ crate::store::StoreError::Json { .. }) => {
                c.note(Level::Fail, format!("{}: {e}", job.id));
                continue;
            }
            Err(e) => return Err(e),
        };
        let Some(spec) = file.map(|f| f.spec) else {
            if store
                .read_status(&job.id)
                .or_else(crate::store::no_damage)?
                .is_some()
            {
                c.note(
                    Level::Fail,
                    format!("{}: job.json or its spec is missing", job.id),
                );
            }
            continue;
        };
        checked += 1;
        let hash = short_hash(&spec);
        if !job.id.ends_with(&format!("-{hash}")) {
            c.note(
                Level::Fail,
                format!("{}: its job.json spec hashes to {hash}: a run of another spec sits under this id", job.id),
            );
        }
    }
    c.evidence
        .insert(0, format!("{checked} specs hash to their run ids"));
    Ok(c)
}

/// The values of one provenance field across the runs of a stage (None:
/// the run's manifest does not record it).
#[derive(Default)]
struct Seen(BTreeMap<Option<String>, Vec<String>>);

impl Seen {
    fn add(&mut self, value: Option<String>, run: &str) {
        self.0.entry(value).or_default().push(run.to_string());
    }

    /// Fails (or warns, per `level`) where runs differ; warns wherever a
    /// run does not record the field at all, even if no run does: a
    /// provenance nobody recorded cannot pass as one that agrees.
    fn report(&self, c: &mut Check, stage: &str, what: &str, level: Level) {
        if self.0.len() > 1 {
            for (value, runs) in &self.0 {
                let value = value.as_deref().unwrap_or("not recorded");
                c.note(
                    level,
                    format!(
                        "stage {stage}: {what} {value} in {} run(s), e.g. {}",
                        runs.len(),
                        runs[0]
                    ),
                );
            }
        }
        if let Some(runs) = self.0.get(&None) {
            c.note(
                Level::Warn,
                format!(
                    "stage {stage}: {} run(s) record no {what}, e.g. {}: theirs cannot be compared",
                    runs.len(),
                    runs[0]
                ),
            );
        }
    }
}

fn provenance(store: &Store, plan: &PlanFile) -> Result<Check, StoreError> {
    let mut c = Check::new("provenance");
    let mut stages: BTreeMap<&str, Vec<&PlanEntry>> = BTreeMap::new();
    for job in &plan.jobs {
        stages.entry(&job.stage).or_default().push(job);
    }
    let mut commits_seen = BTreeSet::new();
    for (stage, jobs) in stages {
        let (mut commits, mut locks, mut packages, mut sources, mut threads) = (
            Seen::default(),
            Seen::default(),
            Seen::default(),
            Seen::default(),
            Seen::default(),
        );
        let mut dirty = Seen::default();
        for job in jobs {
            let m = match crate::store::Manifest::read(store, &job.id) {
                Ok(Some(m)) => m,
                // An attempt's end writes its manifest: a run that never
                // ended one, or whose retry runs now, has none yet, which
                // is the completeness check's to report, not damage.
                Ok(None) => {
                    let ended = store
                        .read_status(&job.id)
                        .or_else(crate::store::no_damage)?
                        .is_some_and(|s| !matches!(s.state, State::Pending | State::Running));
                    if ended {
                        c.note(Level::Fail, format!("{}: no manifest.json", job.id));
                    }
                    continue;
                }
                // Off its type: this check's to fail; a later layout or
                // an unreadable file stops the audit.
                Err(e @ StoreError::Json { .. }) => {
                    c.note(Level::Fail, format!("{}: {e}", job.id));
                    continue;
                }
                Err(e) => return Err(e),
            };
            let commit = m.sweep.git.as_ref().map(|g| g.commit.clone());
            match &m.sweep.git {
                Some(git) if git.dirty => {
                    let diff = git.diff_sha256.as_deref().unwrap_or("not recorded");
                    let tree = format!(
                        "{} with uncommitted changes (diff sha256 {diff})",
                        git.commit
                    );
                    dirty.add(Some(tree.clone()), &job.id);
                    commits.add(Some(tree), &job.id);
                }
                _ => commits.add(commit.clone(), &job.id),
            }
            commits_seen.insert(commit.unwrap_or_else(|| "not recorded".into()));
            locks.add(m.sweep.lock_file_sha256.clone(), &job.id);
            packages.add(
                m.worker_packages()
                    .map(|p| serde_json::to_string(p).expect("json")),
                &job.id,
            );
            sources.add(m.worker_source_sha256().map(str::to_string), &job.id);
            threads.add(Some(m.threads.to_string()), &job.id);
        }
        for (tree, runs) in &dirty.0 {
            let tree = tree.as_deref().unwrap_or_default();
            c.note(
                Level::Warn,
                format!(
                    "stage {stage}: {} run(s) made from {tree}, e.g. {}",
                    runs.len(),
                    runs[0]
                ),
            );
        }
        // Runs of several commits whose workers loaded the same source (the
        // hash the worker takes of its own files) are flagged, not failed.
        let same_source = sources.0.len() == 1 && !sources.0.contains_key(&None);
        if commits.0.len() > 1 && same_source {
            c.note(
                Level::Warn,
                format!(
                    "stage {stage}: several commits, but every run's worker source hash is the same"
                ),
            );
        }
        let level = if same_source {
            Level::Warn
        } else {
            Level::Fail
        };
        commits.report(&mut c, stage, "commit", level);
        locks.report(&mut c, stage, "lock-file sha256", Level::Fail);
        packages.report(&mut c, stage, "package versions", Level::Fail);
        sources.report(&mut c, stage, "worker source sha256", Level::Fail);
        threads.report(&mut c, stage, "threads", Level::Warn);
    }
    let list: Vec<&str> = commits_seen.iter().map(String::as_str).collect();
    c.evidence
        .insert(0, format!("commits: {}", list.join(", ")));
    Ok(c)
}

fn integrity(store: &Store, plan: &PlanFile) -> Result<Check, StoreError> {
    let mut c = Check::new("integrity");
    let mut checked = 0;
    for job in &plan.jobs {
        let Some(status) = store
            .read_status(&job.id)
            .or_else(crate::store::no_damage)?
        else {
            continue;
        };
        if status.state != State::Succeeded {
            continue;
        }
        let dir = store.run_dir(&job.id);
        for (name, out) in &status.outputs {
            match fs::read(dir.join(name)) {
                Ok(bytes) if sha256_hex(&bytes) == out.sha256 => {}
                Ok(_) => c.note(
                    Level::Fail,
                    format!(
                        "{}: {name} changed since it was written (sha256 differs)",
                        job.id
                    ),
                ),
                Err(e) => c.note(Level::Fail, format!("{}: {name}: {e}", job.id)),
            }
        }
        match (
            metrics_parquet_of(job, &dir.join("events.jsonl")),
            fs::read(dir.join("metrics.parquet")),
        ) {
            (Ok(fresh), Ok(stored)) if fresh == stored => checked += 1,
            (Ok(_), Ok(_)) => c.note(
                Level::Fail,
                format!(
                    "{}: metrics.parquet differs from events.jsonl re-ingested",
                    job.id
                ),
            ),
            (Err(e), _) => c.note(Level::Fail, format!("{}: events.jsonl: {e}", job.id)),
            (_, Err(e)) => c.note(Level::Fail, format!("{}: metrics.parquet: {e}", job.id)),
        }
    }
    c.evidence.insert(
        0,
        format!("{checked} runs' metrics re-ingested byte for byte"),
    );
    Ok(c)
}

/// Within each stage and environment, every method's runs must have had the
/// same budget: the SAC step budget and episode cap their specs set
/// (`sac.total_steps`, `sac.total_episodes`: every stage and method takes
/// its SAC settings under `sac`; a store written before that change has
/// `collect`'s and `env_reward`'s at the top of `params`, read there too),
/// else the steps their `done` summary reports; and the same SAC backend, precision and matmul
/// library (`sac.backend`, `sac.precision`, `sac.matmul`; the workers' defaults `sb3`, `fp32`,
/// `torch` where unset), since
/// a comparison across SAC implementations measures the implementations
/// too — unless the backend is what the store compares: every worker
/// method of the stage and environment ran on every backend there, as
/// variants (`env_reward` and `env_reward-lean: {use: env_reward}`), so
/// each method's runs on one backend have their twins on the other. The
/// report's AUC axis and correction family are stated.
fn parity(store: &Store, plan: &PlanFile) -> Result<Check, StoreError> {
    /// Per (stage, environment): the members of each group, e.g. the
    /// methods that ran on each budget.
    type Groups = BTreeMap<(String, String), BTreeMap<String, BTreeSet<String>>>;
    fn add(groups: &mut Groups, at: &(String, String), group: String, member: String) {
        groups
            .entry(at.clone())
            .or_default()
            .entry(group)
            .or_default()
            .insert(member);
    }
    let mut c = Check::new("protocol parity");
    let (mut budgets, mut backends) = (Groups::new(), Groups::new());
    // The backends each worker method (a variant's `use:`) ran on.
    let mut backends_of = Groups::new();
    for job in &plan.jobs {
        let (Some(env), Some(method)) = (&job.env, &job.method) else {
            continue;
        };
        let Some(summary) = store.done_summary(&job.id) else {
            continue;
        };
        // One that does not read fails the identity check above.
        let file = match crate::store::JobFile::read(store, &job.id) {
            Ok(file) => file,
            Err(crate::store::StoreError::Json { .. }) => None,
            Err(e) => return Err(e),
        };
        let worker_method = file
            .as_ref()
            .and_then(|f| f.method.clone())
            .unwrap_or_else(|| method.clone());
        let spec = file.map_or(Json::Null, |f| f.spec);
        let params = &spec["params"];
        let setting = |key: &str| match &params["sac"][key] {
            Json::Null => params[key].clone(),
            v => v.clone(),
        };
        let steps = match setting("total_steps") {
            Json::Null => summary["steps"].clone(),
            v => v,
        };
        let budget = match setting("total_episodes") {
            Json::Null => format!("{steps} steps"),
            cap => format!("{steps} steps, at most {cap} episodes"),
        };
        let at = (job.stage.clone(), env.clone());
        add(&mut budgets, &at, budget, method.clone());
        // Only runs that train SAC have a backend: a `collect` or
        // non-SAC job carries neither key and counts as the default.
        let text = |v: Json, default: &str| v.as_str().unwrap_or(default).to_string();
        let mut backend = format!(
            "SAC backend {} ({}",
            text(setting("backend"), "sb3"),
            text(setting("precision"), "fp32")
        );
        // Named only where set to another library, so older stores'
        // evidence reads as before.
        match text(setting("matmul"), "torch").as_str() {
            "torch" => backend.push(')'),
            other => backend.push_str(&format!(", matmul {other})")),
        }
        add(&mut backends_of, &at, worker_method, backend.clone());
        add(&mut backends, &at, backend, method.clone());
    }
    for (at, by_backend) in &backends {
        let (stage, env) = at;
        let ran_on = &backends_of[at];
        let each_on_all = ran_on.values().all(|set| set.len() == by_backend.len());
        if by_backend.len() > 1 && each_on_all {
            let names: Vec<&str> = by_backend.keys().map(String::as_str).collect();
            let methods: Vec<&str> = ran_on.keys().map(String::as_str).collect();
            c.evidence.push(format!(
                "stage {stage}, {env}: the backend is what is compared, not mixed: {} each ran on {}",
                methods.join(", "),
                names.join(" and ")
            ));
        } else if by_backend.len() > 1 {
            for (backend, methods) in by_backend {
                let list: Vec<&str> = methods.iter().map(String::as_str).collect();
                c.note(
                    Level::Fail,
                    format!("stage {stage}, {env}: {backend} for {}", list.join(", ")),
                );
            }
        } else if let Some((backend, _)) = by_backend.iter().next() {
            c.evidence.push(format!(
                "stage {stage}, {env}: every method on the {backend}"
            ));
        }
    }
    for ((stage, env), by_budget) in &budgets {
        if by_budget.len() > 1 {
            for (budget, methods) in by_budget {
                let list: Vec<&str> = methods.iter().map(String::as_str).collect();
                c.note(
                    Level::Fail,
                    format!("stage {stage}, {env}: {budget} for {}", list.join(", ")),
                );
            }
        } else if let Some((budget, _)) = by_budget.iter().next() {
            c.evidence
                .push(format!("stage {stage}, {env}: every method {budget}"));
        }
    }
    // A report that does not read is the recompute check's to fail.
    if let Ok(Some(report)) = crate::store::ReportSummary::read(store) {
        let o = &report.options;
        c.evidence.push(format!(
            "report: {} test, {} correction over the comparisons with {}{}, final return over the last {} episodes",
            crate::report::analysis::test_name(o.test),
            o.correction.name(),
            o.baseline,
            if o.oracle_in_family { " (the oracle's included)" } else { "" },
            o.last
        ));
        for env in &report.envs {
            c.evidence
                .push(format!("report: {} AUC over {}s", env.env, env.auc_axis));
        }
    }
    Ok(c)
}

/// `audit.md`: one section per check.
pub fn markdown(store: &Store, checks: &[Check]) -> String {
    let mut s = format!(
        "# Audit of {}\n\n| check | result |\n|---|---|\n",
        store.root.display()
    );
    for c in checks {
        s.push_str(&format!("| {} | {:?} |\n", c.name, c.level));
    }
    for c in checks {
        s.push_str(&format!("\n## {} — {:?}\n\n", c.name, c.level));
        for line in &c.evidence {
            s.push_str(&format!("- {line}\n"));
        }
    }
    s
}
