//! Experiment files: the schema, `--set` overrides, and validation.
//!
//! [`load`] reads a YAML file into an [`Experiment`] or returns *every*
//! problem it found, each with file, line, column and key. The only other
//! YAML sweep reads is a claims file (`audit::claims`), with the same tree. The schema is documented in docs/reference.md; in short:
//!
//! ```yaml
//! name: smoke
//! seeds: [0, 1]                 # or {count: 5, start: 0}
//! envs: [reacher, hopper]       # or a mapping name -> {params, resources}
//! methods: [env_reward]         # same forms as envs
//! params: {sac: {total_steps: 500}}   # given to every job
//! stages:                       # optional; default: one `train` stage
//!   - {name: train, over: [env, method, seed]}
//! overrides:
//!   - {when: {env: hopper}, params: {sac: {total_steps: 800}}}
//! resources: {threads: 1, memory: 4G, time_limit: 30m, gpus: 0}
//! retry: {retries: 2, backoff: 5s}
//! worker: {command: [python3, ./my_worker.py]}   # optional
//! ```

mod error;
pub mod params;
pub mod yaml;

use std::path::{Path, PathBuf};
use std::time::Duration;

pub use error::{ConfigError, ConfigErrors, did_you_mean};
use serde_json::Value as Json;
use yaml::{Key, Node, Pos, Value};

use crate::catalog::Catalog;

/// The most seeds a `seeds: {count}` may ask for: a bound on the plan, so
/// a typo'd count is an error instead of gigabytes of jobs.
pub const MAX_SEEDS: u64 = MAX_JOBS as u64;

/// The most jobs one plan may hold: planning is linear in memory but not
/// in time, and no study of this kind needs more.
pub const MAX_JOBS: u128 = 100_000;

/// How many jobs `Plan::expand` makes of `exp`, counted without making
/// them (a product of axis sizes cannot overflow u128 here: each is at
/// most a file's worth of entries or `MAX_SEEDS`).
fn job_count(exp: &Experiment) -> u128 {
    exp.stages
        .iter()
        .map(|stage| {
            let axis = |axis: Axis, n: usize| if stage.spans(axis) { n as u128 } else { 1 };
            let methods = exp
                .methods
                .iter()
                .filter(|m| {
                    stage
                        .methods
                        .as_ref()
                        .is_none_or(|only| only.iter().any(|o| o == &m.name))
                })
                .count();
            axis(Axis::Seed, exp.seeds.len())
                * axis(Axis::Env, exp.envs.len())
                * axis(Axis::Method, methods)
        })
        .sum()
}

/// Free-form parameters handed to workers; maps merge deeply.
pub type Params = serde_json::Map<String, Json>;

/// A validated experiment, ready to be planned.
#[derive(Debug, Clone)]
pub struct Experiment {
    pub name: String,
    pub description: Option<String>,
    /// The file it was read from.
    pub path: PathBuf,
    /// The file's text, copied into the store as `experiment.yaml`.
    pub text: String,
    /// The file parsed, with the `--set`s outside `params` applied (their
    /// nodes at line 0): where each key of a job's layers was written.
    pub tree: Node,
    /// `--set` overrides as given, recorded in manifests.
    pub sets: Vec<String>,
    /// The `--set params.…` among them: applied to every job's resolved
    /// params after all of the file's layers, so they win over each.
    pub param_sets: Params,
    /// Those sets one by one, `(index from 1, patch)`, merged in this order
    /// into `param_sets`: which of them wrote a parameter.
    pub param_patches: Vec<(usize, Params)>,
    pub seeds: Vec<u64>,
    pub envs: Vec<Entry>,
    pub methods: Vec<Entry>,
    pub params: Params,
    pub resources: ResourcesPatch,
    pub retry: RetryPolicy,
    pub stages: Vec<Stage>,
    pub overrides: Vec<Override>,
    /// Jobs not to plan: every combination one of these matches.
    pub exclude: Vec<Matcher>,
    pub worker: Worker,
}

/// An environment or a method, with what it adds to every job it is in.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// The name jobs, ids, stores and reports use.
    pub name: String,
    /// The worker's env or method this entry runs, when the name is a
    /// variant of it (`r4-noise20: {use: r4, params: …}`); ablations are
    /// variants side by side in one file.
    pub uses: Option<String>,
    pub params: Params,
    pub resources: ResourcesPatch,
}

impl Entry {
    fn named(name: String) -> Entry {
        Entry {
            name,
            uses: None,
            params: Params::new(),
            resources: ResourcesPatch::default(),
        }
    }

    /// What the worker runs for this entry.
    pub fn implementation(&self) -> &str {
        self.uses.as_deref().unwrap_or(&self.name)
    }
}

/// The grid dimensions a stage can expand over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Axis {
    Env,
    Method,
    Seed,
}

impl Axis {
    pub const ALL: [Axis; 3] = [Axis::Env, Axis::Method, Axis::Seed];

    pub fn name(self) -> &'static str {
        match self {
            Axis::Env => "env",
            Axis::Method => "method",
            Axis::Seed => "seed",
        }
    }
}

#[derive(Debug, Clone)]
pub struct Stage {
    pub name: String,
    /// Which of env, method, seed this stage is expanded over.
    pub over: Vec<Axis>,
    /// Stages whose matching jobs must finish first.
    pub needs: Vec<String>,
    /// Only these methods, when the stage is over methods (default: all).
    pub methods: Option<Vec<String>>,
    /// The seed of every job when the stage is not over seeds.
    pub seed: u64,
    /// Complete runs of this stage may be reused from other stores under
    /// the same results root (same job id = same spec).
    pub share: bool,
    pub params: Params,
    pub resources: ResourcesPatch,
}

impl Stage {
    pub fn spans(&self, axis: Axis) -> bool {
        self.over.contains(&axis)
    }

    /// Whether the stage has jobs of `method`: it is over methods and its
    /// `methods:` (if given) lists it.
    pub fn runs(&self, method: &str) -> bool {
        self.spans(Axis::Method)
            && self
                .methods
                .as_ref()
                .is_none_or(|only| only.iter().any(|m| m == method))
    }
}

/// Extra params/resources for the jobs that match `when`.
#[derive(Debug, Clone)]
pub struct Override {
    pub when: Matcher,
    pub params: Params,
    pub resources: ResourcesPatch,
}

/// Selects jobs by stage, env, method and seed; an empty field matches all.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Matcher {
    pub stages: Vec<String>,
    pub envs: Vec<String>,
    pub methods: Vec<String>,
    pub seeds: Vec<u64>,
}

impl Matcher {
    pub fn matches(&self, stage: &str, env: Option<&str>, method: Option<&str>, seed: u64) -> bool {
        fn any(list: &[String], value: Option<&str>) -> bool {
            list.is_empty() || value.is_some_and(|v| list.iter().any(|x| x == v))
        }
        any(&self.stages, Some(stage))
            && any(&self.envs, env)
            && any(&self.methods, method)
            && (self.seeds.is_empty() || self.seeds.contains(&seed))
    }
}

