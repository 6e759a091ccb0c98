//! Batch scripts: one job array per stage and resource shape, chunked
//! below the site's `MaxArraySize`, each task running one job of the store
//! through `sweep task`.
//!
//! Only sweep's own words and checked values reach a script: names are
//! reduced to `[A-Za-z0-9_.-]`, site names and paths with other characters
//! are refused (sbatch reads `#SBATCH` lines itself, not through a shell),
//! and the task's command line is shell-quoted. Nothing from the
//! experiment file is in a script but job ids, which are already safe.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::config::Resources;
use crate::plan::Job;

/// Site options from the command line.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    pub account: Option<String>,
    pub qos: Option<String>,
    /// At most this many tasks of an array run at once (`%P`).
    pub array_parallelism: Option<u32>,
    /// Extra `sbatch` arguments, one `#SBATCH` line each.
    pub sbatch_args: Vec<String>,
    /// The site's `MaxArraySize`: array indices must stay below it.
    pub max_array_size: usize,
    /// Seconds of warning before the time limit (`--signal=B:USR1@S`),
    /// for the worker to checkpoint.
    pub signal_seconds: u32,
}

/// One array: the jobs its task indices run, in order, and its script.
#[derive(Debug, Clone)]
pub struct ArrayScript {
    pub name: String,
    pub stage: String,
    /// `tasks[i]` is the job id that array task `i` runs.
    pub tasks: Vec<String>,
    /// Where the task spec goes (`spec::TaskSpec`), read by `sweep task`.
    pub spec_file: PathBuf,
    /// Where the script itself goes.
    pub script_file: PathBuf,
    pub script: String,
}

