//! Expanding an experiment into jobs, each with a content-addressed id.
//!
//! A job is one (stage, env, method, seed) with its resolved parameters and
//! resources. Its id is a readable prefix plus a hash of exactly the fields
//! that can change its results ([`Job::spec`]): stage, env, method, seed,
//! parameters, threads, device, worker command and the ids of the jobs it
//! needs. Memory, time limits and retry policy are left out, so raising a
//! time limit resumes instead of rerunning. Jobs come out in DAG order (a
//! stage after the stages it needs) and seed-major within a stage, so a
//! half-finished sweep has the same seeds for every method.

use std::collections::BTreeMap;

use serde_json::{Value as Json, json};
use sha2::{Digest, Sha256};

use crate::config::{Axis, Experiment, Matcher, Params, Resources, RetryPolicy, Stage, Worker};

/// Version of the job spec and event protocol spoken with workers.
pub const PROTOCOL: u32 = 1;

/// Serializable so that a Slurm task reads exactly the job that was
/// submitted (see `exec::slurm`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Job {
    pub id: String,
    pub stage: String,
    pub env: Option<String>,
    pub method: Option<String>,
    /// The worker's env and method these names run (they differ when the
    /// experiment names a variant with `use:`).
    pub worker_env: Option<String>,
    pub worker_method: Option<String>,
    pub seed: u64,
    pub params: Params,
    pub resources: Resources,
    pub retry: RetryPolicy,
    /// Ids of the jobs that must succeed first.
    pub needs: Vec<String>,
    /// Whether a complete run with this id may be reused from a sibling store.
    pub shared: bool,
    /// The hashed part of the job, stored in `job.json` so that a changed
    /// spec can be explained field by field.
    pub spec: Json,
}

impl Job {
    /// Human-readable coordinates, e.g. `train reacher env_reward seed 3`.
    pub fn label(&self) -> String {
        let mut parts = vec![self.stage.clone()];
        parts.extend(self.env.clone());
        parts.extend(self.method.clone());
        parts.push(format!("seed {}", self.seed));
        parts.join(" ")
    }

    /// The job's place in the grid; two jobs in one slot are versions of the
    /// same experiment cell.
    pub fn slot(&self) -> (String, Option<String>, Option<String>, u64) {
        (
            self.stage.clone(),
            self.env.clone(),
            self.method.clone(),
            self.seed,
        )
    }

    pub fn device(&self) -> &'static str {
        if self.resources.gpus > 0 {
            "cuda"
        } else {
            "cpu"
        }
    }
}

#[derive(Debug, Clone)]
pub struct Plan {
    pub experiment: String,
    /// Every job, in execution order.
    pub jobs: Vec<Job>,
}

impl Plan {
    pub fn expand(exp: &Experiment) -> Plan {
        let mut jobs: Vec<Job> = Vec::new();
        for stage in stage_order(&exp.stages) {
            let seeds = if stage.spans(Axis::Seed) {
                exp.seeds.clone()
            } else {
                vec![stage.seed]
            };
            let envs: Vec<Option<&str>> = if stage.spans(Axis::Env) {
                exp.envs.iter().map(|e| Some(e.name.as_str())).collect()
            } else {
                vec![None]
            };
            let methods: Vec<Option<&str>> = if stage.spans(Axis::Method) {
                exp.methods
                    .iter()
                    .map(|m| m.name.as_str())
                    .filter(|m| stage.runs(m))
                    .map(Some)
                    .collect()
            } else {
                vec![None]
            };
            for &seed in &seeds {
                for &env in &envs {
                    for &method in &methods {
                        if exp
                            .exclude
                            .iter()
                            .any(|m| m.matches(&stage.name, env, method, seed))
                        {
                            continue;
                        }
                        let needs = needed_ids(&jobs, exp, stage, env, method, seed);
                        jobs.push(make_job(exp, stage, env, method, seed, needs));
                    }
                }
            }
        }
        Plan {
            experiment: exp.name.clone(),
            jobs,
        }
    }