/// Per-job resources, each field optional so that layers can be merged.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ResourcesPatch {
    pub threads: Option<u32>,
    pub memory_mb: Option<u64>,
    pub time_limit: Option<Duration>,
    pub gpus: Option<u32>,
}

impl ResourcesPatch {
    /// Fields set in `other` win.
    pub fn apply(&mut self, other: &ResourcesPatch) {
        self.threads = other.threads.or(self.threads);
        self.memory_mb = other.memory_mb.or(self.memory_mb);
        self.time_limit = other.time_limit.or(self.time_limit);
        self.gpus = other.gpus.or(self.gpus);
    }

    pub fn resolve(&self) -> Resources {
        Resources {
            threads: self.threads.unwrap_or(1),
            memory_mb: self.memory_mb,
            time_limit: self.time_limit,
            gpus: self.gpus.unwrap_or(0),
        }
    }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Resources {
    pub threads: u32,
    pub memory_mb: Option<u64>,
    #[serde(with = "optional_secs")]
    pub time_limit: Option<Duration>,
    pub gpus: u32,
}

/// Durations as seconds in JSON (plan output, Slurm task specs).
mod optional_secs {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;

    pub fn serialize<S: Serializer>(d: &Option<Duration>, s: S) -> Result<S::Ok, S::Error> {
        match d {
            Some(d) => s.serialize_some(&d.as_secs_f64()),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Duration>, D::Error> {
        let secs = Option::<f64>::deserialize(d)?;
        secs.map(|s| Duration::try_from_secs_f64(s).map_err(serde::de::Error::custom))
            .transpose()
    }
}

mod secs {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;

    pub fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        Duration::try_from_secs_f64(f64::deserialize(d)?).map_err(serde::de::Error::custom)
    }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RetryPolicy {
    /// Retries after the first failed attempt.
    pub retries: u32,
    /// Wait before each retry.
    #[serde(with = "secs")]
    pub backoff: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        RetryPolicy {
            retries: 2,
            backoff: Duration::from_secs(1),
        }
    }
}

/// What runs a job: the project's Python workers, or any argv that speaks the
/// worker protocol (the path of `job.json` is appended).
#[derive(Debug, Clone, PartialEq)]
pub enum Worker {
    Default,
    Command(Vec<String>),
}

/// The directory paths in a custom worker command are resolved against.
impl Experiment {
    pub fn base_dir(&self) -> PathBuf {
        self.path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."))
    }
}

/// The file as text, reading no more than [`yaml::MAX_BYTES`] of it; a
/// byte that is not UTF-8 is named by its position.
pub fn read_text(path: &Path, what: &str) -> Result<String, (Option<Pos>, String)> {
    use std::io::Read;
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(yaml::MAX_BYTES as u64 + 1).read_to_end(&mut bytes))
        .map_err(|e| (None, format!("cannot read the {what}: {e}")))?;
    if bytes.len() > yaml::MAX_BYTES {
        return Err((
            Some(position_of(&bytes[..yaml::MAX_BYTES])),
            format!(
                "the {what} is larger than {} bytes (this is the first byte past them); such files are a few KiB",
                yaml::MAX_BYTES
            ),
        ));
    }
    String::from_utf8(bytes).map_err(|e| {
        (
            Some(position_of(&e.as_bytes()[..e.utf8_error().valid_up_to()])),
            "this byte is not UTF-8: save the file as UTF-8".to_string(),
        )
    })
}

/// The line and column (in characters) of the byte just after `before`.
fn position_of(before: &[u8]) -> Pos {
    let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let col = 1 + String::from_utf8_lossy(&before[line_start..])
        .chars()
        .count();
    Pos { line, col }
}

/// Reads, overrides and validates an experiment file.
///
/// `catalog` is consulted only when the file uses the default worker: then
/// environment, method and stage names must be ones the workers implement.
pub fn load(
    path: &Path,
    sets: &[String],
    catalog: impl FnOnce() -> Result<Catalog, String>,
) -> Result<Experiment, ConfigErrors> {
    let source = path.display().to_string();
    let text = read_text(path, "experiment file").map_err(|(pos, message)| {
        ConfigErrors(vec![ConfigError {
            source: source.clone(),
            pos,
            key: String::new(),
            message,
            hint: None,
        }])
    })?;
    let mut root = yaml::parse(&text).map_err(|e| {
        ConfigErrors(vec![ConfigError {
            source: source.clone(),
            pos: Some(e.pos),
            key: String::new(),
            message: format!("invalid YAML: {}", e.message),
            hint: None,
        }])
    })?;
    let mut reader = Reader::new(&source);
    let mut param_sets = Params::new();
    let mut param_patches = Vec::new();
    for (i, set) in sets.iter().enumerate() {
        let result = match set.split_once('=') {
            // A parameter wins over every layer of the file (docs/guide.md:
            // params < stage < env < method < overrides < --set).
            Some((key, value)) if key.starts_with("params.") => param_set(key, value, set, i + 1)
                .map(|patch| {
                    crate::plan::merge(&mut param_sets, &patch);
                    param_patches.push((i + 1, patch));
                }),
            _ => apply_set(&mut root, set, i + 1),
        };
        if let Err(e) = result {
            reader.errors.push(e);
        }
    }
    let experiment = reader.experiment(&root, path, text, sets).map(|mut e| {
        e.param_sets = param_sets;
        e.param_patches = param_patches;
        e
    });
    // A `worker` key that did not parse (e.g. an empty command) is its own
    // error: the file meant a worker of its own, so the default workers'
    // names are not its business.
    if let Some(exp) = &experiment
        && exp.worker == Worker::Default
        && root.get("worker").is_none()
    {
        match catalog() {
            Ok(catalog) => reader.check_catalog(exp, &root, &catalog),
            Err(message) => reader.errors.push(ConfigError {
                source: source.clone(),
                pos: None,
                key: String::new(),
                message,
                hint: Some(
                    "set SWEEP_HOME to the sweep checkout, or give `worker: {command: [...]}`"
                        .into(),
                ),
            }),
        }
    }
    match (experiment, reader.errors.is_empty()) {
        (Some(exp), true) => Ok(exp),
        _ => {
            // In the file's order, as a compiler's: a typo's own error comes
            // before what it breaks further down. The command line's and the
            // whole file's (no position) first.
            reader
                .errors
                .sort_by_key(|e| e.pos.map(|p| (p.line, p.col)));
            Err(ConfigErrors(reader.errors))
        }
    }
}

/// A `--set` value that is not YAML, with where in the value it broke: a
/// command line has no file position, but the value's own column has.
fn invalid_value(e: &yaml::SyntaxError, value: &str) -> String {
    let lines = value.lines().count();
    let at = match e.pos {
        Pos { line: 0, .. } => String::new(),
        // The parser places an unclosed bracket past the text (and an
        // unclosed quote at its opening).
        Pos { line, .. } if line > lines => " (at its end)".into(),
        Pos { col, .. } if lines == 1 => format!(" (column {col})"),
        Pos { line, col } => format!(" (line {line}, column {col})"),
    };
    format!("invalid value{at}: {}", e.message)
}

/// `--set params.a.b=VALUE` as a patch `{a: {b: VALUE}}`.
fn param_set(key: &str, value: &str, set: &str, index: usize) -> Result<Params, ConfigError> {
    let error = |message: String| ConfigError {
        source: format!("--set #{index} ({set})"),
        pos: None,
        key: key.to_string(),
        message,
        hint: None,
    };
    let parts: Vec<&str> = key.split('.').skip(1).collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(error("empty key segment".into()));
    }
    let node = yaml::parse_value(value, Pos { line: 0, col: 0 })
        .map_err(|e| error(invalid_value(&e, value)))?;
    let mut value = to_json(&node).map_err(|(_, m)| error(m))?;
    for part in parts.iter().rev() {
        let mut map = Params::new();
        map.insert(part.to_string(), value);
        value = Json::Object(map);
    }
    match value {
        Json::Object(map) => Ok(map),
        _ => Err(error("name a parameter: params.NAME=VALUE".into())),
    }
}

