//! Every job's resolved parameters checked against its worker's schema
//! before anything runs.
//!
//! The workers export the dataclass each (stage, method) parses its params
//! into (`python_workers/sweep_workers/schema.py` → `catalog.json`'s
//! `params`). A key the worker does not know, a value of the wrong type,
//! outside a field's choices or outside its range (`Range` in the workers'
//! `params.py`) is an error here, at the position of the key
//! in the experiment file (or the `--set` that introduced it), instead of
//! a worker's exit 2 hours into a sweep. The rules are the workers'
//! `params.parse`: integers are not floats' superset in reverse (an int
//! field takes only integers, a float field any number), booleans are never
//! numbers, nested mappings merge field by field.

use std::collections::BTreeMap;

use serde::Deserialize;
use serde_json::Value as Json;

use super::yaml::{Node, Pos, Value};
use super::{ConfigError, ConfigErrors, Experiment, did_you_mean};
use crate::plan::Job;

/// One parameter of a job kind.
#[derive(Debug, Clone, Deserialize)]
pub struct Field {
    #[serde(rename = "type")]
    pub kind: Kind,
    /// The element type of a list.
    pub items: Option<Box<Field>>,
    /// The fields of a nested mapping.
    pub fields: Option<BTreeMap<String, Field>>,
    /// The only values allowed, if the worker names them.
    pub choices: Option<Vec<Json>>,
    /// The worker's default (absent for nested mappings).
    pub default: Option<Json>,
    /// The smallest number allowed (`Range` in `params.py`); with
    /// `min_open`, numbers above it only.
    pub min: Option<f64>,
    #[serde(default)]
    pub min_open: bool,
    /// The largest number allowed; with `max_open`, numbers below it only.
    pub max: Option<f64>,
    #[serde(default)]
    pub max_open: bool,
}

