//! `sweep run` with a fixture worker: store layout, resume, retries, the
//! lock, timeouts, plan states and superseded runs.

mod common;
use common::*;
use serde_json::Value;
use std::path::Path;
use std::process::Command;

const GRID: &str = "name: t\nseeds: [0, 1]\nenvs: [a, b]\nmethods: [m, n]\nretry: {retries: 1, backoff: 0}\n{worker}\n";

fn plan_json(sb: &Sandbox, file: &str) -> Value {
    let store = sb.store();
    let out = sb.run(&["plan", file, "--store", store.to_str().unwrap(), "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn plan_expands_seed_major_with_stable_ids() {
    let sb = Sandbox::new();
    sb.experiment(GRID);
    let plan = plan_json(&sb, "exp.yaml");
    let jobs = plan["jobs"].as_array().unwrap();
    assert_eq!(jobs.len(), 8);
    let coords: Vec<(u64, &str, &str)> = jobs
        .iter()
        .map(|j| {
            (
                j["seed"].as_u64().unwrap(),
                j["env"].as_str().unwrap(),
                j["method"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        coords[..4],
        [(0, "a", "m"), (0, "a", "n"), (0, "b", "m"), (0, "b", "n")]
    );
    assert!(coords[4..].iter().all(|c| c.0 == 1));
    let id = jobs[0]["id"].as_str().unwrap();
    assert!(id.starts_with("train.a.m.s0-"), "{id}");
    assert_eq!(
        plan_json(&sb, "exp.yaml")["jobs"][0]["id"],
        jobs[0]["id"],
        "ids are deterministic"
    );
    assert_eq!(plan["totals"]["pending"], 8);
}

#[test]
fn ids_ignore_memory_time_and_retries_but_not_params_or_threads() {
    let sb = Sandbox::new();
    sb.experiment(GRID);
    let base = plan_json(&sb, "exp.yaml")["jobs"][0]["id"].clone();
    let with = |extra: &str| {
        sb.experiment_named("b.yaml", &format!("{GRID}{extra}"));
        plan_json(&sb, "b.yaml")["jobs"][0]["id"].clone()
    };
    assert_eq!(with("resources: {memory: 2G, time_limit: 1h}\n"), base);
    assert_ne!(with("resources: {threads: 2}\n"), base);
    assert_ne!(with("params: {lr: 0.1}\n"), base);
}

#[test]
fn dag_needs_match_shared_axes() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1]\nenvs: [a, b]\nmethods: [m]\nstages:\n  - {name: train, needs: [collect]}\n  - {name: collect, over: [env], seed: 7}\n{worker}\n",
    );
    let plan = plan_json(&sb, "exp.yaml");
    let jobs = plan["jobs"].as_array().unwrap();
    assert_eq!(jobs.len(), 6);
    // collect comes first although the file lists it second.
    assert_eq!(jobs[0]["stage"], "collect");
    assert_eq!(jobs[0]["seed"], 7);
    assert!(jobs[0]["id"].as_str().unwrap().starts_with("collect.a-"));
    let collect_a = jobs[0]["id"].clone();
    for j in &jobs[2..] {
        assert_eq!(j["needs"].as_array().unwrap().len(), 1);
        if j["env"] == "a" {
            assert_eq!(j["needs"][0], collect_a);
        }
    }

    // The DAG runs: dependents see their upstream's artifacts path.
    let out = sb.sweep_run(&["--jobs", "2"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let train = sb
        .run_dirs()
        .into_iter()
        .find(|d| {
            d.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("train.a.m.s1")
        })
        .unwrap();
    let job: Value =
        serde_json::from_slice(&std::fs::read(train.join("job.json")).unwrap()).unwrap();
    let need = &job["needs"]["collect"][0];
    assert_eq!(need["id"], collect_a);
    assert!(train.join(need["artifacts"].as_str().unwrap()).is_dir());
}

#[test]
fn variants_are_their_own_rows_but_run_the_method_they_use() {
    let sb = Sandbox::new();
    let plain = "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{worker}\n";
    sb.experiment_named("plain.yaml", plain);
    let plain_id = plan_json(&sb, "plain.yaml")["jobs"][0]["id"].clone();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods:\n  m: {}\n  m-hot: {use: m, params: {temp: 2}}\n{worker}\n",
    );
    let plan = plan_json(&sb, "exp.yaml");
    assert_eq!(
        plan["jobs"][0]["id"], plain_id,
        "a plain entry's id is unchanged"
    );
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let dir = sb
        .run_dirs()
        .into_iter()
        .find(|d| {
            d.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("train.a.m-hot.s0-")
        })
        .expect("the variant's run is named after the variant");
    let job: Value = serde_json::from_slice(&std::fs::read(dir.join("job.json")).unwrap()).unwrap();
    assert_eq!(job["method"], "m", "the worker is told what to run");
    assert_eq!(job["names"]["method"], "m-hot");
    assert_eq!(job["params"]["temp"], 2);
}

#[test]
fn run_writes_the_store_and_resume_skips_done_runs() {
    let sb = Sandbox::new();
    sb.experiment(GRID);
    let out = sb.sweep_run(&["--jobs", "2"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(stderr(&out).contains("8 succeeded"), "{}", stderr(&out));
    for f in ["experiment.yaml", "plan.json", "sweep.lock"] {
        assert!(sb.store().join(f).is_file(), "{f}");
    }
    let dirs = sb.run_dirs();
    assert_eq!(dirs.len(), 8);
    for d in &dirs {
        for f in [
            "job.json",
            "status.json",
            "manifest.json",
            "events.jsonl",
            "stdout.log",
            "stderr.log",
            "metrics.parquet",
        ] {
            assert!(d.join(f).is_file(), "{}/{f}", d.display());
        }
        let status = sb.status(d);
        assert_eq!(status["state"], "succeeded");
        assert_eq!(status["attempts"][0]["reason"], "ok");
        assert_eq!(status["attempts"][0]["exit_code"], 0);
        let env: Value =
            serde_json::from_slice(&std::fs::read(d.join("env.json")).unwrap()).unwrap();
        assert_eq!(env["OMP_NUM_THREADS"], "1");
        assert_eq!(env["MKL_NUM_THREADS"], "1");
        let manifest: Value =
            serde_json::from_slice(&std::fs::read(d.join("manifest.json")).unwrap()).unwrap();
        assert_eq!(manifest["threads"], 1);
        assert!(manifest["sweep"]["host"].is_string());
        assert!(manifest["sweep"]["cpu"].is_string());
        assert!(manifest["sweep"]["command_line"].is_array());
        assert_eq!(manifest["worker"]["event"], "start", "start event recorded");
    }
    // Temp files of atomic writes never stay behind.
    assert!(
        sb.files()
            .iter()
            .all(|p| !p.file_name().unwrap().to_str().unwrap().contains(".tmp-"))
    );

    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(0));
    assert!(
        stderr(&out).contains("0 succeeded, 8 already done"),
        "{}",
        stderr(&out)
    );
    assert_eq!(plan_json(&sb, "exp.yaml")["totals"]["done"], 8);
}

#[test]
fn metrics_parquet_holds_one_row_per_episode_and_metric() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [3]\nenvs: [a]\nmethods: [m]\nparams: {episodes: 4}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let parquet = std::fs::read(sb.run_dirs()[0].join("metrics.parquet")).unwrap();
    assert_eq!(&parquet[..4], b"PAR1");
    let status = sb.status(&sb.run_dirs()[0]);
    assert_eq!(
        status["outputs"]["metrics.parquet"]["bytes"],
        parquet.len() as u64
    );
    // Content is checked through polars in the library's own tests; here,
    // that the columns exist in the footer.
    let text = String::from_utf8_lossy(&parquet);
    for col in ["job_id", "env_return", "episode", "learned_return", "step"] {
        assert!(text.contains(col), "{col}");
    }
}

#[test]
fn a_lost_table_is_rebuilt_from_intact_events_without_rerunning_the_worker() {
    // metrics.parquet is written without an fsync (see runner::ingest): a
    // crash may cut it. Its events are the record of the run, so the next
    // sweep rebuilds the same bytes from them; only when the events are
    // damaged too does the worker run again.
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1, 2]\nenvs: [a]\nmethods: [m]\nparams: {episodes: 3}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&["--jobs", "2"]).status.code(), Some(0));
    let dirs = sb.run_dirs();
    let read = |d: &std::path::Path, f: &str| std::fs::read(d.join(f)).unwrap();
    let tables: Vec<Vec<u8>> = dirs.iter().map(|d| read(d, "metrics.parquet")).collect();
    let statuses: Vec<Vec<u8>> = dirs.iter().map(|d| read(d, "status.json")).collect();
    std::fs::remove_file(dirs[0].join("metrics.parquet")).unwrap();
    std::fs::write(dirs[1].join("metrics.parquet"), &tables[1][..100]).unwrap();
    // Run 2: the events are cut as well, so nothing can be rebuilt.
    std::fs::write(dirs[2].join("metrics.parquet"), b"").unwrap();
    let events = read(&dirs[2], "events.jsonl");
    std::fs::write(dirs[2].join("events.jsonl"), &events[..events.len() / 2]).unwrap();

    let out = sb.sweep_run(&["--jobs", "2"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert_eq!(
        err.matches("rebuilt it from the run's intact events")
            .count(),
        2,
        "{err}"
    );
    for i in [0, 1] {
        assert!(
            read(&dirs[i], "metrics.parquet") == tables[i],
            "run {i}'s table differs"
        );
        assert!(
            read(&dirs[i], "status.json") == statuses[i],
            "run {i} was run again"
        );
    }
    let rerun = sb.status(&dirs[2]);
    assert_eq!(rerun["attempts"].as_array().unwrap().len(), 2, "{rerun}");
    assert_eq!(rerun["state"], "succeeded", "{rerun}");
    assert_eq!(plan_json(&sb, "exp.yaml")["totals"]["done"], 3);
    // The rebuilt table carries its recorded time again: the next start
    // finds it intact by size and time, without hashing it.
    let recorded = &sb.status(&dirs[0])["outputs"]["metrics.parquet"]["modified_ns"];
    let now = std::fs::metadata(dirs[0].join("metrics.parquet"))
        .unwrap()
        .modified()
        .unwrap()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    assert_eq!(recorded.as_u64(), Some(now));
}

#[test]
fn failures_are_retried_with_every_attempt_recorded() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {fail_attempts: 1}\nretry: {retries: 2, backoff: 0}\n{worker}\n");
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let d = &sb.run_dirs()[0];
    let status = sb.status(d);
    let attempts = status["attempts"].as_array().unwrap();
    assert_eq!(attempts.len(), 2);
    assert_eq!(attempts[0]["reason"], "error");
    assert_eq!(attempts[0]["exit_code"], 1);
    assert!(
        attempts[0]["message"]
            .as_str()
            .unwrap()
            .contains("failing on purpose on attempt 1")
    );
    assert_eq!(attempts[1]["reason"], "ok");
    // The failed attempt's logs are kept.
    let old = std::fs::read_to_string(d.join("attempts/1/stderr.log")).unwrap();
    assert!(old.contains("failing on purpose"));
}

#[test]
fn a_temporary_failure_says_why() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {exit: 75}\nretry: {retries: 0}\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(1));
    let status = sb.status(&sb.run_dirs()[0]);
    assert_eq!(
        status["attempts"][0]["message"],
        "temporary failure (exit 75): exiting with 75 on purpose"
    );
}

