//! Stopping `sweep run`: Ctrl-C/SIGTERM stop workers and record them as
//! interrupted; SIGKILL at any moment leaves no orphans and nothing corrupt,
//! and the next run finishes every job exactly once.
#![cfg(target_os = "linux")]

mod common;
use std::time::{Duration, Instant};

use common::*;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde_json::Value;

/// Every sweep that starts removes the cgroups of dead sweeps and kills
/// what is left in them, whichever test's they are: the test that counts
/// its own leftovers being reaped runs alone (write), the others beside
/// each other (read).
static LEFTOVERS: std::sync::RwLock<()> = std::sync::RwLock::new(());

fn shared() -> std::sync::RwLockReadGuard<'static, ()> {
    LEFTOVERS.read().unwrap_or_else(|p| p.into_inner())
}

fn worker_pids(sb: &Sandbox) -> Vec<i32> {
    sb.run_dirs()
        .iter()
        .filter_map(|d| read_pid(&d.join("pid")))
        .collect()
}

#[test]
fn sigint_and_sigterm_interrupt_running_workers() {
    let _shared = shared();
    for signal in [Signal::SIGINT, Signal::SIGTERM] {
        let sb = Sandbox::new();
        sb.experiment(
            "name: t\nseeds: [0, 1, 2]\nenvs: [a]\nmethods: [m]\nparams: {sleep: 60}\n{worker}\n",
        );
        let mut child = sb
            .cmd(&[
                "run",
                "exp.yaml",
                "--store",
                "store",
                "--jobs",
                "2",
                "--progress",
                "plain",
            ])
            .spawn()
            .unwrap();
        wait_until("two workers", Duration::from_secs(20), || {
            worker_pids(&sb).len() == 2
        });
        let pids = worker_pids(&sb);
        kill(Pid::from_raw(child.id() as i32), signal).unwrap();
        let code = child.wait().unwrap().code();
        assert_eq!(code, Some(130), "{signal:?}");
        for pid in pids {
            assert!(!alive(pid), "worker {pid} survived {signal:?}");
        }
        let states: Vec<Value> = sb.run_dirs().iter().map(|d| sb.status(d)).collect();
        assert_eq!(states.len(), 2, "the third job was never started");
        for s in states {
            assert_eq!(s["state"], "interrupted");
            assert_eq!(s["attempts"][0]["reason"], "interrupted");
        }
        // Interruptions don't spend the retry budget: the rerun finishes.
        let out = sb.sweep_run(&["--set", "params.sleep=0"]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    }
}

#[test]
fn second_ctrl_c_kills_at_once() {
    let _shared = shared();
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {sleep: 60, ignore_term: true}\n{worker}\n");
    let mut child = sb
        .cmd(&[
            "run",
            "exp.yaml",
            "--store",
            "store",
            "--grace",
            "60",
            "--progress",
            "none",
        ])
        .spawn()
        .unwrap();
    wait_until("the worker", Duration::from_secs(20), || {
        worker_pids(&sb).len() == 1
    });
    let pid = Pid::from_raw(child.id() as i32);
    kill(pid, Signal::SIGINT).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let started = Instant::now();
    kill(pid, Signal::SIGINT).unwrap();
    assert_eq!(child.wait().unwrap().code(), Some(130));
    assert!(
        started.elapsed() < Duration::from_secs(10),
        "the grace period was not cut short"
    );
    assert!(!alive(worker_pids(&sb)[0]));
}

#[test]
fn sigkill_leaves_no_orphans_and_resume_completes_each_job_once() {
    let _shared = shared();
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: {count: 10}\nenvs: [a, b]\nmethods: [m]\nparams: {sleep: 0.3}\n{worker}\n",
    );
    let mut seen_pids = Vec::new();
    // Kill at different moments: before, during and between workers.
    for (round, delay_ms) in [40u64, 250, 600, 900, 1300].into_iter().enumerate() {
        let mut child = sb
            .cmd(&[
                "run",
                "exp.yaml",
                "--store",
                "store",
                "--jobs",
                "2",
                "--progress",
                "none",
            ])
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGKILL);
        let _ = child.wait();
        seen_pids.extend(worker_pids(&sb));
        // The kernel delivers the parent-death signal promptly.
        wait_until(
            &format!("orphans to die (round {round})"),
            Duration::from_secs(5),
            || seen_pids.iter().all(|p| !alive(*p)),
        );
    }
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let dirs = sb.run_dirs();
    assert_eq!(dirs.len(), 20);
    for d in &dirs {
        let status = sb.status(d);
        assert_eq!(status["state"], "succeeded");
        let attempts = status["attempts"].as_array().unwrap();
        let ok = attempts.iter().filter(|a| a["reason"] == "ok").count();
        assert_eq!(ok, 1, "{}: {attempts:?}", d.display());
        assert_eq!(attempts.last().unwrap()["reason"], "ok");
        for a in &attempts[..attempts.len() - 1] {
            assert_eq!(a["reason"], "interrupted", "{a}");
        }
        // Every JSON file parses, every line of the events too.
        for f in ["job.json", "manifest.json"] {
            let _: Value = serde_json::from_slice(&std::fs::read(d.join(f)).unwrap()).unwrap();
        }
        for line in std::fs::read_to_string(d.join("events.jsonl"))
            .unwrap()
            .lines()
        {
            let _: Value = serde_json::from_str(line).unwrap();
        }
    }
    assert!(
        sb.files()
            .iter()
            .all(|p| !p.to_str().unwrap().contains(".tmp-")),
        "temp files left"
    );
    let plan: Value = serde_json::from_slice(
        &sb.run(&["plan", "exp.yaml", "--store", "store", "--json"])
            .stdout,
    )
    .unwrap();
    assert_eq!(plan["totals"]["done"], 20);
}

