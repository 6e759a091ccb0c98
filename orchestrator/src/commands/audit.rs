//! `sweep audit STORE` and `sweep audit claims FILE`.

use super::{EXIT_JOBS_FAILED, EXIT_OK, Error, existing_store};
use crate::audit::{claims, store as store_audit};
use crate::cli::{AuditArgs, AuditCmd};
use crate::store;

pub fn audit(args: AuditArgs) -> Result<i32, Error> {
    match args.command {
        None => {
            let st = existing_store(args.store.as_deref(), None)?;
            let checks = store_audit::audit(&st)?;
            let out = args.out.clone().unwrap_or_else(|| st.root.join("audit"));
            std::fs::create_dir_all(&out).map_err(store::io_err(&out))?;
            let md = store_audit::markdown(&st, &checks);
            store::atomic_write(&out.join("audit.md"), md.as_bytes(), false)?;
            store::write_json(&out.join("audit.json"), &checks, false)?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&checks).expect("json"));
            } else {
                for c in &checks {
                    println!("{:<13} {:?}", c.name, c.level);
                    for line in c.evidence.iter().take(20) {
                        println!("    {line}");
                    }
                    if c.evidence.len() > 20 {
                        println!("    ... {} more in audit.md", c.evidence.len() - 20);
                    }
                }
            }
            eprintln!("sweep: wrote {}", out.join("audit.md").display());
            let failed = checks.iter().any(|c| c.level == store_audit::Level::Fail);
            Ok(if failed { EXIT_JOBS_FAILED } else { EXIT_OK })
        }
        Some(AuditCmd::Claims(a)) => {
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