#[test]
fn budget_spent_then_retry_failed_grants_a_new_one() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0, 1]\nenvs: [a]\nmethods: [m]\nparams: {fail: [1]}\nretry: {retries: 1, backoff: 0}\n{worker}\n");
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("1 succeeded, 1 failed"),
        "{}",
        stderr(&out)
    );
    let failed = sb
        .run_dirs()
        .into_iter()
        .find(|d| sb.status(d)["state"] == "failed")
        .unwrap();
    assert_eq!(sb.status(&failed)["attempts"].as_array().unwrap().len(), 2);

    // Budget spent: the next run does not retry it.
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--retry-failed"), "{}", stderr(&out));
    assert_eq!(sb.status(&failed)["attempts"].as_array().unwrap().len(), 2);
    let plan = plan_json(&sb, "exp.yaml");
    assert_eq!(plan["totals"]["failed"], 1);

    // --retry-failed: two more attempts.
    let out = sb.sweep_run(&["--retry-failed"]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(sb.status(&failed)["attempts"].as_array().unwrap().len(), 4);

    // status shows the failure with its stderr.
    let out = sb.run(&["status", sb.store().to_str().unwrap()]);
    let text = stdout(&out);
    assert!(text.contains("1 done, 1 failed"), "{text}");
    assert!(text.contains("failing on purpose for seed 1"), "{text}");
}

