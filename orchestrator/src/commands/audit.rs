//! `sweep audit STORE` and `sweep audit claims FILE`.

use std::path::Path;

use super::{EXIT_JOBS_FAILED, EXIT_OK, Error, existing_store, load};
use crate::audit::determinism;
use crate::audit::{claims, store as store_audit};
use crate::cli::ExperimentArgs;
use crate::cli::{AuditArgs, AuditCmd};
use crate::report::analysis::{AucAxis, TacDefinition, Word};
use crate::store;

pub fn audit(args: AuditArgs) -> Result<i32, Error> {
    match args.command {
        None => {
            if args.steps.is_some() && args.rerun == 0 {
                return Err(Error::Usage(
                    "--steps bounds the runs --rerun K re-executes: give --rerun 1 or more with it"
                        .into(),
                ));
            }
            let st = existing_store(args.store.as_deref(), None)?;
            let mut checks = store_audit::audit(&st)?;
            let out = args.out.clone().unwrap_or_else(|| st.root.join("audit"));
            std::fs::create_dir_all(&out).map_err(store::io_err(&out))?;
            checks.push(recompute(&st, &out)?);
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
    let worker = crate::engine::worker_command(&loaded, true)?;
    let jobs = determinism::sample(st, &loaded.plan, k)?;
    let scratch = out.join("rerun");
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).map_err(store::io_err(&scratch))?;
    }
    Ok(determinism::check(
        st,
        &loaded.plan,
        &jobs,
        &worker,
        &loaded.exp.name,
        steps,
        &scratch,
    )?)
}

/// Recomputes the store's report (`STORE/report/summary.json`) with the
/// options it records and compares every number to 1e-12. With integrity's
/// byte-for-byte re-ingestion of the events, the report's numbers are then
/// traced to the raw events.
fn recompute(st: &store::Store, out: &Path) -> Result<store_audit::Check, Error> {
    use serde_json::Value;
    let mut c = store_audit::Check::new("recompute");
    let path = st.root.join("report/summary.json");
    let Some(stored) = store::read_json::<Value>(&path)? else {
        c.evidence
            .push("no report in the store (STORE/report/summary.json) to recompute".into());
        return Ok(c);
    };
    let summary: store::ReportSummary = match serde_json::from_value(stored.clone()) {
        Ok(summary) => summary,
        Err(e) => {
            c.note(
                store_audit::Level::Fail,
                format!(
                    "{}: its options cannot be read back ({e}), so it cannot be recomputed",
                    path.display()
                ),
            );
            return Ok(c);
        }
    };
    let o = &summary.options;
    let axes: std::collections::BTreeSet<&str> =
        summary.envs.iter().map(|e| e.auc_axis.as_str()).collect();
    let scratch = out.join("recompute");
    let args = crate::cli::ReportArgs {
        store_pos: Some(st.root.clone()),
        store: None,
        baseline: Some(o.baseline.clone()),
        oracle: o.oracle.clone(),
        oracle_in_family: o.oracle_in_family,
        metric: match o.metrics.as_slice() {
            [m] => m.word().into(),
            _ => "both".into(),
        },
        alpha: o.alpha,
        correction: o.correction,
        test: o.test,
        last: o.last,
        // Reports before version 3 did not record the axis asked for: the
        // one every environment used, else `auto`, gives the same numbers.
        auc_axis: match (o.auc_axis, axes.len()) {
            (Some(asked), _) => asked,
            (None, 1) => axes
                .into_iter()
                .next()
                .and_then(|a| AucAxis::from_word(a).ok())
                .unwrap_or(AucAxis::Auto),
            (None, _) => AucAxis::Auto,
        },
        stage: summary.stage.clone(),
        out: Some(scratch.clone()),
        format: "json".into(),
        no_figures: true,
        no_band: false,
        smooth: 10,
        bootstrap: o.bootstrap_resamples,
        seed: o.seed,
        per: o.per.clone(),
        equivalence: o.equivalence,
        quiet: true,
        // A store's report is recomputed by the definitions it was made with.
        tac: o
            .tac
            .unwrap_or_else(|| TacDefinition::of_version(summary.report_version)),
    };
    super::report(args)?;
    let fresh: Value = store::read_json(&scratch.join("summary.json"))?.unwrap_or(Value::Null);
    let mut differences = Vec::new();
    // A report of this version records its options as the recompute was
    // asked for them, so they must come back the same (a misread option
    // shows here); an older report words them otherwise.
    let mut stored = stored;
    let current = summary.report_version >= crate::report::analysis::REPORT_VERSION;
    if !current && let Some(fields) = stored.as_object_mut() {
        fields.remove("options");
    }
    // An older report may lack what later versions added; only a current
    // one must hold everything the recompute does.
    compare("", &stored, &fresh, current, &mut differences);
    if differences.is_empty() {
        c.evidence.push(format!(
            "every number of {} recomputed to 1e-12",
            path.display()
        ));
    } else {
        for d in differences.iter().take(50) {
            c.note(store_audit::Level::Fail, d.clone());
        }
    }
    Ok(c)
}

/// Every value of the stored report `a` against the recomputed `b`; with
/// `whole` (a report of this version) also what `b` has that `a` lacks, so
/// a deleted number is a difference too.
fn compare(
    at: &str,
    a: &serde_json::Value,
    b: &serde_json::Value,
    whole: bool,
    out: &mut Vec<String>,
) {
    use serde_json::Value;
    // Whether a sweep ran then, the version of the sweep recomputing, and
    // the notes it words beside the tables (a later sweep may say more):
    // not numbers of the report.
    let skipped = |k: &str| {
        at.is_empty() && ["sweep_active", "report_version"].contains(&k)
            || k == "notes" && at.starts_with(".envs[")
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                if skipped(k) {
                    continue;
                }
                compare(
                    &format!("{at}.{k}"),
                    va,
                    y.get(k).unwrap_or(&Value::Null),
                    whole,
                    out,
                );
            }
            if whole {
                for (k, vb) in y {
                    if !x.contains_key(k) && !skipped(k) {
                        out.push(format!("{at}.{k}: not in the report, recomputed {vb}"));
                    }
                }
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (i, (va, vb)) in x.iter().zip(y).enumerate() {
                compare(&format!("{at}[{i}]"), va, vb, whole, out);
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (
                x.as_f64().unwrap_or(f64::NAN),
                y.as_f64().unwrap_or(f64::NAN),
            );
            if (x - y).abs() > 1e-12 * x.abs().max(1.0) {
                out.push(format!("{at}: reported {x}, recomputed {y}"));
            }
        }
        _ if a == b => {}
        _ => out.push(format!("{at}: reported {a}, recomputed {b}")),
    }
}
