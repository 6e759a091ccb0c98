//! Starting a worker the way `posix_spawn` does — the child runs in
//! sweep's memory until it execs (`CLONE_VM | CLONE_VFORK`), with no copy
//! of sweep's page tables — while still doing, in the child before
//! `execve`, the two things only the child can do: join its cgroup (so
//! nothing the worker starts is ever outside it) and ask the kernel for
//! SIGKILL when sweep dies.
//!
//! Why not std's (or tokio's) `Command`: a `pre_exec` hook makes std
//! fork, and forking sweep, a multi-threaded tokio process, cost about
//! 1.2 ms of kernel time per job on the 2-core VM (the page-table copy,
//! copy-on-write faults until the exec, the unmap at it) — most of
//! sweep's dispatch overhead over `xargs` (docs/benchmarks.md). Without
//! the hook std would use `posix_spawn`, but then the cgroup could only be
//! joined from the parent once the worker runs (its first children could
//! start outside) and the parent-death signal could not be set at all.
//!
//! The child obeys the rules of a vfork child: it runs on a stack of its
//! own inside sweep's memory while the calling thread waits, so it only
//! makes system calls on data prepared before the clone, never allocates,
//! locks or unwinds, and ends in `execve` or `_exit`. All signals are
//! blocked around the clone and the child resets every handler to the
//! default before unblocking, so no handler of sweep's ever runs in it.
//!
//! The child is reaped by pid on SIGCHLD, as tokio reaps its own children;
//! sweep never waits for "any child", so the two never take each other's.

use std::ffi::{CString, OsStr, OsString};
use std::io;
use std::os::fd::{AsRawFd, OwnedFd};
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::ExitStatus;
use std::sync::atomic::{AtomicI32, Ordering};

use nix::libc;
use nix::sys::signal::{SigSet, SigmaskHow, pthread_sigmask};
use tokio::signal::unix::{Signal, SignalKind, signal};

/// What to start: `argv[0]` is looked up on the child's `PATH` as `execvp`
/// does; the child's environment is sweep's with `env` set on top.
pub struct Spec<'a> {
    pub argv: &'a [String],
    pub cwd: &'a Path,
    pub env: &'a [(String, String)],
    pub stdout: OwnedFd,
    pub stderr: OwnedFd,
    /// `cgroup.procs` of the group to join before the exec.
    pub cgroup_procs: Option<&'a CString>,
}

/// A started worker, reaped by [`Child::wait`] or [`Child::try_wait`];
/// killed (and reaped in the background) if dropped before that.
pub struct Child {
    pid: libc::pid_t,
    status: Option<ExitStatus>,
    /// Wakes [`Child::wait`] whenever some child of sweep's ended.
    sigchld: Signal,
}

impl Child {
    pub fn id(&self) -> Option<u32> {
        self.status.is_none().then_some(self.pid as u32)
    }

    /// Its exit status if it has ended (reaping it), else `None`.
    pub fn try_wait(&mut self) -> io::Result<Option<ExitStatus>> {
        if let Some(status) = self.status {
            return Ok(Some(status));
        }
        let mut raw = 0;
        // SAFETY: `pid` is our unreaped child; `raw` is a valid out-pointer.
        match unsafe { libc::waitpid(self.pid, &mut raw, libc::WNOHANG) } {
            0 => Ok(None),
            pid if pid == self.pid => {
                let status = ExitStatus::from_raw(raw);
                self.status = Some(status);
                Ok(Some(status))
            }
            _ => Err(io::Error::last_os_error()),
        }
    }

    /// Waits for it to end. Cancel-safe: the status is kept once reaped.
    pub async fn wait(&mut self) -> io::Result<ExitStatus> {
        loop {
            if let Some(status) = self.try_wait()? {
                return Ok(status);
            }
            // The stream was made before the child could end, so a
            // SIGCHLD between the check above and this wait is not lost.
            if self.sigchld.recv().await.is_none() {
                return Err(io::Error::other("the SIGCHLD stream ended"));
            }
        }
    }

