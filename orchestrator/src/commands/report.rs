//! `sweep report STORE`: tables, tests and figures of a store's current plan.

use super::{EXIT_OK, Error, existing_store};
use crate::cli::ReportArgs;
use crate::report::{self, Format, Options, analysis, load};

pub fn report(args: ReportArgs) -> Result<i32, Error> {
    let store = existing_store(args.store_pos.as_deref(), args.store.as_deref())?;
    if !(args.alpha > 0.0 && args.alpha < 1.0) {
        return Err(Error::Usage(format!(
            "--alpha {}: must be between 0 and 1",
            args.alpha
        )));
    }
    if let Some(k) = args.equivalence
        && !(k > 0.0 && k.is_finite())
    {
        return Err(Error::Usage(format!(
            "--equivalence {k}: the margin in SDs of the baseline must be a positive number"
        )));
    }
    if args.equivalence.is_some() && args.alpha >= 0.5 {
        return Err(Error::Usage(format!(
            "--alpha {} with --equivalence: each one-sided test needs α below 0.5 (its interval is 1 − 2α)",
            args.alpha
        )));
    }
    if args.last == 0 {
        return Err(Error::Usage("--last 0: need at least one episode".into()));
    }
    if args.smooth == 0 {
        return Err(Error::Usage(
            "--smooth 0: a moving average needs at least one episode (1 draws the raw curves)"
                .into(),
        ));
    }
    if args.bootstrap == 0 {
        return Err(Error::Usage(
            "--bootstrap 0: an interval needs resamples (the default is 10000)".into(),
        ));
    }
    let formats = parse_formats(&args.format)?;
    let loaded = load::load(&store, args.stage.as_deref()).map_err(|e| match e {
        load::LoadError::Store(s) => Error::Store(s),
        // An unreadable metrics file is a damaged store, not bad input.
        load::LoadError::Metrics { path, source } => Error::Store(crate::store::StoreError::Io {
            path,
            source: std::io::Error::other(source.to_string()),
        }),
        other => Error::Usage(other.to_string()),
    })?;
    let loaded = match &args.per {
        Some(key) => load::per_unit(loaded, key).map_err(Error::Usage)?,
        None => loaded,
    };
    let methods: Vec<&str> = loaded.runs.iter().map(|r| r.method.as_str()).collect();
    let baseline = baseline(args.baseline.as_deref(), &methods, &loaded.stage)?;
    let opts = Options {
        baseline,
        oracle: args.oracle.clone(),
        oracle_in_family: args.oracle_in_family,
        metrics: analysis::parse_metrics(&args.metric)
            .map_err(|e| Error::Usage(format!("--metric {e}")))?,
        alpha: args.alpha,
        correction: args.correction,
        test: args.test,
        last: args.last,
        auc_axis: args.auc_axis,
        bootstrap_resamples: args.bootstrap,
        seed: args.seed,
        tac: args.tac,
        per: args.per.clone(),
        equivalence: args.equivalence,
    };
    let analysis = analysis::analyze(&loaded, &opts);
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| store.root.join("report"));
    let output = report::Output {
        dir: &out,
        formats: &formats,
        figures: (!args.no_figures).then_some(report::FigureStyle {
            smoothing: args.smooth,
            band: !args.no_band,
        }),
    };
    let files = report::write(&loaded, &analysis, &opts, &output)?;
    if !args.quiet {
        for env in &analysis.envs {
            println!("{}", report::tables::markdown_env(env, &opts));
        }
        if !analysis.failed.is_empty() {
            println!("{} failed run(s): see report.md", analysis.failed.len());
        }
    }
    eprintln!("sweep: wrote {} files under {}", files.len(), out.display());
    Ok(EXIT_OK)
}

/// `--baseline`, or without it R4 in the stage's form: `r4` offline,
/// `r4_online` online (the methods catalog's names), so that `sweep report`
/// on an online store needs no flag.
fn baseline(given: Option<&str>, methods: &[&str], stage: &str) -> Result<String, Error> {
    let mut known: Vec<&str> = methods.to_vec();
    known.sort();
    known.dedup();
    let chosen = match given {
        Some(name) => Some(name),
        None => ["r4", "r4_online"].into_iter().find(|m| known.contains(m)),
    };
    match chosen {
        Some(name) if known.contains(&name) => Ok(name.to_string()),
        Some(name) => Err(Error::Usage(format!(
            "--baseline {name}: no such method in stage `{stage}`; its methods: {}",
            known.join(", ")
        ))),
        None => Err(Error::Usage(format!(
            "stage `{stage}` has neither r4 nor r4_online, the default baselines; its methods: {}\n  hint: name one with --baseline METHOD",
            known.join(", ")
        ))),
    }
}

fn parse_formats(list: &str) -> Result<Vec<Format>, Error> {
    list.split(',')
        .map(|f| match f.trim() {
            "md" => Ok(Format::Md),
            "html" => Ok(Format::Html),
            "tex" => Ok(Format::Tex),
            "csv" => Ok(Format::Csv),
            "json" => Ok(Format::Json),
            other => Err(Error::Usage(format!(
                "--format {other}: use md, html, tex, csv, json (comma-separated)"
            ))),
        })
        .collect()
}
