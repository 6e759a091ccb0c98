//! `sweep plan --explain`: which layer set each of a job's parameters.
//!
//! The layers are the ones `plan::make_job` merges, in its order: the
//! file's `params`, the stage's, the env's, the method's (a variant's own
//! `params`), each matching `overrides[i]`, then `--set params.…`; a
//! parameter no layer sets is the worker's default (from its schema). A
//! later layer wins; maps merge key by key, anything else replaces what an
//! earlier layer put there, nested keys included.

use serde_json::Value as Json;

use crate::config::params::{Field, Kind};
use crate::config::yaml::{self, Node, Pos};
use crate::config::{Experiment, Params};
use crate::plan::Job;

/// One resolved parameter: its dotted path, its value and who set it.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    pub path: String,
    pub value: Json,
    pub layer: String,
    /// Where in the experiment file the layer sets it (none for `--set`
    /// and worker defaults).
    pub pos: Option<Pos>,
}

/// What `protocol: paper | reference` sets for one job kind: parameter
/// path → {"paper": value, "reference": value} (the catalog's `protocol`).
pub type ProtocolTable =
    std::collections::BTreeMap<String, std::collections::BTreeMap<String, Json>>;

/// Every parameter of `job`, in path order. A parameter no layer sets is
/// the worker's default, or what the job's `protocol` picks for it.
pub fn explain(
    exp: &Experiment,
    job: &Job,
    schema: Option<&std::collections::BTreeMap<String, Field>>,
    protocol: Option<&ProtocolTable>,
) -> Vec<Line> {
    let mut lines = layers(exp, job);
    let picked = job
        .params
        .get("protocol")
        .and_then(Json::as_str)
        .filter(|p| !p.is_empty());
    if let Some(fields) = schema {
        for (path, value) in defaults(fields, "") {
            // The worker resolves these from `protocol` when no layer sets them.
            let from_protocol = picked.and_then(|p| {
                let value = protocol?.get(&path)?.get(p)?.clone();
                Some((value, format!("protocol `{p}`")))
            });
            let (value, layer) = from_protocol.unwrap_or((value, "worker default".into()));
            // An empty mapping hides no default under it: the worker fills it.
            let shadowed = lines.iter().any(|l| {
                l.path == path
                    || path.starts_with(&format!("{}.", l.path)) && !is_empty_map(&l.value)
                    || l.path.starts_with(&format!("{path}."))
            });
            if !shadowed {
                lines.push(Line {
                    path,
                    value,
                    layer,
                    pos: None,
                });
            }
        }
    }
    lines.sort_by(|a, b| a.path.cmp(&b.path));
    lines
}

/// One layer of the file that reaches a job: its name as `--explain`
/// prints it, its params, and the steps from the file's root to them.
pub struct Layer<'e> {
    pub name: String,
    pub params: &'e Params,
    pub steps: Vec<String>,
}

impl Layer<'_> {
    /// The key path as error messages spell it: `overrides[1].params`,
    /// `methods.a.params`.
    pub fn key(&self) -> String {
        let Some((first, rest)) = self.steps.split_first() else {
            return String::new();
        };
        let listed = matches!(first.as_str(), "stages" | "overrides");
        let mut key = first.clone();
        for (i, s) in rest.iter().enumerate() {
            if i == 0 && listed {
                key.push_str(&format!("[{s}]"));
            } else {
                key.push_str(&format!(".{s}"));
            }
        }
        key
    }
}

/// The file's layers that reach `job`, in the order `plan::make_job`
/// merges them (`--set params.…` comes after all of them).
pub fn stack<'e>(exp: &'e Experiment, job: &Job) -> Vec<Layer<'e>> {
    let mut layers = vec![Layer {
        name: "params".into(),
        params: &exp.params,
        steps: vec!["params".into()],
    }];
    if let Some((i, stage)) = exp
        .stages
        .iter()
        .enumerate()
        .find(|(_, s)| s.name == job.stage)
    {
        layers.push(Layer {
            name: format!("stage `{}`", stage.name),
            params: &stage.params,
            steps: vec!["stages".into(), i.to_string(), "params".into()],
        });
    }
    for (axis, name, entries) in [
        ("envs", &job.env, &exp.envs),
        ("methods", &job.method, &exp.methods),
    ] {
        let Some(name) = name else { continue };
        if let Some(entry) = entries.iter().find(|e| &e.name == name) {
            let kind = if axis == "envs" { "env" } else { "method" };
            let uses = entry
                .uses
                .as_ref()
                .map(|u| format!(" (use `{u}`)"))
                .unwrap_or_default();
            layers.push(Layer {
                name: format!("{kind} `{name}`{uses}"),
                params: &entry.params,
                steps: vec![axis.into(), name.clone(), "params".into()],
            });
        }
    }
    for (i, o) in exp.overrides.iter().enumerate() {
        if o.when.matches(
            &job.stage,
            job.env.as_deref(),
            job.method.as_deref(),
            job.seed,
        ) {
            layers.push(Layer {
                name: format!("overrides[{i}]"),
                params: &o.params,
                steps: vec!["overrides".into(), i.to_string(), "params".into()],
            });
        }
    }
    layers
}