    /// The jobs matching `only`, plus everything they transitively need, in
    /// plan order.
    pub fn select(&self, only: &Matcher) -> Vec<&Job> {
        let by_id: BTreeMap<&str, &Job> = self.jobs.iter().map(|j| (j.id.as_str(), j)).collect();
        let mut wanted: std::collections::BTreeSet<&str> = std::collections::BTreeSet::new();
        let mut stack: Vec<&str> = self
            .jobs
            .iter()
            .filter(|j| only.matches(&j.stage, j.env.as_deref(), j.method.as_deref(), j.seed))
            .map(|j| j.id.as_str())
            .collect();
        while let Some(id) = stack.pop() {
            if wanted.insert(id) {
                stack.extend(by_id[id].needs.iter().map(String::as_str));
            }
        }
        self.jobs
            .iter()
            .filter(|j| wanted.contains(j.id.as_str()))
            .collect()
    }

    pub fn job(&self, id: &str) -> Option<&Job> {
        self.jobs.iter().find(|j| j.id == id)
    }
}

/// Stages in dependency order; ties keep file order. Validation has already
/// rejected cycles and unknown names.
fn stage_order(stages: &[Stage]) -> Vec<&Stage> {
    let mut done: Vec<&str> = Vec::new();
    let mut out = Vec::new();
    while out.len() < stages.len() {
        let before = out.len();
        for s in stages {
            if !done.contains(&s.name.as_str())
                && s.needs.iter().all(|n| done.contains(&n.as_str()))
            {
                done.push(&s.name);
                out.push(s);
            }
        }
        assert!(out.len() > before, "stage cycle survived validation");
    }
    out
}

/// A job needs every job of each needed stage that agrees with it on the
/// axes both stages span: `train reacher r4 seed 3` needs `collect reacher`.
fn needed_ids(
    jobs: &[Job],
    exp: &Experiment,
    stage: &Stage,
    env: Option<&str>,
    method: Option<&str>,
    seed: u64,
) -> Vec<String> {
    let mut ids = Vec::new();
    for need in &stage.needs {
        let upstream = exp
            .stages
            .iter()
            .find(|s| &s.name == need)
            .expect("validated");
        let shared = |axis: Axis| stage.spans(axis) && upstream.spans(axis);
        ids.extend(
            jobs.iter()
                .filter(|j| &j.stage == need)
                .filter(|j| !shared(Axis::Env) || j.env.as_deref() == env)
                .filter(|j| !shared(Axis::Method) || j.method.as_deref() == method)
                .filter(|j| !shared(Axis::Seed) || j.seed == seed)
                .map(|j| j.id.clone()),
        );
    }
    ids
}

fn make_job(
    exp: &Experiment,
    stage: &Stage,
    env: Option<&str>,
    method: Option<&str>,
    seed: u64,
    needs: Vec<String>,
) -> Job {
    let env_entry = env.and_then(|e| exp.envs.iter().find(|x| x.name == e));
    let method_entry = method.and_then(|m| exp.methods.iter().find(|x| x.name == m));

    let mut params = exp.params.clone();
    let mut resources = exp.resources.clone();
    merge(&mut params, &stage.params);
    resources.apply(&stage.resources);
    for entry in [env_entry, method_entry].into_iter().flatten() {
        merge(&mut params, &entry.params);
        resources.apply(&entry.resources);
    }
    for o in exp
        .overrides
        .iter()
        .filter(|o| o.when.matches(&stage.name, env, method, seed))
    {
        merge(&mut params, &o.params);
        resources.apply(&o.resources);
    }
    merge(&mut params, &exp.param_sets);
    let resources = resources.resolve();
    let worker = match &exp.worker {
        Worker::Default => json!("default"),
        Worker::Command(argv) => json!(argv),
    };
    let worker_env = env_entry.map(|e| e.implementation().to_string());
    let worker_method = method_entry.map(|m| m.implementation().to_string());
    let mut spec = json!({
        "stage": stage.name,
        "env": env,
        "method": method,
        "seed": seed,
        "params": params,
        "threads": resources.threads,
        "device": if resources.gpus > 0 { "cuda" } else { "cpu" },
        "worker": worker,
        "needs": needs,
    });
    // Only variants carry `use`, so the ids of plain entries stay as they were.
    let uses: Params = [("env", &env_entry), ("method", &method_entry)]
        .into_iter()
        .filter_map(|(axis, entry)| {
            let used = entry.as_ref()?.uses.as_ref()?;
            Some((axis.to_string(), json!(used)))
        })
        .collect();
    if !uses.is_empty() {
        spec["use"] = Json::Object(uses);
    }
    let mut prefix = vec![stage.name.as_str()];
    prefix.extend(env);
    prefix.extend(method);
    let seed_part = format!("s{seed}");
    if stage.spans(Axis::Seed) {
        prefix.push(&seed_part);
    }
    let id = format!("{}-{}", prefix.join("."), short_hash(&spec));
    Job {
        id,
        stage: stage.name.clone(),
        env: env.map(str::to_string),
        method: method.map(str::to_string),
        worker_env,
        worker_method,
        seed,
        params,
        resources,
        retry: exp.retry.clone(),
        needs,
        shared: stage.share,
        spec,
    }
}

