//! The Slurm executor against a real Slurm: the single-node one that
//! `.ci/test.sh` starts with `.ci/slurm.sh` (it exports `SLURM_CONF` and
//! `SWEEP_SLURM_TESTS=require`). Without a Slurm these tests say so and
//! pass, unless `SWEEP_SLURM_TESTS=require`, which makes a missing Slurm a
//! failure, so CI cannot skip them silently.

mod common;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use serde_json::Value;

fn slurm_here() -> bool {
    let up = Command::new("sinfo")
        .arg("--noheader")
        .output()
        .is_ok_and(|o| o.status.success());
    if !up {
        assert_ne!(
            std::env::var("SWEEP_SLURM_TESTS").as_deref(),
            Ok("require"),
            "SWEEP_SLURM_TESTS=require, but `sinfo` does not reach a Slurm (SLURM_CONF={:?})",
            std::env::var("SLURM_CONF")
        );
        eprintln!("no Slurm here (sinfo fails): skipped; .ci/test.sh starts one");
    }
    up
}

fn wait_for(what: &str, timeout: Duration, mut ready: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ready() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(250));
    }
}

fn json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn try_json(path: &Path) -> Option<Value> {
    serde_json::from_slice(&std::fs::read(path).ok()?).ok()
}

/// The Slurm name (`ARRAY_INDEX`) of the task that runs `run_id`.
fn task_name(store: &Path, run_id: &str) -> String {
    let submitted = json(&store.join("slurm/submitted.json"));
    for a in submitted["arrays"].as_array().unwrap() {
        if let Some(i) = a["tasks"]
            .as_array()
            .unwrap()
            .iter()
            .position(|t| t == run_id)
        {
            return format!("{}_{i}", a["job_id"].as_str().unwrap());
        }
    }
    panic!("{run_id} was not submitted");
}

fn queue_empty(store: &Path) -> bool {
    let submitted = json(&store.join("slurm/submitted.json"));
    let ids: Vec<&str> = submitted["arrays"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["job_id"].as_str().unwrap())
        .collect();
    let out = Command::new("squeue")
        .args([
            "--noheader",
            "--array",
            &format!("--jobs={}", ids.join(",")),
        ])
        .output()
        .unwrap();
    out.status.success() && out.stdout.is_empty()
        || String::from_utf8_lossy(&out.stderr).contains("Invalid job id")
}

fn attempts(run: &Path) -> Vec<Value> {
    try_json(&run.join("status.json"))
        .map(|s| s["attempts"].as_array().unwrap().clone())
        .unwrap_or_default()
}

/// The task's Slurm state and reason (`PENDING BeginTime`), or "" once it
/// has left the queue.
fn queue_state(task: &str) -> String {
    let out = Command::new("squeue")
        .args([
            "--noheader",
            "--array",
            "--format=%T %r",
            &format!("--jobs={task}"),
        ])
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// What a failed wait on `task` for `run` prints: the run's record, the
/// task's Slurm record and its log.
fn diagnose(store: &Path, run: &Path, task: &str) -> String {
    let show = Command::new("scontrol")
        .args(["show", "job", task])
        .output()
        .unwrap();
    let logs = std::fs::read_dir(store.join("slurm/logs"))
        .map(|d| {
            d.flatten()
                .map(|e| {
                    let text = std::fs::read_to_string(e.path()).unwrap_or_default();
                    format!("--- {}\n{text}", e.path().display())
                })
                .collect::<String>()
        })
        .unwrap_or_default();
    format!(
        "status.json: {}\nscontrol show job {task}: {}\n{logs}",
        std::fs::read_to_string(run.join("status.json")).unwrap_or_default(),
        String::from_utf8_lossy(&show.stdout),
    )
}

/// Waits for the requeued `task` to run `run` to success.
///
/// Slurm holds a requeued job back for about 120 s (`BeginTime`); this
/// moves that to 2 s from now, once per requeue and only when the task is
/// pending and not completing. Sooner is a different test: Slurm revokes
/// the job's credential when it ends, by the second, and a relaunch in that
/// same second is killed as "non-startable: Job credential revoked" and not
/// requeued again (seen in CI when this released at once, every 250 ms).
fn wait_for_success_releasing(store: &Path, run: &Path, task: &str) {
    let start = Instant::now();
    let mut released = false;
    let mut gone_since: Option<Instant> = None;
    loop {
        if try_json(&run.join("status.json")).is_some_and(|s| s["state"] == "succeeded") {
            return;
        }
        let state = queue_state(task);
        match state.as_str() {
            "PENDING BeginTime" if !released => {
                let out = Command::new("scontrol")
                    .args(["update", &format!("jobid={task}"), "StartTime=now+2"])
                    .output()
                    .unwrap();
                released = out.status.success();
            }
            s if s.starts_with("RUNNING") => released = false,
            _ => {}
        }
        // Out of the queue and not succeeded: nothing will run it again.
        if state.is_empty() {
            let since = *gone_since.get_or_insert_with(Instant::now);
            assert!(
                since.elapsed() < Duration::from_secs(15),
                "the task left the queue and the run did not succeed\n{}",
                diagnose(store, run, task)
            );
        } else {
            gone_since = None;
        }
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "timed out waiting for the requeued task to succeed (last seen {state:?})\n{}",
            diagnose(store, run, task)
        );
        std::thread::sleep(Duration::from_millis(250));
    }
}