impl Default for SlurmOptions {
    fn default() -> Self {
        SlurmOptions {
            partition: None,
            account: None,
            qos: None,
            array_parallelism: None,
            sbatch_args: Vec::new(),
            max_array_size: 1001,
            signal_seconds: 120,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ScriptError {
    #[error(
        "{what} `{path}` has whitespace or quotes, which #SBATCH lines cannot carry; use a path without them"
    )]
    UnsafePath { what: &'static str, path: String },
    #[error("MaxArraySize {0} leaves no array index (it must be at least 2)")]
    ArraySize(usize),
    #[error("--{flag} `{value}`: use letters, digits, `_`, `.` and `-` only")]
    UnsafeName { flag: &'static str, value: String },
    #[error("sbatch argument `{0}` spans lines; give each argument without newlines")]
    UnsafeArg(String),
    #[error(
        "--{0} is empty (it would write an empty #SBATCH line); give a value, or leave the option out"
    )]
    Empty(&'static str),
}

/// Whether the batch scripts can carry these paths and options, checked
/// before anything is written (`sweep run` calls it before the store is
/// made, so a typo leaves no store behind).
pub fn check(sweep: &Path, store: &Path, opts: &SlurmOptions) -> Result<(), ScriptError> {
    check_path("the sweep binary", sweep)?;
    check_path("the store", store)?;
    if opts.max_array_size < 2 {
        return Err(ScriptError::ArraySize(opts.max_array_size));
    }
    for (flag, value) in site_names(opts) {
        if value.is_empty() {
            return Err(ScriptError::Empty(flag));
        }
        if safe_name(value) != *value {
            return Err(ScriptError::UnsafeName {
                flag,
                value: value.clone(),
            });
        }
    }
    if let Some(arg) = opts.sbatch_args.iter().find(|a| a.contains(['\n', '\r'])) {
        return Err(ScriptError::UnsafeArg(arg.clone()));
    }
    if opts.sbatch_args.iter().any(|a| a.trim().is_empty()) {
        return Err(ScriptError::Empty("sbatch"));
    }
    Ok(())
}

/// The arrays for `jobs` (in plan order), grouped by stage and resources.
pub fn arrays(
    experiment: &str,
    jobs: &[&Job],
    sweep: &Path,
    store: &Path,
    opts: &SlurmOptions,
) -> Result<Vec<ArrayScript>, ScriptError> {
    check(sweep, store, opts)?;
    // Indices run 0..n-1 and must be < MaxArraySize.
    let chunk = opts.max_array_size - 1;
    let mut groups: BTreeMap<(usize, String, ResourceKey), Vec<&Job>> = BTreeMap::new();
    let mut stage_order: Vec<&str> = Vec::new();
    for job in jobs {
        if !stage_order.contains(&job.stage.as_str()) {
            stage_order.push(&job.stage);
        }
        let order = stage_order.iter().position(|s| *s == job.stage).unwrap();
        groups
            .entry((order, job.stage.clone(), ResourceKey::of(&job.resources)))
            .or_default()
            .push(job);
    }
    let mut out = Vec::new();
    let mut per_stage: BTreeMap<String, usize> = BTreeMap::new();
    for ((_, stage, _), group) in groups {
        for part in group.chunks(chunk) {
            let k = per_stage.entry(stage.clone()).or_default();
            let name = format!(
                "sweep-{}-{}-{}",
                safe_name(experiment),
                safe_name(&stage),
                k
            );
            *k += 1;
            let spec_file = store.join("slurm").join(format!("{name}.json"));
            let script = render(&name, part, sweep, store, &spec_file, opts);
            out.push(ArrayScript {
                stage: stage.clone(),
                tasks: part.iter().map(|j| j.id.clone()).collect(),
                script_file: store.join("slurm").join(format!("{name}.sbatch")),
                spec_file,
                script,
                name,
            });
        }
    }
    Ok(out)
}

/// Jobs of one array share these; the memory and time limit go to Slurm.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct ResourceKey {
    threads: u32,
    memory_mb: Option<u64>,
    time_limit_s: Option<u64>,
    gpus: u32,
}

impl ResourceKey {
    fn of(r: &Resources) -> ResourceKey {
        ResourceKey {
            threads: r.threads,
            memory_mb: r.memory_mb,
            time_limit_s: r.time_limit.map(|d| d.as_secs()),
            gpus: r.gpus,
        }
    }
}

fn render(
    name: &str,
    jobs: &[&Job],
    sweep: &Path,
    store: &Path,
    spec_file: &Path,
    opts: &SlurmOptions,
) -> String {
    let r = &jobs[0].resources;
    let mut s = String::from("#!/bin/bash\n");
    let mut directive = |line: String| {
        let _ = writeln!(s, "#SBATCH {line}");
    };
    directive(format!("--job-name={name}"));
    let throttle = opts
        .array_parallelism
        .map(|p| format!("%{p}"))
        .unwrap_or_default();
    directive(format!("--array=0-{}{throttle}", jobs.len() - 1));
    directive("--ntasks=1".into());
    directive(format!("--cpus-per-task={}", r.threads));
    if let Some(mb) = r.memory_mb {
        directive(format!("--mem={mb}M"));
    }
    if let Some(limit) = r.time_limit {
        // Slurm's limit leaves room past the runner's own, so that the
        // runner, not Slurm, ends an over-long attempt and records why.
        directive(format!(
            "--time={}",
            slurm_time(limit + Duration::from_secs(300))
        ));
    }
    if r.gpus > 0 {
        directive(format!("--gpus-per-task={}", r.gpus));
    }
    for (flag, value) in site_names(opts) {
        directive(format!("--{flag}={value}"));
    }
    let logs = store.join("slurm").join("logs");
    directive(format!("--output={}/%A_%a.out", logs.display()));
    directive("--open-mode=append".into());
    directive("--requeue".into());
    directive(format!("--signal=B:USR1@{}", opts.signal_seconds));
    for arg in &opts.sbatch_args {
        directive(arg.clone());
    }
    let argv = [
        sweep.display().to_string(),
        "task".into(),
        spec_file.display().to_string(),
    ];
    let quoted: Vec<String> = argv.iter().map(|a| shell_quote(a)).collect();
    let _ = writeln!(
        s,
        "\n# `exec`: sweep gets the USR1 warning itself; it stops the worker\n\
         # (SIGTERM: a checkpointing worker saves and exits 85) and exits 85\n\
         # to be requeued (RequeueExit=85).\n\
         exec {} --index \"$SLURM_ARRAY_TASK_ID\"",
        quoted.join(" ")
    );
    s
}

/// The partition, account and QoS given, checked by `arrays`.
fn site_names(opts: &SlurmOptions) -> impl Iterator<Item = (&'static str, &String)> {
    [
        ("partition", &opts.partition),
        ("account", &opts.account),
        ("qos", &opts.qos),
    ]
    .into_iter()
    .filter_map(|(flag, v)| v.as_ref().map(|v| (flag, v)))
}

/// `D-HH:MM:SS`, rounded up to the minute.
pub fn slurm_time(d: Duration) -> String {
    let minutes = d.as_secs().div_ceil(60);
    let (days, rest) = (minutes / (24 * 60), minutes % (24 * 60));
    format!("{days}-{:02}:{:02}:00", rest / 60, rest % 60)
}

/// Characters outside `[A-Za-z0-9_.-]` become `_`.
pub fn safe_name(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "_.-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// One shell word: single-quoted unless plainly safe.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_./-=:@%+,".contains(c))
    {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn check_path(what: &'static str, p: &Path) -> Result<(), ScriptError> {
    let text = p.display().to_string();
    if text
        .chars()
        .any(|c| c.is_whitespace() || "'\"\\`$".contains(c))
    {
        return Err(ScriptError::UnsafePath { what, path: text });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::RetryPolicy;
    use serde_json::json;

    fn job(id: &str, stage: &str, threads: u32) -> Job {
        Job {
            id: id.into(),
            stage: stage.into(),
            env: Some("reacher".into()),
            method: Some("r4".into()),
            worker_env: None,
            worker_method: None,
            seed: 0,
            params: Default::default(),
            resources: Resources {
                threads,
                memory_mb: Some(4096),
                time_limit: Some(Duration::from_secs(3600)),
                gpus: 0,
            },
            retry: RetryPolicy::default(),
            needs: vec![],
            shared: false,
            spec: json!({}),
        }
    }

    fn opts(max: usize) -> SlurmOptions {
        SlurmOptions {
            max_array_size: max,
            ..Default::default()
        }
    }

    #[test]
    fn one_array_per_stage_chunked_below_max_array_size() {
        let jobs: Vec<Job> = (0..7)
            .map(|i| job(&format!("train.{i}"), "train", 1))
            .chain([job("collect.0", "collect", 1)])
            .collect();
        let refs: Vec<&Job> = jobs.iter().collect();
        let a = arrays(
            "exp",
            &refs,
            Path::new("/bin/sweep"),
            Path::new("/s"),
            &opts(4),
        )
        .unwrap();
        let shape: Vec<(&str, usize)> =
            a.iter().map(|x| (x.name.as_str(), x.tasks.len())).collect();
        // MaxArraySize 4: indices 0..=2, so chunks of 3.
        assert_eq!(
            shape,
            [
                ("sweep-exp-train-0", 3),
                ("sweep-exp-train-1", 3),
                ("sweep-exp-train-2", 1),
                ("sweep-exp-collect-0", 1)
            ]
        );
        assert!(a[0].script.contains("#SBATCH --array=0-2\n"));
        assert_eq!(a[1].tasks, ["train.3", "train.4", "train.5"]);
    }

    #[test]
    fn resources_and_site_options_become_directives() {
        let mut j = job("t.0", "train", 2);
        j.resources.gpus = 1;
        let o = SlurmOptions {
            partition: Some("gpu".into()),
            account: Some("proj-1".into()),
            array_parallelism: Some(8),
            sbatch_args: vec!["--exclusive".into()],
            ..opts(1001)
        };
        let a = arrays(
            "my exp",
            &[&j],
            Path::new("/bin/sweep"),
            Path::new("/s"),
            &o,
        )
        .unwrap();
        let s = &a[0].script;
        for line in [
            "#SBATCH --job-name=sweep-my_exp-train-0",
            "#SBATCH --array=0-0%8",
            "#SBATCH --cpus-per-task=2",
            "#SBATCH --mem=4096M",
            "#SBATCH --time=0-01:05:00",
            "#SBATCH --gpus-per-task=1",
            "#SBATCH --partition=gpu",
            "#SBATCH --account=proj-1",
            "#SBATCH --signal=B:USR1@120",
            "#SBATCH --requeue",
            "#SBATCH --exclusive",
            "exec /bin/sweep task /s/slurm/sweep-my_exp-train-0.json --index \"$SLURM_ARRAY_TASK_ID\"",
        ] {
            assert!(s.lines().any(|l| l == line), "missing {line:?} in\n{s}");
        }
    }

    #[test]
    fn different_resources_split_a_stage() {
        let jobs = [
            job("a", "train", 1),
            job("b", "train", 2),
            job("c", "train", 1),
        ];
        let refs: Vec<&Job> = jobs.iter().collect();
        let a = arrays("e", &refs, Path::new("/b"), Path::new("/s"), &opts(100)).unwrap();
        assert_eq!(a.len(), 2);
        assert_eq!(a[0].tasks, ["a", "c"]);
        assert_eq!(a[1].tasks, ["b"]);
    }

    #[test]
    fn unsafe_paths_are_refused_and_words_quoted() {
        let j = job("a", "train", 1);
        let err = arrays(
            "e",
            &[&j],
            Path::new("/b"),
            Path::new("/my store"),
            &opts(10),
        )
        .unwrap_err();
        assert!(
            err.to_string().contains("`/my store` has whitespace"),
            "{err}"
        );
        let bad = SlurmOptions {
            account: Some("p;rm -rf".into()),
            ..opts(10)
        };
        let err = arrays("e", &[&j], Path::new("/b"), Path::new("/s"), &bad).unwrap_err();
        assert!(err.to_string().starts_with("--account `p;rm -rf`"), "{err}");
        let bad = SlurmOptions {
            sbatch_args: vec!["--x\nrm -rf /".into()],
            ..opts(10)
        };
        assert!(arrays("e", &[&j], Path::new("/b"), Path::new("/s"), &bad).is_err());
        assert_eq!(shell_quote("plain/path-1.2"), "plain/path-1.2");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote("$(rm -rf /)"), "'$(rm -rf /)'");
        assert_eq!(shell_quote(""), "''");
    }

    #[test]
    fn time_is_rounded_up_to_the_minute() {
        assert_eq!(slurm_time(Duration::from_secs(61)), "0-00:02:00");
        assert_eq!(slurm_time(Duration::from_secs(72 * 3600)), "3-00:00:00");
        assert_eq!(slurm_time(Duration::from_secs(90 * 60)), "0-01:30:00");
    }
}
