//! The one owner of stop requests: Ctrl-C, SIGTERM, Slurm's USR1 warning,
//! and the engine's own (a store that cannot be written).
//!
//! Every request raises one [`Cancel`] level that only ever rises; runners
//! and followers watch it. The first request also arms a deadline: if the
//! process has not ended `grace + 5 s` later, whatever it is stuck in (a
//! worker ignoring SIGTERM, a blocked write to a dead file system), every
//! worker group still running is SIGKILLed and sweep exits. So no path
//! outlives the grace period by more than a few seconds.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

use super::{Cancel, RunEvent, process};

/// How long past the grace period a stopping sweep may take to write its
/// last statuses before the deadline ends it.
pub const DEADLINE_MARGIN: Duration = Duration::from_secs(5);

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
/// stops listening (the level stays where it is).
pub struct Signals {
    shared: Arc<Shared>,
    task: JoinHandle<()>,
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
    /// Starts listening; call inside a tokio runtime.
    pub fn install(options: Options) -> Signals {
        let shared = Arc::new(Shared {
            cancel: watch::channel(Cancel::None).0,
            warned: AtomicBool::new(false),
            armed: AtomicBool::new(false),
            deadline: options.deadline,
            grace: options.grace,
            events: options.events,
        });
        // Registered here, before anything starts a worker, not in the
        // task: a signal between the worker's start and the task's first
        // poll would otherwise get its default action (USR1's: terminate).
        let streams = Streams::register(options.usr1);
        let task = tokio::spawn(listen(shared.clone(), streams));
        Signals { shared, task }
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
        self.task.abort();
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
}

/// A plain thread, not a task: it must fire even if every async thread is
/// blocked in a system call.
fn arm_deadline(after: Duration, exit_code: i32) {
    std::thread::spawn(move || {
        std::thread::sleep(after);
        let killed = process::kill_all_groups();
        let message = format!(
            "sweep: still not stopped {:.0}s after the stop began; killed {killed} worker group(s) and exiting\n  hint: run the same command again to resume\n",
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

/// The signal streams a dispatcher listens to.
struct Streams {
    #[cfg(unix)]
    int: Option<tokio::signal::unix::Signal>,
    #[cfg(unix)]
    term: Option<tokio::signal::unix::Signal>,
    /// Without USR1 asked for, its default action (terminate) stays.
    #[cfg(unix)]
    warn: Option<tokio::signal::unix::Signal>,
}

impl Streams {
    fn register(usr1: bool) -> Streams {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{SignalKind, signal};
            Streams {
                int: signal(SignalKind::interrupt()).ok(),
                term: signal(SignalKind::terminate()).ok(),
                warn: usr1
                    .then(|| signal(SignalKind::user_defined1()).ok())
                    .flatten(),
            }
        }
        #[cfg(not(unix))]
        {
            let _ = usr1;
            Streams {}
        }
    }
}

async fn listen(shared: Arc<Shared>, streams: Streams) {
    #[cfg(unix)]
    {
        let Streams {
            int,
            term,
            mut warn,
        } = streams;
        let (Some(mut int), Some(mut term)) = (int, term) else {
            return;
        };
        loop {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
                Some(()) = async { match warn.as_mut() { Some(w) => w.recv().await, None => std::future::pending().await } } => {
                    eprintln!("sweep: Slurm's end-of-allocation warning; stopping the worker to be requeued");
                    shared.warned.store(true, Ordering::SeqCst);
                }
            }
            shared.escalate();
        }
    }
    #[cfg(not(unix))]
    {
        let _ = streams;
        while tokio::signal::ctrl_c().await.is_ok() {
            shared.escalate();
        }
    }
}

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