/// Applies `a.b.c=value` to the tree before validation, so overrides are
/// checked exactly like the file itself.
fn apply_set(root: &mut Node, set: &str, index: usize) -> Result<(), ConfigError> {
    let error = |message: String, hint: Option<String>| ConfigError {
        source: format!("--set #{index} ({set})"),
        pos: None,
        key: set.split('=').next().unwrap_or("").to_string(),
        message,
        hint,
    };
    let Some((key, value)) = set.split_once('=') else {
        return Err(error(
            "expected KEY=VALUE".into(),
            Some("for example --set params.sac.total_steps=1000".into()),
        ));
    };
    let pos = Pos { line: 0, col: 0 };
    let value = yaml::parse_value(value, pos).map_err(|e| error(invalid_value(&e, value), None))?;
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(error("empty key segment".into(), None));
    }
    let mut node = root;
    if node.value == Value::Null {
        node.value = Value::Map(Vec::new());
    }
    for (i, part) in parts.iter().enumerate() {
        let Value::Map(entries) = &mut node.value else {
            return Err(error(
                format!("`{}` is not a mapping", parts[..i].join(".")),
                None,
            ));
        };
        let idx = match entries.iter().position(|(k, _)| k.name == *part) {
            Some(idx) => idx,
            None => {
                let fill = Value::Map(Vec::new());
                entries.push((
                    Key {
                        name: part.to_string(),
                        pos,
                    },
                    Node::new(fill, pos),
                ));
                entries.len() - 1
            }
        };
        // The key the set writes is the set's, even where the file had
        // it: what it holds comes from the command line (line 0).
        if i + 1 == parts.len() {
            entries[idx].0.pos = pos;
        }
        node = &mut entries[idx].1;
    }
    *node = value;
    Ok(())
}

/// Converts the tree to typed config, collecting errors instead of stopping
/// at the first.
struct Reader<'s> {
    source: &'s str,
    errors: Vec<ConfigError>,
}

const TOP_KEYS: &[&str] = &[
    "name",
    "description",
    "seeds",
    "envs",
    "methods",
    "params",
    "stages",
    "overrides",
    "exclude",
    "resources",
    "retry",
    "worker",
];

impl<'s> Reader<'s> {
    fn new(source: &'s str) -> Self {
        Reader {
            source,
            errors: Vec::new(),
        }
    }

    fn err(&mut self, pos: Pos, key: &str, message: impl Into<String>, hint: Option<String>) {
        // Positions of `--set` values are line 0: report them as such.
        let (source, pos) = if pos.line == 0 {
            ("--set".to_string(), None)
        } else {
            (self.source.to_string(), Some(pos))
        };
        self.errors.push(ConfigError {
            source,
            pos,
            key: key.to_string(),
            message: message.into(),
            hint,
        });
    }

    fn expected(&mut self, node: &Node, key: &str, what: &str) {
        self.err(
            node.pos,
            key,
            format!("expected {what}, found {}", node.type_name()),
            None,
        );
    }

