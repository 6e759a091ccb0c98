//! The chaos suite (issue 14): sweep under faults, line by line, each
//! line a number of trials that must all pass.
//!
//! - `sigkill`: `sweep run` SIGKILLed at random moments, then resumed:
//!   every run complete exactly once, results equal to an uninterrupted
//!   run's, no process of the sandbox left, no temp file;
//! - `faults`: workers that fail every way a worker can: the right end
//!   reason, the right number of attempts, no process left;
//! - `malformed`: bad experiment files: exit 2, a `file:line:col` message,
//!   nothing written, bounded memory;
//! - `damage`: each index file of a finished store truncated, garbled or
//!   deleted: no hang, nothing else touched, a rerun completes;
//! - `store_faults`: a full disk, a read-only file system and immutable
//!   directories mid-sweep: sweep ends within grace + 5 s of SIGTERM (or
//!   on its own), nothing finished is lost, a rerun after the fix completes.
//!
//! Quick by default (CI); `SWEEP_CHAOS=long` runs more trials, and
//! `SWEEP_CHAOS_TABLE=FILE` appends one `line trials passed failed
//! skipped` row per line to FILE (`orchestrator/benches/chaos.sh` prints
//! them as a table).
#![cfg(target_os = "linux")]

mod common;
use std::collections::BTreeMap;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde_json::Value;

fn long() -> bool {
    std::env::var("SWEEP_CHAOS").is_ok_and(|v| v == "long")
}

/// `quick` trials in CI, `long` with `SWEEP_CHAOS=long`.
fn trials(quick: usize, long_: usize) -> usize {
    if long() { long_ } else { quick }
}

/// Fails the trial (not the test thread) with a message.
macro_rules! ensure {
    ($cond:expr, $($msg:tt)+) => {
        if !$cond {
            return Err(format!($($msg)+));
        }
    };
}

/// The trials of one line and how they went.
struct Tally {
    line: &'static str,
    trials: usize,
    failures: Vec<String>,
    /// Trials skipped, with the reason (only where the kernel refuses).
    skipped: Vec<String>,
}

impl Tally {
    fn new(line: &'static str) -> Tally {
        Tally {
            line,
            trials: 0,
            failures: Vec::new(),
            skipped: Vec::new(),
        }
    }

    /// Runs one trial; a panic inside counts as its failure.
    fn trial(&mut self, name: &str, f: impl FnOnce() -> Result<(), String>) {
        self.trials += 1;
        let started = Instant::now();
        match std::panic::catch_unwind(AssertUnwindSafe(f)) {
            Ok(Ok(())) => {}
            // One line each, for the table's notes.
            Ok(Err(why)) => self.failures.push(format!(
                "{name}: {}",
                why.split_whitespace().collect::<Vec<_>>().join(" ")
            )),
            Err(panic) => {
                let why = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                self.failures.push(format!("{name}: panicked: {why}"));
            }
        }
        eprintln!(
            "chaos {}: {name}: {:.1}s",
            self.line,
            started.elapsed().as_secs_f64()
        );
    }

    fn skip(&mut self, name: &str, why: &str) {
        self.skipped.push(format!("{name}: {why}"));
        eprintln!("chaos {}: {name}: skipped: {why}", self.line);
    }

    /// Records the row and fails the test if any trial failed.
    fn finish(self) {
        let passed = self.trials - self.failures.len();
        if let Ok(table) = std::env::var("SWEEP_CHAOS_TABLE") {
            use std::io::Write;
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(table)
                .unwrap();
            writeln!(
                f,
                "{}\t{}\t{}\t{}\t{}",
                self.line,
                self.trials,
                passed,
                self.failures.len(),
                self.skipped.len()
            )
            .unwrap();
            for s in &self.skipped {
                writeln!(f, "#\t{}: skipped: {s}", self.line).unwrap();
            }
            for s in &self.failures {
                writeln!(f, "#\t{}: failed: {s}", self.line).unwrap();
            }
        }
        assert!(
            self.failures.is_empty(),
            "{}: {} of {} trials failed:\n{}",
            self.line,
            self.failures.len(),
            self.trials,
            self.failures.join("\n")
        );
    }
}

/// A deterministic stream of numbers for the trials' "random" moments
/// (splitmix64), so a failing trial can be run again as it was.
struct Moments(u64);

impl Moments {
    fn next(&mut self, below: u64) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        (z ^ (z >> 31)) % below
    }
}

/// Processes whose environment places them in this sandbox (every worker
/// and its descendants get `SWEEP_RUN_DIR`), zombies excluded.
fn processes_of(sb: &Sandbox) -> Vec<i32> {
    let marker = format!("SWEEP_RUN_DIR={}", sb.path().display());
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = entry.file_name().to_str().and_then(|s| s.parse().ok()) else {
            continue;
        };
        let ours = std::fs::read(entry.path().join("environ")).is_ok_and(|env| {
            env.split(|b| *b == 0)
                .any(|var| var.starts_with(marker.as_bytes()))
        });
        if ours && alive(pid) {
            out.push(pid);
        }
    }
    out
}

