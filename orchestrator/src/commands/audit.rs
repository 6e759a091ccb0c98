//! `sweep audit claims FILE`: check a paper's printed comparisons.

use super::{EXIT_JOBS_FAILED, EXIT_OK, Error};
use crate::audit::claims;
use crate::cli::{AuditArgs, AuditCmd};
use crate::store;

pub fn audit(args: AuditArgs) -> Result<i32, Error> {
    match args.command {
        AuditCmd::Claims(a) => {
            let checked = claims::check(claims::load(&a.file)?);
            let table = claims::markdown(&checked);
            let json = claims::json(&checked);
            if let Some(dir) = &a.out {
                std::fs::create_dir_all(dir).map_err(store::io_err(dir))?;
                store::atomic_write(&dir.join("claims.md"), table.as_bytes(), false)?;
                store::write_json(&dir.join("claims.json"), &json, false)?;
            }
            if a.json {
                println!("{}", serde_json::to_string_pretty(&json).expect("json"));
            } else {
                print!("{table}");
            }
            let bad = checked.iter().filter(|c| !c.consistent()).count();
            eprintln!("sweep: {} comparison(s), {bad} inconsistent", checked.len());
            Ok(if bad == 0 { EXIT_OK } else { EXIT_JOBS_FAILED })
        }
    }
}