#[test]
fn bad_spec_exit_is_not_retried() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {exit: 2}\nretry: {retries: 3, backoff: 0}\n{worker}\n");
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(1));
    let status = sb.status(&sb.run_dirs()[0]);
    assert_eq!(status["attempts"].as_array().unwrap().len(), 1);
    assert_eq!(status["attempts"][0]["reason"], "bad_spec");
}

/// Protocol violations are the worker's deterministic bugs: one attempt,
/// its own reason, never retried (issue 14).
#[test]
fn exit_zero_without_done_is_a_protocol_error_and_not_retried() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {no_done: true}\nretry: {retries: 2, backoff: 0s}\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(1));
    let status = sb.status(&sb.run_dirs()[0]);
    assert_eq!(status["attempts"].as_array().unwrap().len(), 1);
    assert_eq!(status["attempts"][0]["reason"], "protocol_error");
    assert_eq!(
        status["attempts"][0]["message"],
        "exited 0 without a `done` event (a protocol error: not retried)"
    );
    // A second sweep does not spend the budget on it either.
    let again = sb.sweep_run(&[]);
    assert_eq!(again.status.code(), Some(1));
    assert!(
        stderr(&again).contains("protocol error: not retried"),
        "{}",
        stderr(&again)
    );
    assert_eq!(
        sb.status(&sb.run_dirs()[0])["attempts"]
            .as_array()
            .unwrap()
            .len(),
        1
    );
}

#[test]
fn a_nan_in_events_names_the_line_column_and_nan() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {raw_line: '{\"event\": \"episode\", \"env_return\": NaN}'}\nretry: {retries: 2, backoff: 0s}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(1));
    let status = sb.status(&sb.run_dirs()[0]);
    assert_eq!(status["attempts"].as_array().unwrap().len(), 1);
    assert_eq!(status["attempts"][0]["reason"], "protocol_error");
    // The fixture writes start, 3 x (progress, episode), metric and a
    // custom event (9 lines) before the raw one; NaN starts at column 36.
    let message = status["attempts"][0]["message"].as_str().unwrap();
    assert!(
        message.starts_with("events.jsonl line 10, column 36: NaN is not JSON"),
        "{message}"
    );
    assert!(!message.contains("line 1 column"), "{message}");
}

#[test]
fn downstream_of_a_failed_job_is_skipped() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nstages:\n  - {name: collect, over: [env], params: {exit: 1}}\n  - {name: train, needs: [collect]}\nretry: {retries: 0}\n{worker}\n",
    );
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("1 failed, 1 skipped"),
        "{}",
        stderr(&out)
    );
    assert_eq!(
        sb.run_dirs().len(),
        1,
        "the skipped job never got a run directory"
    );
}

#[test]
fn timeout_kills_the_whole_process_group() {
    let sb = Sandbox::new();
    // 3 s: on a loaded machine Python took over 1 s to start, and the
    // SIGTERM came before the worker ignored it (signal 15, not 9).
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {sleep: 60, child: true, ignore_term: true}\nresources: {time_limit: 3s}\nretry: {retries: 0}\n{worker}\n",
    );
    let started = std::time::Instant::now();
    let out = sb.sweep_run(&["--grace", "1"]);
    assert!(started.elapsed().as_secs() < 30);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let d = &sb.run_dirs()[0];
    let status = sb.status(d);
    assert_eq!(status["attempts"][0]["reason"], "timeout");
    assert_eq!(
        status["attempts"][0]["signal"], 9,
        "TERM was ignored, so KILL ended it"
    );
    let worker = read_pid(&d.join("pid")).unwrap();
    let child = read_pid(&d.join("child.pid")).unwrap();
    assert!(!alive(worker), "worker {worker} survived");
    assert!(!alive(child), "grandchild {child} survived");
}

