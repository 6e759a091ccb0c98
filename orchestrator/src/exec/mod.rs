//! Executing a plan: the per-job runner, the local executor, and Slurm
//! batch scripts.
//!
//! Executors run jobs and only *report* what happens as [`RunEvent`]s;
//! progress bars, plain log lines and the final summary are consumers of the
//! same events (see `progress`). Stopping is a [`Cancel`] level that only
//! rises: first Ctrl-C asks workers to stop (SIGTERM, grace, SIGKILL), a
//! second one kills them at once.

pub mod cgroup;
pub mod local;
pub mod logs;
pub mod process;
pub mod runner;
pub mod signals;
pub mod slurm;
#[cfg(target_os = "linux")]
mod vfork;

use crate::store::EndReason;

/// How hard the sweep is being stopped; only ever rises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Cancel {
    None,
    /// Stop launching; SIGTERM running workers, SIGKILL after the grace period.
    Graceful,
    /// SIGKILL running workers now.
    Now,
}

/// Something that happened while running a sweep.
#[derive(Debug, Clone)]
pub enum RunEvent {
    /// The sweep starts: how many jobs it holds and how many are to run.
    Plan {
        total: usize,
        to_run: usize,
        already_done: usize,
        slots: usize,
    },
    Started {
        id: String,
        label: String,
        attempt: u32,
        slot: usize,
    },
    Progress {
        id: String,
        step: u64,
        total: Option<u64>,
    },
    Finished {
        id: String,
        attempt: u32,
        reason: EndReason,
        message: Option<String>,
        seconds: f64,
        retrying: bool,
    },
    /// Not run because a job it needs failed.
    Skipped { id: String, because: String },
    /// The first (or second) Ctrl-C / SIGTERM arrived.
    Stopping(Cancel),
}