    /// The entries of a mapping, with unknown keys reported.
    fn map<'n>(
        &mut self,
        node: &'n Node,
        key: &str,
        allowed: &[&str],
    ) -> Option<&'n [(Key, Node)]> {
        let Value::Map(entries) = &node.value else {
            self.expected(node, key, "a mapping");
            return None;
        };
        for (k, _) in entries {
            if !allowed.contains(&k.name.as_str()) {
                let hint = did_you_mean(&k.name, allowed.iter().copied())
                    .map(|s| format!("did you mean `{s}`?"))
                    .or_else(|| Some(format!("known keys: {}", allowed.join(", "))));
                self.err(k.pos, &join(key, &k.name), "unknown key", hint);
            }
        }
        Some(entries)
    }

    fn string(&mut self, node: &Node, key: &str) -> Option<String> {
        match &node.value {
            Value::Str(s) => Some(s.clone()),
            _ => {
                self.expected(node, key, "a string");
                None
            }
        }
    }

    /// A name used in paths and job ids: letters, digits, `_` and `-`.
    fn name(&mut self, node: &Node, key: &str) -> Option<String> {
        let s = self.string(node, key)?;
        if let Err(problem) = check_name(&s) {
            self.err(node.pos, key, problem, None);
            return None;
        }
        Some(s)
    }

    fn uint(&mut self, node: &Node, key: &str) -> Option<u64> {
        match node.value {
            Value::Int(i) if i >= 0 => Some(i as u64),
            Value::Int(_) => {
                self.err(node.pos, key, "must not be negative", None);
                None
            }
            // An integer too long for i64 reads as a float.
            Value::Float(f) if f.fract() == 0.0 && f.abs() >= 9.2e18 => {
                self.err(node.pos, key, "is too large for a 64-bit integer", None);
                None
            }
            _ => {
                self.expected(node, key, "a non-negative integer");
                None
            }
        }
    }

    fn list<'n>(&mut self, node: &'n Node, key: &str) -> Option<&'n [Node]> {
        match &node.value {
            Value::Seq(items) => Some(items),
            _ => {
                self.expected(node, key, "a list");
                None
            }
        }
    }

    /// A list of strings, or a single string standing for a list of one.
    fn names(&mut self, node: &Node, key: &str) -> Vec<String> {
        match &node.value {
            Value::Str(_) => self.name(node, key).into_iter().collect(),
            Value::Seq(items) => items
                .iter()
                .enumerate()
                .filter_map(|(i, n)| self.name(n, &format!("{key}[{i}]")))
                .collect(),
            _ => {
                self.expected(node, key, "a name or a list of names");
                Vec::new()
            }
        }
    }

    fn params(&mut self, node: &Node, key: &str) -> Params {
        self.param_names(node, key);
        match to_json(node) {
            Ok(Json::Object(map)) => map,
            Ok(Json::Null) => Params::new(),
            Ok(_) => {
                self.expected(node, key, "a mapping of parameters");
                Params::new()
            }
            Err((pos, message)) => {
                self.err(pos, key, message, None);
                Params::new()
            }
        }
    }

    /// A parameter's name may not hold `.` or `[`: they are how `--set`,
    /// `--explain` and every message address a nested key or an element.
    fn param_names(&mut self, node: &Node, key: &str) {
        let Value::Map(entries) = &node.value else {
            return;
        };
        for (k, v) in entries {
            let at = format!("{key}.{}", k.name);
            if k.name.contains(['.', '[']) {
                self.err(
                    k.pos,
                    &at,
                    format!("the parameter name `{}` holds `.` or `[`, which address nested keys and list elements", k.name),
                    None,
                );
            } else {
                self.param_names(v, &at);
            }
        }
    }

    fn experiment(
        &mut self,
        root: &Node,
        path: &Path,
        text: String,
        sets: &[String],
    ) -> Option<Experiment> {
        if root.value == Value::Null {
            self.err(root.pos, "", "the experiment file is empty", None);
            return None;
        }
        let entries = self.map(root, "", TOP_KEYS)?;
        let get = |k: &str| {
            entries
                .iter()
                .find(|(key, _)| key.name == k)
                .map(|(_, v)| v)
        };

        let name = match get("name") {
            Some(n) => self.name(n, "name"),
            None => {
                self.err(
                    root.pos,
                    "name",
                    "missing; every experiment needs a name (it names the store directory)",
                    None,
                );
                None
            }
        };
        let description = get("description").and_then(|n| self.string(n, "description"));
        let seeds = match get("seeds") {
            Some(n) => self.seeds(n),
            None => vec![0],
        };
        let envs = self.entries(get("envs"), "envs", root.pos);
        let methods = self.entries(get("methods"), "methods", root.pos);
        let params = get("params")
            .map(|n| self.params(n, "params"))
            .unwrap_or_default();
        let resources = get("resources")
            .map(|n| self.resources(n, "resources"))
            .unwrap_or_default();
        let retry = get("retry").map(|n| self.retry(n)).unwrap_or_default();
        let stages = match get("stages") {
            Some(n) => self.stages(n),
            None => vec![Stage {
                name: "train".into(),
                over: Axis::ALL.to_vec(),
                needs: Vec::new(),
                methods: None,
                seed: 0,
                share: false,
                params: Params::new(),
                resources: ResourcesPatch::default(),
            }],
        };
        let overrides = get("overrides")
            .map(|n| self.overrides(n))
            .unwrap_or_default();
        let exclude = get("exclude").map(|n| self.excludes(n)).unwrap_or_default();
        let worker = get("worker")
            .map(|n| self.worker(n))
            .unwrap_or(Worker::Default);

        let exp = Experiment {
            name: name?,
            description,
            path: path.to_path_buf(),
            text,
            tree: root.clone(),
            sets: sets.to_vec(),
            param_sets: Params::new(),
            param_patches: Vec::new(),
            seeds,
            envs,
            methods,
            params,
            resources,
            retry,
            stages,
            overrides,
            exclude,
            worker,
        };
        let jobs = job_count(&exp);
        if jobs > MAX_JOBS {
            let (pos, key) = match get("seeds") {
                Some(n) => (n.pos, "seeds"),
                None => (root.pos, ""),
            };
            self.err(
                pos,
                key,
                format!(
                    "the plan would hold {jobs} jobs, more than the {MAX_JOBS} a plan may hold (seeds x envs x methods, summed over the stages)"
                ),
                Some("split the experiment into several files, or use fewer seeds".into()),
            );
            return None;
        }
        self.check_references(&exp, root);
        self.check_excludes(&exp, root);
        Some(exp)
    }

    fn seeds(&mut self, node: &Node) -> Vec<u64> {
        let errors_before = self.errors.len();
        let seeds: Vec<u64> = match &node.value {
            Value::Seq(items) => items
                .iter()
                .enumerate()
                .filter_map(|(i, n)| self.uint(n, &format!("seeds[{i}]")))
                .collect(),
            Value::Map(_) => {
                let Some(entries) = self.map(node, "seeds", &["count", "start"]) else {
                    return Vec::new();
                };
                let (mut count, mut start, mut given) = (None, Some(0), false);
                for (k, v) in entries {
                    match k.name.as_str() {
                        "count" => {
                            given = true;
                            count = self.uint(v, "seeds.count");
                            if count.is_some_and(|c| c > MAX_SEEDS) {
                                self.err(
                                    v.pos,
                                    "seeds.count",
                                    format!(
                                        "{} seeds is more than the {MAX_SEEDS} a plan may hold",
                                        count.unwrap_or(0)
                                    ),
                                    None,
                                );
                                count = None;
                            }
                        }
                        "start" => start = self.uint(v, "seeds.start"),
                        _ => {}
                    }
                }
                match (count, start) {
                    (Some(count), Some(start)) if start.checked_add(count).is_some() => {
                        (start..start + count).collect()
                    }
                    (Some(_), Some(_)) => {
                        self.err(
                            node.pos,
                            "seeds.start",
                            "start + count overflows a 64-bit seed",
                            None,
                        );
                        return Vec::new();
                    }
                    _ => {
                        // Each wrong value already has its own message.
                        if !given {
                            self.err(node.pos, "seeds.count", "missing", None);
                        }
                        return Vec::new();
                    }
                }
            }
            Value::Int(n) if *n >= 0 => {
                // `seeds: 5` reads as five seeds to some and as seed 5 to
                // others: say both ways to write it (a count of 0 is none).
                let count = format!("`seeds: {{count: {n}}}` runs {n} seeds from 0; ");
                self.err(
                    node.pos,
                    "seeds",
                    "expected a list of seeds or {count, start}, found an integer",
                    Some(format!(
                        "{}`seeds: [{n}]` runs seed {n}",
                        if *n > 0 { count.as_str() } else { "" }
                    )),
                );
                return Vec::new();
            }
            _ => {
                self.expected(node, "seeds", "a list of seeds or {count, start}");
                return Vec::new();
            }
        };
        if seeds.is_empty() && self.errors.len() == errors_before {
            self.err(node.pos, "seeds", "no seeds: the grid is empty", None);
        }
        let mut seen = std::collections::BTreeSet::new();
        for s in &seeds {
            if !seen.insert(*s) {
                self.err(node.pos, "seeds", format!("seed {s} is listed twice"), None);
            }
        }
        seeds
    }

    /// `envs` / `methods`: a list of names or a mapping name -> options.
    fn entries(&mut self, node: Option<&Node>, key: &str, root: Pos) -> Vec<Entry> {
        let Some(node) = node else {
            self.err(
                root,
                key,
                format!("missing; list at least one of the {key} to run"),
                None,
            );
            return Vec::new();
        };
        let mut out: Vec<(Entry, Pos)> = Vec::new();
        match &node.value {
            Value::Seq(items) => {
                for (i, item) in items.iter().enumerate() {
                    if let Some(name) = self.name(item, &format!("{key}[{i}]")) {
                        out.push((Entry::named(name), item.pos));
                    }
                }
            }
            Value::Map(items) => {
                for (k, v) in items {
                    let path = join(key, &k.name);
                    if let Err(problem) = check_name(&k.name) {
                        self.err(k.pos, &path, problem, None);
                        continue;
                    }
                    let mut entry = Entry::named(k.name.clone());
                    if v.value != Value::Null
                        && let Some(fields) = self.map(v, &path, &["use", "params", "resources"])
                    {
                        for (fk, fv) in fields {
                            match fk.name.as_str() {
                                "use" => entry.uses = self.name(fv, &join(&path, "use")),
                                "params" => entry.params = self.params(fv, &join(&path, "params")),
                                "resources" => {
                                    entry.resources = self.resources(fv, &join(&path, "resources"))
                                }
                                _ => {}
                            }
                        }
                    }
                    out.push((entry, k.pos));
                }
            }
            _ => self.expected(node, key, "a list of names or a mapping of name to options"),
        }
        if out.is_empty() && matches!(node.value, Value::Seq(_) | Value::Map(_)) {
            self.err(node.pos, key, format!("no {key}: the grid is empty"), None);
        }
        for (i, (entry, pos)) in out.iter().enumerate() {
            if out[..i].iter().any(|(e, _)| e.name == entry.name) {
                self.err(*pos, key, format!("`{}` is listed twice", entry.name), None);
            }
        }
        out.into_iter().map(|(e, _)| e).collect()
    }

    fn resources(&mut self, node: &Node, key: &str) -> ResourcesPatch {
        let mut r = ResourcesPatch::default();
        let Some(entries) = self.map(node, key, &["threads", "memory", "time_limit", "gpus"])
        else {
            return r;
        };
        for (k, v) in entries {
            let path = join(key, &k.name);
            match k.name.as_str() {
                "threads" => match self.uint(v, &path) {
                    Some(0) => self.err(v.pos, &path, "must be at least 1", None),
                    Some(n) => r.threads = Some(n as u32),
                    None => {}
                },
                "gpus" => r.gpus = self.uint(v, &path).map(|n| n as u32),
                "memory" => match parse_memory(v) {
                    Ok(mb) => r.memory_mb = Some(mb),
                    Err(m) => self.err(
                        v.pos,
                        &path,
                        m,
                        Some("for example 4G, 512M or 2048 (megabytes)".into()),
                    ),
                },
                "time_limit" => match parse_duration(v) {
                    Ok(d) => r.time_limit = Some(d),
                    Err(m) => self.err(v.pos, &path, m, Some(DURATION_HINT.into())),
                },
                _ => {}
            }
        }
        r
    }

    fn retry(&mut self, node: &Node) -> RetryPolicy {
        let mut policy = RetryPolicy::default();
        let Some(entries) = self.map(node, "retry", &["retries", "backoff"]) else {
            return policy;
        };
        for (k, v) in entries {
            let path = join("retry", &k.name);
            match k.name.as_str() {
                "retries" => {
                    policy.retries = self.uint(v, &path).unwrap_or(policy.retries as u64) as u32
                }
                "backoff" => match parse_duration(v) {
                    Ok(d) => policy.backoff = d,
                    Err(m) => self.err(v.pos, &path, m, Some(DURATION_HINT.into())),
                },
                _ => {}
            }
        }
        policy
    }

    fn stages(&mut self, node: &Node) -> Vec<Stage> {
        let Some(items) = self.list(node, "stages") else {
            return Vec::new();
        };
        if items.is_empty() {
            self.err(node.pos, "stages", "no stages: the grid is empty", None);
        }
        let mut stages: Vec<Stage> = Vec::new();
        for (i, item) in items.iter().enumerate() {
            let key = format!("stages[{i}]");
            let Some(fields) = self.map(
                item,
                &key,
                &[
                    "name",
                    "over",
                    "needs",
                    "methods",
                    "seed",
                    "share",
                    "params",
                    "resources",
                ],
            ) else {
                continue;
            };
            let mut stage = Stage {
                name: String::new(),
                over: Axis::ALL.to_vec(),
                needs: Vec::new(),
                methods: None,
                seed: 0,
                share: false,
                params: Params::new(),
                resources: ResourcesPatch::default(),
            };
            let mut named = false;
            for (k, v) in fields {
                let path = join(&key, &k.name);
                match k.name.as_str() {
                    "name" => {
                        if let Some(n) = self.name(v, &path) {
                            if stages.iter().any(|s| s.name == n) {
                                self.err(
                                    v.pos,
                                    &path,
                                    format!("stage `{n}` is defined twice"),
                                    None,
                                );
                            }
                            stage.name = n;
                            named = true;
                        }
                    }
                    "over" => {
                        let names = self.names(v, &path);
                        let mut over = Vec::new();
                        for n in names {
                            match Axis::ALL.iter().find(|a| a.name() == n) {
                                Some(a) if !over.contains(a) => over.push(*a),
                                Some(_) => {
                                    self.err(v.pos, &path, format!("`{n}` is listed twice"), None)
                                }
                                None => {
                                    let hint = did_you_mean(&n, Axis::ALL.iter().map(|a| a.name()))
                                        .map(|s| format!("did you mean `{s}`?"))
                                        .or(Some(
                                            "a stage is over any of: env, method, seed".into(),
                                        ));
                                    self.err(v.pos, &path, format!("unknown axis `{n}`"), hint);
                                }
                            }
                        }
                        over.sort();
                        stage.over = over;
                    }
                    "needs" => stage.needs = self.names(v, &path),
                    "methods" => stage.methods = Some(self.names(v, &path)),
                    "seed" => stage.seed = self.uint(v, &path).unwrap_or(0),
                    "share" => match v.value {
                        Value::Bool(b) => stage.share = b,
                        _ => self.expected(v, &path, "true or false"),
                    },
                    "params" => stage.params = self.params(v, &path),
                    "resources" => stage.resources = self.resources(v, &path),
                    _ => {}
                }
            }
            if !named && !fields.iter().any(|(k, _)| k.name == "name") {
                self.err(
                    item.pos,
                    &join(&key, "name"),
                    "missing; every stage needs a name",
                    None,
                );
            }
            stages.push(stage);
        }
        stages
    }

    fn overrides(&mut self, node: &Node) -> Vec<Override> {
        let Some(items) = self.list(node, "overrides") else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for (i, item) in items.iter().enumerate() {
            let key = format!("overrides[{i}]");
            let Some(fields) = self.map(item, &key, &["when", "params", "resources"]) else {
                continue;
            };
            let mut o = Override {
                when: Matcher::default(),
                params: Params::new(),
                resources: ResourcesPatch::default(),
            };
            for (k, v) in fields {
                let path = join(&key, &k.name);
                match k.name.as_str() {
                    "when" => o.when = self.matcher(v, &path),
                    "params" => o.params = self.params(v, &path),
                    "resources" => o.resources = self.resources(v, &path),
                    _ => {}
                }
            }
            if !fields.iter().any(|(k, _)| k.name == "when") {
                self.err(
                    item.pos,
                    &join(&key, "when"),
                    "missing; say which jobs the override is for",
                    Some("for example when: {env: hopper}".into()),
                );
            }
            out.push(o);
        }
        out
    }

    /// `{stage, env, method, seed}`, each a name or a list (seeds numbers).
    fn matcher(&mut self, node: &Node, path: &str) -> Matcher {
        let mut m = Matcher::default();
        let Some(conds) = self.map(node, path, &["stage", "env", "method", "seed"]) else {
            return m;
        };
        for (ck, cv) in conds {
            let cpath = join(path, &ck.name);
            match ck.name.as_str() {
                "stage" => m.stages = self.names(cv, &cpath),
                "env" => m.envs = self.names(cv, &cpath),
                "method" => m.methods = self.names(cv, &cpath),
                "seed" => {
                    m.seeds = match &cv.value {
                        Value::Seq(items) => {
                            items.iter().filter_map(|n| self.uint(n, &cpath)).collect()
                        }
                        _ => self.uint(cv, &cpath).into_iter().collect(),
                    }
                }
                _ => {}
            }
        }
        m
    }

    /// `exclude:` — the combinations of the axes not to run (e.g. a human
    /// participant who rated only one of the tasks).
    fn excludes(&mut self, node: &Node) -> Vec<Matcher> {
        let Some(items) = self.list(node, "exclude") else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for (i, item) in items.iter().enumerate() {
            let key = format!("exclude[{i}]");
            let m = self.matcher(item, &key);
            if m == Matcher::default() && matches!(item.value, Value::Map(_)) {
                self.err(
                    item.pos,
                    &key,
                    "empty: it would drop every job",
                    Some("name what to leave out, e.g. {env: hopper, method: r4-p8}".into()),
                );
            }
            out.push(m);
        }
        out
    }

    fn worker(&mut self, node: &Node) -> Worker {
        let Some(fields) = self.map(node, "worker", &["command"]) else {
            return Worker::Default;
        };
        let Some((_, cmd)) = fields.iter().find(|(k, _)| k.name == "command") else {
            self.err(node.pos, "worker.command", "missing", None);
            return Worker::Default;
        };
        let Some(items) = self.list(cmd, "worker.command") else {
            return Worker::Default;
        };
        let argv: Vec<String> = items
            .iter()
            .enumerate()
            .filter_map(|(i, n)| match &n.value {
                Value::Str(s) => Some(s.clone()),
                Value::Int(i) => Some(i.to_string()),
                Value::Float(f) => Some(f.to_string()),
                _ => {
                    self.expected(n, &format!("worker.command[{i}]"), "a string");
                    None
                }
            })
            .collect();
        if argv.is_empty() {
            self.err(
                cmd.pos,
                "worker.command",
                "is empty; give the program and its arguments",
                None,
            );
            return Worker::Default;
        }
        Worker::Command(argv)
    }

    /// Names used in `needs`, `methods`, and overrides must exist.
    fn check_references(&mut self, exp: &Experiment, root: &Node) {
        let pos_of = |path: &[&str]| -> Pos {
            let mut node = root;
            for p in path {
                match node.get(p) {
                    Some(n) => node = n,
                    None => break,
                }
            }
            node.pos
        };
        let stage_names: Vec<&str> = exp.stages.iter().map(|s| s.name.as_str()).collect();
        let method_names: Vec<&str> = exp.methods.iter().map(|m| m.name.as_str()).collect();
        let stages_pos = pos_of(&["stages"]);
        for (i, stage) in exp.stages.iter().enumerate() {
            for need in &stage.needs {
                if need == &stage.name {
                    self.err(
                        stage_pos(root, i, "needs"),
                        &format!("stages[{i}].needs"),
                        format!("stage `{need}` needs itself"),
                        None,
                    );
                } else if !stage_names.contains(&need.as_str()) {
                    let hint = did_you_mean(need, stage_names.iter().copied())
                        .map(|s| format!("did you mean `{s}`?"));
                    self.err(
                        stage_pos(root, i, "needs"),
                        &format!("stages[{i}].needs"),
                        format!("unknown stage `{need}`"),
                        hint,
                    );
                }
            }
            let written = root.get("stages").and_then(|l| l.at(i));
            for m in stage.methods.iter().flatten() {
                if !method_names.contains(&m.as_str()) {
                    let is = |v: &Value| matches!(v, Value::Str(s) if s == m);
                    let fallback = stage_pos(root, i, "methods");
                    let (pos, key) =
                        written_at(written, "methods", is, fallback, &format!("stages[{i}]"));
                    self.not_the_experiments(m, &method_names, "method", pos, &key);
                }
            }
            if stage.methods.as_ref().is_some_and(|m| m.is_empty()) {
                self.err(
                    stage_pos(root, i, "methods"),
                    &format!("stages[{i}].methods"),
                    "no methods: the stage is empty",
                    None,
                );
            }
        }
        // A method no stage runs is a name that never reaches a job: most
        // likely left out of a stage's `methods` by mistake, found only
        // when its rows are missing from the report. Not said where no
        // stage is over methods (a file that only collects datasets), nor
        // beside a stage's unknown name, the likelier typo.
        let over_methods = exp.stages.iter().any(|s| s.spans(Axis::Method));
        let unknown_named = exp.stages.iter().any(|s| {
            s.methods
                .iter()
                .flatten()
                .any(|m| !method_names.contains(&m.as_str()))
        });
        for (i, method) in exp.methods.iter().enumerate() {
            if over_methods && !unknown_named && !exp.stages.iter().any(|s| s.runs(&method.name)) {
                let key = match root.get("methods").map(|l| &l.value) {
                    Some(Value::Seq(_)) => format!("methods[{i}]"),
                    _ => format!("methods.{}", method.name),
                };
                self.err(
                    entry_pos(root, root.get("methods"), &method.name),
                    &key,
                    format!("method `{}` runs in no stage", method.name),
                    Some("list it in the `methods` of a stage over methods, or remove it".into()),
                );
            }
        }
        if let Some(cycle) = find_cycle(&exp.stages) {
            self.err(
                stages_pos,
                "stages",
                format!("the stages' needs form a cycle: {}", cycle.join(" -> ")),
                None,
            );
        }
        for (i, o) in exp.overrides.iter().enumerate() {
            let item = root.get("overrides").and_then(|l| l.at(i));
            let when = item.and_then(|n| n.get("when"));
            let pos = when.or(item).map_or(root.pos, |n| n.pos);
            self.check_matcher(&o.when, exp, when, pos, &format!("overrides[{i}].when"));
        }
    }

    /// The stages, envs, methods and seeds a `when` or an `exclude` names
    /// must be the experiment's. `node` is the matcher as written, for the
    /// position and key of each name (`pos` and `key` are the matcher's).
    fn check_matcher(
        &mut self,
        m: &Matcher,
        exp: &Experiment,
        node: Option<&Node>,
        pos: Pos,
        key: &str,
    ) {
        let stage_names: Vec<&str> = exp.stages.iter().map(|s| s.name.as_str()).collect();
        let env_names: Vec<&str> = exp.envs.iter().map(|e| e.name.as_str()).collect();
        let method_names: Vec<&str> = exp.methods.iter().map(|e| e.name.as_str()).collect();
        for (field, names, known) in [
            ("stage", &m.stages, &stage_names),
            ("env", &m.envs, &env_names),
            ("method", &m.methods, &method_names),
        ] {
            for name in names {
                if !known.contains(&name.as_str()) {
                    let is = |v: &Value| matches!(v, Value::Str(s) if s == name);
                    let (pos, key) = written_at(node, field, is, pos, key);
                    self.not_the_experiments(name, known, field, pos, &key);
                }
            }
        }
        for seed in &m.seeds {
            if !exp.seeds.contains(seed) {
                let is = |v: &Value| matches!(v, Value::Int(i) if u64::try_from(*i) == Ok(*seed));
                let (pos, key) = written_at(node, "seed", is, pos, key);
                self.err(
                    pos,
                    &key,
                    format!("seed {seed} is not among the experiment's seeds"),
                    None,
                );
            }
        }
    }

    /// Names in `exclude` must exist, and it may not drop what a kept stage
    /// needs: an excluded upstream job would leave its dependents without
    /// their input.
    fn check_excludes(&mut self, exp: &Experiment, root: &Node) {
        for (i, m) in exp.exclude.iter().enumerate() {
            let item = root.get("exclude").and_then(|l| l.at(i));
            let pos = item.map_or(root.pos, |n| n.pos);
            let key = format!("exclude[{i}]");
            self.check_matcher(m, exp, item, pos, &key);
            for needed in exp
                .stages
                .iter()
                .filter(|s| exp.stages.iter().any(|t| t.needs.contains(&s.name)))
            {
                if m.stages.is_empty() || m.stages.contains(&needed.name) {
                    // A needed stage's jobs have an env, method or seed only
                    // where the stage spans that axis.
                    let reaches = (m.envs.is_empty() || needed.spans(Axis::Env))
                        && (m.methods.is_empty() || needed.spans(Axis::Method))
                        && (m.seeds.is_empty() || needed.spans(Axis::Seed));
                    if reaches {
                        let by = exp
                            .stages
                            .iter()
                            .filter(|t| t.needs.contains(&needed.name))
                            .map(|t| format!("`{}`", t.name))
                            .collect::<Vec<_>>()
                            .join(", ");
                        self.err(
                            pos,
                            &key,
                            format!("drops jobs of stage `{}`, which {by} needs", needed.name),
                            Some(format!(
                                "exclude only jobs no stage needs: add `stage: {}` (or the last stage) to it",
                                exp.stages
                                    .iter()
                                    .rev()
                                    .find(|s| !exp.stages.iter().any(|t| t.needs.contains(&s.name)))
                                    .map(|s| s.name.as_str())
                                    .unwrap_or("train")
                            )),
                        );
                    }
                }
            }
        }
    }

    /// A matcher's name that is not one of the file's own `what`s. The hint
    /// lists them rather than guessing: when the typo is in the list itself
    /// (`methods: [rbrll]` against `when: {method: rbrl}`), the closest name
    /// would be the typo.
    fn not_the_experiments(&mut self, name: &str, known: &[&str], what: &str, pos: Pos, key: &str) {
        self.err(
            pos,
            key,
            format!("`{name}` is not one of the experiment's {what}s"),
            Some(format!("this experiment's {what}s: {}", known.join(", "))),
        );
    }

    /// With the default worker, names must be ones the workers implement.
    fn check_catalog(&mut self, exp: &Experiment, root: &Node, catalog: &Catalog) {
        let find = |list: Option<&Node>, name: &str| entry_pos(root, list, name);
        // A variant's problem is its `use:` value; a plain entry's, its name.
        let at = |list: &str, entry: &Entry| -> (Pos, String) {
            match &entry.uses {
                Some(_) => (
                    root.get(list)
                        .and_then(|l| l.get(&entry.name))
                        .and_then(|e| e.get("use"))
                        .map(|n| n.pos)
                        .unwrap_or(root.pos),
                    format!("{list}.{}.use", entry.name),
                ),
                None => (find(root.get(list), &entry.name), list.to_string()),
            }
        };
        for (i, env) in exp.envs.iter().enumerate() {
            let name = env.implementation();
            if !catalog.envs.iter().any(|e| e == name) {
                let hint = did_you_mean(name, catalog.envs.iter().map(String::as_str))
                    .map(|s| format!("did you mean `{s}`?"))
                    .or_else(|| Some(format!("the workers know: {}", catalog.envs.join(", "))));
                let (pos, key) = at("envs", env);
                let key = if env.uses.is_some() {
                    key
                } else {
                    format!("envs[{i}]")
                };
                self.err(pos, &key, format!("unknown environment `{name}`"), hint);
            }
        }
        for (i, method) in exp.methods.iter().enumerate() {
            let name = method.implementation();
            if !catalog.methods.iter().any(|m| m.name == name) {
                let hint = did_you_mean(name, catalog.methods.iter().map(|m| m.name.as_str()))
                    .map(|s| format!("did you mean `{s}`?"))
                    .or_else(|| {
                        Some(format!(
                            "the workers know: {}",
                            catalog.method_names().join(", ")
                        ))
                    });
                let (pos, key) = at("methods", method);
                let key = if method.uses.is_some() {
                    key
                } else {
                    format!("methods[{i}]")
                };
                self.err(pos, &key, format!("unknown method `{name}`"), hint);
            }
        }
        for (i, stage) in exp.stages.iter().enumerate() {
            let pos = stage_pos(root, i, "name");
            if !catalog.stages.iter().any(|s| s == &stage.name) {
                let hint = did_you_mean(&stage.name, catalog.stages.iter().map(String::as_str))
                    .map(|s| format!("did you mean `{s}`?"))
                    .or_else(|| {
                        Some(format!(
                            "the workers run the stages: {}",
                            catalog.stages.join(", ")
                        ))
                    });
                self.err(
                    pos,
                    &format!("stages[{i}].name"),
                    format!("unknown stage `{}`", stage.name),
                    hint,
                );
            }
        }
    }
}

