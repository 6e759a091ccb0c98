//! sweep: run seeds × methods × environments as worker processes, keep every
//! run in a plain-file store, resume where a sweep stopped.
//!
//! The flow, one module per step:
//! [`config`] reads and validates an experiment file →
//! [`plan`] expands it into content-addressed jobs →
//! [`exec`] runs them (local slots; the per-job [`exec::runner`]) as
//! [`worker`]-protocol processes →
//! [`store`] keeps their status, events and logs →
//! [`ingest`] turns events into `metrics.parquet` →
//! [`report`] turns a store into tables, tests and figures;
//! [`audit`] checks published comparisons.
//! [`commands`] holds the subcommands; `main.rs` only dispatches.

pub mod audit;
pub mod catalog;
pub mod cli;
pub mod commands;
pub mod config;
pub mod engine;
pub mod exec;
pub mod explain;
pub mod ingest;
pub mod plan;
pub mod progress;
pub mod project;
pub mod provenance;
pub mod python_env;
pub mod report;
pub mod store;
pub mod worker;
