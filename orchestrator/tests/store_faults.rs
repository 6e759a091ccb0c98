//! A store that cannot be written (full disk, EIO, immutable directory) ends the
//! sweep within seconds with exit 3, a message naming the path and the fix,
//! and no worker left running; fixing the fault and running the same
//! command finishes with nothing lost. A damaged index file of one run
//! never blocks the others (issue 14).
#![cfg(target_os = "linux")]

mod common;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

/// Waits for the child with a hard limit, so a regression shows as a
/// failed test instead of a hung suite.
fn wait_with_limit(child: &mut std::process::Child, limit: Duration) -> Option<i32> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status.code();
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("sweep did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `sweep run exp.yaml --store STORE --progress plain EXTRA…`, its output
/// captured.
fn sweep_in_background(sb: &Sandbox, store: &Path, extra: &[&str]) -> std::process::Child {
    sb.sweep_run_cmd_at(store, extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn output_of(child: std::process::Child) -> String {
    let out = child.wait_with_output().unwrap();
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn run_dir_of(store: &Path, seed: u64) -> std::path::PathBuf {
    let runs = store.join("runs");
    std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .contains(&format!(".s{seed}-"))
        })
        .unwrap_or_else(|| panic!("no run of seed {seed} in {}", runs.display()))
}

/// Seed 0 runs a minute on its first attempt only (so the rerun is quick);
/// seed 1 ends after 2 s.
const TWO_JOBS: &str = "name: t\nseeds: [0, 1]\nenvs: [a]\nmethods: [m]\nparams: {sleep: 2}\noverrides:\n  - {when: {seed: 0}, params: {sleep: 0, sleep_first: 60}}\nretry: {retries: 0}\n{worker}\n";

/// Waits until both jobs of [`TWO_JOBS`] have a running worker.
fn wait_for_both_workers(store: &Path, limit: Duration) {
    wait_until("both workers", limit, || {
        store.join("runs").is_dir()
            && std::fs::read_dir(store.join("runs"))
                .unwrap()
                .filter(|e| e.as_ref().unwrap().path().join("pid").exists())
                .count()
                == 2
    });
}

/// The same command again, on the healed store, finishes both jobs of
/// [`TWO_JOBS`]; the attempt the fault ended spent no retry (retries: 0).
fn rerun_finishes_both(sb: &Sandbox, store: &Path) {
    let out = sb
        .sweep_run_cmd_at(store, &["--jobs", "2"])
        .output()
        .expect("sweep runs");
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    for seed in [0, 1] {
        let status = sb.status(&run_dir_of(store, seed));
        assert_eq!(status["state"], "succeeded", "seed {seed}: {status}");
        let first = &status["attempts"][0]["reason"];
        assert!(
            first == "interrupted" || first == "store_error",
            "seed {seed}: {status}"
        );
    }
}

#[test]
fn a_full_disk_ends_the_sweep_with_exit_3_and_a_rerun_finishes() {
    let fs = match Tmpfs::mount("4m") {
        Ok(fs) => fs,
        Err(why) => {
            eprintln!("skipped: cannot mount a tmpfs here ({why})");
            return;
        }
    };
    let sb = Sandbox::new();
    sb.experiment(TWO_JOBS);
    let store = fs.path().join("store");
    let mut child = sweep_in_background(&sb, &store, &["--jobs", "2", "--grace", "2"]);
    wait_for_both_workers(&store, Duration::from_secs(20));
    let long_pid = read_pid(&run_dir_of(&store, 0).join("pid")).unwrap();
    // Seed 1 finishes in ~2 s into a full disk; seed 0 would run a minute.
    fs.fill();
    let started = Instant::now();
    let code = wait_with_limit(&mut child, Duration::from_secs(30));
    let took = started.elapsed();
    let err = output_of(child);
    assert_eq!(code, Some(3), "{err}");
    assert!(
        took < Duration::from_secs(2 + 2 + 5 + 3),
        "took {took:?}: {err}"
    );
    assert!(err.contains("No space left on device"), "{err}");
    assert!(err.contains("hint: free space"), "{err}");
    assert!(
        !alive(long_pid),
        "the other job's worker outlived the sweep"
    );

    fs.unfill();
    rerun_finishes_both(&sb, &store);
}

/// `tests/fixtures/eio_fs.py` mounted over a backing directory: writes
/// fail with EIO while [`Eio::fail`] is on. Unmounted when dropped.
struct Eio {
    dir: tempfile::TempDir,
    server: std::process::Child,
}

impl Eio {
    /// Needs /dev/fuse and Debian's python3-fusepy (`.ci/test.sh`
    /// installs it); `Err` says which is missing.
    fn mount() -> Result<Eio, String> {
        // Debian's interpreter, where python3-fusepy installs.
        let python = "/usr/bin/python3";
        if !Path::new("/dev/fuse").exists() {
            return Err("no /dev/fuse".into());
        }
        let probe = Command::new(python).args(["-c", "import fusepy"]).output();
        if !probe.as_ref().is_ok_and(|o| o.status.success()) {
            return Err(format!(
                "{python} cannot import fusepy (apt-get install python3-fusepy)"
            ));
        }
        let dir = tempfile::tempdir().unwrap();
        for d in ["backing", "mnt"] {
            std::fs::create_dir(dir.path().join(d)).unwrap();
        }
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/eio_fs.py");
        let server = Command::new(python)
            .arg(script)
            .arg(dir.path().join("backing"))
            .arg(dir.path().join("mnt"))
            .arg(dir.path().join("fail"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("cannot start {python}: {e}"))?;
        let eio = Eio { dir, server };
        let mounted = || {
            std::fs::read_to_string("/proc/mounts")
                .unwrap_or_default()
                .contains(eio.path().to_str().unwrap())
        };
        let deadline = Instant::now() + Duration::from_secs(10);
        while !mounted() {
            if Instant::now() > deadline {
                return Err("the FUSE file system did not mount within 10 s".into());
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(eio)
    }

    fn path(&self) -> std::path::PathBuf {
        self.dir.path().join("mnt")
    }

    fn fail(&self, on: bool) {
        let switch = self.dir.path().join("fail");
        if on {
            std::fs::write(switch, b"").unwrap();
        } else {
            std::fs::remove_file(switch).unwrap();
        }
    }
}

impl Drop for Eio {
    fn drop(&mut self) {
        // Lazy: a process killed a moment ago may still hold a file there.
        let _ = Command::new("umount").arg("-l").arg(self.path()).status();
        let _ = self.server.kill();
        let _ = self.server.wait();
    }
}

/// EIO, as from a failing disk or network file system: the same clean end
/// as a full disk, and a rerun on the healed file system finishes.
#[test]
fn an_io_error_ends_the_sweep_with_exit_3_and_a_rerun_finishes() {
    let fs = match Eio::mount() {
        Ok(fs) => fs,
        Err(why) => {
            assert_ne!(
                std::env::var("SWEEP_FUSE_TESTS").as_deref(),
                Ok("require"),
                "SWEEP_FUSE_TESTS=require, but: {why}"
            );
            eprintln!("skipped: {why}");
            return;
        }
    };
    let sb = Sandbox::new();
    sb.experiment(TWO_JOBS);
    let store = fs.path().join("store");
    let mut child = sweep_in_background(&sb, &store, &["--jobs", "2", "--grace", "2"]);
    wait_for_both_workers(&store, Duration::from_secs(30));
    let long_pid = read_pid(&run_dir_of(&store, 0).join("pid")).unwrap();
    // Seed 1 ends in ~2 s onto a file system that fails every write.
    fs.fail(true);
    let started = Instant::now();
    let code = wait_with_limit(&mut child, Duration::from_secs(30));
    let took = started.elapsed();
    let err = output_of(child);
    assert_eq!(code, Some(3), "{err}");
    assert!(
        took < Duration::from_secs(2 + 2 + 5 + 3),
        "took {took:?}: {err}"
    );
    assert!(err.contains("Input/output error"), "{err}");
    assert!(
        err.contains(store.to_str().unwrap()),
        "names the path: {err}"
    );
    assert!(err.contains("hint: fix the file system"), "{err}");
    assert!(
        !alive(long_pid),
        "the other job's worker outlived the sweep"
    );

    fs.fail(false);
    rerun_finishes_both(&sb, &store);
}

#[test]
fn an_immutable_run_directory_ends_the_sweep_and_a_rerun_finishes() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1]\nenvs: [a]\nmethods: [m]\nparams: {sleep: 1}\nretry: {retries: 0}\n{worker}\n",
    );
    let store = sb.store();
    let mut child = sweep_in_background(&sb, &store, &["--jobs", "1"]);
    wait_until("the first worker", Duration::from_secs(20), || {
        store.join("runs").is_dir() && sb.run_dirs().iter().any(|d| d.join("pid").exists())
    });
    let run = sb
        .run_dirs()
        .into_iter()
        .find(|d| d.join("pid").exists())
        .unwrap();
    let chattr = Command::new("chattr").arg("+i").arg(&run).output();
    if !chattr.as_ref().is_ok_and(|o| o.status.success()) {
        let _ = child.kill();
        let _ = child.wait();
        eprintln!("skipped: chattr +i refused here ({chattr:?})");
        return;
    }
    let code = wait_with_limit(&mut child, Duration::from_secs(20));
    let _ = Command::new("chattr").arg("-i").arg(&run).status();
    let err = output_of(child);
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains(run.to_str().unwrap()), "names the path: {err}");
    assert!(err.contains("make the store writable"), "{err}");

    let out = sb.sweep_run(&["--jobs", "1"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    for dir in sb.run_dirs() {
        assert_eq!(sb.status(&dir)["state"], "succeeded", "{}", dir.display());
    }
}

#[test]
fn a_damaged_status_is_moved_aside_and_only_that_run_reruns() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0, 1, 2]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    assert_eq!(sb.sweep_run(&["--jobs", "2"]).status.code(), Some(0));
    let dirs = sb.run_dirs();
    let damaged = &dirs[1];
    std::fs::write(damaged.join("status.json"), b"{\"id\": \"t").unwrap();
    let untouched: Vec<Vec<u8>> = [&dirs[0], &dirs[2]]
        .iter()
        .map(|d| std::fs::read(d.join("status.json")).unwrap())
        .collect();

    let status = sb.run(&["status", sb.store().to_str().unwrap()]);
    assert_eq!(status.status.code(), Some(0), "{}", stderr(&status));
    let text = stdout(&status);
    assert!(text.contains("1 damaged, 2 done"), "{text}");
    assert!(text.contains("status.json does not parse"), "{text}");

    let out = sb.sweep_run(&["--jobs", "2"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(err.contains("1 succeeded"), "{err}");
    assert!(err.contains("2 already done"), "{err}");
    assert!(err.contains("is damaged"), "{err}");
    let aside = damaged.join("attempts/damaged-1/status.json");
    assert_eq!(std::fs::read(&aside).unwrap(), b"{\"id\": \"t");
    assert_eq!(sb.status(damaged)["state"], "succeeded");
    for (d, before) in [&dirs[0], &dirs[2]].iter().zip(untouched) {
        assert_eq!(std::fs::read(d.join("status.json")).unwrap(), before);
    }
}

/// A status a later sweep wrote, in a layout this one does not know, is
/// that sweep's to read: not damage to move aside and rerun.
#[test]
fn a_status_from_a_newer_sweep_stops_the_run_and_is_kept() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0, 1]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    assert_eq!(sb.sweep_run(&["--jobs", "2"]).status.code(), Some(0));
    let dir = &sb.run_dirs()[0];
    let mut status = sb.status(dir);
    status["schema"] = 999.into();
    let newer = serde_json::to_vec(&status).unwrap();
    std::fs::write(dir.join("status.json"), &newer).unwrap();

    let out = sb.sweep_run(&["--jobs", "2"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(
        err.contains("written by a newer sweep (store schema 999"),
        "{err}"
    );
    assert!(err.contains("status.json"), "{err}");
    assert_eq!(std::fs::read(dir.join("status.json")).unwrap(), newer);
    assert!(!dir.join("attempts").exists(), "moved aside as damaged");

    let st = sb.run(&["status", sb.store().to_str().unwrap()]);
    assert_eq!(st.status.code(), Some(3), "{}", stdout(&st));
    assert!(stderr(&st).contains("newer sweep"), "{}", stderr(&st));
}

/// A run's manifest of a later layout is that sweep's too: the run is not
/// taken for incomplete and rerun over it (which would replace the newer
/// record), and the commands that read it stop and say why.
#[test]
fn a_manifest_from_a_newer_sweep_is_not_rerun_over() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0, 1]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    assert_eq!(sb.sweep_run(&["--jobs", "2"]).status.code(), Some(0));
    let dir = &sb.run_dirs()[0];
    let status_before = std::fs::read(dir.join("status.json")).unwrap();
    let path = dir.join("manifest.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    v["schema"] = 999.into();
    let newer = serde_json::to_vec(&v).unwrap();
    std::fs::write(&path, &newer).unwrap();

    let store = sb.store();
    let store = store.to_str().unwrap();
    for out in [
        sb.sweep_run(&["--jobs", "2"]),
        sb.run(&["status", store]),
        sb.run(&["audit", store]),
    ] {
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(3), "{err}\n{}", stdout(&out));
        assert!(
            err.contains("manifest.json was written by a newer sweep (store schema 999"),
            "{err}"
        );
    }
    assert_eq!(std::fs::read(&path).unwrap(), newer);
    assert_eq!(
        std::fs::read(dir.join("status.json")).unwrap(),
        status_before
    );
    assert!(!dir.join("attempts").exists(), "moved aside as damaged");
}

/// The same for the store's plan, which every sweep rewrites: a later
/// layout stops the command, and is neither rewritten nor taken for damage.
/// A file where the store would be, or above it: exit 3 naming it (before,
/// a read of `plan.json` under it failed with "Not a directory"), the file
/// untouched.
#[test]
fn a_store_that_is_a_file_is_a_store_error_and_left_as_it_was() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: [a]\nmethods: [m]\n{worker}\n");
    std::fs::write(sb.path().join("notes"), "mine\n").unwrap();
    for (cmd, store, expected) in [
        ("run", "notes", "notes is a file, not a directory"),
        ("plan", "notes", "notes is a file, not a directory"),
        ("run", "notes/a/b", "notes/a/b cannot be made: "),
        ("plan", "notes/a/b", "notes/a/b cannot be made: "),
    ] {
        let out = sb.run(&[cmd, "exp.yaml", "--store", store]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(3), "{cmd}: {err}");
        assert!(err.contains(expected), "{cmd} {store}: {err}");
        assert!(err.contains("notes is a file"), "{cmd} {store}: {err}");
        assert_eq!(
            std::fs::read_to_string(sb.path().join("notes")).unwrap(),
            "mine\n"
        );
    }
}