/// A worker that checkpoints at its time limit resumes in the next
/// attempt without spending the retry budget, as at Slurm's warning
/// before its own limit; one that does not checkpoint times out (above).
#[test]
fn a_time_limit_the_worker_checkpoints_at_keeps_the_retry_budget() {
    let sb = Sandbox::new();
    // Attempt 1 sleeps past its 3 s; the resumed attempt 2 does not.
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {sleep_first: 30, checkpoint: true}\nresources: {time_limit: 3s}\nretry: {retries: 0}\n{worker}\n",
    );
    let out = sb.sweep_run(&["--grace", "5"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let d = &sb.run_dirs()[0];
    let status = sb.status(d);
    assert_eq!(status["state"], "succeeded", "{status}");
    let attempts = status["attempts"].as_array().unwrap();
    assert_eq!(attempts.len(), 2, "{status}");
    assert_eq!(attempts[0]["reason"], "preempted");
    assert_eq!(attempts[0]["exit_code"], 85);
    let message = attempts[0]["message"].as_str().unwrap();
    assert!(
        message.starts_with("time limit of 3s reached; the worker checkpointed"),
        "{message}"
    );
    let events = std::fs::read_to_string(d.join("events.jsonl")).unwrap();
    assert!(
        events.contains(r#""event": "resumed", "checkpoint_of_attempt": 1"#),
        "{events}"
    );
}

/// A worker that checkpoints at every time limit but never finishes would
/// be requeued for good; past the requeue bound its time limit counts as a
/// timeout, which spends the budget (none here), so the job ends failed.
/// (2 s a limit: time for a busy machine to start the worker and install
/// its SIGTERM handler, 21 times.)
#[test]
fn past_its_requeues_a_checkpointed_time_limit_is_a_timeout() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {sleep: 60, checkpoint: true}\nresources: {time_limit: 2s}\nretry: {retries: 0}\n{worker}\n",
    );
    let out = sb.sweep_run(&["--grace", "5"]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let status = sb.status(&sb.run_dirs()[0]);
    assert_eq!(status["state"], "failed", "{status}");
    let attempts = status["attempts"].as_array().unwrap();
    // The bound is sweep's documented 20 requeues, written out rather than
    // read from the code under test.
    assert_eq!(attempts.len(), 21, "{status}");
    for a in &attempts[..20] {
        assert_eq!(a["reason"], "preempted", "{status}");
    }
    let last = &attempts[20];
    assert_eq!(last["reason"], "timeout", "{status}");
    assert_eq!(last["exit_code"], 85, "{status}");
    let message = last["message"].as_str().unwrap();
    assert!(message.contains("requeues are spent"), "{message}");
}

/// Many jobs that end at once: the run loop used to stop when every
/// runner had ended before it took back their slots, leaving the rest of
/// the queue "not started" with exit 1 and no reason (6 sweeps in 10 of
/// 1,000 one-liner jobs on tmpfs, where no fsync slows the runners). On
/// tmpfs, if there is one, to keep the jobs as short as they get.
#[test]
fn a_sweep_of_many_instant_jobs_runs_them_all() {
    let sb = Sandbox::new();
    sb.experiment(
        r#"name: t
seeds: {count: 400}
envs: [a]
methods: [m]
retry: {retries: 0}
worker:
  command: [sh, -c, 'printf "{\"event\":\"done\",\"t\":0}\n" > events.jsonl']
"#,
    );
    let shm = Path::new("/dev/shm");
    let base = if shm.is_dir() { shm } else { sb.path() };
    for round in 0..6 {
        let dir = tempfile::tempdir_in(base).unwrap();
        let store = dir.path().join("store");
        // No progress lines: printing them slows the loop enough to hide it.
        let store = store.to_str().unwrap();
        let out = sb.run(&[
            "run",
            "exp.yaml",
            "--store",
            store,
            "--jobs",
            "2",
            "--progress",
            "none",
        ]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(0), "round {round}: {err}");
        assert!(
            err.contains("sweep: 400 succeeded in"),
            "round {round}: {err}"
        );
    }
}

/// A sweep SIGKILLed while it starts a worker leaves its lock held a
/// moment longer, by the child forked but not yet exec'd (found by the
/// chaos suite: the resume right after the kill was refused). Here a
/// process that is not the holder keeps the lock's file for 0.8 s while
/// the file names a pid that is gone: the next sweep waits it out and
/// runs; one that names a live process is still refused at once.
#[test]
fn a_lock_left_by_a_sweep_that_is_gone_is_waited_out() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    std::fs::create_dir_all(sb.store()).unwrap();
    let lock = sb.store().join("sweep.lock");
    let host = String::from_utf8(Command::new("hostname").output().unwrap().stdout).unwrap();
    let gone = {
        let mut child = Command::new("true").spawn().unwrap();
        child.wait().unwrap();
        child.id()
    };
    let hold = |holder: &str, seconds: &str| {
        std::fs::write(&lock, holder).unwrap();
        let child = Command::new("flock")
            .args(["--exclusive", lock.to_str().unwrap(), "sleep", seconds])
            .spawn()
            .unwrap();
        // flock(1) takes the lock before it runs `sleep`.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while Command::new("flock")
            .args(["--nonblock", "--shared", lock.to_str().unwrap(), "true"])
            .status()
            .unwrap()
            .success()
        {
            assert!(
                std::time::Instant::now() < deadline,
                "flock never took the lock"
            );
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        child
    };

    let mut holder = hold(&format!("pid {gone} on {} since then", host.trim()), "0.8");
    let started = std::time::Instant::now();
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(started.elapsed() >= std::time::Duration::from_millis(300));
    holder.wait().unwrap();

    let mut holder = hold(
        &format!("pid {} on {} since then", std::process::id(), host.trim()),
        "3",
    );
    let started = std::time::Instant::now();
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("is in use by another sweep"),
        "{}",
        stderr(&out)
    );
    assert!(started.elapsed() < std::time::Duration::from_secs(2));
    holder.wait().unwrap();
}