/// Where a name of `node`'s `field` (one name or a list of them) is in the
/// file, and its key: the list entry `is` picks, else the field, else
/// `pos`; `key` is `node`'s.
fn written_at(
    node: Option<&Node>,
    field: &str,
    is: impl Fn(&Value) -> bool,
    pos: Pos,
    key: &str,
) -> (Pos, String) {
    let key = join(key, field);
    match node.and_then(|n| n.get(field)) {
        Some(Node {
            value: Value::Seq(items),
            ..
        }) => match items.iter().position(|n| is(&n.value)) {
            Some(j) => (items[j].pos, format!("{key}[{j}]")),
            None => (pos, key),
        },
        Some(n) => (n.pos, key),
        None => (pos, key),
    }
}

/// Where `name` is written in an `envs:`/`methods:` list or mapping (its
/// list item, or its key), else the list, else the file's start.
fn entry_pos(root: &Node, list: Option<&Node>, name: &str) -> Pos {
    let Some(list) = list else { return root.pos };
    match &list.value {
        Value::Seq(items) => items
            .iter()
            .find(|n| n.value == Value::Str(name.to_string()))
            .map(|n| n.pos)
            .unwrap_or(list.pos),
        Value::Map(entries) => entries
            .iter()
            .find(|(k, _)| k.name == name)
            .map(|(k, _)| k.pos)
            .unwrap_or(list.pos),
        _ => list.pos,
    }
}