#[test]
fn a_plan_from_a_newer_sweep_stops_the_command() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let plan = sb.store().join("plan.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&plan).unwrap()).unwrap();
    v["schema"] = 999.into();
    let newer = serde_json::to_vec(&v).unwrap();
    std::fs::write(&plan, &newer).unwrap();
    for out in [
        sb.sweep_run(&[]),
        sb.run(&["status", sb.store().to_str().unwrap()]),
    ] {
        assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
        assert!(
            stderr(&out).contains("plan.json was written by a newer sweep"),
            "{}",
            stderr(&out)
        );
    }
    assert_eq!(std::fs::read(&plan).unwrap(), newer);
}

/// A worker's start event is the worker's own: one that words a field the
/// protocol names otherwise (`worker` as a string) keeps its run complete.
#[test]
fn a_custom_start_event_keeps_a_finished_run_complete() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let manifest = sb.run_dirs()[0].join("manifest.json");
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest).unwrap()).unwrap();
    v["worker"] = serde_json::json!({"event": "start", "worker": "mytool 1.0", "python": 3});
    std::fs::write(&manifest, serde_json::to_vec(&v).unwrap()).unwrap();
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(stderr(&out).contains("1 already done"), "{}", stderr(&out));
}

#[test]
fn a_garbled_plan_json_is_rewritten_by_the_next_run() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    assert_eq!(sb.sweep_run(&[]).status.code(), Some(0));
    let plan = sb.store().join("plan.json");
    let good = std::fs::read(&plan).unwrap();
    std::fs::write(&plan, b"\x00\x01garbage").unwrap();
    let out = sb.sweep_run(&[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("plan.json is damaged"),
        "{}",
        stderr(&out)
    );
    assert_eq!(std::fs::read(&plan).unwrap(), good);
}
