//! A memory cgroup per running worker, where the kernel offers one.
//!
//! It does three things a process group cannot: it holds every descendant
//! of the worker, even one that left its process group (`setsid`), so the
//! end of an attempt kills them all; it enforces `resources.memory` the
//! way a cluster does (the kernel's OOM killer inside the group, never
//! `RLIMIT_AS`, which torch's and JAX's large virtual reservations would
//! trip); and its OOM counter tells an out-of-memory kill from any other
//! SIGKILL, so the attempt ends as `oom`.
//!
//! The group is a child of the cgroup sweep itself runs in: cgroup v1's
//! memory hierarchy (`/sys/fs/cgroup/memory/...`), else v2's unified one
//! when its memory controller can be enabled for children. Where neither
//! can be written (no root, a read-only mount), workers run without one,
//! as before, and nothing else changes.
//!
//! Groups are reused: creating and removing a memory cgroup cost the
//! kernel 2.6 ms a job on the 2-core VM (under `strace`), so an attempt's
//! group, once empty, goes back to a pool for the next attempt, which sets
//! its own limit and counts OOM kills from the count it found. The pool is
//! removed when sweep exits ([`remove_idle`]); a sweep that dies leaves it
//! to the next sweep's [`remove_stale`].

use std::collections::BTreeSet;
use std::ffi::CString;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Version {
    V1,
    V2,
}

/// One worker's cgroup; removed, after killing what is left in it, when
/// dropped.
#[derive(Debug)]
pub struct JobGroup {
    dir: PathBuf,
    version: Version,
    /// `cgroup.procs` of the group, for the child to join itself before
    /// it runs the worker (so nothing it starts can be outside).
    procs: CString,
    /// The group's OOM-kill count when this attempt got it: a reused
    /// group's counter holds earlier attempts' kills.
    ooms_before: u64,
}

impl JobGroup {
    /// A group for one attempt, limited to `memory_mb` if given (else
    /// unlimited): an idle one of this process's if there is one, else a
    /// new one; `None` where cgroups cannot be used here.
    pub fn create(memory_mb: Option<u64>) -> Option<JobGroup> {
        let (parent, version) = own_cgroup()?;
        if let Some(dir) = idle().pop() {
            match JobGroup::open(dir.clone(), version, memory_mb) {
                Some(group) => return Some(group),
                // The kernel refused the limit (say, a lower one than the
                // charges the last attempt left): a fresh group instead.
                None => {
                    let _ = std::fs::remove_dir(&dir);
                }
            }
        }
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let name = format!(
            "sweep-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        );
        let dir = parent.join(name);
        std::fs::create_dir(&dir).ok()?;
        let group = JobGroup::open(dir.clone(), version, memory_mb);
        if group.is_none() {
            let _ = std::fs::remove_dir(&dir);
        }
        group
    }

    /// The existing, empty group `dir` for one attempt under `memory_mb`.
    fn open(dir: PathBuf, version: Version, memory_mb: Option<u64>) -> Option<JobGroup> {
        let procs = CString::new(
            dir.join("cgroup.procs")
                .into_os_string()
                .into_encoded_bytes(),
        )
        .ok()?;
        if !set_limit(&dir, version, memory_mb) {
            return None;
        }
        live().insert(dir.clone());
        Some(JobGroup {
            procs,
            ooms_before: oom_kills(&dir, version),
            dir,
            version,
        })
    }

    /// The path the child writes its pid to (see `process::spawn`).
    pub fn procs_path(&self) -> &CString {
        &self.procs
    }

    /// Whether the kernel's OOM killer killed a process of the group
    /// during this attempt.
    pub fn oom_killed(&self) -> bool {
        oom_kills(&self.dir, self.version) > self.ooms_before
    }

    /// SIGKILLs every process still in the group, descendants that left
    /// the worker's process group included; returns how many.
    pub fn kill_members(&self) -> usize {
        kill_members(&self.dir)
    }
}

/// Sets the memory limit, swap included, or lifts it (`None`); false
/// if the kernel refused.
fn set_limit(dir: &Path, version: Version, memory_mb: Option<u64>) -> bool {
    let write = |file: &str, value: &str| std::fs::write(dir.join(file), value).is_ok();
    let bytes = memory_mb.map(|mb| (mb << 20).to_string());
    match version {
        // v1 refuses a memory+swap limit below the memory limit, so
        // memsw is lifted first and set last. Swap counts too, else a
        // host with swap pages the job out instead of stopping it (best
        // effort: memsw exists only with swap accounting).
        Version::V1 => {
            let memsw = dir.join("memory.memsw.limit_in_bytes").exists();
            let limit = bytes.as_deref().unwrap_or("-1");
            (!memsw || write("memory.memsw.limit_in_bytes", "-1"))
                && write("memory.limit_in_bytes", limit)
                && (!memsw || write("memory.memsw.limit_in_bytes", limit))
        }
        Version::V2 => {
            let ok = write("memory.max", bytes.as_deref().unwrap_or("max"));
            // Best effort, as above: absent without swap accounting.
            let _ = write("memory.swap.max", if bytes.is_some() { "0" } else { "max" });
            ok
        }
    }
}

/// A group's OOM-kill counter since it was made (0 if unreadable).
fn oom_kills(dir: &Path, version: Version) -> u64 {
    let (file, key) = match version {
        Version::V1 => ("memory.oom_control", "oom_kill"),
        Version::V2 => ("memory.events", "oom_kill"),
    };
    std::fs::read_to_string(dir.join(file))
        .ok()
        .and_then(|text| {
            text.lines().find_map(|l| {
                let (k, v) = l.split_once(' ')?;
                (k == key).then(|| v.trim().parse::<u64>().ok()).flatten()
            })
        })
        .unwrap_or(0)
}

impl Drop for JobGroup {
    fn drop(&mut self) {
        kill_members(&self.dir);
        live().remove(&self.dir);
        // Empty once its last process is reaped; a few retries cover the
        // moment between SIGKILL and exit. Only an empty group is reused.
        for _ in 0..50 {
            if !self.dir.exists() {
                return;
            }
            if members(&self.dir).is_empty() {
                idle().push(self.dir.clone());
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        // Still not empty, so not reusable; an rmdir fails on a group with
        // members, which leaves it to a later sweep's `remove_stale`.
        let _ = std::fs::remove_dir(&self.dir);
    }
}

/// Empty groups of this process, ready for the next attempt.
static IDLE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn idle() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    // A panic elsewhere while holding it leaves the list itself intact.
    IDLE.lock().unwrap_or_else(|p| p.into_inner())
}

/// Removes the pooled groups: for sweep's way out.
pub fn remove_idle() {
    for dir in idle().drain(..) {
        let _ = std::fs::remove_dir(&dir);
    }
}

/// The groups of this process's workers, for [`kill_all_live`]: from
/// creation to removal, so a group whose worker was already reaped but
/// whose escaped descendants live on is still in it.
static LIVE: Mutex<BTreeSet<PathBuf>> = Mutex::new(BTreeSet::new());

fn live() -> std::sync::MutexGuard<'static, BTreeSet<PathBuf>> {
    // A panic elsewhere while holding it leaves the set itself intact.
    LIVE.lock().unwrap_or_else(|p| p.into_inner())
}

/// SIGKILLs every process in the groups of this process's workers: for
/// the stop deadline, which must also reach descendants that left their
/// worker's process group. Returns how many processes it killed.
pub fn kill_all_live() -> usize {
    let dirs: Vec<PathBuf> = live().iter().cloned().collect();
    dirs.iter().map(|dir| kill_members(dir)).sum()
}

/// Removes the groups of sweeps that died (SIGKILL gives them no chance
/// to), killing what is left in them: descendants of their workers that
/// left the process group. Groups of live sweeps are left alone. Returns
/// how many processes were killed.
pub fn remove_stale() -> usize {
    let Some((parent, _)) = own_cgroup() else {
        return 0;
    };
    let Ok(entries) = std::fs::read_dir(&parent) else {
        return 0;
    };
    let mut killed = 0;
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name
            .to_str()
            .and_then(|n| n.strip_prefix("sweep-"))
            .and_then(|rest| rest.split('-').next())
            .and_then(|pid| pid.parse::<u32>().ok())
        else {
            continue;
        };
        if Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        killed += kill_members(&entry.path());
        let _ = std::fs::remove_dir(entry.path());
    }
    killed
}