    /// SIGKILLs it unless it was reaped (its pid cannot have been reused
    /// before that).
    pub fn start_kill(&mut self) -> io::Result<()> {
        if self.status.is_none() {
            // SAFETY: plain kill(2) of our own unreaped child.
            if unsafe { libc::kill(self.pid, libc::SIGKILL) } != 0 {
                return Err(io::Error::last_os_error());
            }
        }
        Ok(())
    }
}

impl Drop for Child {
    fn drop(&mut self) {
        if self.status.is_none() {
            let _ = self.start_kill();
            let pid = self.pid;
            // Rare (an error or panic on the way out): a thread reaps it
            // so no zombie stays behind for the rest of the sweep.
            std::thread::spawn(move || {
                let mut raw = 0;
                // SAFETY: blocking waitpid on our own child.
                unsafe { libc::waitpid(pid, &mut raw, 0) };
            });
        }
    }
}

fn cstring(bytes: impl Into<Vec<u8>>) -> io::Result<CString> {
    CString::new(bytes).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            "a NUL byte in the worker's command or environment",
        )
    })
}

/// The paths `execvp` would try for `program` on `path`, in order.
fn candidates(program: &str, path: Option<&OsStr>) -> io::Result<Vec<CString>> {
    if program.contains('/') {
        return Ok(vec![cstring(program)?]);
    }
    let path = path.unwrap_or(OsStr::new("/usr/local/bin:/usr/bin:/bin"));
    path.as_bytes()
        .split(|b| *b == b':')
        .map(|dir| {
            let dir = if dir.is_empty() { &b"."[..] } else { dir };
            let mut full = dir.to_vec();
            full.push(b'/');
            full.extend_from_slice(program.as_bytes());
            cstring(full)
        })
        .collect()
}

/// Sweep's environment with `env` set on top, as `KEY=value` strings.
fn environment(env: &[(String, String)]) -> io::Result<Vec<CString>> {
    let mut vars: Vec<(OsString, OsString)> = std::env::vars_os()
        .filter(|(k, _)| !env.iter().any(|(set, _)| OsStr::new(set) == k))
        .collect();
    vars.extend(env.iter().map(|(k, v)| (k.into(), v.into())));
    vars.into_iter()
        .map(|(k, v)| {
            let mut kv = k.into_vec();
            kv.push(b'=');
            kv.extend_from_slice(v.as_bytes());
            cstring(kv)
        })
        .collect()
}

/// Everything the child reads, prepared before the clone.
struct Prepared<'a> {
    programs: Vec<CString>,
    argv: Vec<*const libc::c_char>,
    envp: Vec<*const libc::c_char>,
    cwd: CString,
    stdin: libc::c_int,
    stdout: libc::c_int,
    stderr: libc::c_int,
    cgroup_procs: Option<&'a CString>,
    parent: libc::pid_t,
    /// The empty set: a worker starts with no signal blocked, as std's
    /// spawn does, whatever the calling thread blocked.
    no_signals: libc::sigset_t,
    /// The errno of the step that failed in the child, 0 if it exec'd.
    failed: AtomicI32,
}

