//! What a submission leaves in `STORE/slurm/`: per array, the task spec its
//! tasks read (`NAME.json`) and its script (`NAME.sbatch`); for the store,
//! `submitted.json`, every array submitted with its Slurm job id, so that
//! `sweep status` and `sweep cancel` find them later; and `cancelled`,
//! which tells a stopping task not to ask for a requeue.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::plan::Job;
use crate::provenance::SweepProvenance;
use crate::store::{self, Store, StoreError};

/// Everything `sweep task` needs to run one job as the submitting sweep
/// would have run it locally.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskSpec {
    pub store: PathBuf,
    pub experiment: String,
    pub array: String,
    /// Of the submitting sweep: its commit, lock-file hash, command line.
    /// The host and CPU are the node's, filled in by the task.
    pub provenance: SweepProvenance,
    pub argv: Vec<String>,
    pub env: Vec<(String, String)>,
    pub grace_seconds: f64,
    pub retries: Option<u32>,
    /// `--log-limit` in bytes (older specs: the default).
    #[serde(default)]
    pub log_limit: Option<u64>,
    /// Array task `i` runs `jobs[i]`.
    pub jobs: Vec<Job>,
    /// The jobs those need, by id.
    pub needs: BTreeMap<String, Job>,
}

impl TaskSpec {
    pub fn read(path: &Path) -> Result<TaskSpec, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    }
}

/// One submitted array.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SubmittedArray {
    pub name: String,
    pub stage: String,
    pub job_id: String,
    /// Job ids, by array index.
    pub tasks: Vec<String>,
    pub submitted: String,
    /// Slurm job ids it waits for.
    pub after: Vec<String>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Submitted {
    pub arrays: Vec<SubmittedArray>,
}

pub fn dir(store: &Store) -> PathBuf {
    store.root.join("slurm")
}

fn submitted_path(store: &Store) -> PathBuf {
    dir(store).join("submitted.json")
}

pub fn cancelled_path(store: &Store) -> PathBuf {
    dir(store).join("cancelled")
}

impl Submitted {
    /// Empty for a store nothing was submitted from.
    pub fn read(store: &Store) -> Result<Submitted, StoreError> {
        Ok(store::read_json(&submitted_path(store))?.unwrap_or_default())
    }

    pub fn write(&self, store: &Store) -> Result<(), StoreError> {
        store::write_json(&submitted_path(store), self, true)
    }

    pub fn job_ids(&self) -> Vec<String> {
        self.arrays.iter().map(|a| a.job_id.clone()).collect()
    }

    /// The array and index a run was submitted as, the latest submission first.
    pub fn task_of(&self, id: &str) -> Option<(&SubmittedArray, usize)> {
        self.arrays
            .iter()
            .rev()
            .find_map(|a| a.tasks.iter().position(|t| t == id).map(|i| (a, i)))
    }
}
