//! Starting a worker in its own process group, and stopping the whole group.
//!
//! A worker's process group holds the worker and anything it starts, so a
//! time limit or Ctrl-C can stop all of it with one signal: SIGTERM, a grace
//! period, then SIGKILL. On Linux each worker also asks the kernel to
//! SIGKILL it when sweep dies, so a SIGKILLed `sweep` leaves no orphans
//! (children a worker starts outside its group are beyond this; under Slurm
//! the job's cgroup covers them), and it starts without a fork of sweep
//! (see `vfork`).

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

#[cfg(target_os = "linux")]
use super::vfork::Child;
#[cfg(not(target_os = "linux"))]
use {
    std::process::Stdio,
    tokio::process::{Child, Command},
};

use super::cgroup::JobGroup;
use super::logs::{Copier, LogLimit};

/// How a worker process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    Code(i32),
    Signal(i32),
}

/// A running worker. Its group is SIGKILLed exactly once: by
/// [`kill_group`] at the end of the attempt, or when this is dropped on any
/// other way out (an error, a panic, a cancelled task), so no path leaves a
/// worker's descendants running.
pub struct Spawned {
    pub child: Child,
    pub pid: u32,
    group_killed: bool,
    /// Whether `pid` is in the live-group registry (taken out once the
    /// worker is reaped, so a reused pid is never signalled or removed).
    registered: bool,
    /// The copiers of its stdout and stderr into their (capped) files.
    logs: Vec<Copier>,
    /// Its memory cgroup, where the kernel offers one (see `cgroup`).
    group: Option<JobGroup>,
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if !self.group_killed {
            #[cfg(unix)]
            signal_group(self.pid, nix::sys::signal::Signal::SIGKILL);
            let _ = self.child.start_kill();
        }
        if self.registered {
            live_groups().remove(&self.pid);
        }
    }
}

impl Spawned {
    /// Ends the copying of the worker's output (after it exited): the log
    /// files are complete once this returns.
    pub async fn finish_logs(&mut self) {
        for copier in std::mem::take(&mut self.logs) {
            let _ = copier.finish().await;
        }
    }

    /// Whether the kernel's OOM killer ended a process of the worker's
    /// cgroup (always false without one).
    pub fn oom_killed(&self) -> bool {
        self.group.as_ref().is_some_and(JobGroup::oom_killed)
    }
}

/// The groups of the workers this process runs now, for [`kill_all_groups`].
static LIVE_GROUPS: Mutex<BTreeSet<u32>> = Mutex::new(BTreeSet::new());

fn live_groups() -> std::sync::MutexGuard<'static, BTreeSet<u32>> {
    // A panic elsewhere while holding it leaves the set itself intact.
    LIVE_GROUPS.lock().unwrap_or_else(|p| p.into_inner())
}

/// SIGKILLs every worker group still running, and every process left in
/// the workers' cgroups (descendants that left their process group): the
/// last resort of a stop that did not finish in time. Returns how many
/// groups it signalled and how many cgroup members it killed.
pub fn kill_all_groups() -> (usize, usize) {
    let groups: Vec<u32> = live_groups().iter().copied().collect();
    for &pgid in &groups {
        #[cfg(unix)]
        signal_group(pgid, nix::sys::signal::Signal::SIGKILL);
    }
    #[cfg(target_os = "linux")]
    let members = super::cgroup::kill_all_live();
    #[cfg(not(target_os = "linux"))]
    let members = 0;
    (groups.len(), members)
}

