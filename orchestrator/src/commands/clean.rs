//! `sweep clean STORE --superseded`: remove runs the current plan replaced.

use super::{EXIT_OK, Error, existing_store};
use crate::cli::CleanArgs;
use crate::store::{StoreLock, io_err};

pub fn clean(args: CleanArgs) -> Result<i32, Error> {
    let store = existing_store(args.store_pos.as_deref(), args.store.as_deref())?;
    let _lock = StoreLock::acquire(&store)?;
    let plan = store
        .read_plan()?
        .expect("existing_store checked plan.json");
    let ids: Vec<&str> = plan.jobs.iter().map(|j| j.id.as_str()).collect();
    let superseded = store.superseded(&ids)?;
    for s in &superseded {
        let dir = store.run_dir(&s.id);
        if args.dry_run {
            println!("would remove {}", dir.display());
        } else {
            std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
            println!("removed {}", dir.display());
        }
    }
    if superseded.is_empty() {
        println!("no superseded runs in {}", store.root.display());
    }
    Ok(EXIT_OK)
}
