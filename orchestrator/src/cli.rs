//! Command-line arguments. This module only describes options; `commands`
//! turns them into work.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::progress::ProgressMode;

/// Run seeds x methods x environments as worker processes, keep every run in
/// a plain-file store, and resume where a sweep stopped.
#[derive(Debug, Parser)]
#[command(name = "sweep", version, about, max_term_width = 100)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Cmd,
}

#[derive(Debug, Subcommand)]
pub enum Cmd {
    /// Run an experiment file (resumes what an earlier run left).
    Run(RunArgs),
    /// Print the jobs an experiment file expands to, and what would run.
    Plan(PlanArgs),
    /// Summarize a store: counts per state, failures, superseded runs.
    Status(StatusArgs),
    /// Remove runs from a store.
    Clean(CleanArgs),
    /// Create (if needed) the workers' Python environment and print its
    /// interpreter.
    Setup,
}

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// The experiment file (YAML).
    pub file: PathBuf,
    /// The run store [default: results/<experiment name>].
    #[arg(long, value_name = "DIR")]
    pub store: Option<PathBuf>,
    /// Override a key of the file, e.g. `params.total_steps=1000` or
    /// `seeds=[0,1]`; part of every job's spec. Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Only jobs matching these, plus what they need: `stage=train`,
    /// `env=reacher,hopper`, `method=env_reward`, `seed=0,1`. Repeatable.
    #[arg(long, value_name = "AXIS=VALUES")]
    pub only: Vec<String>,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub experiment: ExperimentArgs,
    /// Jobs run at once [default: cores / threads per job].
    #[arg(long, short = 'j', value_name = "N")]
    pub jobs: Option<usize>,
    /// Retries after a failed attempt, for every job (overrides `retry.retries`).
    #[arg(long, value_name = "N")]
    pub retries: Option<u32>,
    /// Give failed runs whose retry budget is spent a fresh budget.
    #[arg(long)]
    pub retry_failed: bool,
    /// How to show progress.
    #[arg(long, value_enum, default_value = "auto")]
    pub progress: ProgressMode,
    /// Seconds between SIGTERM and SIGKILL when stopping a worker.
    #[arg(long, value_name = "SECONDS", default_value = "10")]
    pub grace: f64,
}

#[derive(Debug, Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub experiment: ExperimentArgs,
    /// Print JSON for scripts.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct StatusArgs {
    /// The run store (a directory holding plan.json).
    #[arg(value_name = "STORE")]
    pub store_pos: Option<PathBuf>,
    #[arg(long, value_name = "DIR", conflicts_with = "store_pos")]
    pub store: Option<PathBuf>,
    /// Print JSON for scripts.
    #[arg(long)]
    pub json: bool,
    /// Lines of stderr to show for each failed run.
    #[arg(long, default_value = "10", value_name = "N")]
    pub tail: usize,
}

#[derive(Debug, Args)]
pub struct CleanArgs {
    /// The run store.
    #[arg(value_name = "STORE")]
    pub store_pos: Option<PathBuf>,
    #[arg(long, value_name = "DIR", conflicts_with = "store_pos")]
    pub store: Option<PathBuf>,
    /// Remove runs that are not in the store's current plan.
    #[arg(long, required = true)]
    pub superseded: bool,
    /// List what would be removed, remove nothing.
    #[arg(long)]
    pub dry_run: bool,
}