/// Where `stages[i].field` is in the file: the field, else the stage, else
/// the list, else the document.
fn stage_pos(root: &Node, i: usize, field: &str) -> Pos {
    let Some(list) = root.get("stages") else {
        return root.pos;
    };
    let Value::Seq(items) = &list.value else {
        return list.pos;
    };
    match items.get(i) {
        Some(item) => item.get(field).map(|n| n.pos).unwrap_or(item.pos),
        None => list.pos,
    }
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// Names become directory names and job-id parts, so they must not be able
/// to leave the store or collide with id punctuation.
pub fn check_name(s: &str) -> Result<(), String> {
    if s.is_empty() {
        return Err("must not be empty".into());
    }
    if s.contains('/') || s.contains('\\') || s.contains("..") || s.starts_with('.') {
        return Err(format!(
            "`{s}` would escape the store directory; use letters, digits, `_` and `-`"
        ));
    }
    if !s
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(format!("`{s}` may hold only letters, digits, `_` and `-`"));
    }
    if s.len() > 64 {
        return Err(format!("`{s}` is longer than 64 characters"));
    }
    Ok(())
}

fn find_cycle(stages: &[Stage]) -> Option<Vec<String>> {
    fn visit<'a>(
        name: &'a str,
        stages: &'a [Stage],
        path: &mut Vec<&'a str>,
        done: &mut Vec<&'a str>,
    ) -> Option<Vec<String>> {
        if let Some(start) = path.iter().position(|p| *p == name) {
            let mut cycle: Vec<String> = path[start..].iter().map(|s| s.to_string()).collect();
            cycle.push(name.to_string());
            return Some(cycle);
        }
        if done.contains(&name) {
            return None;
        }
        path.push(name);
        if let Some(stage) = stages.iter().find(|s| s.name == name) {
            for need in &stage.needs {
                if need != name
                    && let Some(c) = visit(need, stages, path, done)
                {
                    return Some(c);
                }
            }
        }
        path.pop();
        done.push(name);
        None
    }
    let mut done = Vec::new();
    stages
        .iter()
        .find_map(|s| visit(&s.name, stages, &mut Vec::new(), &mut done))
}