/// Deep merge: nested maps merge key by key, anything else is replaced.
pub fn merge(base: &mut Params, top: &Params) {
    for (k, v) in top {
        match (base.get_mut(k), v) {
            (Some(Json::Object(b)), Json::Object(t)) => merge(b, t),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// Ten hex digits of SHA-256 over the canonical JSON of the spec: 40 bits,
/// ample for the grid of one experiment.
pub fn short_hash(spec: &Json) -> String {
    let digest = Sha256::digest(canonical_json(spec).as_bytes());
    digest.iter().take(5).map(|b| format!("{b:02x}")).collect()
}

/// JSON with sorted keys and no whitespace, independent of map ordering.
pub fn canonical_json(value: &Json) -> String {
    match value {
        Json::Object(map) => {
            let sorted: BTreeMap<&String, &Json> = map.iter().collect();
            let body: Vec<String> = sorted
                .iter()
                .map(|(k, v)| format!("{}:{}", Json::String((*k).clone()), canonical_json(v)))
                .collect();
            format!("{{{}}}", body.join(","))
        }
        Json::Array(items) => {
            format!(
                "[{}]",
                items
                    .iter()
                    .map(canonical_json)
                    .collect::<Vec<_>>()
                    .join(",")
            )
        }
        other => other.to_string(),
    }
}

/// The fields of two specs that differ, as `path: old -> new` lines.
pub fn spec_diff(old: &Json, new: &Json) -> Vec<String> {
    fn walk(path: &str, old: &Json, new: &Json, out: &mut Vec<String>) {
        match (old, new) {
            (Json::Object(a), Json::Object(b)) => {
                let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
                for k in keys {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    walk(
                        &p,
                        a.get(k).unwrap_or(&Json::Null),
                        b.get(k).unwrap_or(&Json::Null),
                        out,
                    );
                }
            }
            (a, b) if a != b => {
                if path == "needs" {
                    out.push("needs: an upstream job changed".to_string());
                } else {
                    out.push(format!("{path}: {a} -> {b}"));
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk("", old, new, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_json_sorts_keys() {
        let a = json!({"b": 1, "a": {"d": [1, 2], "c": null}});
        assert_eq!(canonical_json(&a), r#"{"a":{"c":null,"d":[1,2]},"b":1}"#);
    }

    #[test]
    fn merge_is_deep() {
        let mut base = json!({"sac": {"lr": 1, "batch": 2}, "x": 1})
            .as_object()
            .unwrap()
            .clone();
        let top = json!({"sac": {"lr": 3}, "x": {"y": 1}})
            .as_object()
            .unwrap()
            .clone();
        merge(&mut base, &top);
        assert_eq!(
            Json::Object(base),
            json!({"sac": {"lr": 3, "batch": 2}, "x": {"y": 1}})
        );
    }

    #[test]
    fn spec_diff_names_fields() {
        let old = json!({"params": {"steps": 1}, "seed": 0, "needs": ["a"]});
        let new = json!({"params": {"steps": 2}, "seed": 0, "needs": ["b"]});
        assert_eq!(
            spec_diff(&old, &new),
            vec!["needs: an upstream job changed", "params.steps: 1 -> 2"]
        );
    }
}
