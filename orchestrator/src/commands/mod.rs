//! The subcommands, each a function from parsed arguments to an exit code.
//!
//! Exit codes (also in docs/reference.md):
//! 0 everything asked for is done; 1 a job failed or was skipped;
//! 2 bad input (experiment file, `--set`, `--only`); 3 store problem
//! (locked, another experiment's, unreadable); 4 the Python environment
//! could not be prepared; 5 Slurm refused or could not be reached; 130
//! stopped by Ctrl-C or SIGTERM. `sweep task` also exits 85 (requeue me).

mod audit;
mod cancel;
mod clean;
mod completions;
mod plan;
mod report;
mod run;
mod status;
mod task;

use std::path::{Path, PathBuf};

pub use audit::audit;
pub use cancel::cancel;
pub use clean::clean;
pub use completions::completions;
pub use plan::plan;
pub use report::report;
pub use run::run;
pub use status::status;
pub use task::task;

use crate::cli::ExperimentArgs;
use crate::config::{self, ConfigError, ConfigErrors, Experiment, Matcher};
use crate::plan::Plan;
use crate::project::Project;
use crate::python_env::PythonError;
use crate::store::{Store, StoreError};

pub const EXIT_OK: i32 = 0;
pub const EXIT_JOBS_FAILED: i32 = 1;
pub const EXIT_BAD_INPUT: i32 = 2;
pub const EXIT_STORE: i32 = 3;
pub const EXIT_PYTHON: i32 = 4;
pub const EXIT_SLURM: i32 = 5;
pub const EXIT_INTERRUPTED: i32 = 130;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Config(#[from] ConfigErrors),
    #[error("{0}")]
    Store(#[from] StoreError),
    #[error("{0}")]
    Python(#[from] PythonError),
    #[error("{0}")]
    Slurm(#[from] crate::exec::slurm::Error),
    #[error("{0}")]
    Usage(String),
}

impl Error {
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Config(_) | Error::Usage(_) => EXIT_BAD_INPUT,
            Error::Store(_) => EXIT_STORE,
            Error::Python(_) => EXIT_PYTHON,
            Error::Slurm(crate::exec::slurm::Error::Store(_)) => EXIT_STORE,
            Error::Slurm(crate::exec::slurm::Error::Script(_)) => EXIT_BAD_INPUT,
            Error::Slurm(_) => EXIT_SLURM,
        }
    }

    /// Config errors render their own `error:` prefixes.
    pub fn render(&self) -> String {
        match self {
            Error::Config(e) => e.to_string(),
            other => format!("error: {other}"),
        }
    }
}

/// An experiment file read and planned, with its store and selection.
pub struct Loaded {
    pub exp: Experiment,
    pub project: Option<Project>,
    pub plan: Plan,
    pub store: Store,
    pub only: Matcher,
}

pub(crate) fn load(args: &ExperimentArgs) -> Result<Loaded, Error> {
    let project = Project::locate(Some(&args.file));
    let exp = config::load(&args.file, &args.sets, || match &project {
        Some(p) => p.catalog(),
        None => {
            Err("cannot find the sweep checkout with the Python workers (python_workers/)".into())
        }
    })?;
    let only = parse_only(&args.only, &exp)?;
    let plan = Plan::expand(&exp);
    // Empty grids and stages are errors of their own, so an empty plan is
    // what `exclude` left: an error, not an empty sweep and a store.
    if plan.jobs.is_empty() {
        let by_set = exp.sets.iter().any(|s| s.starts_with("exclude"));
        return Err(Error::Config(ConfigErrors(vec![ConfigError {
            source: match by_set {
                true => "--set".into(),
                false => exp.path.display().to_string(),
            },
            pos: exp.tree.get("exclude").filter(|_| !by_set).map(|n| n.pos),
            key: "exclude".into(),
            message: "drops every job of the plan: nothing would run".into(),
            hint: None,
        }])));
    }
    // Each value is known, yet together they may match nothing: say so
    // rather than run (and write a store for) an empty selection.
    if !args.only.is_empty() && plan.select(&only).is_empty() {
        return Err(Error::Config(ConfigErrors(vec![ConfigError {
            source: "--only".into(),
            pos: None,
            key: args.only.join(" "),
            message: "no job matches all of these".into(),
            hint: Some("the axes narrow each other, and a stage not over an axis (e.g. one over env only) has no job with a value of it; its jobs come in as what matching jobs need".into()),
        }])));
    }
    // Every job's resolved params against its worker's schema, before
    // anything runs (custom worker commands bring no schema).
    if exp.worker == config::Worker::Default
        && let Some(Ok(catalog)) = project.as_ref().map(|p| p.catalog())
    {
        // What this command would run: `--only`'s jobs and their needs.
        config::params::check_plan(&exp, &plan.select(&only), &catalog.params)?;
    }
    let store = Store::new(store_dir(args.store.as_deref(), &exp.name));
    store.check_root()?;
    Ok(Loaded {
        exp,
        project,
        plan,
        store,
        only,
    })
}

fn store_dir(given: Option<&Path>, name: &str) -> PathBuf {
    match given {
        Some(dir) => dir.to_path_buf(),
        None => PathBuf::from("results").join(name),
    }
}

/// `--only env=reacher,hopper --only seed=0`: the same checks as the file.
fn parse_only(only: &[String], exp: &Experiment) -> Result<Matcher, Error> {
    let mut m = Matcher::default();
    let mut errors = Vec::new();
    for item in only {
        let mut error = |message: String, hint: Option<String>| {
            errors.push(ConfigError {
                source: "--only".into(),
                pos: None,
                key: item.clone(),
                message,
                hint,
            })
        };
        let Some((axis, values)) = item.split_once('=') else {
            error(
                "expected AXIS=VALUES".into(),
                Some("for example --only env=reacher or --only seed=0,1".into()),
            );
            continue;
        };
        let values: Vec<String> = values
            .split(',')
            .map(|v| v.trim().to_string())
            .filter(|v| !v.is_empty())
            .collect();
        let known: Vec<String> = match axis {
            "stage" => exp.stages.iter().map(|s| s.name.clone()).collect(),
            "env" => exp.envs.iter().map(|e| e.name.clone()).collect(),
            "method" => exp.methods.iter().map(|e| e.name.clone()).collect(),
            "seed" => exp.seeds.iter().map(u64::to_string).collect(),
            other => {
                let hint = config::did_you_mean(other, ["stage", "env", "method", "seed"])
                    .map(|s| format!("did you mean `{s}`?"));
                error(
                    format!("unknown axis `{other}`; use stage, env, method or seed"),
                    hint,
                );
                continue;
            }
        };
        for v in &values {
            if known.contains(v) {
                continue;
            }
            if axis == "seed" {
                // An edit distance between numbers means nothing: list them.
                let shown = match known.len() {
                    0..=12 => known.join(", "),
                    n => format!("{}, …, {} ({n} seeds)", known[..3].join(", "), known[n - 1]),
                };
                error(
                    format!("seed {v} is not among the experiment's seeds"),
                    Some(format!("this experiment's seeds: {shown}")),
                );
            } else {
                let hint = config::did_you_mean(v, known.iter().map(String::as_str))
                    .map(|s| format!("did you mean `{s}`?"))
                    .or_else(|| Some(format!("this experiment's {axis}s: {}", known.join(", "))));
                error(format!("unknown {axis} `{v}`"), hint);
            }
        }
        let target = match axis {
            "stage" => &mut m.stages,
            "env" => &mut m.envs,
            "method" => &mut m.methods,
            _ => {
                m.seeds
                    .extend(values.iter().filter_map(|v| v.parse::<u64>().ok()));
                continue;
            }
        };
        target.extend(values);
    }
    if errors.is_empty() {
        Ok(m)
    } else {
        Err(Error::Config(ConfigErrors(errors)))
    }
}

/// The store named positionally or by `--store`.
pub(crate) fn existing_store(pos: Option<&Path>, flag: Option<&Path>) -> Result<Store, Error> {
    let dir = pos
        .or(flag)
        .ok_or_else(|| Error::Usage("name the store: sweep status results/<experiment>".into()))?;
    let store = Store::new(dir);
    if store.exists() {
        return Ok(store);
    }
    let made = "stores are made by `sweep run`; the default is results/<experiment name>";
    let (problem, hint) = match dir.try_exists() {
        Err(e) => (format!("cannot be read: {e}"), made),
        Ok(false) => ("does not exist".into(), made),
        // Most often the experiment file, given where its store belongs.
        Ok(true) if dir.is_file() => ("is a file, not a store directory".into(), made),
        Ok(true) if store.runs_dir().is_dir() => (
            "has runs but no plan.json".into(),
            "`sweep run` or `sweep plan` with the experiment file rewrites it",
        ),
        Ok(true) => ("is not a sweep store (no plan.json)".into(), made),
    };
    Err(Error::Usage(format!(
        "{} {problem}\n  hint: {hint}",
        dir.display()
    )))
}

/// `sweep setup`: build the workers' environment now and print its python.
pub fn setup() -> Result<i32, Error> {
    let project = Project::locate(None).ok_or_else(|| {
        Error::Usage("cannot find the sweep checkout (python_workers/); set SWEEP_HOME".into())
    })?;
    let python = crate::python_env::interpreter(&project)?;
    println!("{}", python.display());
    Ok(EXIT_OK)
}