/// The node at `steps` below `root`: a mapping by key (a method may be
/// named `1`), a list by index.
pub fn node_at<'t>(root: &'t Node, steps: &[String]) -> Option<&'t Node> {
    let mut node = root;
    for s in steps {
        node = match &node.value {
            yaml::Value::Seq(items) => items.get(s.parse::<usize>().ok()?)?,
            _ => node.get(s)?,
        };
    }
    Some(node)
}

/// The parameters the layers set for `job`, in the order they apply (the
/// last line of a path is the one that reached the job). Positions are
/// those in `exp.tree`, where a `--set` outside `params` sits at line 0:
/// such a line is the `--set`'s.
pub fn layers(exp: &Experiment, job: &Job) -> Vec<Line> {
    // Leaf path → (value, layer, position), in the order layers apply.
    let mut set: Vec<(String, Json, String, Option<Pos>)> = Vec::new();
    let mut apply = |layer: &str, params: &Params, steps: Option<&[String]>| {
        for (path, value) in leaves(params, "") {
            let under = format!("{path}.");
            let above = |p: &String| path.starts_with(&format!("{p}."));
            // An empty mapping merges nothing into a mapping already there;
            // anywhere else it is a value like any other.
            if is_empty_map(&value)
                && set
                    .iter()
                    .any(|(p, v, ..)| p.starts_with(&under) || p == &path && is_empty_map(v))
            {
                continue;
            }
            // A value replaces whatever an earlier layer had at or under it.
            set.retain(|(p, ..)| p != &path && !p.starts_with(&under) && !above(p));
            let parts: Vec<String> = path.split('.').map(str::to_string).collect();
            let pos = steps
                .and_then(|s| node_at(&exp.tree, s))
                .and_then(|node| crate::config::params::descend(node, &parts));
            let (layer, pos) = match pos {
                Some(Pos { line: 0, .. }) => ("--set", None),
                _ => (layer, pos),
            };
            set.push((path, value, layer.to_string(), pos));
        }
    };
    for layer in stack(exp, job) {
        apply(&layer.name, layer.params, Some(&layer.steps));
    }
    apply("--set", &exp.param_sets, None);

    set.into_iter()
        .map(|(path, value, layer, pos)| Line {
            path,
            value,
            layer,
            pos,
        })
        .collect()
}

fn is_empty_map(value: &Json) -> bool {
    value.as_object().is_some_and(|m| m.is_empty())
}

/// The non-mapping values of `params` by dotted path, and its empty
/// mappings (which still replace a value an earlier layer set there).
fn leaves(params: &Params, prefix: &str) -> Vec<(String, Json)> {
    let mut out = Vec::new();
    for (k, v) in params {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            Json::Object(inner) if !inner.is_empty() => out.extend(leaves(inner, &path)),
            other => out.push((path, other.clone())),
        }
    }
    out
}

fn defaults(
    fields: &std::collections::BTreeMap<String, Field>,
    prefix: &str,
) -> Vec<(String, Json)> {
    let mut out = Vec::new();
    for (k, f) in fields {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match (&f.kind, &f.fields) {
            (Kind::Object, Some(inner)) => out.extend(defaults(inner, &path)),
            _ => out.extend(f.default.clone().map(|d| (path, d))),
        }
    }
    out
}

/// The lines as a table for the terminal.
pub fn render(job: &Job, lines: &[Line], file: &str) -> String {
    use std::fmt::Write as _;
    let mut s = format!("{}  [{}]\n", job.id, job.label());
    let width = lines.iter().map(|l| l.path.len()).max().unwrap_or(0);
    for l in lines {
        let at = l.pos.map(|p| format!("  {file}:{p}")).unwrap_or_default();
        let _ = writeln!(s, "  {:<width$}  {}  ← {}{at}", l.path, l.value, l.layer);
    }
    s
}