fn members(dir: &Path) -> Vec<i32> {
    std::fs::read_to_string(dir.join("cgroup.procs"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.trim().parse().ok())
        .collect()
}

fn kill_members(dir: &Path) -> usize {
    // Counted by pid: a process SIGKILLed here can still be listed on the
    // next read while it exits, and counting it again made one leftover
    // read as three.
    let mut killed = BTreeSet::new();
    // A process may fork between the read and the kill: repeat until no
    // live member is left. A zombie is already dead (v1 lists it until its
    // parent reaps it), so it is neither signalled nor counted.
    for _ in 0..20 {
        let pids: Vec<i32> = members(dir)
            .into_iter()
            .filter(|&pid| !exited(pid))
            .collect();
        if pids.is_empty() {
            break;
        }
        for pid in pids {
            if nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(pid),
                nix::sys::signal::Signal::SIGKILL,
            )
            .is_ok()
            {
                killed.insert(pid);
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    killed.len()
}

/// Whether `pid` has exited and waits to be reaped (or is gone): the
/// state field of `/proc/<pid>/stat`, which follows the last `)` because
/// the command name before it may hold any character.
fn exited(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |stat| {
        stat.rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with(['Z', 'X']))
    })
}

/// The cgroup directory this process runs in, and its version: the v1
/// memory hierarchy's, or the v2 one's if its memory controller can be
/// handed to children.
fn own_cgroup() -> Option<(PathBuf, Version)> {
    // Read once: a process does not move between cgroups here, and this
    // runs for every attempt.
    static OWN: std::sync::OnceLock<Option<(PathBuf, Version)>> = std::sync::OnceLock::new();
    OWN.get_or_init(find_own_cgroup).clone()
}

fn find_own_cgroup() -> Option<(PathBuf, Version)> {
    let table = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let root = Path::new("/sys/fs/cgroup");
    for line in table.lines() {
        let mut parts = line.splitn(3, ':');
        let (_, controllers, path) = (parts.next()?, parts.next()?, parts.next()?);
        if controllers.split(',').any(|c| c == "memory") {
            let dir = root.join("memory").join(path.trim_start_matches('/'));
            if dir.join("memory.limit_in_bytes").exists() {
                return Some((dir, Version::V1));
            }
        }
    }
    let path = table.lines().find_map(|l| l.strip_prefix("0::"))?;
    let dir = root.join(path.trim_start_matches('/'));
    let available = std::fs::read_to_string(dir.join("cgroup.controllers")).ok()?;
    if !available.split_whitespace().any(|c| c == "memory") {
        return None;
    }
    // v2 gives children a controller only through the parent's
    // subtree_control, which a group holding processes (sweep) may not
    // set; where this write fails, v2 is not used.
    let control = dir.join("cgroup.subtree_control");
    let enabled = std::fs::read_to_string(&control)
        .is_ok_and(|t| t.split_whitespace().any(|c| c == "memory"))
        || std::fs::write(&control, "+memory").is_ok();
    enabled.then_some((dir, Version::V2))
}