#[test]
fn leftovers_of_a_sigkilled_sweep_are_reaped_on_resume() {
    let _alone = LEFTOVERS.write().unwrap_or_else(|p| p.into_inner());
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {sleep: 60, child: true}\n{worker}\n");
    let mut child = sb
        .cmd(&["run", "exp.yaml", "--store", "store", "--progress", "none"])
        .spawn()
        .unwrap();
    wait_until("the grandchild", Duration::from_secs(20), || {
        sb.run_dirs()
            .first()
            .is_some_and(|d| read_pid(&d.join("child.pid")).is_some())
    });
    let dir = sb.run_dirs()[0].clone();
    let worker = read_pid(&dir.join("pid")).unwrap();
    let grandchild = read_pid(&dir.join("child.pid")).unwrap();
    kill(Pid::from_raw(child.id() as i32), Signal::SIGKILL).unwrap();
    child.wait().unwrap();
    wait_until(
        "the worker to die with sweep",
        Duration::from_secs(5),
        || !alive(worker),
    );
    // The grandchild was not the parent-death signal's business...
    assert!(alive(grandchild));
    // ...but the next run on the store finds and kills it, whatever it
    // runs: through the dead sweep's cgroup where there is one (as root on
    // Linux), else through the run's recorded process group.
    let out = sb.sweep_run(&["--set", "params.sleep=0", "--set", "params.child=false"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("killed 1 leftover process(es)")
            || err.contains("killed 1 process(es) left in the cgroups of sweeps that died"),
        "{err}"
    );
    wait_until("the grandchild to die", Duration::from_secs(5), || {
        !alive(grandchild)
    });
}

#[test]
fn a_checkpointing_worker_resumes_after_ctrl_c_and_after_asking_to_be_requeued() {
    let _shared = shared();
    let sb = Sandbox::new();
    // retries: 0, so an attempt counted as a failure would end the run.
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {sleep_first: 60, checkpoint: true}\nretry: {retries: 0}\n{worker}\n",
    );
    let args = ["run", "exp.yaml", "--store", "store", "--progress", "plain"];
    let mut child = sb.cmd(&args).spawn().unwrap();
    wait_until("the worker", Duration::from_secs(20), || {
        worker_pids(&sb).len() == 1
    });
    // Ctrl-C: sweep stops the worker, which checkpoints and exits 85.
    kill(Pid::from_raw(child.id() as i32), Signal::SIGINT).unwrap();
    assert_eq!(child.wait().unwrap().code(), Some(130));
    let run = sb.run_dirs().remove(0);
    let status = sb.status(&run);
    assert_eq!(status["state"], "interrupted");
    assert_eq!(status["attempts"][0]["reason"], "preempted");

    // The next sweep resumes from the checkpoint (attempt 2 does not sleep).
    let out = sb.run(&args);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let events = std::fs::read_to_string(run.join("events.jsonl")).unwrap();
    assert!(events.contains("\"checkpoint_of_attempt\": 1"), "{events}");

    // A worker that checkpoints on its own (here: told by a signal sweep
    // did not send) is restarted at once, without spending the budget.
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {sleep_first: 60, checkpoint: true}\nretry: {retries: 0}\n{worker}\n",
    );
    let child = sb.cmd(&args).spawn().unwrap();
    wait_until("the worker", Duration::from_secs(20), || {
        worker_pids(&sb).len() == 1
    });
    kill(Pid::from_raw(worker_pids(&sb)[0]), Signal::SIGTERM).unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let status = sb.status(&sb.run_dirs()[0]);
    let reasons: Vec<&Value> = status["attempts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| &a["reason"])
        .collect();
    assert_eq!(reasons, ["preempted", "ok"]);
}

/// Issue 14: the stop deadline (grace + 5 s after the first stop) killed
/// every worker's process group but not a descendant that left it
/// (setsid), which outlived the sweep. Here the runner is stuck in a
/// system call (an open(2) of a FIFO nobody writes), so only the deadline
/// can end the sweep; the escaped descendant must die with it.
#[test]
fn the_stop_deadline_kills_descendants_that_left_the_process_group() {
    let _shared = shared();
    if !cgroups_writable() {
        eprintln!("skipped: no writable memory cgroup here");
        return;
    }
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {escape: true, fifo_events: true}\n{worker}\n",
    );
    let child = sb
        .cmd(&[
            "run",
            "exp.yaml",
            "--store",
            "store",
            "--grace",
            "1",
            "--progress",
            "none",
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let fifo = |sb: &Sandbox| {
        sb.run_dirs().first().is_some_and(|d| {
            use std::os::unix::fs::FileTypeExt;
            std::fs::metadata(d.join("events.jsonl")).is_ok_and(|m| m.file_type().is_fifo())
        })
    };
    wait_until("the FIFO", Duration::from_secs(20), || fifo(&sb));
    let dir = sb.run_dirs()[0].clone();
    let escaped = read_pid(&dir.join("escaped.pid")).unwrap();
    // The runner polls events.jsonl every 200 ms: let it block.
    std::thread::sleep(Duration::from_millis(600));
    let started = Instant::now();
    kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM).unwrap();
    let out = child.wait_with_output().unwrap();
    let took = started.elapsed();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(
        err.contains("still not stopped 6s after the stop began"),
        "{err}"
    );
    assert!(took < Duration::from_secs(1 + 5 + 3), "took {took:?}");
    wait_until(
        "the escaped descendant to die",
        Duration::from_secs(2),
        || !alive(escaped),
    );
}
