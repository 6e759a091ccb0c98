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
    let tree = yaml::parse(&exp.text).ok();
    let mut lines = layers(exp, tree.as_ref(), job);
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
            let shadowed = lines.iter().any(|l| {
                l.path == path
                    || path.starts_with(&format!("{}.", l.path))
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

/// The parameters the layers set for `job`, in the order they apply (the
/// last line of a path is the one that reached the job); `tree` is the
/// experiment file parsed, for positions.
pub fn layers(exp: &Experiment, tree: Option<&Node>, job: &Job) -> Vec<Line> {
    let at = |steps: &[&str], path: &str| -> Option<Pos> {
        let mut node: &Node = tree?;
        for s in steps {
            node = match s.parse::<usize>() {
                Ok(i) => match &node.value {
                    yaml::Value::Seq(items) => items.get(i)?,
                    _ => return None,
                },
                Err(_) => node.get(s)?,
            };
        }
        let parts: Vec<String> = path.split('.').map(str::to_string).collect();
        crate::config::params::descend(node, &parts)
    };

    let mut layers: Vec<(String, &Params, Vec<String>)> =
        vec![("params".into(), &exp.params, vec!["params".into()])];
    if let Some((i, stage)) = exp
        .stages
        .iter()
        .enumerate()
        .find(|(_, s)| s.name == job.stage)
    {
        layers.push((
            format!("stage `{}`", stage.name),
            &stage.params,
            vec!["stages".into(), i.to_string(), "params".into()],
        ));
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
            layers.push((
                format!("{kind} `{name}`{uses}"),
                &entry.params,
                vec![axis.into(), name.clone(), "params".into()],
            ));
        }
    }
    for (i, o) in exp.overrides.iter().enumerate() {
        if o.when.matches(
            &job.stage,
            job.env.as_deref(),
            job.method.as_deref(),
            job.seed,
        ) {
            layers.push((
                format!("overrides[{i}]"),
                &o.params,
                vec!["overrides".into(), i.to_string(), "params".into()],
            ));
        }
    }

    // Leaf path → (value, layer, position), in the order layers apply.
    let mut set: Vec<(String, Json, String, Option<Pos>)> = Vec::new();
    let mut apply = |layer: &str, params: &Params, steps: Option<&[String]>| {
        for (path, value) in leaves(params, "") {
            // A value replaces whatever an earlier layer had at or under it.
            set.retain(|(p, ..)| {
                p != &path
                    && !p.starts_with(&format!("{path}."))
                    && !path.starts_with(&format!("{p}."))
            });
            let pos =
                steps.and_then(|s| at(&s.iter().map(String::as_str).collect::<Vec<_>>(), &path));
            set.push((path, value, layer.to_string(), pos));
        }
    };
    for (layer, params, steps) in &layers {
        apply(layer, params, Some(steps));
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

/// The non-mapping values of `params` by dotted path (an empty mapping
/// merges nothing, so it has none).
fn leaves(params: &Params, prefix: &str) -> Vec<(String, Json)> {
    let mut out = Vec::new();
    for (k, v) in params {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            Json::Object(inner) => out.extend(leaves(inner, &path)),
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
