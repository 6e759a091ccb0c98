//! Showing a sweep's [`RunEvent`]s: live bars on a terminal, timestamped
//! lines elsewhere (Slurm log files, CI), or nothing.

use std::collections::HashMap;
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use tokio::sync::mpsc;

use crate::exec::{Cancel, RunEvent};
use crate::provenance;
use crate::store::EndReason;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ProgressMode {
    /// Bars on a terminal, plain lines otherwise.
    Auto,
    Bar,
    Plain,
    None,
}

impl ProgressMode {
    pub fn resolve(self) -> ProgressMode {
        match self {
            ProgressMode::Auto if std::io::stderr().is_terminal() => ProgressMode::Bar,
            ProgressMode::Auto => ProgressMode::Plain,
            other => other,
        }
    }
}

/// Consumes events until the channel closes.
pub async fn report(mode: ProgressMode, mut rx: mpsc::UnboundedReceiver<RunEvent>) {
    match mode.resolve() {
        ProgressMode::Bar => {
            let mut bars = Bars::new();
            while let Some(e) = rx.recv().await {
                bars.on(e);
            }
            bars.finish();
        }
        ProgressMode::Plain => {
            let mut plain = Plain::default();
            while let Some(e) = rx.recv().await {
                plain.on(e);
            }
        }
        _ => while rx.recv().await.is_some() {},
    }
}

fn reason_word(reason: EndReason) -> String {
    reason.word().to_string()
}

/// One line per start, finish and (at most every 30 s per job) progress.
#[derive(Default)]
struct Plain {
    total: usize,
    finished: usize,
    last_progress: HashMap<String, Instant>,
    labels: HashMap<String, String>,
}

impl Plain {
    fn line(&self, text: String) {
        let mut err = std::io::stderr().lock();
        let _ = writeln!(err, "{} {text}", provenance::now());
    }

    fn on(&mut self, event: RunEvent) {
        match event {
            RunEvent::Plan {
                total,
                to_run,
                already_done,
                slots,
            } => {
                self.total = to_run;
                self.line(format!(
                    "sweep: {}, {already_done} already done, {to_run} to run on {}",
                    count(total, "job"),
                    count(slots, "slot")
                ));
            }
            RunEvent::Started {
                id, label, attempt, ..
            } => {
                let again = if attempt > 1 {
                    format!(" (attempt {attempt})")
                } else {
                    String::new()
                };
                self.line(format!("start  {id}{again}  [{label}]"));
                self.labels.insert(id, label);
            }
            RunEvent::Progress { id, step, total } => {
                let now = Instant::now();
                let due = self
                    .last_progress
                    .get(&id)
                    .is_none_or(|t| now - *t >= Duration::from_secs(30));
                if due {
                    self.last_progress.insert(id.clone(), now);
                    let of = total.map(|t| format!("/{t}")).unwrap_or_default();
                    self.line(format!("step   {id}  {step}{of}"));
                }
            }
            RunEvent::Finished {
                id,
                attempt,
                reason,
                message,
                seconds,
                retrying,
            } => {
                if !retrying {
                    self.finished += 1;
                }
                let what = if reason == EndReason::Ok {
                    "ok".to_string()
                } else {
                    reason_word(reason)
                };
                let extra = message.map(|m| format!(": {m}")).unwrap_or_default();
                let next = if retrying { ", will retry" } else { "" };
                self.line(format!(
                    "{:<6} {id}  attempt {attempt}, {seconds:.1}s{extra}{next}  ({}/{})",
                    what, self.finished, self.total
                ));
                self.last_progress.remove(&id);
            }
            RunEvent::Skipped { id, because } => {
                self.finished += 1;
                self.line(format!("skip   {id}: needs {because}, which failed"));
            }
            RunEvent::Stopping(level) => self.line(match level {
                Cancel::Now => "stopping now: killing workers".into(),
                _ => "stopping: no new jobs; asking workers to stop (Ctrl-C again to kill)".into(),
            }),
        }
    }
}

/// A bar for the sweep and one per running job.
struct Bars {
    multi: MultiProgress,
    main: ProgressBar,
    jobs: HashMap<String, ProgressBar>,
}

impl Bars {
    fn new() -> Bars {
        let multi = MultiProgress::with_draw_target(ProgressDrawTarget::stderr_with_hz(8));
        let main = multi.add(ProgressBar::new(0));
        main.set_style(
            ProgressStyle::with_template("{prefix:>8.bold} [{bar:30.cyan/blue}] {pos}/{len} jobs  {msg}  elapsed {elapsed}, eta {eta}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        main.set_prefix("sweep");
        // Redraw each second so elapsed time moves between job events.
        main.enable_steady_tick(Duration::from_secs(1));
        Bars {
            multi,
            main,
            jobs: HashMap::new(),
        }
    }

    fn job_style() -> ProgressStyle {
        ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} {msg}  eta {eta}")
            .expect("valid template")
            .progress_chars("=> ")
    }

    fn on(&mut self, event: RunEvent) {
        match event {
            RunEvent::Plan {
                to_run,
                already_done,
                ..
            } => {
                self.main.set_length(to_run as u64);
                self.main
                    .set_message(format!("({already_done} done before)"));
            }
            RunEvent::Started {
                id, attempt, slot, ..
            } => {
                let bar = self.multi.add(ProgressBar::new(0));
                bar.set_style(Self::job_style());
                bar.set_prefix(format!("slot {slot}"));
                let again = if attempt > 1 {
                    format!(" (attempt {attempt})")
                } else {
                    String::new()
                };
                bar.set_message(format!("{id}{again}"));
                self.jobs.insert(id, bar);
            }
            RunEvent::Progress { id, step, total } => {
                if let Some(bar) = self.jobs.get(&id) {
                    if let Some(t) = total {
                        bar.set_length(t);
                    }
                    bar.set_position(step);
                }
            }
            RunEvent::Finished {
                id,
                reason,
                message,
                seconds,
                retrying,
                ..
            } => {
                if let Some(bar) = self.jobs.remove(&id) {
                    bar.finish_and_clear();
                    self.multi.remove(&bar);
                }
                if reason != EndReason::Ok {
                    let extra = message.map(|m| format!(": {m}")).unwrap_or_default();
                    let next = if retrying { " (will retry)" } else { "" };
                    let _ = self.multi.println(format!(
                        "{} {id} after {seconds:.1}s{extra}{next}",
                        reason_word(reason)
                    ));
                }
                if !retrying {
                    self.main.inc(1);
                }
            }
            RunEvent::Skipped { id, because } => {
                let _ = self
                    .multi
                    .println(format!("skipped {id}: needs {because}, which failed"));
                self.main.inc(1);
            }
            RunEvent::Stopping(level) => {
                let _ = self.multi.println(match level {
                    Cancel::Now => "stopping now: killing workers",
                    _ => "stopping: no new jobs; asking workers to stop (Ctrl-C again to kill)",
                });
            }
        }
    }

    fn finish(self) {
        for bar in self.jobs.values() {
            bar.finish_and_clear();
        }
        self.main.finish();
    }
}

/// `1 job`, `2 jobs`.
pub(crate) fn count(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

#[cfg(test)]
mod tests {
    use super::count;

    #[test]
    fn one_reads_in_the_singular() {
        assert_eq!(count(1, "slot"), "1 slot");
        assert_eq!(count(2, "slot"), "2 slots");
        assert_eq!(count(0, "job"), "0 jobs");
    }
}
