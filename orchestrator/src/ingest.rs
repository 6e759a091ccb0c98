//! Turning a finished run's `events.jsonl` into `metrics.parquet`.
//!
//! One row per `episode`, `eval` or `metric` event, with the job's
//! coordinates repeated on every row so that a report can scan thousands of
//! runs lazily without joining. Columns (all nullable except the first six):
//!
//! | column | type | from |
//! |---|---|---|
//! | job_id, stage, event | str | job / event kind |
//! | env, method | str | job |
//! | seed | i64 | job |
//! | step, episode, length, feedback | i64 | event fields of those names |
//! | env_return, learned_return, value | f64 | event fields of those names |
//! | name | str | `metric` events |
//! | t | f64 | the event's unix time |

use std::io::Cursor;
use std::path::Path;

use polars::prelude::*;
use serde_json::Value as Json;

use crate::plan::Job;
use crate::store::PlanEntry;

/// The event kinds that become rows.
const ROW_EVENTS: [&str; 3] = ["episode", "eval", "metric"];

#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("events.jsonl line {line}: {problem}")]
    BadLine { line: usize, problem: String },
    #[error("cannot build metrics.parquet: {0}")]
    Polars(#[from] PolarsError),
}

/// Reads `events.jsonl` and returns the bytes of `metrics.parquet`.
pub fn metrics_parquet(job: &Job, events: &Path) -> Result<Vec<u8>, IngestError> {
    metrics_parquet_of(&PlanEntry::of(job), events)
}

/// [`metrics_parquet`] for a run known by its `plan.json` entry (an audit
/// re-ingesting a store).
pub fn metrics_parquet_of(job: &PlanEntry, events: &Path) -> Result<Vec<u8>, IngestError> {
    let text = std::fs::read_to_string(events).map_err(|source| IngestError::Read {
        path: events.display().to_string(),
        source,
    })?;
    let mut rows = Rows::default();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let value: Json = serde_json::from_str(line).map_err(|e| IngestError::BadLine {
            line: i + 1,
            problem: e.to_string(),
        })?;
        let kind = value
            .get("event")
            .and_then(Json::as_str)
            .unwrap_or_default();
        if ROW_EVENTS.contains(&kind) {
            rows.push(kind, &value);
        }
    }
    let mut df = rows.into_frame(job)?;
    let mut bytes = Vec::new();
    ParquetWriter::new(Cursor::new(&mut bytes)).finish(&mut df)?;
    Ok(bytes)
}

#[derive(Default)]
struct Rows {
    event: Vec<String>,
    step: Vec<Option<i64>>,
    episode: Vec<Option<i64>>,
    length: Vec<Option<i64>>,
    feedback: Vec<Option<i64>>,
    env_return: Vec<Option<f64>>,
    learned_return: Vec<Option<f64>>,
    value: Vec<Option<f64>>,
    name: Vec<Option<String>>,
    t: Vec<Option<f64>>,
}

impl Rows {
    fn push(&mut self, kind: &str, v: &Json) {
        let int = |k: &str| v.get(k).and_then(Json::as_i64);
        let float = |k: &str| v.get(k).and_then(Json::as_f64);
        self.event.push(kind.to_string());
        self.step.push(int("step"));
        self.episode.push(int("episode"));
        self.length.push(int("length"));
        self.feedback.push(int("feedback"));
        self.env_return.push(float("env_return"));
        self.learned_return.push(float("learned_return"));
        self.value.push(float("value"));
        self.name
            .push(v.get("name").and_then(Json::as_str).map(str::to_string));
        self.t.push(float("t"));
    }

