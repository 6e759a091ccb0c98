//! The worker protocol, sweep's side (documented in `python_workers/PROTOCOL.md`).
//!
//! A worker is started as `ARGV... <run_dir>/job.json` with the run directory
//! as its working directory. It appends one JSON object per line to
//! `events.jsonl` and exits with one of the codes in [`exit`]. Unknown events
//! are kept and ignored here, so workers can grow without breaking sweep.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use serde_json::Value as Json;

use crate::plan::{Job, PROTOCOL};
use crate::store;

/// Exit codes with a meaning; anything else is a failed attempt.
pub mod exit {
    pub const OK: i32 = 0;
    /// The job spec is wrong: retrying cannot help.
    pub const BAD_SPEC: i32 = 2;
    /// A temporary failure: retry.
    pub const TEMPFAIL: i32 = 75;
    /// Checkpointed on a pre-end signal: requeue without spending retries.
    pub const REQUEUE: i32 = 85;
}

/// The content of `job.json` for `attempt` of `job`; `needs` pairs each
/// finished run it reads with that run's directory, relative to its own.
pub fn job_file(
    job: &Job,
    experiment: &str,
    attempt: u32,
    needs: &[(&Job, String)],
) -> store::JobFile {
    let mut by_stage: BTreeMap<String, Vec<store::JobNeed>> = BTreeMap::new();
    for (dep, dir) in needs {
        by_stage
            .entry(dep.stage.clone())
            .or_default()
            .push(store::JobNeed {
                id: dep.id.clone(),
                env: dep.worker_env.clone(),
                method: dep.worker_method.clone(),
                seed: dep.seed,
                dir: dir.clone(),
                artifacts: format!("{dir}/artifacts"),
            });
    }
    store::JobFile {
        protocol: PROTOCOL,
        id: job.id.clone(),
        experiment: experiment.to_string(),
        stage: job.stage.clone(),
        env: job.worker_env.clone(),
        method: job.worker_method.clone(),
        names: store::JobNames {
            env: job.env.clone(),
            method: job.method.clone(),
        },
        seed: job.seed,
        params: job.params.clone(),
        threads: job.resources.threads,
        device: job.device().into(),
        gpus: job.resources.gpus,
        memory_mb: job.resources.memory_mb,
        time_limit_s: job.resources.time_limit.map(|d| d.as_secs_f64()),
        attempt,
        needs: by_stage,
        paths: store::JobPaths {
            events: "events.jsonl".into(),
            artifacts: "artifacts".into(),
        },
        spec: job.spec.clone(),
    }
}

/// What sweep acts on while a worker runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Start(Json),
    Progress {
        step: u64,
        total: Option<u64>,
    },
    Done(Json),
    /// Any other event, including `episode`, `eval` and `metric`.
    Other,
}

/// Parses one line of `events.jsonl`; the error says what is wrong in
/// words, with the column (the caller knows the line).
pub fn parse_event(line: &str) -> Result<Event, String> {
    let value: Json = serde_json::from_str(line).map_err(|e| describe_json_error(line, &e))?;
    let kind = value
        .get("event")
        .and_then(Json::as_str)
        .ok_or("no \"event\" field (every line is an object with \"event\": NAME)")?;
    Ok(match kind {
        "start" => Event::Start(value),
        "done" => Event::Done(value),
        "progress" => Event::Progress {
            step: value.get("step").and_then(Json::as_u64).unwrap_or(0),
            total: value.get("total").and_then(Json::as_u64),
        },
        _ => Event::Other,
    })
}

/// serde's message without its "at line 1 column N" (the line is the
/// file's, which serde does not know), and Python's non-JSON floats named.
fn describe_json_error(line: &str, e: &serde_json::Error) -> String {
    let column = e.column();
    // serde stops on or just past the token's first character.
    for start in column.saturating_sub(3)..column {
        let at = line
            .char_indices()
            .nth(start)
            .map_or("", |(i, _)| &line[i..]);
        for token in ["-Infinity", "Infinity", "NaN"] {
            if at.starts_with(token) {
                return format!(
                    "column {}: {token} is not JSON (Python's json.dumps writes it unless allow_nan=False; send null or a finite number)",
                    start + 1
                );
            }
        }
    }
    let message = e.to_string();
    let message = message
        .rsplit_once(" at line ")
        .map_or(message.as_str(), |(m, _)| m);
    match e.classify() {
        serde_json::error::Category::Eof => {
            format!("column {column}: the line ends inside a JSON value ({message})")
        }
        _ => format!("column {column}: {message}"),
    }
}

/// Follows a growing `events.jsonl`, handing out complete lines only.
#[derive(Debug, Default)]
pub struct EventTail {
    offset: u64,
    partial: Vec<u8>,
    pub lines: usize,
    pub start: Option<Json>,
    pub done: Option<Json>,
    pub progress: Option<(u64, Option<u64>)>,
    /// The first line that was not a valid event (line number, problem).
    pub bad_line: Option<(usize, String)>,
}