#[test]
fn a_second_sweep_on_the_same_store_is_refused() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {sleep: 6}\n{worker}\n");
    let mut first = sb
        .cmd(&["run", "exp.yaml", "--store", "store", "--progress", "none"])
        .spawn()
        .unwrap();
    let lock = sb.store().join("sweep.lock");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    // The lock is taken a moment before plan.json is written; `sweep
    // status` below needs both (a loaded machine widens that moment).
    while !(std::fs::read_to_string(&lock).is_ok_and(|s| s.contains("pid"))
        && sb.store().join("plan.json").is_file())
    {
        assert!(std::time::Instant::now() < deadline);
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let out = sb.run(&["run", "exp.yaml", "--store", "store"]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("is in use by another sweep"),
        "{}",
        stderr(&out)
    );
    let status = sb.run(&["status", "--store", "store", "--json"]);
    let status: Value = serde_json::from_slice(&status.stdout).unwrap();
    assert_eq!(status["sweep_active"], true);
    // The plan shows the live run as running, not as left behind.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while plan_json(&sb, "exp.yaml")["totals"]["running"] != 1 {
        assert!(
            std::time::Instant::now() < deadline,
            "the job never showed as running"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert_eq!(first.wait().unwrap().code(), Some(0));
}

#[test]
#[cfg(unix)]
fn status_shows_how_far_each_running_job_is() {
    let sb = Sandbox::new();
    // The fixture reports progress 0/3, 1/3, 2/3 (one before each episode),
    // then sleeps: 2 of 3 is its last word while it runs.
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {sleep: 60}\n{worker}\n");
    let mut sweep = sb
        .cmd(&["run", "exp.yaml", "--store", "store", "--progress", "none"])
        .spawn()
        .unwrap();
    let status = || -> Value {
        serde_json::from_slice(&sb.run(&["status", "store", "--json"]).stdout)
            .unwrap_or(Value::Null)
    };
    wait_until(
        "the worker's last progress",
        std::time::Duration::from_secs(20),
        || status()["progress"][0]["step"] == 2,
    );
    let json = status();
    let id = json["running"][0].as_str().unwrap().to_string();
    assert_eq!(json["progress"][0]["id"], id.as_str());
    assert_eq!(json["progress"][0]["total"], 3);
    assert_eq!(json["progress"][0]["attempt"], 1);
    let text = stdout(&sb.run(&["status", "store"]));
    let line = text
        .lines()
        .find(|l| l.starts_with("running "))
        .unwrap_or_else(|| panic!("no running line in {text}"));
    let expected = format!("running {id}  2/3 steps (66%), attempt 1 for ");
    assert!(line.starts_with(&expected), "{line}");
    // Seconds since the attempt started, by humantime ("1s", "12s").
    let elapsed = &line[expected.len()..];
    assert!(
        elapsed.ends_with('s') && elapsed[..elapsed.len() - 1].parse::<u64>().is_ok(),
        "{line}"
    );
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(sweep.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    assert_eq!(sweep.wait().unwrap().code(), Some(130));
}

#[test]
fn changed_spec_supersedes_and_clean_removes() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {episodes: 2}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let old = sb.run_dirs();

    // A --set changes the spec: the plan explains the rerun field by field.
    let store = sb.store();
    let out = sb.run(&[
        "plan",
        "exp.yaml",
        "--store",
        store.to_str().unwrap(),
        "--set",
        "params.episodes=5",
    ]);
    let text = stdout(&out);
    assert!(
        text.contains("will rerun (spec changed: params.episodes: 2 -> 5)"),
        "{text}"
    );

    assert_eq!(
        sb.sweep_run(&["--set", "params.episodes=5"]).status.code(),
        Some(0)
    );
    let dirs = sb.run_dirs();
    assert_eq!(dirs.len(), 2, "the old run is kept");
    let plan: Value =
        serde_json::from_slice(&std::fs::read(store.join("plan.json")).unwrap()).unwrap();
    assert_eq!(plan["sets"][0], "params.episodes=5");
    let manifest: Value = serde_json::from_slice(
        &std::fs::read(
            dirs.iter()
                .find(|d| !old.contains(d))
                .unwrap()
                .join("manifest.json"),
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(manifest["sweep"]["sets"][0], "params.episodes=5");

    let status: Value = serde_json::from_slice(
        &sb.run(&["status", store.to_str().unwrap(), "--json"])
            .stdout,
    )
    .unwrap();
    assert_eq!(
        status["superseded"][0]["id"],
        old[0].file_name().unwrap().to_str().unwrap()
    );

    let out = sb.run(&["clean", store.to_str().unwrap(), "--superseded"]);
    assert_eq!(out.status.code(), Some(0));
    assert!(!old[0].exists());
    assert_eq!(sb.run_dirs().len(), 1);
}

#[test]
fn only_filters_and_pulls_in_what_is_needed() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1]\nenvs: [a, b]\nmethods: [m]\nstages:\n  - {name: collect, over: [env]}\n  - {name: train, needs: [collect]}\n{worker}\n",
    );
    let out = sb.sweep_run(&[
        "--only",
        "env=b",
        "--only",
        "seed=1",
        "--only",
        "stage=train",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let names: Vec<String> = sb
        .run_dirs()
        .iter()
        .map(|d| d.file_name().unwrap().to_str().unwrap().to_string())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
    assert!(names.iter().any(|n| n.starts_with("collect.b-")));
    assert!(names.iter().any(|n| n.starts_with("train.b.m.s1-")));
}

#[test]
fn an_artifact_deleted_after_its_job_succeeded_reruns_that_job_not_its_readers() {
    // A scratch purge or a machine move can drop a collect job's dataset
    // while its small records stay: the job that made it runs again,
    // before the stage that reads it, instead of that stage failing.
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1]\nenvs: [a]\nmethods: [m]\nstages:\n  - {name: collect, over: [env], params: {artifact: true}}\n  - {name: train, needs: [collect], params: {read_needs: true}}\n{worker}\n",
    );
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let (collect, trains): (Vec<_>, Vec<_>) = sb.run_dirs().into_iter().partition(|d| {
        d.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("collect.")
    });
    let collect = &collect[0];
    let outputs = sb.status(collect)["outputs"].clone();
    let recorded: Vec<&String> = outputs.as_object().unwrap().keys().collect();
    assert_eq!(
        recorded,
        [
            "artifacts/data/collect.txt",
            "events.jsonl",
            "metrics.parquet"
        ],
        "the checkpoint directory is not an output"
    );
    let train_status: Vec<Vec<u8>> = trains
        .iter()
        .map(|d| std::fs::read(d.join("status.json")).unwrap())
        .collect();

    std::fs::remove_file(collect.join("artifacts/data/collect.txt")).unwrap();
    let plan = sb.run(&["plan", "exp.yaml", "--store", sb.store().to_str().unwrap()]);
    let text = String::from_utf8_lossy(&plan.stdout);
    assert!(
        text.contains(
            "will rerun (artifacts/data/collect.txt missing or changed since it succeeded)"
        ),
        "{text}"
    );
    assert_eq!(plan_json(&sb, "exp.yaml")["totals"]["done"], 2);

    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let rerun = sb.status(collect);
    assert_eq!(rerun["attempts"].as_array().unwrap().len(), 2, "{rerun}");
    assert!(collect.join("artifacts/data/collect.txt").exists());
    for (d, before) in trains.iter().zip(&train_status) {
        assert!(
            std::fs::read(d.join("status.json")).unwrap() == *before,
            "{} was run again",
            d.display()
        );
    }
    // A file changed in place, same size, is found by its hash.
    std::fs::write(
        collect.join("artifacts/data/collect.txt"),
        "x".repeat(
            rerun["outputs"]["artifacts/data/collect.txt"]["bytes"]
                .as_u64()
                .unwrap() as usize,
        ),
    )
    .unwrap();
    assert_eq!(plan_json(&sb, "exp.yaml")["totals"]["done"], 2);
}

