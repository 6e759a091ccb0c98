//! `sweep audit STORE` and `sweep audit claims FILE`.

use std::path::Path;

use super::{EXIT_JOBS_FAILED, EXIT_OK, Error, existing_store, load};
use crate::audit::determinism;
use crate::audit::{claims, store as store_audit};
use crate::cli::ExperimentArgs;
use crate::cli::{AuditArgs, AuditCmd};
use crate::store;

pub fn audit(args: AuditArgs) -> Result<i32, Error> {
    match args.command {
        None => {
            let st = existing_store(args.store.as_deref(), None)?;
            let mut checks = store_audit::audit(&st)?;
            let out = args.out.clone().unwrap_or_else(|| st.root.join("audit"));
            std::fs::create_dir_all(&out).map_err(store::io_err(&out))?;
            if args.rerun > 0 {
                checks.push(determinism(&st, &out, args.rerun, args.steps)?);
            }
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

/// Re-plans the store's own experiment file with its `--set`s, checks it
/// still expands to the stored plan, and re-runs a sample of its runs.
fn determinism(
    st: &store::Store,
    out: &Path,
    k: usize,
    steps: Option<u64>,
) -> Result<store_audit::Check, Error> {
    let stored = st.read_plan()?.expect("checked by existing_store");
    let loaded = load(&ExperimentArgs {
        file: st.root.join("experiment.yaml"),
        store: Some(st.root.clone()),
        sets: stored.sets.clone(),
        only: Vec::new(),
    })?;
    let ids: Vec<&str> = loaded.plan.jobs.iter().map(|j| j.id.as_str()).collect();
    let stored_ids: Vec<&str> = stored.jobs.iter().map(|j| j.id.as_str()).collect();
    if ids != stored_ids {
        let mut c = store_audit::Check::new("determinism");
        c.note(
            store_audit::Level::Fail,
            "the store's experiment.yaml (with its --set overrides) no longer expands to its plan.json: nothing re-run".into(),
        );
        return Ok(c);
    }
    let (argv, env) = super::run::worker_command(&loaded, true)?;
    let jobs = determinism::sample(st, &loaded.plan, k)?;
    let scratch = out.join("rerun");
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).map_err(store::io_err(&scratch))?;
    }
    Ok(determinism::check(
        st,
        &loaded.plan,
        &jobs,
        &argv,
        &env,
        &loaded.exp.name,
        steps,
        &scratch,
    )?)
}
