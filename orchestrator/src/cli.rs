//! Command-line arguments. This module only describes options; `commands`
//! turns them into work.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::progress::ProgressMode;
use crate::report::analysis::{AucAxis, TacDefinition, Word};
use stats::{Correction, Variance};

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
    /// Tables, tests and figures of a store: Welch + Bonferroni/Holm, AUC,
    /// final return, TAC, effect sizes and intervals.
    Report(ReportArgs),
    /// Remove runs from a store.
    Clean(CleanArgs),
    /// Reproducibility audits: `sweep audit STORE` checks a store is
    /// complete, traceable and intact; `sweep audit claims FILE` checks
    /// printed comparisons against their own summary statistics.
    Audit(AuditArgs),
    /// Cancel what the store submitted to Slurm.
    Cancel(CancelArgs),
    /// Create (if needed) the workers' Python environment and print its
    /// interpreter.
    Setup,
    /// Print the shell's completion script, e.g. `source <(sweep completions bash)`.
    Completions(CompletionsArgs),
    /// Run one task of a Slurm array (what the batch scripts call).
    #[command(hide = true)]
    Task(TaskArgs),
}

#[derive(Debug, Args)]
pub struct CompletionsArgs {
    /// The shell to complete for.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExecutorKind {
    /// Worker processes on this machine.
    Local,
    /// Slurm job arrays, submitted with sbatch.
    Slurm,
}

/// Where jobs run, and the Slurm site's options.
#[derive(Debug, Args)]
pub struct ExecutorArgs {
    /// Where jobs run.
    #[arg(long, value_enum, default_value = "local")]
    pub executor: ExecutorKind,
    /// Slurm partition.
    #[arg(long, value_name = "NAME", help_heading = "Slurm")]
    pub partition: Option<String>,
    /// Slurm account.
    #[arg(long, value_name = "NAME", help_heading = "Slurm")]
    pub account: Option<String>,
    /// Slurm quality of service.
    #[arg(long, value_name = "NAME", help_heading = "Slurm")]
    pub qos: Option<String>,
    /// At most P tasks of an array at once (`--array=...%P`).
    #[arg(long, value_name = "P", help_heading = "Slurm", value_parser = clap::value_parser!(u32).range(1..))]
    pub array_parallelism: Option<u32>,
    /// An extra `#SBATCH` line for every array, e.g. `--sbatch=--constraint=a100`. Repeatable.
    #[arg(
        long = "sbatch",
        value_name = "ARG",
        allow_hyphen_values = true,
        help_heading = "Slurm"
    )]
    pub sbatch_args: Vec<String>,
    /// The site's MaxArraySize (`scontrol show config`): arrays are split below it.
    #[arg(long, value_name = "N", default_value = "1001", help_heading = "Slurm")]
    pub max_array_size: usize,
    /// Seconds before the time limit at which tasks are warned (USR1) to stop and be requeued.
    #[arg(
        long,
        value_name = "SECONDS",
        default_value = "120",
        help_heading = "Slurm"
    )]
    pub signal_seconds: u32,
}

#[derive(Debug, Args)]
pub struct TaskArgs {
    /// The array's task spec (STORE/slurm/NAME.json).
    pub spec: PathBuf,
    /// The array task index (`$SLURM_ARRAY_TASK_ID`).
    #[arg(long)]
    pub index: usize,
}

#[derive(Debug, Args)]
pub struct CancelArgs {
    /// The run store.
    #[arg(value_name = "STORE")]
    pub store_pos: Option<PathBuf>,
    /// The run store (the same as STORE).
    #[arg(long, value_name = "DIR", conflicts_with = "store_pos")]
    pub store: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// The experiment file (YAML).
    pub file: PathBuf,
    /// The run store [default: results/<experiment name>].
    #[arg(long, value_name = "DIR")]
    pub store: Option<PathBuf>,
    /// Override a key of the file, e.g. `params.sac.total_steps=1000` or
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
    /// Bytes of each worker's stdout and of its stderr kept in the run's
    /// log files: the first half and the last half, the middle cut with a
    /// marker (K, M, G suffixes).
    #[arg(long, value_name = "SIZE", default_value = "20M", value_parser = parse_size)]
    pub log_limit: u64,
    #[command(flatten)]
    pub executor: ExecutorArgs,
    /// Slurm: submit and return; `sweep status` and `sweep report` read the
    /// store later, `sweep cancel` stops it.
    #[arg(long)]
    pub detach: bool,
}

#[derive(Debug, Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub experiment: ExperimentArgs,
    /// Print JSON for scripts.
    #[arg(long)]
    pub json: bool,
    /// For each job (narrow with --only): every resolved parameter, the
    /// layer that set it (params, stage, env, method, overrides[i], --set,
    /// worker default) and where in the file.
    #[arg(long)]
    pub explain: bool,
    /// `--executor slurm`: print the batch scripts that `sweep run` would submit.
    #[command(flatten)]
    pub executor: ExecutorArgs,
}

