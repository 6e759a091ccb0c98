//! `sweep cancel STORE`: cancel the Slurm arrays the store submitted.
//! Their tasks stop their workers and record the attempts as interrupted;
//! `sweep run` on the store later resumes them.

use super::{EXIT_OK, Error, existing_store};
use crate::cli::CancelArgs;
use crate::exec::slurm::{client, records};
use crate::store;

pub fn cancel(args: CancelArgs) -> Result<i32, Error> {
    let store = existing_store(args.store_pos.as_deref(), args.store.as_deref())?;
    let submitted = records::Submitted::read(&store)?;
    let queued = client::queued(&submitted.job_ids()).map_err(crate::exec::slurm::Error::from)?;
    let live: Vec<String> = submitted
        .arrays
        .iter()
        .filter(|a| queued.iter().any(|q| q.array_job_id == a.job_id))
        .map(|a| a.job_id.clone())
        .collect();
    if live.is_empty() {
        eprintln!(
            "sweep: nothing of {} is queued or running on Slurm",
            store.root.display()
        );
        return Ok(EXIT_OK);
    }
    // Written first, so that a stopping task does not ask to be requeued.
    store::atomic_write(&records::cancelled_path(&store), b"", true)?;
    client::scancel(&live).map_err(crate::exec::slurm::Error::from)?;
    let tasks = queued
        .iter()
        .filter(|q| live.contains(&q.array_job_id))
        .count();
    eprintln!(
        "sweep: cancelled Slurm job(s) {} ({tasks} task(s) queued or running); `sweep status {}` shows what they left",
        live.join(", "),
        store.root.display()
    );
    Ok(EXIT_OK)
}