fn to_json(node: &Node) -> Result<Json, (Pos, String)> {
    Ok(match &node.value {
        Value::Null => Json::Null,
        Value::Bool(b) => Json::Bool(*b),
        Value::Int(i) => Json::from(*i),
        Value::Float(f) => serde_json::Number::from_f64(*f).map(Json::Number).ok_or((
            node.pos,
            "NaN and infinity cannot be passed to workers".to_string(),
        ))?,
        Value::Str(s) => Json::String(s.clone()),
        Value::Seq(items) => Json::Array(items.iter().map(to_json).collect::<Result<_, _>>()?),
        Value::Map(entries) => Json::Object(
            entries
                .iter()
                .map(|(k, v)| Ok((k.name.clone(), to_json(v)?)))
                .collect::<Result<_, _>>()?,
        ),
    })
}

fn parse_memory(node: &Node) -> Result<u64, String> {
    // Bytes must fit a u64 for the cgroup limit (a larger size wrapped
    // round to a tiny limit there); 1 PiB is more than any node has.
    const MAX_MB: u64 = 1 << 30;
    let mb = parse_memory_mb(node)?;
    if mb > MAX_MB {
        return Err(format!(
            "{mb} MB is more memory than any machine has (at most {MAX_MB} MB, 1 PiB)"
        ));
    }
    Ok(mb)
}