/// Waits up to 5 s for the sandbox's processes to be gone (the kernel's
/// parent-death signal and group kills are prompt, not instant).
fn no_orphans(sb: &Sandbox) -> Result<(), String> {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let left = processes_of(sb);
        if left.is_empty() {
            return Ok(());
        }
        if Instant::now() > deadline {
            let names: Vec<String> = left
                .iter()
                .map(|p| {
                    let cmd = std::fs::read(format!("/proc/{p}/cmdline")).unwrap_or_default();
                    format!("{p} ({})", String::from_utf8_lossy(&cmd).replace('\0', " "))
                })
                .collect();
            return Err(format!("processes left: {}", names.join(", ")));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Files whose name marks an unfinished atomic write.
fn temp_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.to_string_lossy().contains(".tmp-") {
                out.push(p);
            }
        }
    }
    out
}

/// Memory cgroups left by the sweeps with these pids (all dead by now),
/// under this process's own cgroup (where sweep makes them). Only these:
/// a test running beside may have a SIGKILLed sweep of its own.
fn cgroups_of(sweeps: &[i32]) -> Vec<String> {
    let table = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    let Some(path) = table.lines().find_map(|l| {
        let mut parts = l.splitn(3, ':');
        let (_, c, p) = (parts.next()?, parts.next()?, parts.next()?);
        c.split(',').any(|c| c == "memory").then_some(p.to_string())
    }) else {
        return Vec::new();
    };
    let dir = Path::new("/sys/fs/cgroup/memory").join(path.trim_start_matches('/'));
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    rd.flatten()
        .filter_map(|e| e.file_name().to_str().map(String::from))
        .filter(|n| {
            n.strip_prefix("sweep-")
                .and_then(|r| r.split('-').next())
                .and_then(|p| p.parse::<i32>().ok())
                .is_some_and(|pid| sweeps.contains(&pid))
        })
        .collect()
}

/// Every run's events without their timestamps, by run directory name:
/// what an uninterrupted run and a resumed one must agree on.
fn results(sb: &Sandbox) -> BTreeMap<String, Vec<Value>> {
    sb.run_dirs()
        .iter()
        .map(|d| {
            let events = std::fs::read_to_string(d.join("events.jsonl"))
                .unwrap_or_default()
                .lines()
                .map(|l| {
                    let mut v: Value = serde_json::from_str(l).expect("an event line parses");
                    v.as_object_mut().unwrap().remove("t");
                    v
                })
                .collect();
            (d.file_name().unwrap().to_str().unwrap().to_string(), events)
        })
        .collect()
}

fn spawn_sweep(sb: &Sandbox, extra: &[&str]) -> std::process::Child {
    sb.sweep_run_cmd(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for the child at most `limit`; `None` (after killing it) when it
/// did not exit in time.
fn wait_at_most(child: &mut std::process::Child, limit: Duration) -> Option<Option<i32>> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status.code());
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn stderr_of(child: &mut std::process::Child) -> String {
    use std::io::Read;
    let mut s = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut s);
    }
    s
}

// ---------------------------------------------------------------- sigkill

/// Eight jobs of ~0.3 s each on two slots.
const KILL_EXPERIMENT: &str =
    "name: t\nseeds: {count: 4}\nenvs: [a, b]\nmethods: [m]\nparams: {sleep: 0.2}\n{worker}\n";

#[test]
fn chaos_sigkill_at_random_moments() {
    let reference = {
        let sb = Sandbox::new();
        sb.experiment(KILL_EXPERIMENT);
        let out = sb.sweep_run(&["--jobs", "2"]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        results(&sb)
    };
    assert_eq!(reference.len(), 8);
    let mut tally = Tally::new("sigkill");
    let mut moments = Moments(14);
    for trial in 0..trials(5, 24) {
        // One to three kills, each at a moment between 0 and 1.6 s.
        let kills: Vec<u64> = (0..1 + moments.next(3))
            .map(|_| moments.next(1600))
            .collect();
        tally.trial(&format!("trial {trial} (kills at {kills:?} ms)"), || {
            let sb = Sandbox::new();
            sb.experiment(KILL_EXPERIMENT);
            let mut sweeps = Vec::new();
            for &ms in &kills {
                let mut child = spawn_sweep(&sb, &["--jobs", "2"]);
                sweeps.push(child.id() as i32);
                std::thread::sleep(Duration::from_millis(ms));
                let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGKILL);
                let _ = child.wait();
                no_orphans(&sb)?;
            }
            let out = sb.sweep_run(&["--jobs", "2"]);
            ensure!(
                out.status.code() == Some(0),
                "the resume exited {:?}: {}",
                out.status.code(),
                stderr(&out)
            );
            for d in sb.run_dirs() {
                let status = sb.status(&d);
                let attempts = status["attempts"].as_array().unwrap();
                let ok = attempts.iter().filter(|a| a["reason"] == "ok").count();
                ensure!(
                    status["state"] == "succeeded" && ok == 1,
                    "{}: {status}",
                    d.display()
                );
                ensure!(
                    attempts[..attempts.len() - 1]
                        .iter()
                        .all(|a| a["reason"] == "interrupted"),
                    "{}: an earlier attempt did not end as interrupted: {status}",
                    d.display()
                );
            }
            ensure!(
                results(&sb) == reference,
                "the results differ from an uninterrupted run's"
            );
            let temps = temp_files(&sb.store());
            ensure!(temps.is_empty(), "temp files left: {temps:?}");
            no_orphans(&sb)?;
            let cgroups = cgroups_of(&sweeps);
            ensure!(
                cgroups.is_empty(),
                "cgroups of dead sweeps left: {cgroups:?}"
            );
            Ok(())
        });
    }
    tally.finish();
}

