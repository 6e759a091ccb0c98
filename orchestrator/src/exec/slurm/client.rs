//! The Slurm commands sweep calls — `sbatch`, `squeue`, `scancel` — each
//! one process, found on `PATH`. What they print is parsed by separate
//! functions, tested without a Slurm.

use std::path::Path;
use std::process::Command;

#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    #[error(
        "cannot run `{program}`: {source}\n  hint: run where Slurm's commands are on PATH (a login node)"
    )]
    Spawn {
        program: &'static str,
        source: std::io::Error,
    },
    #[error("`{command}` failed: {stderr}")]
    Failed { command: String, stderr: String },
    #[error("`sbatch --parsable` printed `{0}`, not a job id")]
    BadJobId(String),
}

/// One array task (or plain job) that Slurm still knows as not finished.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct QueuedTask {
    /// The array's job id (`%F`), the id `sbatch` printed.
    pub array_job_id: String,
    /// The task index (`%K`); `None` for a job that is not an array.
    pub index: Option<usize>,
    /// `PENDING`, `RUNNING`, `COMPLETING`, ...
    pub state: String,
}

fn output(program: &'static str, args: &[String]) -> Result<String, SlurmError> {
    let out = Command::new(program)
        .args(args)
        .output()
        .map_err(|source| SlurmError::Spawn { program, source })?;
    if !out.status.success() {
        return Err(SlurmError::Failed {
            command: format!("{program} {}", args.join(" ")),
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Submits `script`, after every job in `after` has ended (in any state:
/// a later stage's tasks check what they need themselves). Returns the job id.
pub fn sbatch(script: &Path, after: &[String]) -> Result<String, SlurmError> {
    let mut args = vec!["--parsable".to_string()];
    if !after.is_empty() {
        args.push(format!("--dependency=afterany:{}", after.join(":")));
    }
    args.push(script.display().to_string());
    parse_job_id(&output("sbatch", &args)?)
}

/// `sbatch --parsable` prints `ID` or `ID;CLUSTER`.
pub fn parse_job_id(stdout: &str) -> Result<String, SlurmError> {
    let id = stdout.trim().split(';').next().unwrap_or("").trim();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(SlurmError::BadJobId(stdout.trim().to_string()));
    }
    Ok(id.to_string())
}

/// The tasks of these jobs that are still queued or running.
pub fn queued(job_ids: &[String]) -> Result<Vec<QueuedTask>, SlurmError> {
    if job_ids.is_empty() {
        return Ok(Vec::new());
    }
    let args = vec![
        "--noheader".to_string(),
        "--array".to_string(),
        format!("--jobs={}", job_ids.join(",")),
        "--format=%F|%K|%T".to_string(),
    ];
    match output("squeue", &args) {
        Ok(text) => Ok(parse_queue(&text)),
        // Slurm forgets finished jobs after MinJobAge; asking for only
        // such ids is an error, and means none of them is queued.
        Err(SlurmError::Failed { stderr, .. }) if stderr.contains("Invalid job id") => {
            Ok(Vec::new())
        }
        Err(e) => Err(e),
    }
}

/// Lines of `squeue --array --format=%F|%K|%T`.
pub fn parse_queue(text: &str) -> Vec<QueuedTask> {
    text.lines()
        .filter_map(|line| {
            let mut parts = line.trim().split('|');
            let (id, index, state) = (parts.next()?, parts.next()?, parts.next()?);
            if id.is_empty() {
                return None;
            }
            Some(QueuedTask {
                array_job_id: id.to_string(),
                index: index.parse().ok(),
                state: state.to_string(),
            })
        })
        .collect()
}

/// Cancels these jobs (an array's id cancels all its tasks).
pub fn scancel(job_ids: &[String]) -> Result<(), SlurmError> {
    if job_ids.is_empty() {
        return Ok(());
    }
    output("scancel", job_ids).map(|_| ())
}

/// Where this process runs when Slurm started it, from the environment
/// Slurm gives a batch step.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SlurmTask {
    pub job_id: String,
    pub array_job_id: Option<String>,
    pub array_task_id: Option<String>,
    pub node: Option<String>,
    /// How often Slurm requeued this task before (0 on the first run).
    pub restart_count: u32,
}

impl SlurmTask {
    pub fn from_env() -> Option<SlurmTask> {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        Some(SlurmTask {
            job_id: var("SLURM_JOB_ID")?,
            array_job_id: var("SLURM_ARRAY_JOB_ID"),
            array_task_id: var("SLURM_ARRAY_TASK_ID"),
            node: var("SLURMD_NODENAME"),
            restart_count: var("SLURM_RESTART_COUNT")
                .and_then(|v| v.parse().ok())
                .unwrap_or(0),
        })
    }

    /// `ARRAY_INDEX` as squeue and scancel name a task, else the job id.
    pub fn name(&self) -> String {
        match (&self.array_job_id, &self.array_task_id) {
            (Some(a), Some(i)) => format!("{a}_{i}"),
            _ => self.job_id.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn job_ids_with_and_without_a_cluster() {
        assert_eq!(parse_job_id("4711\n").unwrap(), "4711");
        assert_eq!(parse_job_id("4711;big-cluster\n").unwrap(), "4711");
        assert!(parse_job_id("Submitted batch job 4711").is_err());
        assert!(parse_job_id("").is_err());
    }

    #[test]
    fn queue_lines_of_arrays_and_plain_jobs() {
        let text = "12|0|RUNNING\n12|3|PENDING\n15|N/A|PENDING\n\n";
        let q = parse_queue(text);
        assert_eq!(q.len(), 3);
        assert_eq!(q[0].index, Some(0));
        assert_eq!(q[1].state, "PENDING");
        assert_eq!(q[2].array_job_id, "15");
        assert_eq!(q[2].index, None);
    }
}