impl Field {
    /// Whether a number is in the field's range, and the range in words
    /// (as `Range.words` in `params.py` says it, so the plan and a worker
    /// run by hand word one error alike).
    fn admits(&self, x: f64) -> Result<(), String> {
        let above = self
            .min
            .is_none_or(|m| if self.min_open { x > m } else { x >= m });
        let below = self
            .max
            .is_none_or(|m| if self.max_open { x < m } else { x <= m });
        if above && below {
            return Ok(());
        }
        let low = self.min.map(|m| match self.min_open {
            true => format!("> {m}"),
            false => format!("at least {m}"),
        });
        let high = self.max.map(|m| match self.max_open {
            true => format!("< {m}"),
            false => format!("at most {m}"),
        });
        Err(match (self.min, self.max) {
            (Some(lo), Some(hi)) if !self.min_open && !self.max_open => {
                format!("between {lo} and {hi}")
            }
            _ => [low, high]
                .into_iter()
                .flatten()
                .collect::<Vec<_>>()
                .join(" and "),
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    Int,
    Float,
    Bool,
    Str,
    List,
    Object,
    Any,
}

/// The schemas by job kind: `collect`, `train/r4`, ….
pub type Schemas = BTreeMap<String, BTreeMap<String, Field>>;

/// The schema key of a job: its stage, and the implementation its method
/// runs (a variant's `use:`).
pub fn kind_of(stage: &str, worker_method: Option<&str>) -> String {
    match worker_method {
        Some(m) => format!("{stage}/{m}"),
        None => stage.to_string(),
    }
}

/// The message of a key the worker does not take (one place, as
/// `check_plan` tells this problem from the others by it).
const UNKNOWN: &str = "unknown parameter";

/// A problem with one parameter: its dotted path under `params`, what is
/// wrong, and a hint.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub path: Vec<String>,
    pub message: String,
    pub hint: Option<String>,
}

/// Checks `params` against `fields`.
pub fn check(
    params: &serde_json::Map<String, Json>,
    fields: &BTreeMap<String, Field>,
) -> Vec<Problem> {
    let mut out = Vec::new();
    check_map(params, fields, &mut Vec::new(), &mut out);
    out
}

fn check_map(
    params: &serde_json::Map<String, Json>,
    fields: &BTreeMap<String, Field>,
    path: &mut Vec<String>,
    out: &mut Vec<Problem>,
) {
    for (key, value) in params {
        path.push(key.clone());
        match fields.get(key) {
            None => out.push(Problem {
                path: path.clone(),
                message: UNKNOWN.into(),
                hint: nested_home(key, fields)
                    .or_else(|| {
                        did_you_mean(key, fields.keys().map(String::as_str))
                            .map(|s| format!("did you mean `{s}`?"))
                    })
                    .or_else(|| {
                        Some(format!(
                            "the worker knows: {}",
                            fields.keys().cloned().collect::<Vec<_>>().join(", ")
                        ))
                    }),
            }),
            Some(field) => check_value(value, field, path, out),
        }
        path.pop();
    }
}

/// Where `key` lives one level down, if a nested mapping here has a field
/// of exactly that name: a setting written at the wrong depth, such as a
/// SAC setting at the top of `params` in a file from before every stage
/// took them under `sac:`. An exact name one level down says more than a
/// near name at this level, so it is the hint when there is one.
fn nested_home(key: &str, fields: &BTreeMap<String, Field>) -> Option<String> {
    let homes: Vec<String> = fields
        .iter()
        .filter(|(_, f)| {
            f.fields
                .as_ref()
                .is_some_and(|inner| inner.contains_key(key))
        })
        .map(|(name, _)| format!("`{name}.{key}`"))
        .collect();
    (!homes.is_empty()).then(|| format!("did you mean {}?", homes.join(" or ")))
}

fn check_value(value: &Json, field: &Field, path: &mut Vec<String>, out: &mut Vec<Problem>) {
    let wrong = |expected: &str| Problem {
        path: path.clone(),
        message: format!("expected {expected}, found {}", describe(value)),
        hint: None,
    };
    match field.kind {
        Kind::Int if !(value.is_i64() || value.is_u64()) => out.push(wrong("an integer")),
        Kind::Float if !value.is_number() => out.push(wrong("a number")),
        Kind::Bool if !value.is_boolean() => out.push(wrong("true or false")),
        Kind::Str if !value.is_string() => out.push(wrong("a string")),
        Kind::List => match (value, &field.items) {
            (Json::Array(items), Some(inner)) => {
                for (i, item) in items.iter().enumerate() {
                    let last = path.pop().unwrap_or_default();
                    path.push(format!("{last}[{i}]"));
                    check_value(item, inner, path, out);
                    path.pop();
                    path.push(last);
                }
            }
            (Json::Array(_), None) => {}
            _ => out.push(wrong("a list")),
        },
        Kind::Object => match (value, &field.fields) {
            (Json::Object(map), Some(fields)) => check_map(map, fields, path, out),
            (Json::Object(_), None) => {}
            _ => out.push(wrong("a mapping")),
        },
        _ => {}
    }
    // Only a number of the right type is measured against the range: one
    // error a key.
    if matches!(field.kind, Kind::Int | Kind::Float)
        && out.last().is_none_or(|p| p.path != *path)
        && let Some(x) = value.as_f64()
        && let Err(range) = field.admits(x)
    {
        out.push(Problem {
            path: path.clone(),
            message: format!("{value} is out of range: must be {range}"),
            hint: None,
        });
    }
    if let Some(choices) = &field.choices {
        let fits = choices.iter().any(|c| c == value)
            || matches!(field.kind, Kind::Float)
                && choices.iter().any(|c| c.as_f64() == value.as_f64());
        if !fits && out.last().is_none_or(|p| p.path != *path) {
            let names: Vec<String> = choices
                .iter()
                .map(|c| c.as_str().map_or_else(|| c.to_string(), str::to_string))
                .collect();
            let given = value
                .as_str()
                .map_or_else(|| value.to_string(), str::to_string);
            out.push(Problem {
                path: path.clone(),
                message: format!("`{given}` is not one of: {}", names.join(", ")),
                hint: value
                    .as_str()
                    .and_then(|v| did_you_mean(v, names.iter().map(String::as_str)))
                    .map(|s| format!("did you mean `{s}`?")),
            });
        }
    }
}

fn describe(value: &Json) -> &'static str {
    match value {
        Json::Null => "null",
        Json::Bool(_) => "a boolean",
        Json::Number(n) if n.is_f64() => "a float",
        Json::Number(_) => "an integer",
        Json::String(_) => "a string",
        Json::Array(_) => "a list",
        Json::Object(_) => "a mapping",
    }
}

/// Every job of `jobs` checked against `schemas`; each problem reported
/// once per place that gave it to jobs — the layer that reached them, as
/// `sweep plan --explain` names it (a key two overrides set for two
/// methods is two places), or the `--set` — with the jobs it affects.
pub fn check_plan(exp: &Experiment, jobs: &[&Job], schemas: &Schemas) -> Result<(), ConfigErrors> {
    // (kind, path, message, place) → (hint, the jobs it reaches).
    type Found = BTreeMap<(String, Vec<String>, String, Place), (Option<String>, Vec<String>)>;
    let mut found = Found::new();
    // Jobs that differ only in seed or env share their params: check once.
    let mut checked: std::collections::HashMap<(String, String), Vec<Problem>> =
        std::collections::HashMap::new();
    for job in jobs {
        let kind = kind_of(&job.stage, job.worker_method.as_deref());
        let Some(fields) = schemas.get(&kind) else {
            continue;
        };
        let fingerprint = (kind.clone(), Json::Object(job.params.clone()).to_string());
        let problems = checked
            .entry(fingerprint)
            .or_insert_with(|| check(&job.params, fields));
        for p in problems.iter() {
            let place = place(exp, job, &p.path);
            found
                .entry((kind.clone(), p.path.clone(), p.message.clone(), place))
                .or_insert_with(|| (p.hint.clone(), Vec::new()))
                .1
                .push(job.id.clone());
        }
    }
    if found.is_empty() {
        return Ok(());
    }
    let errors = found
        .into_iter()
        .map(|((kind, path, message, place), (hint, reached))| {
            let hint = match path.as_slice() {
                [key] if message == UNKNOWN => taken_elsewhere(key, &kind, jobs, schemas).or(hint),
                _ => hint,
            };
            let (stage, method) = kind.split_once('/').unwrap_or((&kind, ""));
            let whose = if method.is_empty() {
                format!("stage `{stage}`")
            } else {
                format!("method `{method}` (stage `{stage}`)")
            };
            let of = if reached.len() == 1 {
                format!("job {}", reached[0])
            } else {
                format!("{} jobs, e.g. {}", reached.len(), reached[0])
            };
            ConfigError {
                source: place.source,
                pos: place.at.map(|(line, col)| Pos { line, col }),
                key: place.key,
                message: format!("{message} for {whose}, in {of}"),
                hint,
            }
        })
        .collect();
    Err(ConfigErrors(errors))
}

/// A top-level parameter one job kind does not take but others of the plan
/// do (`rater` for `collect`, taken by `r4` and `rbrl`): most often set for
/// every job where it was meant for some, as `--set params.…` and the
/// file's `params` do. The hint names who takes it and how to reach just
/// them.
fn taken_elsewhere(key: &str, kind: &str, jobs: &[&Job], schemas: &Schemas) -> Option<String> {
    let mut methods: Vec<&str> = Vec::new();
    let mut stages: Vec<&str> = Vec::new();
    for job in jobs {
        let other = kind_of(&job.stage, job.worker_method.as_deref());
        if other == kind || !schemas.get(&other).is_some_and(|f| f.contains_key(key)) {
            continue;
        }
        match &job.method {
            Some(m) if !methods.contains(&m.as_str()) => methods.push(m),
            Some(_) => {}
            None if !stages.contains(&job.stage.as_str()) => stages.push(&job.stage),
            None => {}
        }
    }
    let quoted = |what: &str, names: &[&str]| {
        let list: Vec<String> = names.iter().map(|n| format!("`{n}`")).collect();
        let plural = if names.len() > 1 { "s" } else { "" };
        format!("{what}{plural} {}", list.join(", "))
    };
    let when = |axis: &str, names: &[&str]| format!("`when: {{{axis}: [{}]}}`", names.join(", "));
    // One `when` matches all its axes at once, so jobs of methods and jobs
    // of a stage without methods need an override each.
    let (who, how) = match (methods.as_slice(), stages.as_slice()) {
        ([], []) => return None,
        (m, []) => (
            quoted("method", m),
            format!("an override with {}", when("method", m)),
        ),
        ([], st) => (
            quoted("stage", st),
            format!("an override with {}", when("stage", st)),
        ),
        (m, st) => (
            format!("{} and {}", quoted("method", m), quoted("stage", st)),
            format!(
                "overrides with {} and {}",
                when("method", m),
                when("stage", st)
            ),
        ),
    };
    Some(format!(
        "`{key}` is a parameter of {who} only; to give it just to them, set it in {how}"
    ))
}

/// Where a problem's parameter reached a job from, as the error prints it.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct Place {
    /// The file, or `--set #i (…)`.
    source: String,
    at: Option<(usize, usize)>,
    /// The key as the file (or the `--set`) spells it, down to the list
    /// element the problem names.
    key: String,
}