#[test]
fn a_store_holds_one_experiment() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: [a]\nmethods: [m]\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    sb.experiment("name: other\nenvs: [a]\nmethods: [m]\n{worker}\n");
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(3));
    assert!(
        stderr(&out).contains("holds the experiment `t`, not `other`"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_missing_python_is_a_clear_error() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [reacher]\nmethods: [env_reward]\n");
    let out = sb
        .cmd(&["run", "exp.yaml", "--store", "store", "--progress", "none"])
        .env_remove("SWEEP_PYTHON")
        .env("SWEEP_VENV", sb.path().join("venv"))
        .env("SWEEP_BOOTSTRAP_PYTHON", "/nonexistent/python3")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("no `/nonexistent/python3` found"),
        "{}",
        stderr(&out)
    );
    assert!(!sb.path().join("venv").exists());
}

#[test]
fn shared_stages_are_reused_across_stores_of_one_results_root() {
    let sb = Sandbox::new();
    let stages = "stages:\n  - {name: collect, over: [env], share: true}\n  - {name: train, needs: [collect]}\n";
    sb.experiment_named(
        "a.yaml",
        &format!("name: a\nseeds: [0]\nenvs: [x]\nmethods: [m]\n{stages}{{worker}}\n"),
    );
    sb.experiment_named(
        "b.yaml",
        &format!("name: b\nseeds: [1]\nenvs: [x]\nmethods: [m]\n{stages}{{worker}}\n"),
    );
    let root = sb.path().join("results");
    let run = |file: &str, name: &str| {
        let store = root.join(name);
        sb.run(&[
            "run",
            file,
            "--store",
            store.to_str().unwrap(),
            "--progress",
            "none",
        ])
    };
    assert_eq!(run("a.yaml", "a").status.code(), Some(0));
    let out = run("b.yaml", "b");
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("sweep: reused collect.x-"),
        "{}",
        stderr(&out)
    );
    let collect = |name: &str| {
        std::fs::read_dir(root.join(name).join("runs"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| {
                p.file_name()
                    .unwrap()
                    .to_str()
                    .unwrap()
                    .starts_with("collect.")
            })
            .unwrap()
    };
    let (a, b) = (collect("a"), collect("b"));
    assert_eq!(a.file_name(), b.file_name(), "same spec, same id");
    assert!(b.join("reused.json").is_file());
    assert_eq!(
        std::fs::read(a.join("events.jsonl")).unwrap(),
        std::fs::read(b.join("events.jsonl")).unwrap()
    );
    // b's train job read b's own copy of the dataset.
    let train = std::fs::read_dir(root.join("b/runs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_str().unwrap().contains("train."))
        .unwrap();
    assert_eq!(sb.status(&train)["state"], "succeeded");
}

/// Issue 15: `--set params.X` edited the file's lowest layer, so an
/// override setting X beat it. It is the last layer now, as documented.
#[test]
fn a_set_parameter_wins_over_every_layer_of_the_file() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: {a: {params: {episodes: 3}}}\nmethods: {m: {params: {episodes: 4}}}\nparams: {episodes: 2}\noverrides:\n  - {when: {method: m}, params: {episodes: 6}}\n{worker}\n",
    );
    let out = sb.sweep_run(&["--set", "params.episodes=5"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let dir = &sb.run_dirs()[0];
    let job: Value = serde_json::from_slice(&std::fs::read(dir.join("job.json")).unwrap()).unwrap();
    assert_eq!(job["params"]["episodes"], 5);
    let events = std::fs::read_to_string(dir.join("events.jsonl")).unwrap();
    assert_eq!(events.matches("\"event\": \"episode\"").count(), 5);
}

/// Issue 15: `sweep plan --explain` names the layer (and file position)
/// that set each resolved parameter; the values are the job's own.
#[test]
fn explain_names_the_layer_and_position_of_every_parameter() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods:\n  m: {}\n  m-big: {use: m, params: {net: {width: 8}, lr: 0.1}}\nparams: {lr: 0.3, net: {width: 2, depth: 1}, episodes: 2}\nstages:\n  - {name: train, params: {episodes: 3}}\noverrides:\n  - when: {method: m-big}\n    params: {lr: 0.2}\n{worker}\n",
    );
    let out = sb.run(&[
        "plan",
        "exp.yaml",
        "--store",
        "store",
        "--explain",
        "--json",
        "--only",
        "method=m-big",
        "--set",
        "params.net.depth=4",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let jobs: Value = serde_json::from_slice(&out.stdout).unwrap();
    let lines = jobs[0]["params"].as_array().unwrap();
    let got: Vec<(String, Value, String, Value)> = lines
        .iter()
        .map(|l| {
            (
                l["path"].as_str().unwrap().to_string(),
                l["value"].clone(),
                l["layer"].as_str().unwrap().to_string(),
                serde_json::json!([l["line"], l["column"]]),
            )
        })
        .collect();
    use serde_json::json;
    assert_eq!(
        got,
        vec![
            (
                "episodes".into(),
                json!(3),
                "stage `train`".into(),
                json!([9, 28])
            ),
            (
                "lr".into(),
                json!(0.2),
                "overrides[0]".into(),
                json!([12, 14])
            ),
            (
                "net.depth".into(),
                json!(4),
                "--set".into(),
                json!([null, null])
            ),
            (
                "net.width".into(),
                json!(8),
                "method `m-big` (use `m`)".into(),
                json!([6, 34])
            ),
        ]
    );
    // The same values as the plan's resolved params.
    let plan = sb.run(&[
        "plan",
        "exp.yaml",
        "--store",
        "store",
        "--json",
        "--only",
        "method=m-big",
        "--set",
        "params.net.depth=4",
    ]);
    let plan: Value = serde_json::from_slice(&plan.stdout).unwrap();
    assert_eq!(
        plan["jobs"][0]["params"],
        json!({"episodes": 3, "lr": 0.2, "net": {"depth": 4, "width": 8}})
    );
}

/// Issue 14: a worker printing in a loop filled the disk with its log.
/// Each stream keeps its first and last halves of --log-limit.
#[test]
fn a_runaway_log_is_cut_to_its_head_and_tail() {
    let sb = Sandbox::new();
    // 100,000 lines of 14 bytes: 1.4 MB against a 64 KiB limit.
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {spew: 100000}\n{worker}\n",
    );
    let out = sb.sweep_run(&["--log-limit", "64K"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let log = std::fs::read_to_string(sb.run_dirs()[0].join("stdout.log")).unwrap();
    assert!(
        log.starts_with("line 00000000\nline 00000001\n"),
        "{}",
        &log[..40]
    );
    assert!(
        log.ends_with("line 00099999\n"),
        "{}",
        &log[log.len() - 40..]
    );
    let marker = "bytes of this stream were cut here; the first 32768 and the last 32768 are kept (--log-limit)]";
    assert!(log.contains(marker));
    // 1,400,000 bytes, 65,536 kept: the marker says how many went.
    assert!(
        log.contains("[sweep: 1334464 bytes"),
        "{}",
        log.lines().find(|l| l.contains("sweep:")).unwrap_or("")
    );
    assert!(log.len() < 65_536 + 200, "{} bytes", log.len());
}

/// The per-job memory cgroup (where the kernel offers one, as here as
/// root): `resources.memory` is enforced, and an OOM kill is `oom`, not
/// "killed by a signal" (issue 14).
#[cfg(target_os = "linux")]
#[test]
fn a_job_over_its_memory_limit_ends_as_oom() {
    if !cgroups_writable() {
        eprintln!("skipped: no writable memory cgroup here");
        return;
    }
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {hog_mb: 400}\nresources: {memory: 150M}\nretry: {retries: 0}\n{worker}\n");
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let status = sb.status(&sb.run_dirs()[0]);
    assert_eq!(status["attempts"][0]["reason"], "oom", "{status}");
    assert_eq!(status["attempts"][0]["signal"], 9);
    assert_eq!(
        status["attempts"][0]["message"],
        "out of memory: the kernel killed the worker at its limit of 150 MB (resources.memory)"
    );
    // The same worker under the limit runs to the end.
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {hog_mb: 50}\nresources: {memory: 150M}\nretry: {retries: 0}\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
}

/// Attempts reuse one another's cgroups (creating one costs the kernel
/// milliseconds): on one slot, an OOM-killed attempt's group runs the next
/// ones, which must neither inherit its limit nor read its OOM kill as
/// theirs.
#[cfg(target_os = "linux")]
#[test]
fn a_reused_cgroup_carries_no_limit_and_no_oom_over() {
    if !cgroups_writable() {
        eprintln!("skipped: no writable memory cgroup here");
        return;
    }
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nstages:\n  - {name: hog, params: {hog_mb: 400}, resources: {memory: 150M}}\n  - {name: killed, params: {hog_mb: 20, self_signal: 9}, resources: {memory: 150M}}\n  - {name: free, params: {hog_mb: 300}}\nretry: {retries: 0}\n{worker}\n",
    );
    let out = sb.sweep_run(&["--jobs", "1"]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let attempt = |stage: &str| {
        let dir = sb
            .run_dirs()
            .into_iter()
            .find(|d| d.file_name().unwrap().to_str().unwrap().starts_with(stage))
            .unwrap();
        sb.status(&dir)["attempts"][0].clone()
    };
    let (hog, killed, free) = (attempt("hog."), attempt("killed."), attempt("free."));
    // In this order, so the later two ran in the group the OOM kill was in.
    let started = |a: &Value| a["started"].as_str().unwrap().to_string();
    assert!(started(&hog) < started(&killed) && started(&killed) < started(&free));
    assert_eq!(hog["reason"], "oom", "{hog}");
    assert_eq!(killed["reason"], "error", "{killed}");
    assert_eq!(killed["signal"], 9, "{killed}");
    // 300 MB under no limit: the earlier 150 MB limit is gone.
    assert_eq!(free["reason"], "ok", "{free}");
}

/// A descendant that left the worker's process group (setsid) used to
/// outlive its job; the job's cgroup holds it, and the attempt's end kills it.
#[cfg(target_os = "linux")]
#[test]
fn a_descendant_that_left_the_process_group_dies_with_its_job() {
    if !cgroups_writable() {
        eprintln!("skipped: no writable memory cgroup here");
        return;
    }
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {escape: true}\n{worker}\n",
    );
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let pid =
        read_pid(&sb.run_dirs()[0].join("escaped.pid")).expect("the fixture wrote escaped.pid");
    assert!(!alive(pid), "the setsid grandchild {pid} outlived its job");
}

/// A choice no layer sets is what the job's `protocol` picks (the workers'
/// table in catalog.json), and `--explain` says so; a choice set on its own
/// beats the protocol (issue 13).
#[test]
fn explain_shows_what_the_protocol_picks_and_what_beats_it() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: [walker_walk]\nmethods: [r4_online]\nparams: {protocol: reference, train: {batch: 32}}\n");
    let line = explained(&sb, &[]);
    assert_eq!(line("selection.stratum")["value"], "bottom");
    assert_eq!(line("selection.stratum")["layer"], "protocol `reference`");
    assert_eq!(line("train.batch")["value"], 32);
    assert_eq!(line("train.batch")["layer"], "params");
    assert_eq!(line("sac.batch_size")["layer"], "worker default");
}

/// A `--set` into a method's own params is the `--set`'s line, not the
/// method's. An empty mapping merges nothing into a mapping an earlier
/// layer set, and where there was none it hides no default under it.
#[test]
fn explain_names_a_set_into_a_layer_and_an_emptied_value() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: [walker_walk]\nmethods:\n  r4_online: {params: {sac: {learning_rate: 0.1}}}\nparams: {train: {batch: 32}}\noverrides:\n  - when: {method: r4_online}\n    params: {train: {}, selection: {}}\n");
    let line = explained(&sb, &["--set", "methods.r4_online.params.sac.tau=0.01"]);
    assert_eq!(line("sac.tau")["value"], 0.01);
    assert_eq!(line("sac.tau")["layer"], "--set");
    assert_eq!(line("sac.tau")["line"], Value::Null);
    assert_eq!(line("sac.learning_rate")["layer"], "method `r4_online`");
    assert_eq!(line("sac.learning_rate")["line"], 4);
    assert_eq!(line("train.batch")["layer"], "params");
    assert_eq!(line("selection")["value"], serde_json::json!({}));
    assert_eq!(line("selection")["layer"], "overrides[0]");
    assert_eq!(line("selection.stratum")["layer"], "worker default");
}

