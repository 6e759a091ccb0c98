//! The Slurm commands sweep calls — `sbatch`, `squeue`, `scancel` — each
//! one process, found on `PATH`. What they print is parsed by separate
//! functions, tested without a Slurm.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use crate::store::EndReason;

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

/// How Slurm recorded the end of each task of these jobs, by the name
/// squeue and scancel use (`ARRAY_INDEX`, or the job id of a plain job):
/// from `sacct` where the cluster keeps accounting, else from `scontrol`,
/// which knows a job until MinJobAge after its end. Empty where neither
/// answers (a finished job long forgotten, no Slurm commands).
pub fn final_states(job_ids: &[String]) -> BTreeMap<String, String> {
    final_states_with(job_ids, output)
}

/// [`final_states`] through `run` (the program and its arguments to its
/// stdout), so tests feed it recorded outputs.
pub fn final_states_with(
    job_ids: &[String],
    run: impl Fn(&'static str, &[String]) -> Result<String, SlurmError>,
) -> BTreeMap<String, String> {
    if job_ids.is_empty() {
        return BTreeMap::new();
    }
    let sacct = run(
        "sacct",
        &[
            "--parsable2".into(),
            "--noheader".into(),
            format!("--jobs={}", job_ids.join(",")),
            "--format=JobID,State".into(),
        ],
    );
    if let Ok(text) = sacct {
        let states = parse_sacct(&text);
        if !states.is_empty() {
            return states;
        }
    }
    // No accounting ("Slurm accounting storage is disabled"): scontrol
    // still holds recently ended jobs.
    let mut states = BTreeMap::new();
    for id in job_ids {
        if let Ok(text) = run(
            "scontrol",
            &["show".into(), "job".into(), "-o".into(), id.clone()],
        ) {
            states.extend(parse_scontrol(&text));
        }
    }
    states
}

/// Lines of `sacct --parsable2 --noheader --format=JobID,State`: one per
/// job or array task, then one per step (`.batch`, `.extern`), whose
/// states are the steps' own (a step of a timed-out job is CANCELLED).
/// Only the allocations' lines count; `CANCELLED by 1000` is `CANCELLED`.
pub fn parse_sacct(text: &str) -> BTreeMap<String, String> {
    text.lines()
        .filter_map(|line| {
            let (id, state) = line.trim().split_once('|')?;
            let state = state.split('|').next()?.split_whitespace().next()?;
            let plain = id.chars().all(|c| c.is_ascii_digit() || c == '_');
            (plain && !id.is_empty()).then(|| (id.to_string(), state.to_string()))
        })
        .collect()
}

/// Lines of `scontrol show job -o ID`: one per job, or per array task
/// (`ArrayJobId=` and `ArrayTaskId=`; a range of pending tasks such as
/// `5-9` is left out).
pub fn parse_scontrol(text: &str) -> BTreeMap<String, String> {
    text.lines()
        .filter_map(|line| {
            let field = |key: &str| {
                line.split_whitespace()
                    .find_map(|f| f.strip_prefix(key)?.strip_prefix('='))
            };
            let state = field("JobState")?;
            let name = match (field("ArrayJobId"), field("ArrayTaskId")) {
                (Some(array), Some(task)) => {
                    task.parse::<usize>().ok()?;
                    format!("{array}_{task}")
                }
                _ => field("JobId")?.to_string(),
            };
            Some((name, state.to_string()))
        })
        .collect()
}

/// The end reason a Slurm job state means, for the states that say more
/// than what the task could record itself: a task killed with its node,
/// by Slurm's OOM handling, at the allocation's time limit, or preempted
/// ends without (or with a misleading) record of its own.
pub fn end_reason_of(state: &str) -> Option<EndReason> {
    match state {
        "OUT_OF_MEMORY" => Some(EndReason::Oom),
        "NODE_FAIL" | "BOOT_FAIL" => Some(EndReason::NodeFail),
        "TIMEOUT" | "DEADLINE" => Some(EndReason::Timeout),
        "PREEMPTED" => Some(EndReason::Preempted),
        _ => None,
    }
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

    /// Recorded `sacct --parsable2` output of an array whose tasks ended
    /// every way, with their steps, a pending range and a plain job.
    const SACCT: &str = include_str!("../../../tests/fixtures/slurm/sacct.txt");
    /// Recorded `scontrol show job -o` of an array on a cluster without
    /// accounting.
    const SCONTROL: &str = include_str!("../../../tests/fixtures/slurm/scontrol.txt");
    const SACCT_DISABLED: &str = include_str!("../../../tests/fixtures/slurm/sacct_disabled.txt");

    #[test]
    fn sacct_states_of_tasks_not_of_their_steps() {
        let states = parse_sacct(SACCT);
        let get = |k: &str| states.get(k).map(String::as_str);
        assert_eq!(get("4711_0"), Some("COMPLETED"));
        assert_eq!(get("4711_1"), Some("OUT_OF_MEMORY"));
        // Its batch step says CANCELLED; the task's line says why.
        assert_eq!(get("4711_2"), Some("NODE_FAIL"));
        assert_eq!(get("4711_3"), Some("TIMEOUT"));
        assert_eq!(get("4711_4"), Some("PREEMPTED"));
        assert_eq!(get("4711_5"), Some("CANCELLED"));
        assert_eq!(get("4711_6"), Some("FAILED"));
        assert_eq!(get("4720"), Some("OUT_OF_MEMORY"));
        // Steps and the pending range are not tasks.
        assert_eq!(states.len(), 8, "{states:?}");
    }

    #[test]
    fn scontrol_states_of_array_tasks() {
        let states = parse_scontrol(SCONTROL);
        let get = |k: &str| states.get(k).map(String::as_str);
        assert_eq!(get("4712_0"), Some("OUT_OF_MEMORY"));
        assert_eq!(get("4712_1"), Some("NODE_FAIL"));
        assert_eq!(get("4712_2"), Some("TIMEOUT"));
        assert_eq!(get("4712_3"), Some("PREEMPTED"));
        // The array's own record is its last task, under the array's id.
        assert_eq!(get("4712_4"), Some("COMPLETED"));
        assert_eq!(states.len(), 5, "{states:?}");
    }

    #[test]
    fn without_accounting_the_states_come_from_scontrol() {
        let asked = std::cell::RefCell::new(Vec::new());
        let states = final_states_with(&["4712".to_string()], |program, args| {
            asked
                .borrow_mut()
                .push(format!("{program} {}", args.join(" ")));
            match program {
                "sacct" => Err(SlurmError::Failed {
                    command: "sacct".into(),
                    stderr: SACCT_DISABLED.trim().into(),
                }),
                _ => Ok(SCONTROL.to_string()),
            }
        });
        assert_eq!(
            *asked.borrow(),
            [
                "sacct --parsable2 --noheader --jobs=4712 --format=JobID,State",
                "scontrol show job -o 4712"
            ]
        );
        assert_eq!(states.get("4712_1").map(String::as_str), Some("NODE_FAIL"));
        // With accounting, scontrol is not asked.
        let states = final_states_with(&["4711".to_string()], |program, _| match program {
            "sacct" => Ok(SACCT.to_string()),
            _ => panic!("scontrol asked"),
        });
        assert_eq!(end_reason_of(&states["4711_1"]), Some(EndReason::Oom));
    }

    #[test]
    fn the_states_that_name_an_end_reason() {
        assert_eq!(end_reason_of("OUT_OF_MEMORY"), Some(EndReason::Oom));
        assert_eq!(end_reason_of("NODE_FAIL"), Some(EndReason::NodeFail));
        assert_eq!(end_reason_of("TIMEOUT"), Some(EndReason::Timeout));
        assert_eq!(end_reason_of("PREEMPTED"), Some(EndReason::Preempted));
        for other in ["COMPLETED", "FAILED", "CANCELLED", "PENDING", "RUNNING"] {
            assert_eq!(end_reason_of(other), None, "{other}");
        }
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