/// The place the parameter at `path` of `job` was last written, merging
/// as `plan::make_job` does: the file's layers, then the `--set params.…`
/// merged together (and within them, the one that wrote it). A layer's
/// line at line 0 is the `--set` outside `params` that wrote it there.
fn place(exp: &Experiment, job: &Job, path: &[String]) -> Place {
    let bare: Vec<String> = path
        .iter()
        .map(|p| p.split('[').next().unwrap_or(p).to_string())
        .collect();
    let full = path.join(".");
    let file = exp.path.display().to_string();
    let set_place = |i: usize, key: String| Place {
        source: format!("--set #{i} ({})", exp.sets[i - 1]),
        at: None,
        key,
    };
    let stack = crate::explain::stack(exp, job);
    let layers = stack.iter().map(|l| (Some(l), l.params));
    let sets = std::iter::once((None, &exp.param_sets));
    let Some(writer) = last_writer(layers.chain(sets), &bare) else {
        return Place {
            source: file,
            at: None,
            key: format!("params.{full}"),
        };
    };
    let Some(layer) = writer else {
        // The `--set params.…` merge into one another as into this layer.
        let patches = exp.param_patches.iter().map(|(i, p)| (*i, p));
        let key = format!("params.{full}");
        return match last_writer(patches, &bare) {
            Some(i) => set_place(i, key),
            None => Place {
                source: "--set".into(),
                at: None,
                key,
            },
        };
    };
    let key = format!("{}.{full}", layer.key());
    let pos = crate::explain::node_at(&exp.tree, &layer.steps).and_then(|n| descend(n, &bare));
    match pos {
        // A `--set` outside `params` wrote it into the layer: the last one
        // naming it, a mapping above it or a key under it (each replaces).
        Some(Pos { line: 0, .. }) => {
            let prefix = layer.steps.join(".");
            let set = exp
                .sets
                .iter()
                .enumerate()
                .rev()
                .find(|(_, s)| !s.starts_with("params.") && set_names(s, &prefix, &bare));
            match set {
                Some((i, _)) => set_place(i + 1, key),
                None => Place {
                    source: file,
                    at: None,
                    key,
                },
            }
        }
        pos => Place {
            source: file,
            at: pos.map(|p| (p.line, p.col)),
            key,
        },
    }
}