/// `sweep plan --explain --json` of the sandbox's one job: its line of a
/// parameter path.
fn explained(sb: &Sandbox, extra: &[&str]) -> impl Fn(&str) -> Value {
    let mut args = vec![
        "plan",
        "exp.yaml",
        "--store",
        "store",
        "--explain",
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = sb.run(&args);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let jobs: Value = serde_json::from_slice(&out.stdout).unwrap();
    move |path: &str| {
        jobs[0]["params"]
            .as_array()
            .unwrap()
            .iter()
            .find(|l| l["path"] == path)
            .cloned()
            .unwrap_or_else(|| panic!("no {path}"))
    }
}

/// A flag that cannot apply is bad input: refused before the store exists.
#[test]
fn detach_without_slurm_is_refused_before_anything_is_written() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    let out = sb.sweep_run(&["--detach"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("--detach is for --executor slurm"),
        "{}",
        stderr(&out)
    );
    assert!(!sb.store().exists(), "the store was written");
}

/// `--retries` is the budget for every decision of a sweep, the planner's
/// too: a run that spent the file's budget is attempted again while the
/// flag's budget lasts, then reported spent by that budget.
#[test]
fn retries_flag_sets_the_budget_the_planner_reads() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {fail: [0]}\nretry: {retries: 0, backoff: 0}\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(1));
    let dir = &sb.run_dirs()[0];
    assert_eq!(sb.status(dir)["attempts"].as_array().unwrap().len(), 1);

    let out = sb.sweep_run(&["--retries", "2"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(!err.contains("not rerunning"), "{err}");
    // Failures 1, 2 and 3: the third is more than 2 retries.
    assert_eq!(sb.status(dir)["attempts"].as_array().unwrap().len(), 3);

    let out = sb.sweep_run(&["--retries", "2"]);
    let err = stderr(&out);
    assert!(
        err.contains("3 failed attempts spent the retry budget"),
        "{err}"
    );
    assert_eq!(sb.status(dir)["attempts"].as_array().unwrap().len(), 3);
}

/// A detached Slurm submission has no follower: a task Slurm ended itself
/// (here a time limit, in `sacct`'s words) recorded no end of its own. The
/// next sweep records Slurm's reason before it decides, then reruns it.
#[test]
fn the_next_sweep_records_how_slurm_ended_a_detached_task() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let dir = sb.run_dirs()[0].clone();
    let id = dir.file_name().unwrap().to_str().unwrap().to_string();
    // As a task on another node leaves it when Slurm kills it: running,
    // its attempt open.
    let mut status = sb.status(&dir);
    status["state"] = "running".into();
    status["outputs"] = serde_json::json!({});
    let attempt = &mut status["attempts"][0];
    attempt["ended"] = Value::Null;
    attempt["reason"] = Value::Null;
    attempt["host"] = "node-7".into();
    std::fs::write(
        dir.join("status.json"),
        serde_json::to_vec(&status).unwrap(),
    )
    .unwrap();
    let slurm = sb.store().join("slurm");
    std::fs::create_dir_all(&slurm).unwrap();
    let submitted = serde_json::json!({"arrays": [{"name": "train", "stage": "train", "job_id": "4242",
        "tasks": [id], "submitted": "2026-12-18T00:00:00Z", "after": []}]});
    std::fs::write(slurm.join("submitted.json"), submitted.to_string()).unwrap();
    let bin = sb.path().join("fake-slurm");
    std::fs::create_dir_all(&bin).unwrap();
    let sacct = bin.join("sacct");
    std::fs::write(
        &sacct,
        "#!/bin/sh\necho '4242|TIMEOUT'\necho '4242_0|TIMEOUT'\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&sacct, std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());

    let out = sb.sweep_run_cmd(&[]).env("PATH", path).output().unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("Slurm ended task 4242_0: TIMEOUT (the task recorded no end of its own)"),
        "{err}"
    );
    let status = sb.status(&dir);
    let attempts = status["attempts"].as_array().unwrap();
    assert_eq!(attempts.len(), 2, "{status}");
    assert_eq!(attempts[0]["reason"], "timeout");
    assert_eq!(status["state"], "succeeded");
}

/// `sweep plan | head`: a listing whose reader goes ends quietly (as a
/// Unix tool, by SIGPIPE), not with a panic about printing to stdout.
#[test]
fn a_listing_whose_reader_goes_ends_quietly() {
    use std::io::Read;
    use std::os::unix::process::ExitStatusExt;
    let sb = Sandbox::new();
    // Enough jobs that the listing outgrows the pipe's buffer.
    sb.experiment("name: t\nseeds: {count: 5000}\nenvs: [a]\nmethods: [m]\n{worker}\n");
    for args in [
        &["plan", "exp.yaml", "--json"][..],
        &["plan", "exp.yaml"][..],
    ] {
        let mut child = sb
            .cmd(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut head = [0u8; 100];
        child.stdout.take().unwrap().read_exact(&mut head).unwrap();
        // The pipe's read end is dropped here.
        let out = child.wait_with_output().unwrap();
        let err = stderr(&out);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(
            out.status.success() || out.status.signal() == Some(13),
            "{args:?}: {:?} {err}",
            out.status
        );
    }
}