    fn into_frame(self, job: &PlanEntry) -> PolarsResult<DataFrame> {
        let n = self.event.len();
        let repeat = |s: Option<&str>| vec![s.map(str::to_string); n];
        DataFrame::new(
            n,
            vec![
                Column::new("job_id".into(), vec![job.id.clone(); n]),
                Column::new("stage".into(), vec![job.stage.clone(); n]),
                Column::new("env".into(), repeat(job.env.as_deref())),
                Column::new("method".into(), repeat(job.method.as_deref())),
                Column::new("seed".into(), vec![job.seed as i64; n]),
                Column::new("event".into(), self.event),
                Column::new("step".into(), self.step),
                Column::new("episode".into(), self.episode),
                Column::new("length".into(), self.length),
                Column::new("feedback".into(), self.feedback),
                Column::new("env_return".into(), self.env_return),
                Column::new("learned_return".into(), self.learned_return),
                Column::new("value".into(), self.value),
                Column::new("name".into(), self.name),
                Column::new("t".into(), self.t),
            ],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Resources;
    use crate::plan::Job;

    fn job() -> Job {
        Job {
            id: "train.a.m.s3-0123456789".into(),
            stage: "train".into(),
            env: Some("a".into()),
            method: Some("m".into()),
            worker_env: Some("a".into()),
            worker_method: Some("m".into()),
            seed: 3,
            params: Default::default(),
            resources: Resources {
                threads: 1,
                memory_mb: None,
                time_limit: None,
                gpus: 0,
            },
            retry: Default::default(),
            needs: Vec::new(),
            shared: false,
            spec: serde_json::Value::Null,
        }
    }

    #[test]
    fn one_row_per_episode_eval_and_metric_event() {
        let dir = tempfile::tempdir().unwrap();
        let events = dir.path().join("events.jsonl");
        std::fs::write(
            &events,
            concat!(
                "{\"event\":\"start\",\"t\":1.0}\n",
                "{\"event\":\"episode\",\"t\":2.0,\"step\":50,\"episode\":1,\"env_return\":-3.5,\"length\":50}\n",
                "{\"event\":\"episode\",\"t\":3.0,\"step\":100,\"episode\":2,\"env_return\":-2.0,\"learned_return\":0.25,\"length\":50}\n",
                "{\"event\":\"progress\",\"t\":3.5,\"step\":100}\n",
                "{\"event\":\"metric\",\"t\":4.0,\"name\":\"tac\",\"value\":0.5}\n",
                "{\"event\":\"done\",\"t\":5.0}\n",
            ),
        )
        .unwrap();
        let bytes = metrics_parquet(&job(), &events).unwrap();
        let df = ParquetReader::new(Cursor::new(bytes)).finish().unwrap();
        assert_eq!(df.height(), 3);
        let col = |name: &str| df.column(name).unwrap().as_materialized_series().clone();
        let strs = |name: &str| {
            let c = col(name);
            let ca = c.str().unwrap();
            (0..ca.len())
                .map(|i| ca.get(i).map(str::to_string))
                .collect::<Vec<_>>()
        };
        let floats = |name: &str| {
            let c = col(name);
            let ca = c.f64().unwrap();
            (0..ca.len()).map(|i| ca.get(i)).collect::<Vec<_>>()
        };
        let some = |s: &str| Some(s.to_string());
        assert_eq!(
            strs("event"),
            [some("episode"), some("episode"), some("metric")]
        );
        assert_eq!(floats("env_return"), [Some(-3.5), Some(-2.0), None]);
        assert_eq!(floats("learned_return"), [None, Some(0.25), None]);
        assert_eq!(strs("name"), [None, None, some("tac")]);
        assert_eq!(col("seed").i64().unwrap().get(2), Some(3));
        assert_eq!(strs("job_id")[0], some("train.a.m.s3-0123456789"));
    }

    #[test]
    fn a_bad_line_names_its_number() {
        let dir = tempfile::tempdir().unwrap();
        let events = dir.path().join("events.jsonl");
        std::fs::write(&events, "{\"event\":\"start\"}\n{oops\n").unwrap();
        let err = metrics_parquet(&job(), &events).unwrap_err();
        assert!(err.to_string().starts_with("events.jsonl line 2:"), "{err}");
    }
}
