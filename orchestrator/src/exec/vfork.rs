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
//! locks or unwinds, and ends in `execve` or `_exit`. Its file and process
//! calls are raw system calls, not libc's functions, because a cluster's
//! preloaded I/O tracer (Darshan, XALT) wraps those and may allocate in
//! sweep's heap; only the signal calls go through libc, whose wrappers
//! are bare system calls too. All signals are blocked around the clone and
//! the child resets every handler to the default before unblocking, so no
//! handler of sweep's ever runs in it.
//!
//! The child is reaped by pid when its pidfd becomes readable (as tokio
//! reaps its own), or on SIGCHLD where the kernel has no `pidfd_open`
//! (before 5.3); sweep never waits for "any child", so nothing else can
//! take its status.

use std::cell::Cell;
use std::ffi::{CString, OsStr, OsString};
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::ExitStatus;
use std::sync::atomic::{AtomicI32, Ordering};

use nix::libc;
use nix::sys::signal::{SigSet, SigmaskHow, pthread_sigmask};
use tokio::io::unix::AsyncFd;
use tokio::signal::unix::{Signal, SignalKind, signal};

/// What to start: `argv[0]` is looked up on the child's `PATH` as `execvp`
/// does; the child's environment is sweep's with `env` set on top (the
/// last value of a key repeated in `env` wins).
pub struct Spec<'a> {
    pub argv: &'a [String],
    pub cwd: &'a Path,
    pub env: &'a [(String, String)],
    pub stdout: OwnedFd,
    pub stderr: OwnedFd,
    /// `cgroup.procs` of the group to join before the exec.
    pub cgroup_procs: Option<&'a CString>,
}

/// What wakes [`Child::wait`].
enum Exited {
    /// Readable once the child has ended.
    Pidfd(AsyncFd<OwnedFd>),
    /// Some child of sweep's ended (kernels without `pidfd_open`).
    Sigchld(Signal),
}

/// A started worker, reaped by [`Child::wait`] or [`Child::try_wait`];
/// killed (and reaped in the background) if dropped before that.
pub struct Child {
    pid: libc::pid_t,
    status: Option<ExitStatus>,
    exited: Exited,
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
            match &mut self.exited {
                Exited::Pidfd(fd) => fd.readable().await?.clear_ready(),
                // The stream existed before the check above, so a SIGCHLD
                // between that check and this wait is not lost.
                Exited::Sigchld(stream) => {
                    if stream.recv().await.is_none() {
                        return Err(io::Error::other("the SIGCHLD stream ended"));
                    }
                }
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
            // Rare (an error or panic on the way out): a thread reaps it,
            // so no zombie stays behind for the rest of the sweep. Where no
            // thread can be made (a process limit reached), the zombie
            // stays until sweep exits rather than a panic in a drop.
            let _ = std::thread::Builder::new().spawn(move || reap(pid));
        }
    }
}

/// Blocks until `pid`, a child of sweep's that nothing else reaps, has
/// ended and been reaped.
fn reap(pid: libc::pid_t) {
    let mut raw = 0;
    // SAFETY: blocking waitpid on our own child; `raw` is a valid out-pointer.
    while unsafe { libc::waitpid(pid, &mut raw, 0) } < 0
        && io::Error::last_os_error().kind() == io::ErrorKind::Interrupted
    {}
}

fn cstring(bytes: impl Into<Vec<u8>>) -> io::Result<CString> {
    CString::new(bytes).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            "a NUL byte in the worker's command or environment",
        )
    })
}

/// The paths `execvp` would try for `program` on `path`, in order (glibc's
/// default path where `PATH` is unset).
fn candidates(program: &str, path: Option<&OsStr>) -> io::Result<Vec<CString>> {
    if program.is_empty() {
        return Err(io::Error::new(
            io::ErrorKind::NotFound,
            "an empty program name",
        ));
    }
    if program.contains('/') {
        return Ok(vec![cstring(program)?]);
    }
    let path = path.unwrap_or(OsStr::new("/bin:/usr/bin"));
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
    let mut vars: Vec<(OsString, OsString)> = std::env::vars_os().collect();
    for (k, v) in env {
        vars.retain(|(set, _)| set != OsStr::new(k));
        vars.push((k.into(), v.into()));
    }
    vars.into_iter()
        .map(|(k, v)| {
            let mut kv = k.into_vec();
            kv.push(b'=');
            kv.extend_from_slice(v.as_bytes());
            cstring(kv)
        })
        .collect()
}