/// Starts `argv` in its own process group; its stdout and stderr go to
/// the files through [`Copier`]s that keep at most `limit` bytes of each.
/// It runs in a memory cgroup of its own where one can be made, limited
/// to `memory_mb` if given.
pub fn spawn(
    argv: &[String],
    cwd: &Path,
    env: &[(String, String)],
    stdout: std::fs::File,
    stderr: std::fs::File,
    limit: LogLimit,
    memory_mb: Option<u64>,
) -> std::io::Result<Spawned> {
    let (out_read, out_write) = std::io::pipe()?;
    let (err_read, err_write) = std::io::pipe()?;
    #[cfg(target_os = "linux")]
    let (group, mut child) = {
        let group = JobGroup::create(memory_mb);
        let child = super::vfork::spawn(super::vfork::Spec {
            argv,
            cwd,
            env,
            stdout: out_write.into(),
            stderr: err_write.into(),
            cgroup_procs: group.as_ref().map(JobGroup::procs_path),
        })?;
        (group, child)
    };
    #[cfg(not(target_os = "linux"))]
    let (group, mut child): (Option<JobGroup>, Child) = {
        let _ = memory_mb;
        let mut cmd = Command::new(&argv[0]);
        cmd.args(&argv[1..])
            .current_dir(cwd)
            .envs(env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            .stdout(out_write)
            .stderr(err_write)
            .kill_on_drop(true)
            .process_group(0);
        (None, cmd.spawn()?)
    };
    let pid = child.id().unwrap_or(0);
    live_groups().insert(pid);
    let logs = [(out_read, stdout), (err_read, stderr)]
        .into_iter()
        .map(|(read, file)| {
            let read = tokio::net::unix::pipe::Receiver::from_owned_fd(read.into())?;
            Ok(Copier::start(read, file, limit))
        })
        .collect::<std::io::Result<Vec<_>>>();
    let logs = match logs {
        Ok(logs) => logs,
        Err(e) => {
            #[cfg(unix)]
            signal_group(pid, nix::sys::signal::Signal::SIGKILL);
            let _ = child.start_kill();
            live_groups().remove(&pid);
            return Err(e);
        }
    };
    Ok(Spawned {
        child,
        pid,
        group_killed: false,
        registered: true,
        logs,
        group,
    })
}

pub fn exit_of(status: std::process::ExitStatus) -> Exit {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(sig) = status.signal() {
            return Exit::Signal(sig);
        }
    }
    Exit::Code(status.code().unwrap_or(-1))
}

/// Sends `signal` to every process of the group; a gone group is fine.
#[cfg(unix)]
pub fn signal_group(pgid: u32, signal: nix::sys::signal::Signal) {
    if pgid > 1 {
        let _ = nix::sys::signal::killpg(nix::unistd::Pid::from_raw(pgid as i32), signal);
    }
}

/// TERM the group, wait up to `grace` for the worker to exit, then KILL the
/// group. Always KILLs the group at the end, so nothing the worker left
/// behind survives the attempt.
pub async fn stop_group(
    spawned: &mut Spawned,
    grace: Duration,
) -> Option<std::process::ExitStatus> {
    #[cfg(unix)]
    signal_group(spawned.pid, nix::sys::signal::Signal::SIGTERM);
    #[cfg(not(unix))]
    let _ = spawned.child.start_kill();
    let status = tokio::time::timeout(grace, spawned.child.wait())
        .await
        .ok()
        .and_then(Result::ok);
    kill_group(spawned).await;
    match status {
        Some(s) => Some(s),
        None => spawned.child.wait().await.ok(),
    }
}

/// Kills what is left of a worker's process group from a sweep that was
/// SIGKILLed: the worker itself died with sweep, but processes it started
/// may live on. Only processes still in that group *and* carrying the job's
/// `SWEEP_JOB_ID` are killed, so a reused process-group id is never hit.
/// Returns how many were killed.
#[cfg(target_os = "linux")]
pub fn reap_stale_group(pgid: u32, job_id: &str) -> usize {
    let marker = format!("SWEEP_JOB_ID={job_id}");
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return 0;
    };
    let mut killed = 0;
    for entry in procs.flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<i32>().ok())
        else {
            continue;
        };
        let in_group = nix::unistd::getpgid(Some(nix::unistd::Pid::from_raw(pid)))
            .is_ok_and(|g| g.as_raw() as u32 == pgid);
        if !in_group {
            continue;
        }
        let ours = std::fs::read(entry.path().join("environ"))
            .is_ok_and(|env| env.split(|b| *b == 0).any(|var| var == marker.as_bytes()));
        if ours
            && nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(pid),
                nix::sys::signal::Signal::SIGKILL,
            )
            .is_ok()
        {
            killed += 1;
        }
    }
    killed
}

#[cfg(not(target_os = "linux"))]
pub fn reap_stale_group(_pgid: u32, _job_id: &str) -> usize {
    0
}

pub async fn kill_group(spawned: &mut Spawned) {
    #[cfg(unix)]
    signal_group(spawned.pid, nix::sys::signal::Signal::SIGKILL);
    let _ = spawned.child.start_kill();
    // Descendants that left the process group are still in the cgroup.
    if let Some(group) = &spawned.group {
        group.kill_members();
    }
    if spawned.registered && matches!(spawned.child.try_wait(), Ok(Some(_))) {
        live_groups().remove(&spawned.pid);
        spawned.registered = false;
    }
    spawned.group_killed = true;
}
