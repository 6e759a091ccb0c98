//! The one owner of stop requests: Ctrl-C, SIGTERM, Slurm's USR1 warning,
//! and the engine's own (a store that cannot be written).
//!
//! Every request raises one [`Cancel`] level that only ever rises; runners
//! and followers watch it. The first request also arms a deadline: if the
//! process has not ended `grace + 5 s` later, whatever it is stuck in (a
//! worker ignoring SIGTERM, a blocked write to a dead file system), every
//! worker group still running is SIGKILLed, with every process left in the
//! workers' cgroups (descendants that left their group), and sweep exits. So no path
//! outlives the grace period by more than a few seconds.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tokio::sync::{mpsc, watch};

use super::{Cancel, RunEvent, process};

/// How long past the grace period a stopping sweep may take to write its
/// last statuses before the deadline ends it.
pub const DEADLINE_MARGIN: Duration = Duration::from_secs(5);

/// For the commands that only print (`plan`, `status`, `completions`):
/// end quietly when the reader of stdout goes, as `sweep plan | head`
/// expects of a Unix tool. Rust's runtime ignores SIGPIPE, so a write to
/// the closed pipe would panic ("failed printing to stdout"). Not for
/// `run` or `audit`, which stop their workers before they end; the
/// workers get SIGPIPE's default either way (see `vfork`).
#[cfg(unix)]
pub fn end_quietly_on_closed_stdout() {
    use nix::sys::signal::{SigHandler, Signal, signal};
    // SAFETY: set once at startup, before any thread or handler exists.
    let _ = unsafe { signal(Signal::SIGPIPE, SigHandler::SigDfl) };
}

pub struct Options {
    /// The workers' grace period between SIGTERM and SIGKILL.
    pub grace: Duration,
    /// Whether SIGUSR1 (Slurm's end-of-allocation warning) stops too.
    pub usr1: bool,
    /// Where `Stopping` events go, for the progress output.
    pub events: Option<mpsc::UnboundedSender<RunEvent>>,
    /// Whether the first stop arms the `grace + 5 s` deadline. The Slurm
    /// follower does not: after `scancel` it waits for the tasks, whose
    /// own stops take Slurm's KillWait; a second Ctrl-C leaves them.
    pub deadline: bool,
}

/// Installed signal handlers and the cancel level they raise; dropping it
/// stops listening (the level stays where it is; later signals are
/// swallowed).
pub struct Signals {
    shared: Arc<Shared>,
    listener: Listener,
}

struct Shared {
    cancel: watch::Sender<Cancel>,
    warned: AtomicBool,
    armed: AtomicBool,
    deadline: bool,
    grace: Duration,
    events: Option<mpsc::UnboundedSender<RunEvent>>,
}

impl Signals {
    /// Starts listening. The handlers are installed here, before anything
    /// starts a worker: a signal in between would otherwise get its
    /// default action (USR1's: terminate).
    pub fn install(options: Options) -> Signals {
        let shared = Arc::new(Shared {
            cancel: watch::channel(Cancel::None).0,
            warned: AtomicBool::new(false),
            armed: AtomicBool::new(false),
            deadline: options.deadline,
            grace: options.grace,
            events: options.events,
        });
        let listener = Listener::start(shared.clone(), options.usr1);
        Signals { shared, listener }
    }

    pub fn subscribe(&self) -> watch::Receiver<Cancel> {
        self.shared.cancel.subscribe()
    }

    pub fn level(&self) -> Cancel {
        *self.shared.cancel.borrow()
    }

    /// A stop the engine asks for itself; `exit_code` is what the deadline
    /// exits with should the stop not finish in time.
    pub fn stop(&self, level: Cancel, exit_code: i32) {
        self.shared.raise(level, exit_code);
    }

    /// Whether Slurm's USR1 warning came (the task then asks to be requeued).
    pub fn warned(&self) -> bool {
        self.shared.warned.load(Ordering::SeqCst)
    }
}

impl Drop for Signals {
    fn drop(&mut self) {
        self.listener.stop();
    }
}

impl Shared {
    fn raise(&self, level: Cancel, exit_code: i32) {
        let rose = self.cancel.send_if_modified(|now| {
            let higher = level > *now;
            if higher {
                *now = level;
            }
            higher
        });
        if rose && let Some(events) = &self.events {
            let _ = events.send(RunEvent::Stopping(level));
        }
        if self.deadline && !self.armed.swap(true, Ordering::SeqCst) {
            arm_deadline(self.grace + DEADLINE_MARGIN, exit_code);
        }
    }