/// `fd`, moved above 0–2 if it is one of them, so that putting the
/// worker's streams in place can never overwrite it.
fn above_stdio(fd: OwnedFd) -> io::Result<OwnedFd> {
    if fd.as_raw_fd() > 2 {
        return Ok(fd);
    }
    // SAFETY: F_DUPFD_CLOEXEC of a valid fd; the new fd is owned here.
    let new = unsafe { libc::fcntl(fd.as_raw_fd(), libc::F_DUPFD_CLOEXEC, 3) };
    if new < 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: `new` is a fresh fd nothing else owns.
    Ok(unsafe { OwnedFd::from_raw_fd(new) })
}

/// Everything the child reads, prepared before the clone.
struct Prepared<'a> {
    programs: Vec<CString>,
    argv: Vec<*const libc::c_char>,
    /// `/bin/sh <program> argv[1..]`, for a program that is a script
    /// without `#!` (ENOEXEC), as `execvp` runs it; slot 1 is set by the
    /// child to the candidate that failed.
    sh_argv: Vec<Cell<*const libc::c_char>>,
    envp: Vec<*const libc::c_char>,
    cwd: CString,
    stdin: libc::c_int,
    stdout: libc::c_int,
    stderr: libc::c_int,
    cgroup_procs: Option<&'a CString>,
    parent: libc::pid_t,
    /// The empty set: a worker starts with no signal blocked, whatever the
    /// calling thread blocked (std's spawn passes the mask on; a worker
    /// that inherited a blocked SIGTERM could not be stopped gracefully).
    no_signals: libc::sigset_t,
    /// The errno of the step that failed in the child, 0 if it exec'd.
    failed: AtomicI32,
}

const SH: &std::ffi::CStr = c"/bin/sh";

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
        .rev()
        .find(|(k, _)| k == "PATH")
        .map(|(_, v)| OsString::from(v))
        .or_else(|| std::env::var_os("PATH"));
    let stdin = above_stdio(std::fs::File::open("/dev/null")?.into())?;
    let stdout = above_stdio(spec.stdout)?;
    let stderr = above_stdio(spec.stderr)?;
    let null_terminated = |v: &[CString]| {
        v.iter()
            .map(|s| s.as_ptr())
            .chain(std::iter::once(std::ptr::null()))
            .collect::<Vec<_>>()
    };
    let argv = null_terminated(&args);
    let sh_argv = [SH.as_ptr(), std::ptr::null()]
        .into_iter()
        .chain(argv.iter().skip(1).copied())
        .map(Cell::new)
        .collect();
    let prepared = Prepared {
        programs: candidates(&spec.argv[0], path.as_deref())?,
        argv,
        sh_argv,
        envp: null_terminated(&env),
        cwd: cstring(spec.cwd.as_os_str().as_bytes())?,
        stdin: stdin.as_raw_fd(),
        stdout: stdout.as_raw_fd(),
        stderr: stderr.as_raw_fd(),
        cgroup_procs: spec.cgroup_procs,
        parent: std::process::id() as libc::pid_t,
        no_signals: *SigSet::empty().as_ref(),
        failed: AtomicI32::new(0),
    };
    let mut stack = vec![0u8; 64 << 10];
    let child_args = &prepared;

    let mut old = SigSet::empty();
    pthread_sigmask(
        SigmaskHow::SIG_SETMASK,
        Some(&SigSet::all()),
        Some(&mut old),
    )?;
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
    // Restoring a mask this thread just read cannot fail.
    let _ = pthread_sigmask(SigmaskHow::SIG_SETMASK, Some(&old), None);
    let pid = cloned?.as_raw();
    let errno = prepared.failed.load(Ordering::SeqCst);
    if errno != 0 {
        // It has exited already; reap it before saying why.
        reap(pid);
        return Err(io::Error::from_raw_os_error(errno));
    }
    match exited(pid) {
        Ok(exited) => Ok(Child {
            pid,
            status: None,
            exited,
        }),
        Err(e) => {
            // Nothing could wait for it: it and its group end here.
            // SAFETY: signals to our own unreaped child and its group.
            unsafe {
                libc::killpg(pid, libc::SIGKILL);
                libc::kill(pid, libc::SIGKILL);
            }
            reap(pid);
            Err(e)
        }
    }
}