/// Of `layers` merged in order (`plan::merge`), the last that wrote the
/// value at `path`: an empty mapping merges nothing into a mapping, and a
/// value over a mapping above `path` removes what was written.
fn last_writer<'a, W>(
    layers: impl Iterator<Item = (W, &'a serde_json::Map<String, Json>)>,
    path: &[String],
) -> Option<W> {
    let (mut last, mut is_map) = (None, None);
    for (writer, params) in layers {
        match effect(params, path) {
            Effect::Untouched => {}
            Effect::Removed => (last, is_map) = (None, None),
            Effect::Wrote(value) => {
                let empty = value.as_object().is_some_and(|m| m.is_empty());
                if !(empty && is_map == Some(true)) {
                    last = Some(writer);
                }
                is_map = Some(value.is_object());
            }
        }
    }
    last
}

/// What merging one layer's params does to the value at `path`.
enum Effect<'a> {
    Untouched,
    /// A value replaces a mapping above `path`.
    Removed,
    Wrote(&'a Json),
}

fn effect<'a>(params: &'a serde_json::Map<String, Json>, path: &[String]) -> Effect<'a> {
    let Some((last, above)) = path.split_last() else {
        return Effect::Untouched;
    };
    let mut here = params;
    for part in above {
        match here.get(part) {
            None => return Effect::Untouched,
            Some(Json::Object(inner)) => here = inner,
            Some(_) => return Effect::Removed,
        }
    }
    here.get(last).map_or(Effect::Untouched, Effect::Wrote)
}