// ----------------------------------------------------------------- faults

/// One way for a worker to end.
struct Fault {
    name: &'static str,
    /// The experiment's `params`, `resources` and `retry`.
    params: &'static str,
    resources: &'static str,
    retries: u32,
    /// Each attempt's end reason, in order.
    reasons: &'static [&'static str],
    /// Extra `sweep run` arguments.
    args: &'static [&'static str],
    /// Signal sent to the worker of the first attempt from outside.
    outside: Option<Signal>,
    /// Pid files of descendants that must be dead afterwards.
    pids: &'static [&'static str],
    needs_cgroup: bool,
}

const FAULT: Fault = Fault {
    name: "",
    params: "{}",
    resources: "{}",
    retries: 0,
    reasons: &[],
    args: &[],
    outside: None,
    pids: &[],
    needs_cgroup: false,
};

const FAULTS: &[Fault] = &[
    Fault {
        name: "exit 1, retried",
        params: "{exit: 1}",
        retries: 1,
        reasons: &["error", "error"],
        ..FAULT
    },
    Fault {
        name: "exit 2 (bad spec), not retried",
        params: "{exit: 2}",
        retries: 2,
        reasons: &["bad_spec"],
        ..FAULT
    },
    Fault {
        name: "exit 75 (temporary), retried",
        params: "{exit: 75}",
        retries: 1,
        reasons: &["error", "error"],
        ..FAULT
    },
    Fault {
        name: "failing once, then succeeding",
        params: "{fail_attempts: 1}",
        retries: 1,
        reasons: &["error", "ok"],
        ..FAULT
    },
    Fault {
        name: "exit 0 without done",
        params: "{no_done: true}",
        retries: 2,
        reasons: &["protocol_error"],
        ..FAULT
    },
    Fault {
        name: "NaN in events.jsonl",
        params: "{raw_line: '{\"event\": \"metric\", \"name\": \"loss\", \"value\": NaN, \"step\": 1}'}",
        retries: 2,
        reasons: &["protocol_error"],
        ..FAULT
    },
    Fault {
        name: "a line that is not JSON",
        params: "{raw_line: 'garbage'}",
        retries: 2,
        reasons: &["protocol_error"],
        ..FAULT
    },
    Fault {
        name: "killed by its own signal (SIGUSR2)",
        params: "{self_signal: 12}",
        retries: 1,
        reasons: &["error", "error"],
        ..FAULT
    },
    Fault {
        name: "SIGKILL from outside",
        params: "{sleep_first: 60}",
        retries: 1,
        reasons: &["error", "ok"],
        outside: Some(Signal::SIGKILL),
        ..FAULT
    },
    Fault {
        name: "SIGTERM from outside",
        params: "{sleep_first: 60}",
        retries: 1,
        reasons: &["error", "ok"],
        outside: Some(Signal::SIGTERM),
        ..FAULT
    },
    Fault {
        name: "hang past the time limit",
        params: "{sleep: 60, child: true}",
        // As below: child.pid must be written before the limit falls.
        resources: "{time_limit: 5s}",
        retries: 1,
        reasons: &["timeout", "timeout"],
        args: &["--grace", "1"],
        pids: &["child.pid"],
        ..FAULT
    },
    Fault {
        name: "hang ignoring SIGTERM past the time limit",
        params: "{sleep: 60, ignore_term: true}",
        resources: "{time_limit: 1s}",
        reasons: &["timeout"],
        args: &["--grace", "1"],
        ..FAULT
    },
    Fault {
        name: "huge output",
        params: "{spew: 300000}",
        reasons: &["ok"],
        args: &["--log-limit", "64K"],
        ..FAULT
    },
    Fault {
        name: "a grandchild in its group, then exit 1",
        params: "{child: true, exit: 1}",
        reasons: &["error"],
        pids: &["child.pid"],
        ..FAULT
    },
    Fault {
        name: "an escaped (setsid) descendant",
        params: "{escape: true}",
        reasons: &["ok"],
        pids: &["escaped.pid"],
        needs_cgroup: true,
        ..FAULT
    },
    Fault {
        name: "an escaped descendant past the time limit",
        params: "{escape: true, sleep: 60}",
        // Long enough for the fixture to start Python and write its pid
        // file first on a loaded node (1 s was not, once, in CI beside
        // two SAC workers): the limit must fall in the sleep.
        resources: "{time_limit: 5s}",
        reasons: &["timeout"],
        args: &["--grace", "1"],
        pids: &["escaped.pid"],
        needs_cgroup: true,
        ..FAULT
    },
    Fault {
        name: "over its memory limit",
        params: "{hog_mb: 400}",
        resources: "{memory: 150M}",
        reasons: &["oom"],
        needs_cgroup: true,
        ..FAULT
    },
];