    /// The first request stops gracefully, any later one at once.
    fn escalate(&self) {
        let next = if *self.cancel.borrow() == Cancel::None {
            Cancel::Graceful
        } else {
            Cancel::Now
        };
        self.raise(next, crate::commands::EXIT_INTERRUPTED);
    }

    fn on_signal(&self, usr1: bool) {
        if usr1 {
            eprintln!(
                "sweep: Slurm's end-of-allocation warning; stopping the worker to be requeued"
            );
            self.warned.store(true, Ordering::SeqCst);
        }
        self.escalate();
    }
}

/// A plain thread, not a task: it must fire even if every async thread is
/// blocked in a system call.
fn arm_deadline(after: Duration, exit_code: i32) {
    std::thread::spawn(move || {
        std::thread::sleep(after);
        let (groups, members) = process::kill_all_groups();
        let message = format!(
            "sweep: still not stopped {:.0}s after the stop began; killed {groups} worker group(s) and {members} process(es) of their cgroups and exiting\n  hint: run the same command again to resume\n",
            after.as_secs_f64()
        );
        // Not eprintln! (another thread may hold stderr's lock, blocked on a
        // full pipe) and not exit (it runs destructors and flushes): a
        // best-effort write, then _exit.
        // SAFETY: write and _exit on a valid buffer.
        unsafe {
            nix::libc::write(2, message.as_ptr().cast(), message.len());
            nix::libc::_exit(exit_code);
        }
    });
}

/// Signals reach the dispatcher through signal-hook's self-pipe, read by a
/// plain thread, not through tokio's signal streams: those are read by the
/// runtime's I/O driver, which a worker thread blocked in a system call
/// (an open of a hung network file) can hold, so a SIGTERM would never arm
/// the deadline that exists for exactly that case.
#[cfg(unix)]
mod listener {
    use std::sync::Arc;

    use signal_hook::consts::{SIGINT, SIGTERM, SIGUSR1};
    use signal_hook::iterator::{Handle, Signals};

    use super::Shared;

    pub struct Listener {
        handle: Option<Handle>,
    }

    impl Listener {
        pub fn start(shared: Arc<Shared>, usr1: bool) -> Listener {
            let mut wanted = vec![SIGINT, SIGTERM];
            if usr1 {
                wanted.push(SIGUSR1);
            }
            let mut signals = match Signals::new(&wanted) {
                Ok(signals) => signals,
                Err(e) => {
                    eprintln!(
                        "sweep: cannot listen for signals ({e}); Ctrl-C will end sweep at once"
                    );
                    return Listener { handle: None };
                }
            };
            let handle = signals.handle();
            std::thread::spawn(move || {
                for signal in signals.forever() {
                    shared.on_signal(signal == SIGUSR1);
                }
            });
            Listener {
                handle: Some(handle),
            }
        }

        /// Ends the thread and unregisters the handlers' actions. Later
        /// signals are swallowed: signal-hook leaves its handler installed
        /// with nothing to do, rather than restoring the default action
        /// (termination), so a late Ctrl-C cannot cut the last writes.
        pub fn stop(&mut self) {
            if let Some(handle) = self.handle.take() {
                handle.close();
            }
        }
    }
}

#[cfg(not(unix))]
mod listener {
    use std::sync::Arc;

    use super::Shared;

    pub struct Listener {
        task: tokio::task::JoinHandle<()>,
    }

    impl Listener {
        pub fn start(shared: Arc<Shared>, _usr1: bool) -> Listener {
            let task = tokio::spawn(async move {
                while tokio::signal::ctrl_c().await.is_ok() {
                    shared.escalate();
                }
            });
            Listener { task }
        }

        pub fn stop(&mut self) {
            self.task.abort();
        }
    }
}

use listener::Listener;

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn the_level_only_rises_and_each_rise_is_reported_once() {
        let (tx, mut rx) = mpsc::unbounded_channel();
        let signals = Signals::install(Options {
            // Long enough that the armed deadline never fires in a test.
            grace: Duration::from_secs(3600),
            usr1: false,
            events: Some(tx),
            deadline: false,
        });
        let cancel = signals.subscribe();
        signals.stop(Cancel::Graceful, 3);
        signals.stop(Cancel::Graceful, 3);
        assert_eq!(*cancel.borrow(), Cancel::Graceful);
        signals.stop(Cancel::Now, 3);
        signals.stop(Cancel::Graceful, 3);
        assert_eq!(*cancel.borrow(), Cancel::Now);
        drop(signals);
        let mut seen = Vec::new();
        while let Some(RunEvent::Stopping(level)) = rx.recv().await {
            seen.push(level);
        }
        assert_eq!(seen, [Cancel::Graceful, Cancel::Now]);
    }
}