fn parse_memory_mb(node: &Node) -> Result<u64, String> {
    match &node.value {
        Value::Int(mb) if *mb > 0 => Ok(*mb as u64),
        Value::Str(s) => {
            let s = s.trim();
            let split = s
                .find(|c: char| !c.is_ascii_digit() && c != '.')
                .unwrap_or(s.len());
            let (num, unit) = s.split_at(split);
            let num: f64 = num
                .parse()
                .map_err(|_| format!("cannot read `{s}` as a memory size"))?;
            let factor = match unit.trim().to_ascii_uppercase().as_str() {
                "" | "M" | "MB" | "MIB" => 1.0,
                "G" | "GB" | "GIB" => 1024.0,
                "T" | "TB" | "TIB" => 1024.0 * 1024.0,
                "K" | "KB" | "KIB" => 1.0 / 1024.0,
                other => return Err(format!("unknown memory unit `{other}`")),
            };
            let mb = (num * factor).ceil();
            if mb <= 0.0 {
                return Err("must be more than zero".into());
            }
            Ok(mb as u64)
        }
        _ => Err(format!(
            "expected a memory size, found {}",
            node.type_name()
        )),
    }
}

const DURATION_HINT: &str = "for example 90s, 30m, 2h or 1h30m";

/// Durations: plain seconds, or humantime strings such as `30m` or `1h30m`.
pub fn parse_duration(node: &Node) -> Result<Duration, String> {
    match &node.value {
        Value::Int(s) if *s >= 0 => Ok(Duration::from_secs(*s as u64)),
        Value::Float(s) if *s >= 0.0 && s.is_finite() => Ok(Duration::from_secs_f64(*s)),
        Value::Str(s) => humantime::parse_duration(s)
            .map_err(|e| format!("cannot read `{s}` as a duration: {e}")),
        _ => Err(format!("expected a duration, found {}", node.type_name())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_units() {
        let n = |s: &str| Node::new(Value::Str(s.into()), Pos::default());
        assert_eq!(parse_memory(&n("4G")), Ok(4096));
        assert_eq!(parse_memory(&n("512M")), Ok(512));
        assert_eq!(parse_memory(&n("1.5GB")), Ok(1536));
        assert!(parse_memory(&n("4Q")).is_err());
    }

    #[test]
    fn names_cannot_escape() {
        assert!(check_name("../etc").is_err());
        assert!(check_name("a/b").is_err());
        assert!(check_name(".hidden").is_err());
        assert!(check_name("half_cheetah-v5").is_ok());
    }

    #[test]
    fn set_overlays_nested_keys() {
        let mut root = yaml::parse("name: x\nparams: {a: 1}\n").unwrap();
        apply_set(&mut root, "params.b.c=1e-3", 1).unwrap();
        apply_set(&mut root, "params.a=[1, 2]", 2).unwrap();
        let params = to_json(root.get("params").unwrap()).unwrap();
        assert_eq!(params, serde_json::json!({"a": [1, 2], "b": {"c": 0.001}}));
        assert!(apply_set(&mut root, "params", 3).is_err());
    }

    #[test]
    fn matcher_empty_fields_match_all() {
        let m = Matcher {
            envs: vec!["hopper".into()],
            ..Default::default()
        };
        assert!(m.matches("train", Some("hopper"), Some("r4"), 3));
        assert!(!m.matches("train", Some("reacher"), Some("r4"), 3));
        assert!(!m.matches("collect", None, None, 0));
    }
}