#[derive(Debug, Args)]
pub struct StatusArgs {
    /// The run store (a directory holding plan.json).
    #[arg(value_name = "STORE")]
    pub store_pos: Option<PathBuf>,
    /// The run store (the same as STORE).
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
    /// The run store (the same as STORE).
    #[arg(long, value_name = "DIR", conflicts_with = "store_pos")]
    pub store: Option<PathBuf>,
    /// Remove runs that are not in the store's current plan.
    #[arg(long, required = true)]
    pub superseded: bool,
    /// List what would be removed, remove nothing.
    #[arg(long)]
    pub dry_run: bool,
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run store.
    #[arg(value_name = "STORE")]
    pub store_pos: Option<PathBuf>,
    /// The run store (the same as STORE).
    #[arg(long, value_name = "DIR", conflicts_with = "store_pos")]
    pub store: Option<PathBuf>,
    /// The method every other is tested against [default: r4, or r4_online
    /// in a stage without r4]
    #[arg(long, value_name = "METHOD")]
    pub baseline: Option<String>,
    /// The true-reward method: shown, outside the correction family.
    #[arg(long, default_value = "env_reward", value_name = "METHOD")]
    pub oracle: String,
    /// Count the oracle's comparison in the correction family too.
    #[arg(long)]
    pub oracle_in_family: bool,
    /// Which metric to test: final, auc or both.
    #[arg(long, default_value = "both")]
    pub metric: String,
    /// Significance level before correction.
    #[arg(long, default_value = "0.05")]
    pub alpha: f64,
    /// bonferroni, holm or none.
    #[arg(long, default_value = "bonferroni", value_parser = Correction::from_word)]
    pub correction: Correction,
    /// welch or student.
    #[arg(long, default_value = "welch", value_parser = Variance::from_word)]
    pub test: Variance,
    /// K: the final return is the mean of the last K episodes.
    #[arg(long, default_value = "100", value_name = "K")]
    pub last: usize,
    /// AUC over episodes, env steps, or auto (episodes when every run of an
    /// environment has as many, else steps).
    #[arg(long, default_value = "auto", value_parser = AucAxis::from_word)]
    pub auc_axis: AucAxis,
    /// The stage to report [default: train, else the last stage with methods].
    #[arg(long)]
    pub stage: Option<String>,
    /// Where to write [default: STORE/report].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Files to write, comma-separated: md, html, tex, csv, json.
    #[arg(long, default_value = "md,html,tex,csv,json")]
    pub format: String,
    /// Skip the figures.
    #[arg(long)]
    pub no_figures: bool,
    /// Draw learning curves without the shaded mean ± 1 SE band.
    #[arg(long)]
    pub no_band: bool,
    /// Episodes of the moving average in learning-curve figures.
    #[arg(long, default_value = "10", value_name = "EPISODES")]
    pub smooth: usize,
    /// Bootstrap resamples per interval.
    #[arg(long, default_value = "10000", value_name = "N")]
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value = "0")]
    pub seed: u64,
    /// Also test equivalence (two one-sided tests at --alpha each, with
    /// --test's variance): the margin is K sample SDs of the baseline's
    /// runs, per environment and metric.
    #[arg(long, value_name = "K")]
    pub equivalence: Option<f64>,
    /// Average each method's runs per value of this parameter first (a
    /// dotted params key, e.g. rater.participant: per participant, then
    /// across participants); n then counts values, not runs.
    #[arg(long, value_name = "KEY")]
    pub per: Option<String>,
    /// Print nothing but the files written.
    #[arg(long, short)]
    pub quiet: bool,
    /// What TAC is: the final reward model's (reports since version 2) or
    /// over the episodes' logged learned returns (version 1); for `sweep
    /// audit` recomputing an older report.
    #[arg(long, default_value = "final_model", value_parser = TacDefinition::from_word, hide = true)]
    pub tac: TacDefinition,
}

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct AuditArgs {
    #[command(subcommand)]
    pub command: Option<AuditCmd>,
    /// The store to audit.
    #[arg(value_name = "STORE")]
    pub store: Option<PathBuf>,
    /// Print JSON instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Where to write audit.md and audit.json [default: STORE/audit].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Re-execute this many complete runs (evenly spaced over the plan) and
    /// compare their episodes with the stored ones bit for bit.
    #[arg(long, value_name = "K", default_value = "0")]
    pub rerun: usize,
    /// Re-run only each run's first N environment steps (with --rerun).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub steps: Option<u64>,
}

#[derive(Debug, Subcommand)]
pub enum AuditCmd {
    /// Recompute each printed comparison's t and p from its printed means,
    /// SDs and n (Welch and Student; SD as ddof 1 or 0; over the printed
    /// rounding), and GRIM/GRIMMER for integer data.
    Claims(ClaimsArgs),
}

#[derive(Debug, Args)]
pub struct ClaimsArgs {
    /// The claims file (YAML; see docs/audit.md).
    pub file: PathBuf,
    /// Print JSON instead of the Markdown table.
    #[arg(long)]
    pub json: bool,
    /// Also write claims.md and claims.json here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// `20M`, `512K`, `1G` or a number of bytes.
fn parse_size(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let (digits, unit) = match t.char_indices().find(|(_, c)| !c.is_ascii_digit()) {
        Some((i, _)) => (&t[..i], &t[i..]),
        None => (t, ""),
    };
    let n: u64 = digits
        .parse()
        .map_err(|_| format!("`{text}`: give bytes, or a number with K, M or G"))?;
    let scale: u64 = match unit.to_ascii_uppercase().as_str() {
        "" | "B" => 1,
        "K" | "KB" | "KIB" => 1 << 10,
        "M" | "MB" | "MIB" => 1 << 20,
        "G" | "GB" | "GIB" => 1 << 30,
        _ => return Err(format!("`{text}`: unknown unit `{unit}`; use K, M or G")),
    };
    let bytes = n
        .checked_mul(scale)
        .ok_or_else(|| format!("`{text}` is too large"))?;
    if bytes < 2 {
        return Err(format!("`{text}`: keep at least 2 bytes"));
    }
    Ok(bytes)
}