const TWO_STAGES: &str = "name: t\nseeds: [0, 1]\nenvs: [a, b]\nmethods: [m1, m2]\nstages:\n  - {name: collect, over: [env]}\n  - {name: train, needs: [collect]}\nresources: {threads: 1, memory: 200M, time_limit: 5m}\n{worker}\n";

#[test]
fn a_two_stage_sweep_runs_as_arrays_and_records_its_slurm_ids() {
    if !slurm_here() {
        return;
    }
    let sb = Sandbox::new();
    sb.experiment(TWO_STAGES);
    let out = sb.sweep_run(&["--executor", "slurm", "--array-parallelism", "2"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("submitted 10 job(s) as 2 Slurm array(s)"),
        "{err}"
    );
    assert!(err.contains("10 succeeded"), "{err}");

    let submitted = json(&sb.store().join("slurm/submitted.json"));
    let arrays = submitted["arrays"].as_array().unwrap();
    assert_eq!(arrays[0]["stage"], "collect");
    // train waits for the collect array.
    assert_eq!(arrays[1]["after"][0], arrays[0]["job_id"]);
    let script = std::fs::read_to_string(sb.store().join("slurm/sweep-t-train-0.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-7%2\n"), "{script}");

    for run in sb.run_dirs() {
        let status = sb.status(&run);
        assert_eq!(status["state"], "succeeded", "{}", run.display());
        let manifest = json(&run.join("manifest.json"));
        let ex = &manifest["executor"];
        assert_eq!(ex["kind"], "slurm");
        assert!(
            ex["job_id"].as_str().unwrap().parse::<u64>().is_ok(),
            "{ex}"
        );
        assert!(
            ex["array_task_id"].is_string() && ex["node"].is_string(),
            "{ex}"
        );
        assert!(run.join("metrics.parquet").exists());
    }

    // A duplicate of a finished task leaves the run alone.
    let spec = sb.store().join("slurm/sweep-t-train-0.json");
    let again = sb.run(&["task", spec.to_str().unwrap(), "--index", "0"]);
    assert_eq!(again.status.code(), Some(0), "{}", stderr(&again));
    for run in sb.run_dirs() {
        assert_eq!(attempts(&run).len(), 1, "{}", run.display());
    }
    // A second `sweep run` finds nothing to submit.
    let out = sb.sweep_run(&["--executor", "slurm"]);
    assert_eq!(out.status.code(), Some(0));
    assert!(
        stderr(&out).contains("nothing to submit"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_task_leaves_a_run_another_runner_has_claimed() {
    if !slurm_here() {
        return;
    }
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nstages: [{name: train}]\n{worker}\n",
    );
    let plan = sb.run(&[
        "plan",
        "exp.yaml",
        "--store",
        sb.store().to_str().unwrap(),
        "--json",
    ]);
    let plan: Value = serde_json::from_slice(&plan.stdout).unwrap();
    let id = plan["jobs"][0]["id"].as_str().unwrap().to_string();
    let run = sb.store().join("runs").join(&id);
    std::fs::create_dir_all(&run).unwrap();
    let claim = std::fs::File::create(run.join("claim")).unwrap();
    claim.try_lock().unwrap();
    let out = sb.sweep_run(&["--executor", "slurm"]);
    assert_ne!(out.status.code(), Some(0), "{}", stderr(&out));
    let log_dir = sb.store().join("slurm/logs");
    let logs: String = std::fs::read_dir(&log_dir)
        .unwrap()
        .map(|e| std::fs::read_to_string(e.unwrap().path()).unwrap())
        .collect();
    assert!(logs.contains("is being run by"), "{logs}");
    assert!(attempts(&run).is_empty(), "the claimed run was run");
    drop(claim);
}

#[test]
fn a_failed_task_is_retried_then_reported() {
    if !slurm_here() {
        return;
    }
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1]\nenvs: [a]\nmethods: [m]\nstages: [{name: train}]\nparams: {fail: [1]}\nretry: {retries: 1, backoff: 0s}\n{worker}\n",
    );
    let out = sb.sweep_run(&["--executor", "slurm"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("1 succeeded, 1 failed"), "{err}");
    assert!(err.contains("failing on purpose for seed 1"), "{err}");
    let failed = sb
        .run_dirs()
        .into_iter()
        .find(|r| sb.status(r)["state"] == "failed")
        .unwrap();
    let a = attempts(&failed);
    assert_eq!(a.len(), 2, "one retry");
    assert!(
        a.iter()
            .all(|a| a["reason"] == "error" && a["exit_code"] == 1)
    );
    let status = sb.run(&["status", sb.store().to_str().unwrap()]);
    assert!(
        stdout(&status).contains("1 done, 1 failed"),
        "{}",
        stdout(&status)
    );
}

#[test]
fn a_detached_sweep_is_cancelled_and_its_attempts_recorded() {
    if !slurm_here() {
        return;
    }
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1, 2, 3]\nenvs: [a]\nmethods: [m]\nstages: [{name: train}]\nparams: {sleep: 300}\n{worker}\n",
    );
    let started = Instant::now();
    let out = sb.sweep_run(&["--executor", "slurm", "--detach"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        started.elapsed() < Duration::from_secs(10),
        "--detach waited"
    );
    assert!(!sb.store().join("sweep.lock").exists() || !is_locked(&sb.store()));
    let running = |sb: &Sandbox| {
        sb.run_dirs()
            .iter()
            .filter(|r| r.join("pid").exists())
            .count()
    };
    wait_for("two running workers", Duration::from_secs(300), || {
        running(&sb) >= 2
    });
    let status = sb.run(&["status", sb.store().to_str().unwrap()]);
    let text = stdout(&status);
    assert!(
        text.contains("2 running") && text.contains("queued on Slurm"),
        "{text}"
    );

    // Submitting again leaves what is queued to the first submission.
    let again = sb.sweep_run(&["--executor", "slurm", "--detach"]);
    assert_eq!(again.status.code(), Some(0), "{}", stderr(&again));
    assert!(
        stderr(&again).contains("4 job(s) still queued or running from an earlier submission"),
        "{}",
        stderr(&again)
    );
    let submitted = json(&sb.store().join("slurm/submitted.json"));
    assert_eq!(submitted["arrays"].as_array().unwrap().len(), 1);

    let out = sb.run(&["cancel", sb.store().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    wait_for("the queue to empty", Duration::from_secs(120), || {
        queue_empty(&sb.store())
    });
    let mut interrupted = 0;
    for run in sb.run_dirs() {
        let Some(pid) = read_pid(&run.join("pid")) else {
            continue;
        };
        wait_for("the worker to end", Duration::from_secs(30), || !alive(pid));
        wait_for(
            "the attempt to be recorded",
            Duration::from_secs(30),
            || {
                attempts(&run)
                    .last()
                    .is_some_and(|a| a["reason"].is_string())
            },
        );
        let a = attempts(&run);
        assert_eq!(
            a.last().unwrap()["reason"],
            "interrupted",
            "{}",
            run.display()
        );
        interrupted += 1;
    }
    assert!(interrupted >= 2);
    // Not requeued: a cancelled task does not ask for it.
    std::thread::sleep(Duration::from_secs(2));
    assert!(queue_empty(&sb.store()));
}

fn is_locked(store: &Path) -> bool {
    let f = std::fs::File::open(store.join("sweep.lock")).unwrap();
    matches!(f.try_lock(), Err(std::fs::TryLockError::WouldBlock))
}

/// One job that sleeps on its first attempt only; returns the store's run dir.
fn one_sleeping_job(sb: &Sandbox, params: &str) -> PathBuf {
    sb.experiment(&format!(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nstages: [{{name: train}}]\nparams: {params}\nretry: {{retries: 0}}\n{{worker}}\n"
    ));
    let out = sb.sweep_run(&["--executor", "slurm", "--detach"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    wait_for("the worker to start", Duration::from_secs(300), || {
        sb.run_dirs()
            .first()
            .is_some_and(|r| r.join("pid").exists())
    });
    sb.run_dirs().remove(0)
}

#[test]
fn a_requeued_task_runs_the_job_again() {
    if !slurm_here() {
        return;
    }
    let sb = Sandbox::new();
    let run = one_sleeping_job(&sb, "{sleep_first: 300}");
    let task = task_name(&sb.store(), run.file_name().unwrap().to_str().unwrap());
    let out = Command::new("scontrol")
        .args(["requeue", &task])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    wait_for_success_releasing(&sb.store(), &run, &task);
    let a = attempts(&run);
    assert_eq!(a.len(), 2, "{a:?}");
    assert_eq!(a[0]["reason"], "interrupted");
    assert_eq!(a[1]["reason"], "ok");
    let manifest = json(&run.join("manifest.json"));
    assert_eq!(manifest["executor"]["restart_count"], 1);
}

#[test]
fn the_end_of_allocation_warning_checkpoints_and_requeues_without_spending_retries() {
    if !slurm_here() {
        return;
    }
    let sb = Sandbox::new();
    // retries: 0, so a counted failure would end the run failed.
    let run = one_sleeping_job(&sb, "{sleep_first: 300, checkpoint: true}");
    let task = task_name(&sb.store(), run.file_name().unwrap().to_str().unwrap());
    // What `--signal=B:USR1@S` delivers before the time limit.
    let out = Command::new("scancel")
        .args(["--batch", "--signal=USR1", &task])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    wait_for_success_releasing(&sb.store(), &run, &task);
    let a = attempts(&run);
    assert_eq!(a.len(), 2, "{a:?}");
    assert_eq!(a[0]["reason"], "preempted");
    assert_eq!(a[0]["exit_code"], 85);
    assert_eq!(a[1]["reason"], "ok");
    // The second attempt started from the first one's checkpoint.
    let events = std::fs::read_to_string(run.join("events.jsonl")).unwrap();
    assert!(events.contains("\"checkpoint_of_attempt\": 1"), "{events}");
}

#[test]
fn the_smoke_experiment_runs_through_slurm() {
    if !slurm_here() {
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let sb = Sandbox::new();
    let store = sb.store();
    let out = Command::new(sweep_bin())
        .args(["run", "experiments/smoke.yaml", "--store"])
        .arg(&store)
        .args(["--executor", "slurm", "--progress", "plain"])
        .current_dir(root)
        .output()
        .unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let plan = json(&store.join("plan.json"));
    for job in plan["jobs"].as_array().unwrap() {
        let dir = store.join("runs").join(job["id"].as_str().unwrap());
        assert_eq!(sb.status(&dir)["state"], "succeeded", "{}", dir.display());
        assert_eq!(
            json(&dir.join("manifest.json"))["executor"]["kind"],
            "slurm"
        );
    }
    let report = Command::new(sweep_bin())
        .args(["report", store.to_str().unwrap(), "--quiet", "--no-figures"])
        .output()
        .unwrap();
    assert_eq!(report.status.code(), Some(0), "{}", stderr(&report));
}

fn episodes(run: &Path) -> Vec<(u64, f64)> {
    std::fs::read_to_string(run.join("events.jsonl"))
        .unwrap()
        .lines()
        // A line being written is not whole yet.
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|e| e["event"] == "episode")
        .map(|e| {
            (
                e["step"].as_u64().unwrap(),
                e["env_return"].as_f64().unwrap(),
            )
        })
        .collect()
}

fn done_summary(run: &Path) -> Value {
    let text = std::fs::read_to_string(run.join("events.jsonl")).unwrap();
    let done = text.lines().rev().find(|l| l.contains("\"done\"")).unwrap();
    serde_json::from_str::<Value>(done).unwrap()["summary"].clone()
}

#[test]
fn a_real_sac_run_warned_and_requeued_resumes_from_its_checkpoint_bit_for_bit() {
    resumes_bit_for_bit_through_slurm("sb3");
}

/// The same for the lean SAC backend (issue 16): its checkpoint holds
/// everything its next update reads.
#[test]
fn a_lean_sac_run_warned_and_requeued_resumes_from_its_checkpoint_bit_for_bit() {
    resumes_bit_for_bit_through_slurm("lean");
}

/// A real SAC run of `backend`, once whole and once through Slurm with an
/// end-of-allocation warning at step 2000: the same episodes and policy.
fn resumes_bit_for_bit_through_slurm(backend: &str) {
    if !slurm_here() {
        return;
    }
    // One at a time: each runs two real SAC jobs on the 2-CPU test node, and
    // once, side by side beside a running sweep, a requeued task did not
    // finish within its 600 s wait.
    static ONE_SAC_TEST: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _turn = ONE_SAC_TEST.lock().unwrap_or_else(|e| e.into_inner());
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let sb = Sandbox::new();
    let file = sb.path().join("resume.yaml");
    std::fs::write(
        &file,
        format!("name: resume\nseeds: [0]\nenvs: [inverted_double_pendulum]\nmethods: [env_reward]\nstages: [{{name: train}}]\nparams: {{sac: {{backend: {backend}, total_steps: 5000, learning_starts: 500, buffer_size: 10000, net_arch: [64, 64]}}}}\nresources: {{threads: 1}}\nretry: {{retries: 0}}\n"),
    )
    .unwrap();
    let sweep = |store: &Path, extra: &[&str]| {
        Command::new(sweep_bin())
            .arg("run")
            .arg(&file)
            .arg("--store")
            .arg(store)
            .args(["--progress", "plain"])
            .args(extra)
            .current_dir(root)
            .output()
            .unwrap()
    };
    let (whole, stopped) = (sb.path().join("whole"), sb.path().join("stopped"));
    let out = sweep(&whole, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));

    let out = sweep(&stopped, &["--executor", "slurm", "--detach"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let id = std::fs::read_dir(whole.join("runs"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .file_name();
    let run = stopped.join("runs").join(&id);
    wait_for("SAC to pass step 2000", Duration::from_secs(900), || {
        episodes_or_empty(&run)
            .last()
            .is_some_and(|(step, _)| *step >= 2000)
    });
    let task = task_name(&stopped, id.to_str().unwrap());
    let out = Command::new("scancel")
        .args(["--batch", "--signal=USR1", &task])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    wait_for_success_releasing(&stopped, &run, &task);

    let a = attempts(&run);
    let reasons: Vec<&Value> = a.iter().map(|a| &a["reason"]).collect();
    assert_eq!(reasons, ["preempted", "ok"]);
    let text = std::fs::read_to_string(run.join("events.jsonl")).unwrap();
    assert!(text.contains("\"event\": \"resumed\""), "no resume");
    let reference = whole.join("runs").join(&id);
    assert_eq!(episodes(&run), episodes(&reference));
    let (s, r) = (done_summary(&run), done_summary(&reference));
    assert_eq!(s["sac"]["backend"], backend);
    assert_eq!(s["policy_sha256"], r["policy_sha256"]);
    assert!(!run.join("artifacts/checkpoint").exists());
}

fn episodes_or_empty(run: &Path) -> Vec<(u64, f64)> {
    if run.join("events.jsonl").exists() {
        episodes(run)
    } else {
        Vec::new()
    }
}
