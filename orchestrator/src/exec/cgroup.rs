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
}

impl JobGroup {
    /// A new group for one attempt, limited to `memory_mb` if given; `None`
    /// where cgroups cannot be used here.
    pub fn create(memory_mb: Option<u64>) -> Option<JobGroup> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let (parent, version) = own_cgroup()?;
        let name = format!(
            "sweep-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        );
        let dir = parent.join(name);
        std::fs::create_dir(&dir).ok()?;
        live().insert(dir.clone());
        let group = JobGroup {
            procs: CString::new(
                dir.join("cgroup.procs")
                    .into_os_string()
                    .into_encoded_bytes(),
            )
            .ok()?,
            dir,
            version,
        };
        if let Some(mb) = memory_mb {
            let (file, bytes) = match version {
                Version::V1 => ("memory.limit_in_bytes", mb << 20),
                Version::V2 => ("memory.max", mb << 20),
            };
            if std::fs::write(group.dir.join(file), bytes.to_string()).is_err() {
                return None;
            }
            // Swap counts too, else a host with swap pages the job out
            // instead of stopping it (best effort: absent without swap
            // accounting).
            let _ = match version {
                Version::V1 => std::fs::write(
                    group.dir.join("memory.memsw.limit_in_bytes"),
                    bytes.to_string(),
                ),
                Version::V2 => std::fs::write(group.dir.join("memory.swap.max"), "0"),
            };
        }
        Some(group)
    }

    /// The path the child writes its pid to (see `process::spawn`).
    pub fn procs_path(&self) -> &CString {
        &self.procs
    }

    /// Whether the kernel's OOM killer killed a process of the group.
    pub fn oom_killed(&self) -> bool {
        let (file, key) = match self.version {
            Version::V1 => ("memory.oom_control", "oom_kill"),
            Version::V2 => ("memory.events", "oom_kill"),
        };
        std::fs::read_to_string(self.dir.join(file))
            .ok()
            .and_then(|text| {
                text.lines().find_map(|l| {
                    let (k, v) = l.split_once(' ')?;
                    (k == key).then(|| v.trim().parse::<u64>().ok()).flatten()
                })
            })
            .is_some_and(|n| n > 0)
    }

    /// SIGKILLs every process still in the group, descendants that left
    /// the worker's process group included; returns how many.
    pub fn kill_members(&self) -> usize {
        kill_members(&self.dir)
    }
}

impl Drop for JobGroup {
    fn drop(&mut self) {
        kill_members(&self.dir);
        live().remove(&self.dir);
        // The kernel frees the group once its last process is reaped;
        // a few retries cover the moment between SIGKILL and exit.
        for _ in 0..50 {
            if std::fs::remove_dir(&self.dir).is_ok() || !self.dir.exists() {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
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
    let mut killed = 0;
    // A process may fork between the read and the kill: repeat until empty.
    for _ in 0..20 {
        let pids = members(dir);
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
                killed += 1;
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    killed
}

/// The cgroup directory this process runs in, and its version: the v1
/// memory hierarchy's, or the v2 one's if its memory controller can be
/// handed to children.
fn own_cgroup() -> Option<(PathBuf, Version)> {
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

/// Moves the calling process into the group whose `cgroup.procs` is
/// `procs`. For the child between fork and exec: only async-signal-safe
/// calls (open, write, close, getpid), no allocation.
pub fn join_in_child(procs: &CString) -> std::io::Result<()> {
    use nix::libc;
    let mut digits = [0u8; 20];
    // SAFETY: getpid never fails; the buffer holds any pid's digits.
    let mut pid = unsafe { libc::getpid() } as u64;
    let mut at = digits.len();
    loop {
        at -= 1;
        digits[at] = b'0' + (pid % 10) as u8;
        pid /= 10;
        if pid == 0 {
            break;
        }
    }
    // SAFETY: `procs` is a valid NUL-terminated path; the fd is closed.
    unsafe {
        let fd = libc::open(procs.as_ptr(), libc::O_WRONLY | libc::O_CLOEXEC);
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let n = libc::write(fd, digits[at..].as_ptr().cast(), digits.len() - at);
        libc::close(fd);
        if n < 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}