/// Starts the worker; returns once it has exec'd (or failed to, with the
/// error that stopped it, as `Command::spawn` does).
pub fn spawn(spec: Spec) -> io::Result<Child> {
    let args: Vec<CString> = spec
        .argv
        .iter()
        .map(|a| cstring(a.as_bytes()))
        .collect::<io::Result<_>>()?;
    let env = environment(spec.env)?;
    let path = spec
        .env
        .iter()
        .find(|(k, _)| k == "PATH")
        .map(|(_, v)| OsString::from(v))
        .or_else(|| std::env::var_os("PATH"));
    let stdin = std::fs::File::open("/dev/null")?;
    // Made before the child exists, so its SIGCHLD cannot be missed.
    let sigchld = signal(SignalKind::child())?;
    let null_terminated = |v: &[CString]| {
        v.iter()
            .map(|s| s.as_ptr())
            .chain(std::iter::once(std::ptr::null()))
            .collect::<Vec<_>>()
    };
    let prepared = Prepared {
        programs: candidates(&spec.argv[0], path.as_deref())?,
        argv: null_terminated(&args),
        envp: null_terminated(&env),
        cwd: cstring(spec.cwd.as_os_str().as_bytes())?,
        stdin: stdin.as_raw_fd(),
        stdout: spec.stdout.as_raw_fd(),
        stderr: spec.stderr.as_raw_fd(),
        cgroup_procs: spec.cgroup_procs,
        parent: std::process::id() as libc::pid_t,
        no_signals: *SigSet::empty().as_ref(),
        failed: AtomicI32::new(0),
    };

    let mut old = SigSet::empty();
    pthread_sigmask(
        SigmaskHow::SIG_SETMASK,
        Some(&SigSet::all()),
        Some(&mut old),
    )?;
    let mut stack = vec![0u8; 64 << 10];
    let child_args = &prepared;
    // SAFETY: the child only runs `child`, which keeps the vfork rules
    // above; `prepared` and `stack` outlive it, since CLONE_VFORK holds
    // this thread until the child has exec'd or exited.
    let cloned = unsafe {
        nix::sched::clone(
            Box::new(move || child(child_args)),
            &mut stack,
            nix::sched::CloneFlags::CLONE_VM | nix::sched::CloneFlags::CLONE_VFORK,
            Some(libc::SIGCHLD),
        )
    };
    pthread_sigmask(SigmaskHow::SIG_SETMASK, Some(&old), None)?;
    let pid = cloned?.as_raw();
    let mut started = Child {
        pid,
        status: None,
        sigchld,
    };
    match prepared.failed.load(Ordering::SeqCst) {
        0 => Ok(started),
        errno => {
            // It has exited already; reap it before saying why.
            let _ = started.try_wait();
            while started.status.is_none() {
                let mut raw = 0;
                // SAFETY: blocking waitpid on our own, already ended child.
                if unsafe { libc::waitpid(pid, &mut raw, 0) } == pid {
                    started.status = Some(ExitStatus::from_raw(raw));
                }
            }
            Err(io::Error::from_raw_os_error(errno))
        }
    }
}