/// The child's pidfd where the kernel has `pidfd_open`, else a SIGCHLD
/// stream (made after the child started: [`Child::wait`] checks before
/// it waits, so an exit before the stream existed is not missed).
fn exited(pid: libc::pid_t) -> io::Result<Exited> {
    // SAFETY: pidfd_open of our own unreaped child (its pid cannot be
    // reused yet); the fd it returns is owned here.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, libc::PIDFD_NONBLOCK) };
    if fd >= 0 {
        // SAFETY: `fd` is a fresh pidfd nothing else owns; as an `OwnedFd`
        // it stays open, the same description, as long as the `AsyncFd`.
        let fd = unsafe { OwnedFd::from_raw_fd(fd as libc::c_int) };
        let fd = unsafe { AsyncFd::register_with_interest(fd, tokio::io::Interest::READABLE) }?;
        return Ok(Exited::Pidfd(fd));
    }
    Ok(Exited::Sigchld(signal(SignalKind::child())?))
}

/// A raw system call, not libc's wrapper (see the module's documentation);
/// its result, -1 with errno set on failure. Every argument goes as a full
/// `long`: `syscall` is variadic and the kernel reads whole registers.
macro_rules! sys {
    ($name:ident $(, $arg:expr)*) => {
        libc::syscall(libc::$name $(, ($arg) as libc::c_long)*)
    };
}