/// Whether `--set KEY=VALUE` writes the parameter at `prefix.path`: names
/// it, a mapping above it, or a key under it.
fn set_names(set: &str, prefix: &str, path: &[String]) -> bool {
    let key = set.split_once('=').map_or(set, |(k, _)| k);
    let full = format!("{prefix}.{}", path.join("."));
    full == key || full.starts_with(&format!("{key}.")) || key.starts_with(&format!("{full}."))
}

/// The position of the key at `path` under `node`, if it is there.
pub(crate) fn descend(node: &Node, path: &[String]) -> Option<Pos> {
    let (first, rest) = path.split_first()?;
    let Value::Map(entries) = &node.value else {
        return None;
    };
    let (key, value) = entries.iter().find(|(k, _)| k.name == *first)?;
    if rest.is_empty() {
        Some(key.pos)
    } else {
        descend(value, rest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn schema() -> BTreeMap<String, Field> {
        serde_json::from_value(serde_json::json!({
            "total_steps": {"type": "int", "default": 100},
            "sac": {"type": "object", "fields": {
                "learning_rate": {"type": "float", "default": 3e-4},
                "net_arch": {"type": "list", "items": {"type": "int"}, "default": [256, 256]},
            }},
            "kind": {"type": "str", "choices": ["uniform", "dynamic"], "default": "uniform"},
            "normalize": {"type": "bool", "default": true},
        }))
        .unwrap()
    }

    fn problems(params: serde_json::Value) -> Vec<(String, String, Option<String>)> {
        check(params.as_object().unwrap(), &schema())
            .into_iter()
            .map(|p| (p.path.join("."), p.message, p.hint))
            .collect()
    }

    #[test]
    fn good_params_pass_and_an_int_is_a_float() {
        assert!(problems(serde_json::json!({"total_steps": 5, "sac": {"learning_rate": 1, "net_arch": [8]}, "kind": "dynamic", "normalize": false})).is_empty());
    }

    #[test]
    fn a_key_of_a_nested_mapping_at_the_top_is_sent_there() {
        // `learning_rate` is a field of `sac`, not of the top level: the
        // hint names its place rather than a near name or the list.
        assert_eq!(
            problems(serde_json::json!({"learning_rate": 1e-3})),
            vec![(
                "learning_rate".into(),
                "unknown parameter".into(),
                Some("did you mean `sac.learning_rate`?".into())
            )]
        );
        // Only an exact name: `learning_rat` at the top is no field below.
        assert_eq!(
            problems(serde_json::json!({"learning_rat": 1e-3}))[0].2,
            Some("the worker knows: kind, normalize, sac, total_steps".into())
        );
    }

    #[test]
    fn each_kind_of_mistake_is_named_with_its_path() {
        assert_eq!(
            problems(serde_json::json!({
                "sac": {"learning_rat": 1e-3, "net_arch": [8, 1.5]},
                "total_steps": 1e3,
                "kind": "dynamc",
                "normalize": 1,
            })),
            vec![
                (
                    "kind".into(),
                    "`dynamc` is not one of: uniform, dynamic".into(),
                    Some("did you mean `dynamic`?".into())
                ),
                (
                    "normalize".into(),
                    "expected true or false, found an integer".into(),
                    None
                ),
                (
                    "sac.learning_rat".into(),
                    "unknown parameter".into(),
                    Some("did you mean `learning_rate`?".into())
                ),
                (
                    "sac.net_arch[1]".into(),
                    "expected an integer, found a float".into(),
                    None
                ),
                (
                    "total_steps".into(),
                    "expected an integer, found a float".into(),
                    None
                ),
            ]
        );
    }
}