/// The child, from the clone to the exec. Only system calls on `p`.
fn child(p: &Prepared) -> isize {
    // SAFETY: every call is a plain system call on memory prepared before
    // the clone; see the module's documentation.
    unsafe {
        let fail = |p: &Prepared| -> isize {
            let errno = *libc::__errno_location();
            p.failed
                .store(if errno == 0 { libc::EIO } else { errno }, Ordering::SeqCst);
            libc::_exit(127);
        };
        // No handler of sweep's may run here; SIGPIPE goes back to the
        // default Rust's runtime changed (as std's spawn does).
        for sig in 1..=libc::SIGRTMAX() {
            if sig == libc::SIGKILL || sig == libc::SIGSTOP {
                continue;
            }
            let mut old: libc::sigaction = std::mem::zeroed();
            if libc::sigaction(sig, std::ptr::null(), &mut old) != 0 {
                continue;
            }
            if sig == libc::SIGPIPE
                || (old.sa_sigaction != libc::SIG_DFL && old.sa_sigaction != libc::SIG_IGN)
            {
                let mut dfl: libc::sigaction = std::mem::zeroed();
                dfl.sa_sigaction = libc::SIG_DFL;
                libc::sigaction(sig, &dfl, std::ptr::null_mut());
            }
        }
        if libc::setpgid(0, 0) != 0
            || libc::dup2(p.stdin, 0) < 0
            || libc::dup2(p.stdout, 1) < 0
            || libc::dup2(p.stderr, 2) < 0
            || libc::chdir(p.cwd.as_ptr()) != 0
        {
            return fail(p);
        }
        // First, so that everything the worker starts is inside; a group
        // that cannot be joined just goes unused.
        if let Some(procs) = p.cgroup_procs {
            let _ = super::cgroup::join_in_child(procs);
        }
        if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong) != 0 {
            return fail(p);
        }
        // sweep may have died before the prctl took effect.
        if libc::getppid() != p.parent {
            libc::_exit(137);
        }
        libc::pthread_sigmask(libc::SIG_SETMASK, &p.no_signals, std::ptr::null_mut());
        // As execvp: the first candidate that exists; EACCES is reported
        // only if no later one runs.
        let mut denied = false;
        for program in &p.programs {
            libc::execve(program.as_ptr(), p.argv.as_ptr(), p.envp.as_ptr());
            match *libc::__errno_location() {
                libc::ENOENT | libc::ENOTDIR => {}
                libc::EACCES => denied = true,
                _ => return fail(p),
            }
        }
        *libc::__errno_location() = if denied { libc::EACCES } else { libc::ENOENT };
        fail(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::AsyncReadExt;

    /// Runs `argv` with `env`, returning its exit status and stdout.
    async fn run(argv: &[&str], env: &[(&str, &str)]) -> io::Result<(ExitStatus, String)> {
        let argv: Vec<String> = argv.iter().map(|s| s.to_string()).collect();
        let env: Vec<(String, String)> = env
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        let (out_read, out_write) = std::io::pipe()?;
        let (_err_read, err_write) = std::io::pipe()?;
        let mut child = spawn(Spec {
            argv: &argv,
            cwd: Path::new("/"),
            env: &env,
            stdout: out_write.into(),
            stderr: err_write.into(),
            cgroup_procs: None,
        })?;
        let mut out = String::new();
        tokio::net::unix::pipe::Receiver::from_owned_fd(out_read.into())?
            .read_to_string(&mut out)
            .await?;
        Ok((child.wait().await?, out))
    }

    fn status_mask(status: &str, field: &str) -> u64 {
        let line = status
            .lines()
            .find(|l| l.starts_with(field))
            .unwrap_or_else(|| panic!("no {field} in {status}"));
        u64::from_str_radix(line[field.len()..].trim(), 16).unwrap()
    }

    #[tokio::test]
    async fn a_worker_starts_with_no_signal_blocked_and_sigpipe_at_its_default() {
        // Blocked in the calling thread: not passed on (as with std's spawn).
        let mut usr2 = SigSet::empty();
        usr2.add(nix::sys::signal::Signal::SIGUSR2);
        pthread_sigmask(SigmaskHow::SIG_BLOCK, Some(&usr2), None).unwrap();
        let (status, out) = run(&["cat", "/proc/self/status"], &[]).await.unwrap();
        pthread_sigmask(SigmaskHow::SIG_UNBLOCK, Some(&usr2), None).unwrap();
        assert!(status.success());
        assert_eq!(status_mask(&out, "SigBlk:"), 0, "{out}");
        // What sweep's own parent ignores stays ignored (as with any
        // spawn); SIGPIPE, which Rust's runtime ignores, does not.
        let ours = std::fs::read_to_string("/proc/self/status").unwrap();
        let sigpipe = 1 << (libc::SIGPIPE - 1);
        assert_eq!(
            status_mask(&out, "SigIgn:"),
            status_mask(&ours, "SigIgn:") & !sigpipe
        );
        assert_ne!(
            status_mask(&ours, "SigIgn:") & sigpipe,
            0,
            "the test assumes Rust ignores SIGPIPE"
        );
    }

    #[tokio::test]
    async fn the_program_is_looked_up_on_the_childs_path_and_its_environment_is_set() {
        let (status, out) = run(
            &["sh", "-c", "echo \"$SWEEP_TEST_VAR\"; exit 3"],
            &[
                ("PATH", "/nonexistent:/usr/bin:/bin"),
                ("SWEEP_TEST_VAR", "set"),
            ],
        )
        .await
        .unwrap();
        assert_eq!((status.code(), out.as_str()), (Some(3), "set\n"));
        let missing = run(&["sh"], &[("PATH", "/nonexistent")]).await.unwrap_err();
        assert_eq!(missing.kind(), io::ErrorKind::NotFound, "{missing}");
        let nul = run(&["sh", "a\0b"], &[]).await.unwrap_err();
        assert_eq!(nul.kind(), io::ErrorKind::InvalidInput, "{nul}");
    }

    #[tokio::test]
    async fn a_worker_is_a_child_of_sweep_in_a_process_group_of_its_own() {
        let (status, out) = run(&["cat", "/proc/self/stat"], &[]).await.unwrap();
        assert!(status.success());
        // pid (comm) state ppid pgrp ...: the group is the process itself.
        let fields: Vec<&str> = out.rsplit_once(')').unwrap().1.split_whitespace().collect();
        let pid: &str = out.split_whitespace().next().unwrap();
        assert_eq!(fields[2], pid, "{out}");
        assert_eq!(fields[1], std::process::id().to_string(), "{out}");
    }
}