impl EventTail {
    /// Reads what was appended since the last call; returns whether the
    /// progress changed.
    pub fn poll(&mut self, path: &Path) -> bool {
        let Ok(mut file) = File::open(path) else {
            return false;
        };
        if file.seek(SeekFrom::Start(self.offset)).is_err() {
            return false;
        }
        let mut buf = Vec::new();
        let Ok(n) = file.read_to_end(&mut buf) else {
            return false;
        };
        self.offset += n as u64;
        self.partial.extend_from_slice(&buf);
        let mut progressed = false;
        while let Some(end) = self.partial.iter().position(|&b| b == b'\n') {
            let line: Vec<u8> = self.partial.drain(..=end).collect();
            self.lines += 1;
            let text = String::from_utf8_lossy(&line[..line.len() - 1]);
            if text.trim().is_empty() {
                continue;
            }
            match parse_event(&text) {
                Ok(Event::Start(v)) => self.start = Some(v),
                Ok(Event::Done(v)) => self.done = Some(v),
                Ok(Event::Progress { step, total }) => {
                    self.progress = Some((step, total));
                    progressed = true;
                }
                Ok(Event::Other) => {}
                Err(problem) => {
                    self.bad_line.get_or_insert((self.lines, problem));
                }
            }
        }
        progressed
    }
}

/// The last `progress` event in the final `window` bytes of an
/// `events.jsonl`, for a glance at a running job (`sweep status`): a long
/// run's file grows by a line a second, so it is not read whole. A line cut
/// by the window's start, or still being written, is skipped; a bad line
/// is the runner's to report, not this.
pub fn last_progress(path: &Path, window: u64) -> Option<(u64, Option<u64>)> {
    let mut file = File::open(path).ok()?;
    let len = file.metadata().ok()?.len();
    let from = len.saturating_sub(window);
    file.seek(SeekFrom::Start(from)).ok()?;
    let mut buf = Vec::new();
    file.read_to_end(&mut buf).ok()?;
    let mut lines: Vec<&[u8]> = buf.split(|&b| b == b'\n').collect();
    // After the split the last piece is what follows the final newline:
    // empty, or a line being written.
    lines.pop();
    let whole = if from > 0 {
        lines.get(1..)?
    } else {
        &lines[..]
    };
    whole
        .iter()
        .rev()
        .find_map(|line| match parse_event(std::str::from_utf8(line).ok()?) {
            Ok(Event::Progress { step, total }) => Some((step, total)),
            _ => None,
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn tail_waits_for_complete_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.jsonl");
        let mut f = File::create(&path).unwrap();
        write!(
            f,
            "{{\"event\":\"start\",\"python\":\"3.11\"}}\n{{\"event\":\"progress\",\"step\":5,"
        )
        .unwrap();
        let mut tail = EventTail::default();
        assert!(!tail.poll(&path));
        assert!(tail.start.is_some());
        write!(
            f,
            "\"total\":10}}\n{{\"event\":\"custom\"}}\n{{\"event\":\"done\"}}\n"
        )
        .unwrap();
        assert!(tail.poll(&path));
        assert_eq!(tail.progress, Some((5, Some(10))));
        assert!(tail.done.is_some());
        assert_eq!(tail.bad_line, None);
        assert_eq!(tail.lines, 4);
    }

    #[test]
    fn bad_lines_are_reported_with_their_number() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.jsonl");
        std::fs::write(&path, "{\"event\":\"start\"}\nnot json\n{\"no_event\":1}\n").unwrap();
        let mut tail = EventTail::default();
        tail.poll(&path);
        assert_eq!(tail.bad_line.as_ref().map(|b| b.0), Some(2));
    }

    #[test]
    fn json_errors_name_the_column_and_python_floats_in_words() {
        let nan = parse_event(r#"{"event":"episode","env_return":NaN}"#).unwrap_err();
        assert_eq!(
            nan,
            "column 33: NaN is not JSON (Python's json.dumps writes it unless allow_nan=False; send null or a finite number)"
        );
        let inf = parse_event(r#"{"event":"metric","value":-Infinity}"#).unwrap_err();
        assert!(inf.starts_with("column 27: -Infinity is not JSON"), "{inf}");
        let cut = parse_event(r#"{"event":"episode","#).unwrap_err();
        assert!(
            cut.starts_with("column 19: the line ends inside a JSON value"),
            "{cut}"
        );
        assert!(!cut.contains("line 1"), "{cut}");
        let word = parse_event("not json").unwrap_err();
        assert_eq!(word, "column 2: expected ident");
    }

    #[test]
    fn last_progress_reads_only_whole_lines_of_the_end() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.jsonl");
        assert_eq!(last_progress(&path, 4096), None);
        let mut text = String::from("{\"event\":\"start\"}\n");
        for step in 1..=500 {
            text += &format!("{{\"event\":\"progress\",\"step\":{step},\"total\":1000}}\n");
            text += &format!("{{\"event\":\"episode\",\"step\":{step}}}\n");
        }
        // A progress line being written when the file is read.
        text += "{\"event\":\"progress\",\"step\":501,\"to";
        std::fs::write(&path, &text).unwrap();
        assert_eq!(last_progress(&path, 300), Some((500, Some(1000))));
        assert_eq!(
            last_progress(&path, text.len() as u64 * 2),
            Some((500, Some(1000)))
        );
        // A window that starts inside the only progress line in it: that
        // line is cut, so nothing is read from it.
        let tail = "{\"event\":\"progress\",\"step\":7}\n{\"event\":\"episode\"}\n";
        std::fs::write(&path, tail).unwrap();
        assert_eq!(last_progress(&path, 40), None);
        assert_eq!(last_progress(&path, tail.len() as u64), Some((7, None)));
    }
}
