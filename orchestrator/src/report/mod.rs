//! `sweep report`: what a reviewer reads. [`load`] reads the store's
//! current plan, [`analysis`] computes every number with the `stats`
//! crate, [`tables`] and [`figures`] render them, and [`write`] puts
//! `report.md`, LaTeX, CSV, `summary.json` and the figures under one
//! directory, each file written atomically.

pub mod analysis;
pub mod figures;
pub mod load;
pub mod tables;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::json;

use analysis::Analysis;
pub use analysis::{AucAxis, Metric, Options};
use load::{Loaded, Provenance};

use crate::store::{StoreError, atomic_write};

/// The output formats; figures come with every format but `json`-only.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Md,
    Tex,
    Csv,
    Json,
}

/// Where a report goes and what it holds besides the numbers.
pub struct Output<'a> {
    pub dir: &'a Path,
    pub formats: &'a [Format],
    /// `None`: no figures.
    pub figures: Option<FigureStyle>,
}

#[derive(Debug, Clone, Copy)]
pub struct FigureStyle {
    /// Episodes of the moving average in learning curves.
    pub smoothing: usize,
    /// Whether curves carry the shaded mean ± 1 SE band.
    pub band: bool,
}

/// Writes the report; returns the files written.
pub fn write(
    loaded: &Loaded,
    analysis: &Analysis,
    opts: &Options,
    output: &Output,
) -> Result<Vec<PathBuf>, StoreError> {
    let (out, formats) = (output.dir, output.formats);
    std::fs::create_dir_all(out).map_err(crate::store::io_err(out))?;
    let mut files = Vec::new();
    let mut figure_files = Vec::new();
    if let Some(style) = output.figures {
        let dir = out.join("figures");
        figure_files = figures::draw_all(
            loaded,
            analysis,
            &dir,
            opts.last,
            style.smoothing,
            style.band,
        )
        .map_err(|e| StoreError::Io {
            path: dir.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
        files.extend(figure_files.iter().cloned());
    }
    let mut put = |name: &str, text: String| -> Result<(), StoreError> {
        let path = out.join(name);
        atomic_write(&path, text.as_bytes(), false)?;
        files.push(path);
        Ok(())
    };
    if formats.contains(&Format::Md) {
        put(
            "report.md",
            markdown(loaded, analysis, opts, out, &figure_files),
        )?;
    }
    if formats.contains(&Format::Tex) {
        put("tables.tex", tables::latex(analysis, opts))?;
    }
    if formats.contains(&Format::Csv) {
        put("results.csv", tables::csv(analysis))?;
    }
    if formats.contains(&Format::Json) {
        put(
            "summary.json",
            serde_json::to_string_pretty(&summary_json(loaded, analysis, opts)).expect("json")
                + "\n",
        )?;
    }
    Ok(files)
}

fn summary_json(loaded: &Loaded, analysis: &Analysis, opts: &Options) -> serde_json::Value {
    json!({
        "report_version": analysis::REPORT_VERSION,
        "experiment": loaded.experiment,
        "stage": loaded.stage,
        "sweep_active": loaded.sweep_active,
        "options": {
            "baseline": opts.baseline,
            "oracle": opts.oracle,
            "oracle_in_family": opts.oracle_in_family,
            "metrics": opts.metrics,
            "alpha": opts.alpha,
            "correction": opts.correction.name(),
            "test": tables::test_name(opts),
            "last": opts.last,
            "sd": "sample (ddof = 1)",
            "bootstrap_resamples": opts.bootstrap_resamples,
            "seed": opts.seed,
            "tac": opts.tac,
        },
        "envs": analysis.envs,
        "ablations": analysis.ablations,
        "failed": analysis.failed,
        "superseded": loaded.superseded,
        "provenance": {
            "commits": loaded.provenance.commits,
            "lock_file_sha256": loaded.provenance.lock_hashes,
            "sweep_versions": loaded.provenance.sweep_versions,
            "hosts": loaded.provenance.hosts,
            "packages": loaded.provenance.packages,
            "threads": loaded.provenance.threads,
        },
    })
}

fn methods_paragraph(analysis: &Analysis, opts: &Options) -> String {
    let axes: Vec<String> = analysis
        .envs
        .iter()
        .map(|e| format!("{}: {}", e.env, e.auc_axis))
        .collect();
    format!(
        "**Methods.** Each method ran once per seed. Per run, the final return is the mean true return of its last {last} \
         episodes and the AUC is the area under its per-episode true-return curve by the trapezoid rule (axis per \
         environment — {axes}). Groups are summarized by mean ± sample SD (ddof = 1), a 95% t-interval and a 95% \
         percentile bootstrap interval ({boot} resamples, seeded; at n = 5 its coverage is below nominal, so read the \
         t-interval first), and the interquartile mean. `{base}` is compared with every other method of an environment \
         by {test} t-test (two-sided, α = {alpha}); the {corr} correction runs over the family of those comparisons \
         {oracle}, and its size m is printed beside each adjusted p. Hedges' g (small-sample corrected, normal-approximation \
         interval), the probability that a `{base}` run beats a run of the other method (Mann–Whitney U / n₁n₂), and the \
         minimum detectable effect at this n, α/m and 80% power (exact noncentral t) go with each test. {tac}",
        tac = match opts.tac {
            analysis::TacDefinition::FinalModel =>
                "TAC is Kendall's τ-b between the true and the learned return under a run's \
                final reward model, as its worker scored it at the end: offline over the episodes SAC played on that fixed \
                reward, online over a reservoir of the run's episodes rescored by the final ensemble.",
            analysis::TacDefinition::Episodes =>
                "TAC is Kendall's τ-b between the true return and the learned return each \
                episode logged (report version 1: online, each episode under the reward model of its moment).",
        },
        last = opts.last,
        axes = axes.join(", "),
        boot = opts.bootstrap_resamples,
        base = opts.baseline,
        test = tables::test_name(opts),
        alpha = opts.alpha,
        corr = opts.correction.name(),
        oracle = if opts.oracle_in_family {
            format!("(`{}` included)", opts.oracle)
        } else {
            format!(
                "(`{}`, the true reward, is shown but not in the family)",
                opts.oracle
            )
        },
    )
}

fn counted(map: &std::collections::BTreeMap<String, usize>) -> String {
    map.iter()
        .map(|(k, n)| format!("`{k}` ({n})"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn provenance_footer(p: &Provenance) -> String {
    let mut s = String::from(
        "## Provenance\n\nFrom the manifests of the runs reported (value and number of runs):\n\n",
    );
    let _ = writeln!(s, "- code commit: {}", counted(&p.commits));
    let _ = writeln!(
        s,
        "- lock file (SHA-256 prefix): {}",
        counted(&p.lock_hashes)
    );
    let _ = writeln!(s, "- sweep: {}", counted(&p.sweep_versions));
    let _ = writeln!(s, "- hosts: {}", counted(&p.hosts));
    let _ = writeln!(s, "- threads per run: {}", counted(&p.threads));
    let _ = writeln!(s, "- packages: {}", counted(&p.packages));
    if p.commits.len() > 1 || p.commits.keys().any(|c| c.ends_with("-dirty")) {
        let _ = writeln!(
            s,
            "\n> **Warning:** the runs come from more than one commit or from a dirty tree."
        );
    }
    s
}

fn markdown(
    loaded: &Loaded,
    analysis: &Analysis,
    opts: &Options,
    out: &Path,
    figures: &[PathBuf],
) -> String {
    let mut s = format!(
        "# Report: {} (stage `{}`)\n\n",
        loaded.experiment, loaded.stage
    );
    if loaded.sweep_active {
        s.push_str("> A sweep is running on this store: the numbers below are of the runs finished so far.\n\n");
    }
    s.push_str(&methods_paragraph(analysis, opts));
    s.push_str("\n\n");
    for env in &analysis.envs {
        s.push_str(&tables::markdown_env(env, opts));
        let mut figs: Vec<&PathBuf> = figures
            .iter()
            .filter(|f| f.extension().is_some_and(|e| e == "png"))
            .filter(|f| {
                let name = f.file_stem().and_then(|n| n.to_str()).unwrap_or_default();
                name.ends_with(&format!("-{}", env.env))
                    || name.starts_with(&format!("sweep-{}-", env.env))
            })
            .collect();
        figs.sort();
        if !figs.is_empty() {
            s.push('\n');
        }
        for f in figs {
            let rel = f.strip_prefix(out).unwrap_or(f);
            let _ = writeln!(s, "![{}]({})", rel.display(), rel.display());
        }
        s.push('\n');
    }
    for a in &analysis.ablations {
        let _ = writeln!(
            s,
            "## Sweep: {} `{}` in {}\n",
            a.worker_method, a.parameter, a.env
        );
        let _ = writeln!(
            s,
            "| {} | method | n | final return (mean ± SD) | 95% CI (t) |\n|---:|---|---:|---:|---:|",
            a.parameter
        );
        for (v, m, sm) in &a.points {
            let _ = writeln!(
                s,
                "| {} | {m} | {} | {} ± {} | [{}, {}] |",
                tables::num(*v),
                sm.n,
                tables::num(sm.mean),
                tables::num(sm.sd),
                tables::num(sm.ci_low),
                tables::num(sm.ci_high)
            );
        }
        s.push('\n');
    }
    let _ = writeln!(s, "## Runs not in the numbers\n");
    if analysis.failed.is_empty() {
        let _ = writeln!(s, "No run failed.");
    } else {
        let _ = writeln!(
            s,
            "{} failed run(s), counted in the cells' n above, never dropped silently:\n",
            analysis.failed.len()
        );
        for (id, why) in &analysis.failed {
            let _ = writeln!(s, "- `{id}`: {why}");
        }
    }
    if !loaded.superseded.is_empty() {
        let _ = writeln!(
            s,
            "\n{} superseded run(s) (not in the current plan) are in the store and are not mixed in: {}",
            loaded.superseded.len(),
            loaded
                .superseded
                .iter()
                .map(|r| format!("`{}`", r.id))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    s.push('\n');
    s.push_str(&provenance_footer(&loaded.provenance));
    s
}
