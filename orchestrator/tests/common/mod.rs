//! Helpers shared by the integration tests: run the real `sweep` binary on
//! experiment files written into a temporary directory.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

pub fn sweep_bin() -> &'static str {
    env!("CARGO_BIN_EXE_sweep")
}

pub fn fixture_worker() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/worker.py")
}

/// A temporary directory holding an experiment file and its store.
pub struct Sandbox {
    pub dir: tempfile::TempDir,
}

impl Sandbox {
    pub fn new() -> Sandbox {
        Sandbox {
            dir: tempfile::tempdir().expect("tempdir"),
        }
    }

    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    pub fn store(&self) -> PathBuf {
        self.path().join("store")
    }

    /// Writes `exp.yaml`; `{worker}` in the text becomes the fixture worker.
    pub fn experiment(&self, yaml: &str) -> PathBuf {
        self.experiment_named("exp.yaml", yaml)
    }

    pub fn experiment_named(&self, name: &str, yaml: &str) -> PathBuf {
        let worker = format!(
            "worker: {{command: [python3, \"{}\"]}}",
            fixture_worker().display()
        );
        let path = self.path().join(name);
        std::fs::write(&path, yaml.replace("{worker}", &worker)).unwrap();
        path
    }

    /// `sweep ARGS...` with the sandbox as working directory.
    pub fn cmd(&self, args: &[&str]) -> Command {
        let mut c = Command::new(sweep_bin());
        c.args(args)
            .current_dir(self.path())
            .env_remove("SWEEP_HOME");
        c
    }

    pub fn run(&self, args: &[&str]) -> Output {
        self.cmd(args).output().expect("sweep runs")
    }

    /// `sweep run exp.yaml --store store --progress plain ARGS...`
    pub fn sweep_run(&self, extra: &[&str]) -> Output {
        self.sweep_run_cmd(extra).output().expect("sweep runs")
    }

    /// The command [`Sandbox::sweep_run`] runs, to start it otherwise
    /// (in the background, with another environment).
    pub fn sweep_run_cmd(&self, extra: &[&str]) -> Command {
        self.sweep_run_cmd_at(&self.store(), extra)
    }

    /// The same with the store elsewhere (e.g. on a small tmpfs).
    pub fn sweep_run_cmd_at(&self, store: &Path, extra: &[&str]) -> Command {
        let mut args = vec![
            "run",
            "exp.yaml",
            "--store",
            store.to_str().unwrap(),
            "--progress",
            "plain",
        ];
        args.extend_from_slice(extra);
        self.cmd(&args)
    }

    pub fn run_dirs(&self) -> Vec<PathBuf> {
        let mut dirs: Vec<PathBuf> = match std::fs::read_dir(self.store().join("runs")) {
            Ok(rd) => rd.map(|e| e.unwrap().path()).collect(),
            Err(_) => Vec::new(),
        };
        dirs.sort();
        dirs
    }

    pub fn status(&self, run_dir: &Path) -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(run_dir.join("status.json")).unwrap()).unwrap()
    }

    /// Every file under the sandbox except the experiment files.
    pub fn files(&self) -> Vec<PathBuf> {
        fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
            for e in std::fs::read_dir(dir).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    walk(&p, out);
                } else {
                    out.push(p);
                }
            }
        }
        let mut out = Vec::new();
        walk(self.path(), &mut out);
        out.retain(|p| p.extension().is_none_or(|e| e != "yaml"));
        out
    }
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Whether a process with this pid exists (and is not a zombie).
pub fn alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat
            .rsplit(')')
            .next()
            .unwrap_or("")
            .trim_start()
            .starts_with('Z'),
        Err(_) => false,
    }
}

pub fn read_pid(path: &Path) -> Option<i32> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// Polls `f` every 20 ms until it holds; fails the test after `timeout`.
pub fn wait_until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Whether this process may make memory cgroups (cgroup v1, as root):
/// where not, the tests of what cgroups add skip.
#[cfg(target_os = "linux")]
pub fn cgroups_writable() -> bool {
    let table = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    table.lines().any(|l| {
        let path = l.splitn(3, ':').nth(2).unwrap_or("");
        let v1 = l
            .split(':')
            .nth(1)
            .is_some_and(|c| c.split(',').any(|c| c == "memory"));
        let dir = std::path::Path::new("/sys/fs/cgroup/memory").join(path.trim_start_matches('/'));
        v1 && {
            let probe = dir.join(format!("sweep-probe-{}", std::process::id()));
            let ok = std::fs::create_dir(&probe).is_ok();
            let _ = std::fs::remove_dir(&probe);
            ok
        }
    })
}

/// A private tmpfs mounted for one test, unmounted when dropped (the
/// store-fault tests and the chaos suite's store faults; needs root).
pub struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    pub fn mount(size: &str) -> Result<Tmpfs, String> {
        let dir = tempfile::tempdir().unwrap();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .output()
            .map_err(|e| format!("cannot run mount: {e}"))?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
        }
        Ok(Tmpfs { dir })
    }

    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Writes a file until the file system refuses: no byte left.
    pub fn fill(&self) {
        let _ = Command::new("dd")
            .args(["if=/dev/zero", "bs=64k"])
            .arg(format!("of={}", self.path().join("filler").display()))
            .stderr(std::process::Stdio::null())
            .status();
    }

    pub fn unfill(&self) {
        std::fs::remove_file(self.path().join("filler")).unwrap();
    }

    /// Remounts with `how` (`ro`, `rw`). The files of a process killed a
    /// moment ago are closed a little after it is gone (the kernel defers
    /// the last close), and until then a read-only remount is refused as
    /// busy: tried for up to 5 s.
    pub fn remount(&self, how: &str) -> Result<(), String> {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let out = Command::new("mount")
                .args(["-o", &format!("remount,{how}")])
                .arg(self.path())
                .output()
                .map_err(|e| e.to_string())?;
            if out.status.success() {
                return Ok(());
            }
            if Instant::now() > deadline {
                return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount")
            .arg("-l")
            .arg(self.dir.path())
            .status();
    }
}
