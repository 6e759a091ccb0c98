//! `sweep report`: what a reviewer reads. [`load`] reads the store's
//! current plan, [`analysis`] computes every number with the `stats`
//! crate, [`tables`] and [`figures`] render them, and [`write`] puts
//! `report.md`, `report.html`, LaTeX, CSV, `summary.json` and the figures
//! under one directory, each file written atomically.
//!
//! `report.html` is `report.md` rendered (one text, two formats) with the
//! figures inline as SVG and the figures' font embedded: one file that
//! opens offline, makes no network request and prints.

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
    Html,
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
    let mut drawn = Vec::new();
    if let Some(style) = output.figures {
        let dir = out.join("figures");
        drawn = figures::draw_all(
            loaded,
            analysis,
            &dir,
            opts.last,
            style.smoothing,
            style.band,
            opts.per.as_deref(),
        )
        .map_err(|e| StoreError::Io {
            path: dir.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
        files.extend(drawn.iter().flat_map(|d| [d.png.clone(), d.svg.clone()]));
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
            markdown(loaded, analysis, opts, &drawn, &|i| {
                let d = &drawn[i];
                let rel = d.png.strip_prefix(out).unwrap_or(&d.png).display();
                format!("![{}]({rel})\n\n*{}*\n", d.caption, d.caption)
            }),
        )?;
    }
    if formats.contains(&Format::Html) {
        let page = html(loaded, analysis, opts, &drawn)
            .map_err(|(path, source)| StoreError::Io { path, source })?;
        put("report.html", page)?;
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
        "options": options_record(opts),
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

/// The options as `summary.json` records them: the words of the flags
/// that made the report, which `sweep audit` recomputes it with.
fn options_record(opts: &Options) -> crate::store::ReportOptions {
    crate::store::ReportOptions {
        baseline: opts.baseline.clone(),
        oracle: opts.oracle.clone(),
        oracle_in_family: opts.oracle_in_family,
        metrics: opts.metrics.clone(),
        alpha: opts.alpha,
        correction: opts.correction,
        test: opts.test,
        last: opts.last,
        auc_axis: Some(opts.auc_axis),
        sd: "sample (ddof = 1)".into(),
        bootstrap_resamples: opts.bootstrap_resamples,
        seed: opts.seed,
        tac: Some(opts.tac),
        per: opts.per.clone(),
        equivalence: opts.equivalence,
    }
}

fn methods_paragraph(analysis: &Analysis, opts: &Options) -> String {
    let per = opts.per.as_ref().map(|key| {
        format!(
            "**Units.** Runs are first averaged per value of `{key}` (a unit: that value's runs, its seeds; its \
             curve their mean episode by episode, its TAC their mean), and every number below is across those \
             units, as the paper's human study averages per participant, then across participants: n counts \
             values of `{key}`, not runs. A run without `{key}` (the true reward) is a unit of its own.\n\n"
        )
    });
    let equivalence = opts.equivalence.map(|k| {
        format!(
            " Equivalence of `{base}` and each method is tested by two one-sided {test} t-tests (TOST), each at \
             α = {alpha}, with the margin ±{k} sample SDs of `{base}`'s {units} on that metric (so the margin is estimated \
             from the data): equivalent when the {level}% interval of the difference lies inside it. These tests are \
             outside the correction family; a claim over several of them needs each to pass.",
            base = opts.baseline,
            test = analysis::test_name(opts.test),
            alpha = opts.alpha,
            k = tables::plain(k),
            units = if opts.per.is_some() { "units" } else { "runs" },
            level = tables::plain(100.0 * (1.0 - 2.0 * opts.alpha)),
        )
    });
    per.unwrap_or_default() + &methods_text(analysis, opts) + &equivalence.unwrap_or_default()
}

fn methods_text(analysis: &Analysis, opts: &Options) -> String {
    let axes: Vec<String> = analysis
        .envs
        .iter()
        .map(|e| format!("{}: {}", e.env, e.auc_axis))
        .collect();
    format!(
        "**Methods.** Each method ran once per seed. Per run, the final return is the mean true return of its last {last} \
         episodes and the AUC is the area under its per-episode true-return curve by the trapezoid rule (axis per \
         environment — {axes}). Groups are summarized by mean ± sample SD (ddof = 1), a 95% t-interval and a 95% \
         percentile bootstrap interval ({boot} resamples, seeded{coverage}), and the interquartile mean. `{base}` is \
         compared with every other method of an environment by {test} t-test (two-sided, α = {alpha}); the {corr} correction runs over the family of those comparisons{oracle}, \
         and its size m is printed beside each adjusted p. Hedges' g (small-sample corrected, normal-approximation \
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
        // Said of the smallest group that has a t-interval to read instead.
        coverage = analysis
            .envs
            .iter()
            .flat_map(|e| &e.methods)
            .map(|m| m.runs.len())
            .filter(|&n| n >= 2)
            .min()
            .map(|n| format!(
                "; at n = {n}, the fewest runs of a group here, its coverage is below nominal, so read the t-interval first"
            ))
            .unwrap_or_default(),
        base = opts.baseline,
        test = analysis::test_name(opts.test),
        alpha = opts.alpha,
        corr = opts.correction.name(),
        // The true reward as the baseline (two SAC backends compared) or
        // not run at all leaves no oracle to speak of.
        oracle = if opts.oracle == opts.baseline
            || !analysis
                .envs
                .iter()
                .any(|e| e.methods.iter().any(|m| m.method == opts.oracle))
        {
            String::new()
        } else if opts.oracle_in_family {
            format!(" (`{}` included)", opts.oracle)
        } else {
            format!(
                " (`{}`, the true reward, is shown but not in the family)",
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

/// The report's text; `figure(i)` writes figure `i` of `figures` where it
/// goes (an image link in `report.md`, a placeholder for `report.html`).
fn markdown(
    loaded: &Loaded,
    analysis: &Analysis,
    opts: &Options,
    figures: &[figures::Drawn],
    figure: &dyn Fn(usize) -> String,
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
        let mine: Vec<usize> = (0..figures.len())
            .filter(|i| figures[*i].env == env.env)
            .collect();
        for i in mine {
            s.push('\n');
            s.push_str(&figure(i));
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
            let ((mean, sd), (lo, hi)) = (
                tables::pair(sm.mean, sm.sd),
                tables::pair(sm.ci_low, sm.ci_high),
            );
            let _ = writeln!(
                s,
                "| {} | {m} | {} | {mean} ± {sd} | [{lo}, {hi}] |",
                tables::num(*v),
                sm.n,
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

/// `report.md`'s text as one self-contained HTML page: figures inline as
/// SVG, their font embedded as a data URL, no script, nothing fetched.
fn html(
    loaded: &Loaded,
    analysis: &Analysis,
    opts: &Options,
    figures: &[figures::Drawn],
) -> Result<String, (PathBuf, std::io::Error)> {
    use base64::Engine as _;
    use pulldown_cmark::{Options as Md, Parser, html::push_html};

    // Placeholders pass through the Markdown renderer as HTML comments and
    // are swapped for the figures afterwards, so no SVG text is ever read
    // as Markdown.
    let placeholder = |i: usize| format!("<!--sweep-figure-{i}-->");
    let text = markdown(loaded, analysis, opts, figures, &|i| {
        format!("{}\n", placeholder(i))
    });
    let mut body = String::new();
    push_html(&mut body, Parser::new_ext(&text, Md::ENABLE_TABLES));
    for (i, d) in figures.iter().enumerate() {
        let svg = std::fs::read_to_string(&d.svg).map_err(|e| (d.svg.clone(), e))?;
        let svg = &svg[svg.find("<svg").unwrap_or(0)..];
        let mut caption = String::new();
        push_html(&mut caption, Parser::new(&d.caption));
        body = body.replace(
            &placeholder(i),
            &format!("<figure>\n{svg}\n<figcaption>{caption}</figcaption>\n</figure>"),
        );
    }
    let font = base64::engine::general_purpose::STANDARD.encode(dejavu::sans::regular());
    let title = format!("Report: {} (stage {})", loaded.experiment, loaded.stage);
    let title_html = title
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    Ok(format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{title_html}</title>\n<style>\n\
         @font-face {{ font-family: \"{font_name}\"; src: url(data:font/ttf;base64,{font}) format(\"truetype\"); }}\n\
         {STYLE}</style>\n</head>\n<body>\n{body}</body>\n</html>\n",
        font_name = figures::FONT,
    ))
}

/// The page's look: readable on a screen, tables and figures kept whole
/// on paper.
const STYLE: &str = r#"body { font-family: "DejaVu Sans", sans-serif; max-width: 62rem; margin: 2rem auto; padding: 0 1rem; line-height: 1.45; color: #1a1a1a; }
h1 { font-size: 1.6rem; } h2 { font-size: 1.3rem; margin-top: 2.2rem; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 0.85rem; display: block; overflow-x: auto; max-width: 100%; }
th, td { border: 1px solid #ccc; padding: 0.2rem 0.5rem; }
td { white-space: nowrap; }
th { background: #f3f3f3; }
tr:nth-child(even) td { background: #fafafa; }
code { font-size: 0.9em; background: #f3f3f3; padding: 0 0.2em; }
blockquote { border-left: 4px solid #d9a400; margin: 1rem 0; padding: 0.2rem 1rem; background: #fff8e1; }
figure { margin: 1.5rem 0; }
figure svg { width: 100%; height: auto; }
figcaption { font-size: 0.85rem; color: #444; }
figcaption p { margin: 0.3rem 0; }
@media print {
  body { max-width: none; margin: 0; font-size: 10pt; }
  table, figure { break-inside: avoid; }
  h2 { break-after: avoid; }
}
"#;