/// Writes the child's pid into the cgroup's `cgroup.procs`, moving it in
/// (the same for cgroup v1 and v2); where that fails, the child stays
/// where it is and the group goes unused.
///
/// # Safety
/// Only system calls; safe in a vfork child.
unsafe fn join_cgroup(procs: &CString) {
    let mut digits = [0u8; 20];
    // SAFETY: getpid never fails; the buffer holds any pid's digits.
    let mut pid = unsafe { sys!(SYS_getpid) } as u64;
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
        let fd = sys!(
            SYS_openat,
            libc::AT_FDCWD,
            procs.as_ptr(),
            libc::O_WRONLY | libc::O_CLOEXEC
        );
        if fd >= 0 {
            sys!(SYS_write, fd, digits[at..].as_ptr(), digits.len() - at);
            sys!(SYS_close, fd);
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
            sys!(SYS_exit_group, 127);
            libc::_exit(127)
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
        // The fds are above 0-2 (`above_stdio`), so dup3 never sees two
        // equal ones, and the copies it makes lose close-on-exec.
        if sys!(SYS_setpgid, 0, 0) != 0
            || sys!(SYS_dup3, p.stdin, 0, 0) < 0
            || sys!(SYS_dup3, p.stdout, 1, 0) < 0
            || sys!(SYS_dup3, p.stderr, 2, 0) < 0
            || sys!(SYS_chdir, p.cwd.as_ptr()) != 0
        {
            return fail(p);
        }
        // First, so that everything the worker starts is inside; a group
        // that cannot be joined just goes unused.
        if let Some(procs) = p.cgroup_procs {
            join_cgroup(procs);
        }
        if sys!(SYS_prctl, libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
            return fail(p);
        }
        // sweep may have died before the prctl took effect.
        if sys!(SYS_getppid) != p.parent as libc::c_long {
            sys!(SYS_exit_group, 137);
        }
        libc::pthread_sigmask(libc::SIG_SETMASK, &p.no_signals, std::ptr::null_mut());
        // As glibc's execvp: the first candidate that runs; EACCES is
        // reported only if no later one does; a file without `#!` runs
        // under /bin/sh.
        let mut denied = false;
        for program in &p.programs {
            sys!(
                SYS_execve,
                program.as_ptr(),
                p.argv.as_ptr(),
                p.envp.as_ptr()
            );
            match *libc::__errno_location() {
                libc::ENOENT | libc::ENOTDIR | libc::ESTALE | libc::ENODEV | libc::ETIMEDOUT => {}
                libc::EACCES => denied = true,
                libc::ENOEXEC => {
                    p.sh_argv[1].set(program.as_ptr());
                    sys!(SYS_execve, SH.as_ptr(), p.sh_argv.as_ptr(), p.envp.as_ptr());
                    return fail(p);
                }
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
    use std::time::{Duration, Instant};
    use tokio::io::AsyncReadExt;

    fn start(
        argv: &[&str],
        env: &[(&str, &str)],
        cwd: &Path,
        procs: Option<&CString>,
    ) -> io::Result<(Child, OwnedFd)> {
        let argv: Vec<String> = argv.iter().map(|s| s.to_string()).collect();
        let env: Vec<(String, String)> = env
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        let (out_read, out_write) = std::io::pipe()?;
        let (_err_read, err_write) = std::io::pipe()?;
        let child = spawn(Spec {
            argv: &argv,
            cwd,
            env: &env,
            stdout: out_write.into(),
            stderr: err_write.into(),
            cgroup_procs: procs,
        })?;
        Ok((child, out_read.into()))
    }

    /// Runs `argv` with `env` in `/`, returning its exit status and stdout.
    async fn run(argv: &[&str], env: &[(&str, &str)]) -> io::Result<(ExitStatus, String)> {
        let (mut child, out) = start(argv, env, Path::new("/"), None)?;
        let mut text = String::new();
        tokio::net::unix::pipe::Receiver::from_owned_fd(out)?
            .read_to_string(&mut text)
            .await?;
        Ok((child.wait().await?, text))
    }

    fn status_mask(status: &str, field: &str) -> u64 {
        let line = status
            .lines()
            .find(|l| l.starts_with(field))
            .unwrap_or_else(|| panic!("no {field} in {status}"));
        u64::from_str_radix(line[field.len()..].trim(), 16).unwrap()
    }

    fn wait_until(what: &str, mut done: impl FnMut() -> bool) {
        let start = Instant::now();
        while !done() {
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "timed out waiting for {what}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    #[tokio::test]
    async fn a_worker_starts_with_no_signal_blocked_and_sigpipe_at_its_default() {
        // Blocked in the calling thread: not passed on.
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
            &[
                "sh",
                "-c",
                "echo \"$SWEEP_TEST_VAR\"; env | grep -c '^SWEEP_TEST_VAR='; exit 3",
            ],
            &[
                ("PATH", "/nonexistent:/usr/bin:/bin"),
                ("SWEEP_TEST_VAR", "first"),
                ("SWEEP_TEST_VAR", "last"),
            ],
        )
        .await
        .unwrap();
        assert_eq!((status.code(), out.as_str()), (Some(3), "last\n1\n"));
        let missing = run(&["sh"], &[("PATH", "/nonexistent")]).await.unwrap_err();
        assert_eq!(missing.kind(), io::ErrorKind::NotFound, "{missing}");
        let nul = run(&["sh", "a\0b"], &[]).await.unwrap_err();
        assert_eq!(nul.kind(), io::ErrorKind::InvalidInput, "{nul}");
    }

    #[tokio::test]
    async fn a_script_without_a_shebang_runs_under_sh_in_the_given_directory() {
        let dir = tempfile::tempdir().unwrap();
        let script = dir.path().join("job");
        std::fs::write(&script, "pwd; echo \"$1\"\n").unwrap();
        std::fs::set_permissions(&script, std::os::unix::fs::PermissionsExt::from_mode(0o755))
            .unwrap();
        // Another test's thread may fork while this file is still open for
        // writing here; its child holds the descriptor until it execs, and
        // until then exec of the script fails with ETXTBSY (a race of every
        // multithreaded program that writes and runs a file,
        // rust-lang/rust#114554). Once that child has exec'd, it runs.
        let mut tries = 0;
        let (mut child, out) = loop {
            match start(&["./job", "arg"], &[], dir.path(), None) {
                Err(e) if e.kind() == io::ErrorKind::ExecutableFileBusy && tries < 100 => {
                    tries += 1;
                    std::thread::sleep(Duration::from_millis(10));
                }
                started => break started.unwrap(),
            }
        };
        let mut text = String::new();
        tokio::net::unix::pipe::Receiver::from_owned_fd(out)
            .unwrap()
            .read_to_string(&mut text)
            .await
            .unwrap();
        assert!(child.wait().await.unwrap().success());
        let cwd = dir.path().canonicalize().unwrap();
        assert_eq!(text, format!("{}\narg\n", cwd.display()));
        let gone = start(&["true"], &[], &dir.path().join("missing"), None)
            .err()
            .unwrap();
        assert_eq!(gone.kind(), io::ErrorKind::NotFound, "{gone}");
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

    #[tokio::test]
    async fn the_child_writes_its_pid_into_the_cgroup_before_it_execs() {
        // A plain file stands in for `cgroup.procs`: what the child wrote
        // there is what the kernel would have read.
        let dir = tempfile::tempdir().unwrap();
        let procs = dir.path().join("cgroup.procs");
        std::fs::write(&procs, "").unwrap();
        let procs_c = CString::new(procs.as_os_str().as_bytes()).unwrap();
        let (mut child, _out) = start(&["true"], &[], Path::new("/"), Some(&procs_c)).unwrap();
        let pid = child.id().unwrap();
        assert!(child.wait().await.unwrap().success());
        assert_eq!(std::fs::read_to_string(&procs).unwrap(), pid.to_string());
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn wait_wakes_when_a_running_child_ends_by_pidfd_or_by_sigchld() {
        for pidfd in [true, false] {
            let (mut child, _out) = start(
                &["sh", "-c", "sleep 0.3; exit 4"],
                &[],
                Path::new("/"),
                None,
            )
            .unwrap();
            assert!(
                matches!(child.exited, Exited::Pidfd(_)),
                "this kernel has pidfd_open"
            );
            if !pidfd {
                // What a kernel before 5.3 gets.
                child.exited = Exited::Sigchld(signal(SignalKind::child()).unwrap());
            }
            assert_eq!(child.try_wait().unwrap(), None);
            let status = tokio::time::timeout(Duration::from_secs(10), child.wait())
                .await
                .expect("wait returned")
                .unwrap();
            assert_eq!(status.code(), Some(4), "pidfd: {pidfd}");
        }
    }

    #[test]
    fn a_dropped_child_is_killed_and_reaped() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let pid = rt.block_on(async {
            let (child, _out) = start(&["sleep", "60"], &[], Path::new("/"), None).unwrap();
            child.id().unwrap()
        });
        // Gone from /proc only once reaped, not while a zombie.
        wait_until("the dropped child to be reaped", || {
            !Path::new(&format!("/proc/{pid}")).exists()
        });
    }

    #[test]
    fn a_worker_is_sigkilled_when_the_thread_that_started_it_ends() {
        // The parent-death signal follows the thread that started the
        // child; a thread that ends stands in for a sweep that dies.
        let pid = std::thread::spawn(|| {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async {
                let (child, _out) = start(&["sleep", "60"], &[], Path::new("/"), None).unwrap();
                let pid = child.id().unwrap();
                // Not dropped: dropping would kill it itself.
                std::mem::forget(child);
                pid as libc::pid_t
            })
        })
        .join()
        .unwrap();
        let mut raw = 0;
        wait_until("the worker to die", || {
            // SAFETY: WNOHANG waitpid on this test's own child.
            unsafe { libc::waitpid(pid, &mut raw, libc::WNOHANG) == pid }
        });
        assert_eq!(ExitStatus::from_raw(raw).signal(), Some(libc::SIGKILL));
    }
}
