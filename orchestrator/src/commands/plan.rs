//! `sweep plan FILE`: the expansion and what a run would do, without running.

use serde_json::json;

use super::{EXIT_OK, Error, load};
use crate::cli::{ExecutorKind, PlanArgs};
use crate::exec::slurm::scripts;
use crate::store::JobState;

pub fn plan(args: PlanArgs) -> Result<i32, Error> {
    let loaded = load(&args.experiment)?;
    let (plan, store) = (&loaded.plan, &loaded.store);
    store.check_experiment(&loaded.exp.name)?;
    let states = store.job_states(plan, store.is_locked(), None)?;
    // A set: a plan of 10⁵ jobs made `contains` on a list take minutes.
    let selected: std::collections::HashSet<&str> = plan
        .select(&loaded.only)
        .iter()
        .map(|j| j.id.as_str())
        .collect();
    let ids: Vec<&str> = plan.jobs.iter().map(|j| j.id.as_str()).collect();
    let superseded = store.superseded(&ids)?;
    let rows: Vec<(&crate::plan::Job, &JobState)> = plan
        .jobs
        .iter()
        .zip(states.iter())
        .filter(|(j, _)| selected.contains(&j.id.as_str()))
        .collect();
    let count = |word: &str| rows.iter().filter(|(_, s)| s.word() == word).count();

    if args.executor.executor == ExecutorKind::Slurm {
        let to_run: Vec<&crate::plan::Job> = rows
            .iter()
            .filter(|(_, s)| s.needs_run())
            .map(|(j, _)| *j)
            .collect();
        let arrays = scripts::arrays(
            &loaded.exp.name,
            &to_run,
            &crate::engine::this_binary()?,
            &store.root,
            &super::run::slurm_options(&args.executor),
        )
        .map_err(crate::exec::slurm::Error::from)?;
        for a in &arrays {
            println!(
                "# {}: stage {}, {} task(s); `sweep run --executor slurm` writes it to {}\n{}",
                a.name,
                a.stage,
                a.tasks.len(),
                a.script_file.display(),
                a.script
            );
        }
        eprintln!(
            "sweep: {} job(s) to run in {} array(s); nothing submitted",
            to_run.len(),
            arrays.len()
        );
        return Ok(EXIT_OK);
    }

    if args.explain {
        let catalog = loaded.project.as_ref().and_then(|p| p.catalog().ok());
        let file = loaded.exp.path.display().to_string();
        let mut out = Vec::new();
        for (job, _) in &rows {
            let kind = crate::config::params::kind_of(&job.stage, job.worker_method.as_deref());
            let schema = catalog.as_ref().and_then(|c| c.params.get(&kind));
            // The protocol table names job kinds by method, and env_reward
            // by setting (offline when it trains after a collect job).
            let protocol_kind = match job.worker_method.as_deref() {
                None => job.stage.clone(),
                Some("env_reward") if job.needs.is_empty() => "env_reward/online".into(),
                Some("env_reward") => "env_reward/offline".into(),
                Some(m) => m.to_string(),
            };
            let protocol = catalog
                .as_ref()
                .and_then(|c| c.protocol_choices.get(&protocol_kind));
            let lines = crate::explain::explain(&loaded.exp, job, schema, protocol);
            if args.json {
                out.push(json!({
                    "id": job.id,
                    "params": lines.iter().map(|l| json!({
                        "path": l.path, "value": l.value, "layer": l.layer,
                        "line": l.pos.map(|p| p.line), "column": l.pos.map(|p| p.col),
                    })).collect::<Vec<_>>(),
                }));
            } else {
                println!("{}", crate::explain::render(job, &lines, &file));
            }
        }
        if args.json {
            println!("{}", serde_json::to_string_pretty(&out).expect("json"));
        }
        return Ok(EXIT_OK);
    }

    if args.json {
        let jobs: Vec<_> = rows
            .iter()
            .map(|(j, s)| {
                json!({
                    "id": j.id, "stage": j.stage, "env": j.env, "method": j.method, "seed": j.seed,
                    "uses": {"env": j.worker_env, "method": j.worker_method},
                    "state": s.word(), "detail": s.detail(), "needs": j.needs,
                    "threads": j.resources.threads, "gpus": j.resources.gpus,
                    "memory_mb": j.resources.memory_mb,
                    "time_limit_s": j.resources.time_limit.map(|d| d.as_secs_f64()),
                    "params": j.params,
                })
            })
            .collect();
        let out = json!({
            "experiment": loaded.exp.name,
            "store": store.root,
            "jobs": jobs,
            "totals": {
                "jobs": rows.len(), "done": count("done"), "pending": count("pending"),
                "will_rerun": count("will rerun"), "failed": count("failed"),
                "running": count("running"),
            },
            "superseded": superseded,
        });
        println!("{}", serde_json::to_string_pretty(&out).expect("json"));
        return Ok(EXIT_OK);
    }

    let width = rows
        .iter()
        .map(|(j, _)| j.id.len())
        .max()
        .unwrap_or(2)
        .max(2);
    let col = |rows: &[(&crate::plan::Job, &JobState)],
               f: fn(&crate::plan::Job) -> String,
               min: usize| {
        rows.iter()
            .map(|(j, _)| f(j).len())
            .max()
            .unwrap_or(0)
            .max(min)
    };
    let (ws, we, wm) = (
        col(&rows, |j| j.stage.clone(), 5),
        col(&rows, |j| j.env.clone().unwrap_or_default(), 3),
        col(&rows, |j| j.method.clone().unwrap_or_default(), 6),
    );
    println!(
        "{:<width$}  {:<ws$}  {:<we$}  {:<wm$}  {:>4}  STATE",
        "ID", "STAGE", "ENV", "METHOD", "SEED"
    );
    for (job, state) in &rows {
        let detail = state.detail();
        println!(
            "{:<width$}  {:<ws$}  {:<we$}  {:<wm$}  {:>4}  {}{}",
            job.id,
            job.stage,
            job.env.as_deref().unwrap_or("-"),
            job.method.as_deref().unwrap_or("-"),
            job.seed,
            state.word(),
            if detail.is_empty() {
                String::new()
            } else {
                format!(" ({detail})")
            },
        );
    }
    println!(
        "\n{}: {} done, {} running, {} pending, {} will rerun, {} failed; store {}",
        crate::progress::count(rows.len(), "job"),
        count("done"),
        count("running"),
        count("pending"),
        count("will rerun"),
        count("failed"),
        store.root.display()
    );
    if !superseded.is_empty() {
        println!(
            "{} superseded runs kept on disk (not in this plan; `sweep clean --superseded` removes them)",
            superseded.len()
        );
    }
    Ok(EXIT_OK)
}