fn run_fault(f: &Fault) -> Result<(), String> {
    let sb = Sandbox::new();
    sb.experiment(&format!(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {}\nresources: {}\nretry: {{retries: {}, backoff: 0s}}\n{{worker}}\n",
        f.params, f.resources, f.retries
    ));
    let mut child = spawn_sweep(&sb, f.args);
    if let Some(signal) = f.outside {
        let pid_file = || sb.run_dirs().first().map(|d| d.join("pid"));
        let deadline = Instant::now() + Duration::from_secs(20);
        let pid = loop {
            if let Some(pid) = pid_file().and_then(|p| read_pid(&p)) {
                break pid;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                return Err("the worker never started".into());
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        // A worker already gone is the case's own failure, seen below.
        let _ = kill(Pid::from_raw(pid), signal);
    }
    let code = wait_at_most(&mut child, Duration::from_secs(60));
    let err = stderr_of(&mut child);
    ensure!(code.is_some(), "sweep did not end within 60 s: {err}");
    let want_ok = f.reasons.last() == Some(&"ok");
    ensure!(
        code == Some(Some(if want_ok { 0 } else { 1 })),
        "sweep exited {code:?}: {err}"
    );
    let dir = sb.run_dirs().remove(0);
    let status = sb.status(&dir);
    let reasons: Vec<&str> = status["attempts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["reason"].as_str().unwrap_or("(open)"))
        .collect();
    ensure!(
        reasons == f.reasons,
        "attempts ended {reasons:?}, not {:?}: {status}",
        f.reasons
    );
    for file in f.pids {
        let pid = read_pid(&dir.join(file)).ok_or(format!("no {file}"))?;
        ensure!(!alive(pid), "{file} {pid} outlived its job");
    }
    if f.name == "huge output" {
        let bytes = std::fs::metadata(dir.join("stdout.log")).unwrap().len();
        ensure!(bytes < 65_536 + 200, "stdout.log kept {bytes} bytes");
    }
    no_orphans(&sb)
}

#[test]
fn chaos_fault_matrix() {
    let cgroups = cgroups_writable();
    let mut tally = Tally::new("faults");
    for round in 0..trials(1, 3) {
        for f in FAULTS {
            let name = format!("{} (round {round})", f.name);
            if f.needs_cgroup && !cgroups {
                tally.skip(&name, "no writable memory cgroup (not root, or no v1/v2 memory controller to delegate)");
                continue;
            }
            tally.trial(&name, || run_fault(f));
        }
    }
    tally.finish();
}

// -------------------------------------------------------------- malformed

/// Nine levels of ten aliases each: 10⁹ values once expanded.
fn alias_bomb(indent: &str) -> String {
    let mut text = format!("{indent}l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]\n");
    for level in 1..=9 {
        let prev = format!("*l{}", level - 1);
        let items = [prev.as_str(); 10].join(", ");
        text.push_str(&format!("{indent}l{level}: &l{level} [{items}]\n"));
    }
    text
}

/// The head every case builds on: name, seeds, envs, methods on lines
/// 1-4, the fixture worker on line 5, so a case's own lines start at 6.
const HEAD: &str = "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{worker}\n";

/// (what, file bytes, the position its message must start with). The
/// positions are worked out by hand from the text.
fn malformed_cases() -> Vec<(&'static str, Vec<u8>, &'static str)> {
    let with = |extra: &str| format!("{HEAD}{extra}").into_bytes();
    let mut huge = HEAD.as_bytes().to_vec();
    huge.extend(b"description: \"");
    huge.extend(std::iter::repeat_n(b'x', 5 << 20));
    huge.extend(b"\"\n");
    vec![
        ("alias bomb at the top", with(&alias_bomb("")), "exp.yaml:"),
        (
            "alias bomb in params",
            with(&format!("params:\n{}", alias_bomb("  "))),
            "exp.yaml:",
        ),
        (
            "seeds.count of 10⁹",
            b"name: t\nseeds: {count: 1000000000}\nenvs: [a]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:16:",
        ),
        (
            "negative seeds.count",
            b"name: t\nseeds: {count: -3}\nenvs: [a]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:16:",
        ),
        (
            "seeds.count past 64 bits",
            b"name: t\nseeds: {count: 100000000000000000000}\nenvs: [a]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:16:",
        ),
        (
            "a plan of 150,000 jobs",
            b"name: t\nseeds: {count: 50000}\nenvs: [a, b, c]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:8:",
        ),
        (
            "a byte that is not UTF-8",
            b"name: t\nenvs: [caf\xe9]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:11:",
        ),
        ("a file of 5 MiB", huge, "exp.yaml:6:"),
        (
            "unknown top-level key",
            with("parms: {x: 1}\n"),
            "exp.yaml:6:1:",
        ),
        (
            "unknown nested key",
            with("resources: {memroy: 4G}\n"),
            "exp.yaml:6:13:",
        ),
        (
            "seeds of the wrong type",
            b"name: t\nseeds: many\nenvs: [a]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:8:",
        ),
        (
            "a float seed",
            b"name: t\nseeds: [0.5]\nenvs: [a]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:9:",
        ),
        (
            "a seed past 64 bits",
            b"name: t\nseeds: [99999999999999999999]\nenvs: [a]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:9:",
        ),
        (
            "null seeds",
            b"name: t\nseeds: ~\nenvs: [a]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:8:",
        ),
        (
            "an empty method list",
            b"name: t\nenvs: [a]\nmethods: []\n".to_vec(),
            "exp.yaml:3:",
        ),
        ("params not a mapping", with("params: 5\n"), "exp.yaml:6:9:"),
        ("a duplicate key", with("name: u\n"), "exp.yaml:6:1:"),
        (
            "a duplicate key in params",
            with("params: {a: 1, a: 2}\n"),
            "exp.yaml:6:16:",
        ),
        (
            "an unclosed list",
            b"name: t\nseeds: [0]\nenvs: [a, b\nmethods: [m]\n".to_vec(),
            "exp.yaml:4:8:",
        ),
        (
            "a tab for indentation",
            with("\tparams: {}\n"),
            "exp.yaml:6:",
        ),
        (
            "an unknown alias",
            b"name: t\nenvs: [*nope]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:8:",
        ),
        (
            "a mapping as a key",
            with("? {a: 1}\n: 2\n"),
            "exp.yaml:6:3:",
        ),
        (
            "a NUL byte",
            b"name: t\nenvs: [a\x00]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:9:",
        ),
        (
            "the file is a list",
            b"- a\n- b\n".to_vec(),
            "exp.yaml:1:1:",
        ),
        ("the file is empty", Vec::new(), "exp.yaml:1:1:"),
        (
            "100,000 nested lists",
            format!(
                "{HEAD}params: {{x: {}{}}}\n",
                "[".repeat(100_000),
                "]".repeat(100_000)
            )
            .into_bytes(),
            "exp.yaml:6:",
        ),
        (
            "negative retries",
            with("retry: {retries: -1}\n"),
            "exp.yaml:6:18:",
        ),
        (
            "retries of the wrong type",
            with("retry: {retries: often}\n"),
            "exp.yaml:6:18:",
        ),
        (
            "a memory size that is not one",
            with("resources: {memory: lots}\n"),
            "exp.yaml:6:21:",
        ),
        (
            "a memory size past any machine",
            with("resources: {memory: 99999999999999T}\n"),
            "exp.yaml:6:21:",
        ),
        (
            "a time limit that is not one",
            with("resources: {time_limit: forever}\n"),
            "exp.yaml:6:25:",
        ),
        (
            "a time limit past any duration",
            with("resources: {time_limit: 99999999999999999999d}\n"),
            "exp.yaml:6:25:",
        ),
        (
            "zero threads",
            with("resources: {threads: 0}\n"),
            "exp.yaml:6:22:",
        ),
        (
            "a name that escapes the store",
            b"name: ../x\nenvs: [a]\nmethods: [m]\n".to_vec(),
            "exp.yaml:1:7:",
        ),
        (
            "an empty worker command",
            b"name: t\nenvs: [a]\nmethods: [m]\nworker: {command: []}\n".to_vec(),
            "exp.yaml:4:19:",
        ),
        (
            "a cycle of stages",
            with("stages:\n  - {name: a, needs: [b]}\n  - {name: b, needs: [a]}\n"),
            "exp.yaml:7:3:",
        ),
        (
            "an override of an unknown env",
            with("overrides:\n  - {when: {env: zz}, params: {x: 1}}\n"),
            "exp.yaml:7:18:",
        ),
        (
            "a negative seeds.start",
            b"name: t\nseeds: {count: 3, start: -5}\nenvs: [a]\nmethods: [m]\n".to_vec(),
            "exp.yaml:2:26:",
        ),
    ]
}

/// Runs sweep with stderr into a file outside the sandbox and returns
/// its exit code, stderr, wall time and largest resident set (KiB).
// The child is reaped by wait4, which also gives its own rusage.
#[allow(clippy::zombie_processes)]
fn measured(sb: &Sandbox, args: &[&str]) -> (Option<i32>, String, Duration, i64) {
    let log = tempfile::NamedTempFile::new().unwrap();
    let started = Instant::now();
    let child = sb
        .cmd(args)
        .stdout(Stdio::null())
        .stderr(log.reopen().unwrap())
        .spawn()
        .unwrap();
    let mut status = 0;
    let mut usage = std::mem::MaybeUninit::<nix::libc::rusage>::zeroed();
    // SAFETY: wait4 on our own child fills status and rusage.
    let rc = unsafe { nix::libc::wait4(child.id() as i32, &mut status, 0, usage.as_mut_ptr()) };
    assert!(rc > 0, "wait4");
    let took = started.elapsed();
    let rss = unsafe { usage.assume_init() }.ru_maxrss;
    let code = nix::libc::WIFEXITED(status).then(|| nix::libc::WEXITSTATUS(status));
    let err = std::fs::read_to_string(log.path()).unwrap_or_default();
    (code, err, took, rss)
}

#[test]
fn chaos_malformed_experiment_files() {
    let mut tally = Tally::new("malformed");
    let cases = malformed_cases();
    assert!(cases.len() >= 30, "{} cases", cases.len());
    for (what, bytes, position) in cases {
        tally.trial(what, || {
            let sb = Sandbox::new();
            let worker = format!(
                "worker: {{command: [python3, \"{}\"]}}",
                fixture_worker().display()
            );
            let text = String::from_utf8_lossy(&bytes).replace("{worker}", &worker);
            // Replacing through a lossy string would repair the bad bytes.
            let bytes = if bytes.windows(8).any(|w| w == b"{worker}") {
                text.into_bytes()
            } else {
                bytes
            };
            std::fs::write(sb.path().join("exp.yaml"), &bytes).unwrap();
            for cmd in ["plan", "run"] {
                let (code, err, took, rss) = measured(&sb, &[cmd, "exp.yaml", "--store", "store"]);
                ensure!(code == Some(2), "{cmd} exited {code:?}: {err}");
                ensure!(
                    err.lines()
                        .any(|l| l.starts_with(&format!("error: {position}"))),
                    "{cmd}: no message at {position}: {err}"
                );
                ensure!(err.contains("nothing was run or written"), "{cmd}: {err}");
                // Issue 14: its own error, not also the default workers'
                // catalog checks.
                ensure!(
                    what != "an empty worker command" || err.matches("error:").count() == 1,
                    "{cmd}: more than one error: {err}"
                );
                ensure!(
                    sb.files().is_empty() && !sb.store().exists(),
                    "{cmd} wrote {:?}",
                    sb.files()
                );
                ensure!(rss < 200 * 1024, "{cmd} used {rss} KiB");
                ensure!(took < Duration::from_secs(10), "{cmd} took {took:?}");
            }
            Ok(())
        });
    }
    tally.finish();
}

// ----------------------------------------------------------------- damage

/// How an index file is damaged.
#[derive(Debug, Clone, Copy)]
enum Damage {
    /// Cut to half its length (a write that stopped part-way).
    Truncated,
    /// Its second half overwritten with other bytes, same length (bit rot).
    Garbled,
    Deleted,
}

fn damage(path: &Path, how: Damage) {
    match how {
        Damage::Deleted => std::fs::remove_file(path).unwrap(),
        Damage::Truncated => {
            let bytes = std::fs::read(path).unwrap();
            std::fs::write(path, &bytes[..bytes.len() / 2]).unwrap();
        }
        Damage::Garbled => {
            let mut bytes = std::fs::read(path).unwrap();
            let half = bytes.len() / 2;
            for (i, b) in bytes[half..].iter_mut().enumerate() {
                *b = b"\x00\xff#garbage"[i % 10];
            }
            std::fs::write(path, &bytes).unwrap();
        }
    }
}

const DAMAGE_EXPERIMENT: &str = "name: t\nseeds: [0, 1, 2]\nenvs: [a]\nmethods: [m]\n{worker}\n";

/// Files of one run (damaged in the second of three runs) and of the store.
const RUN_FILES: &[&str] = &[
    "status.json",
    "job.json",
    "manifest.json",
    "events.jsonl",
    "metrics.parquet",
    "claim",
];
const STORE_FILES: &[&str] = &[
    "plan.json",
    "experiment.yaml",
    "sweep.lock",
    "slurm/submitted.json",
];

fn run_damaged(file: &str, in_run: bool, how: Damage) -> Result<(), String> {
    let sb = Sandbox::new();
    sb.experiment(DAMAGE_EXPERIMENT);
    let out = sb.sweep_run(&["--jobs", "2"]);
    ensure!(out.status.code() == Some(0), "{}", stderr(&out));
    let dirs = sb.run_dirs();
    let path = if in_run {
        dirs[1].join(file)
    } else {
        sb.store().join(file)
    };
    let before: Vec<Vec<u8>> = dirs
        .iter()
        .map(|d| std::fs::read(d.join("status.json")).unwrap())
        .collect();
    if file == "slurm/submitted.json" {
        // As a store that once submitted its runs to a Slurm since gone.
        let ids: Vec<String> = dirs
            .iter()
            .map(|d| d.file_name().unwrap().to_str().unwrap().to_string())
            .collect();
        std::fs::create_dir_all(sb.store().join("slurm")).unwrap();
        let record = serde_json::json!({"arrays": [{"name": "t-train", "stage": "train", "job_id": "999999", "tasks": ids, "submitted": "2026-12-16T10:00:00Z", "after": []}]});
        std::fs::write(&path, serde_json::to_vec_pretty(&record).unwrap()).unwrap();
    }
    let original = std::fs::read(&path).unwrap();
    damage(&path, how);

    // Every command that reads the store answers, and promptly.
    let store = sb.store();
    for args in [
        vec!["status", store.to_str().unwrap()],
        vec!["plan", "exp.yaml", "--store", "store"],
    ] {
        let mut child = sb
            .cmd(&args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let code = wait_at_most(&mut child, Duration::from_secs(20));
        let err = stderr_of(&mut child);
        ensure!(code.is_some(), "`sweep {}` hung", args[0]);
        ensure!(
            code == Some(Some(0)),
            "`sweep {}` exited {code:?}: {err}",
            args[0]
        );
    }
    let mut child = spawn_sweep(&sb, &["--jobs", "2"]);
    let code = wait_at_most(&mut child, Duration::from_secs(60));
    let err = stderr_of(&mut child);
    ensure!(
        code == Some(Some(0)),
        "the rerun exited {code:?} (None: hung): {err}"
    );
    for (i, d) in dirs.iter().enumerate() {
        let status = sb.status(d);
        ensure!(status["state"] == "succeeded", "{}: {status}", d.display());
        let damaged_run = in_run && i == 1;
        if !damaged_run {
            ensure!(
                std::fs::read(d.join("status.json")).unwrap() == before[i],
                "{} was touched",
                d.display()
            );
        }
    }
    // What the damaged run held is kept: either in place (the run stayed
    // done), or moved aside under attempts/ with the run run afresh.
    // metrics.parquet is derived (rebuilt from the events), job.json too
    // (written from the plan for each attempt), the claim a lock file:
    // none holds anything to keep.
    let derived = ["metrics.parquet", "job.json", "claim"].contains(&file);
    if in_run && !matches!(how, Damage::Deleted) && !derived {
        let now = std::fs::read(&path).ok();
        let kept = now.as_deref() == Some(&original[..]) || {
            let mut found = false;
            let mut stack = vec![dirs[1].join("attempts")];
            while let Some(d) = stack.pop() {
                for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                    let p = e.path();
                    if p.is_dir() {
                        stack.push(p);
                    } else if p.file_name().unwrap() == file {
                        found = true;
                    }
                }
            }
            found
        };
        ensure!(
            kept,
            "the damaged {file} was neither repaired nor moved aside"
        );
    }
    // Every run is sound again: its records parse, and each recorded
    // output has the recorded hash.
    for d in &dirs {
        for f in ["status.json", "job.json", "manifest.json"] {
            let bytes = std::fs::read(d.join(f)).map_err(|e| format!("{f}: {e}"))?;
            serde_json::from_slice::<Value>(&bytes)
                .map_err(|e| format!("{}/{f} does not parse: {e}", d.display()))?;
        }
        for line in std::fs::read_to_string(d.join("events.jsonl"))
            .map_err(|e| format!("events.jsonl: {e}"))?
            .lines()
        {
            serde_json::from_str::<Value>(line)
                .map_err(|e| format!("{}/events.jsonl: {e}", d.display()))?;
        }
        let status = sb.status(d);
        for (name, out) in status["outputs"].as_object().unwrap() {
            let bytes = std::fs::read(d.join(name)).map_err(|e| format!("{name}: {e}"))?;
            use sha2::Digest;
            let sha: String = sha2::Sha256::digest(&bytes)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            ensure!(
                out["sha256"] == sha.as_str(),
                "{}/{name} differs from its record",
                d.display()
            );
        }
    }
    let plan: Value = serde_json::from_slice(
        &sb.run(&["plan", "exp.yaml", "--store", "store", "--json"])
            .stdout,
    )
    .map_err(|e| format!("plan --json: {e}"))?;
    ensure!(plan["totals"]["done"] == 3, "{}", plan["totals"]);
    no_orphans(&sb)
}

#[test]
fn chaos_damaged_index_files() {
    let mut tally = Tally::new("damage");
    let files = RUN_FILES
        .iter()
        .map(|f| (*f, true))
        .chain(STORE_FILES.iter().map(|f| (*f, false)));
    for (file, in_run) in files {
        for how in [Damage::Truncated, Damage::Garbled, Damage::Deleted] {
            let name = format!("{}{file} {how:?}", if in_run { "runs/ID/" } else { "" });
            tally.trial(&name, || run_damaged(file, in_run, how));
        }
    }
    tally.finish();
}

// ----------------------------------------------------------- store faults

/// What goes wrong with the store, and how it is put right.
#[derive(Debug, Clone, Copy)]
enum StoreFault {
    /// The file system fills up.
    Full,
    /// The file system is read-only when a sweep starts on a store that
    /// holds finished and unfinished runs.
    ReadOnly,
    /// `chattr +i` on a path under the store.
    Immutable(&'static str),
}

fn chattr(flag: &str, path: &Path) -> Result<(), String> {
    let out = Command::new("chattr")
        .arg(flag)
        .arg(path)
        .output()
        .map_err(|e| e.to_string())?;
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
    }
}

/// Six jobs of 0.5 s on two slots; the fault comes at `at_ms`.
fn run_store_fault(fault: StoreFault, at_ms: u64) -> Result<(), String> {
    const GRACE: u64 = 1;
    let fs = Tmpfs::mount("16m").map_err(|e| format!("mount: {e}"))?;
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: {count: 6}\nenvs: [a]\nmethods: [m]\nparams: {sleep: 0.5}\nretry: {retries: 0}\n{worker}\n",
    );
    let store = fs.path().join("store");
    let store_arg = store.to_str().unwrap().to_string();
    let args = [
        "run",
        "exp.yaml",
        "--store",
        &store_arg,
        "--jobs",
        "2",
        "--grace",
        "1",
        "--progress",
        "plain",
    ];
    let mut child = sb
        .cmd(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_until("the first worker", Duration::from_secs(20), || {
        std::fs::read_dir(store.join("runs"))
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| e.path().join("pid").exists())
    });
    std::thread::sleep(Duration::from_millis(at_ms));
    let done_before: Vec<(PathBuf, Vec<u8>)> = std::fs::read_dir(store.join("runs"))
        .unwrap()
        .flatten()
        .filter_map(|e| {
            let bytes = std::fs::read(e.path().join("status.json")).ok()?;
            let v: Value = serde_json::from_slice(&bytes).ok()?;
            (v["state"] == "succeeded").then_some((e.path(), bytes))
        })
        .collect();
    let mut undo: Vec<PathBuf> = Vec::new();
    match fault {
        StoreFault::Full => fs.fill(),
        StoreFault::ReadOnly => {
            // The kernel refuses a read-only remount while files are open
            // for writing (EBUSY): here a SIGKILL ends the sweep first, so
            // the next sweep meets a store that is read-only from its start.
            let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGKILL);
            let _ = child.wait();
            no_orphans(&sb)?;
            fs.remount("ro")?;
            child = sb
                .cmd(&args)
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
        }
        StoreFault::Immutable(what) => {
            let path = match what {
                "store" => store.clone(),
                "runs" => store.join("runs"),
                "a running run" => std::fs::read_dir(store.join("runs"))
                    .unwrap()
                    .flatten()
                    .map(|e| e.path())
                    // Started (the fixture wrote its pid) and not ended:
                    // a first attempt's status.json is written at its end.
                    .find(|p| p.join("pid").exists() && !p.join("status.json").exists())
                    .unwrap_or_else(|| store.join("runs")),
                _ => unreachable!(),
            };
            chattr("+i", &path)?;
            undo.push(path);
        }
    }
    // It may end by itself (exit 3); if not within 3 s, SIGTERM, and then
    // it must end within the grace period + 5 s.
    let mut code = wait_at_most_quietly(&mut child, Duration::from_secs(3));
    if code.is_none() {
        let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
        code = wait_at_most_quietly(&mut child, Duration::from_secs(GRACE + 5 + 1));
        if code.is_none() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
    let err = stderr_of(&mut child);
    // Put it right.
    for p in &undo {
        chattr("-i", p)?;
    }
    match fault {
        StoreFault::Full => fs.unfill(),
        StoreFault::ReadOnly => fs.remount("rw")?,
        StoreFault::Immutable(_) => {}
    }
    ensure!(
        code.is_some(),
        "sweep did not end within grace + 5 s of SIGTERM: {err}"
    );
    ensure!(
        matches!(code, Some(Some(0 | 3 | 130))),
        "sweep exited {code:?}: {err}"
    );
    no_orphans(&sb)?;
    for (dir, bytes) in &done_before {
        ensure!(
            std::fs::read(dir.join("status.json")).ok().as_ref() == Some(bytes),
            "{} was done before the fault and changed",
            dir.display()
        );
    }
    let out = sb.run(&args);
    ensure!(
        out.status.code() == Some(0),
        "the rerun exited {:?}: {}",
        out.status.code(),
        stderr(&out)
    );
    let runs: Vec<PathBuf> = std::fs::read_dir(store.join("runs"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    ensure!(runs.len() == 6, "{} runs", runs.len());
    for d in &runs {
        let status: Value =
            serde_json::from_slice(&std::fs::read(d.join("status.json")).unwrap()).unwrap();
        ensure!(status["state"] == "succeeded", "{}: {status}", d.display());
    }
    let temps = temp_files(&store);
    ensure!(temps.is_empty(), "temp files left: {temps:?}");
    no_orphans(&sb)
}

fn wait_at_most_quietly(child: &mut std::process::Child, limit: Duration) -> Option<Option<i32>> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status.code());
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn chaos_store_faults() {
    let mut tally = Tally::new("store_faults");
    if let Err(why) = Tmpfs::mount("1m") {
        tally.skip(
            "every store fault",
            &format!("cannot mount a tmpfs ({why})"),
        );
        tally.finish();
        return;
    }
    let mut moments = Moments(3);
    let faults = [
        StoreFault::Full,
        StoreFault::ReadOnly,
        StoreFault::Immutable("store"),
        StoreFault::Immutable("runs"),
        StoreFault::Immutable("a running run"),
    ];
    for round in 0..trials(1, 4) {
        for fault in faults {
            let at = moments.next(1500);
            tally.trial(&format!("{fault:?} at +{at} ms (round {round})"), || {
                run_store_fault(fault, at)
            });
        }
    }
    tally.finish();
}
