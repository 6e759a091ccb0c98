//! Tables in Markdown, LaTeX (booktabs) and CSV, from an [`Analysis`].

use std::fmt::Write;

use super::analysis::{Analysis, Comparison, EnvReport, Metric, Options, Summary};

/// A number for a table: 4 significant digits, `—` when undefined.
pub fn num(x: f64) -> String {
    if !x.is_finite() {
        return if x.is_nan() {
            "—".into()
        } else if x > 0.0 {
            "∞".into()
        } else {
            "−∞".into()
        };
    }
    let magnitude = x.abs();
    if magnitude != 0.0 && !(1e-3..1e6).contains(&magnitude) {
        return format!("{x:.3e}");
    }
    let decimals = if magnitude == 0.0 {
        0
    } else {
        (3 - magnitude.log10().floor() as i32).clamp(0, 6)
    };
    format!("{x:.*}", decimals as usize)
}

/// A parameter as written: no trailing zeros (`8`, `0.5`, `90`).
pub fn plain(x: f64) -> String {
    format!("{}", (x * 1e6).round() / 1e6)
}

/// A p-value: at least 3 significant digits, `< 1e-16` below what a
/// double can tell from 0.
pub fn pval(p: f64) -> String {
    if p.is_nan() {
        "—".into()
    } else if p < 1e-16 {
        "< 1e-16".into()
    } else if p < 1e-3 {
        format!("{p:.2e}")
    } else {
        format!("{p:.4}")
    }
}

/// Two numbers read together (an interval's ends, a mean and its SD) in
/// one notation: where one needs scientific notation because it is large,
/// both take it, so an interval never reads `[-9.690e6, 851486]`.
pub fn pair(a: f64, b: f64) -> (String, String) {
    let defined = |x: f64| x.is_finite() && x != 0.0;
    let scientific = |x: f64| defined(x) && !(1e-3..1e6).contains(&x.abs());
    if defined(a) && defined(b) && scientific(a) != scientific(b) && a.abs().max(b.abs()) >= 1e6 {
        (format!("{a:.3e}"), format!("{b:.3e}"))
    } else {
        (num(a), num(b))
    }
}

fn mean_sd(s: &Summary) -> String {
    if s.n == 0 {
        "—".into()
    } else {
        let (mean, sd) = pair(s.mean, s.sd);
        format!("{mean} ± {sd}")
    }
}

fn interval(lo: f64, hi: f64) -> String {
    let (lo, hi) = pair(lo, hi);
    format!("[{lo}, {hi}]")
}

pub fn metric_label(metric: Metric, env: &EnvReport, opts: &Options) -> String {
    match metric {
        Metric::Final => format!("final return (mean of last {} episodes)", opts.last),
        Metric::Auc => format!("AUC ({} axis, trapezoid)", env.auc_axis),
    }
}

fn cell_note(env: &EnvReport) -> String {
    let mut parts = Vec::new();
    for m in &env.methods {
        let c = &m.counts;
        if c.done < c.planned {
            parts.push(format!(
                "{}: {} of {} runs done ({} failed, {} running, {} not run)",
                m.method, c.done, c.planned, c.failed, c.running, c.missing
            ));
        }
    }
    parts.join("; ")
}

pub fn markdown_env(env: &EnvReport, opts: &Options) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "## {}\n", env.env);
    for note in &env.notes {
        let _ = writeln!(s, "> {note}\n");
    }
    let incomplete = cell_note(env);
    if !incomplete.is_empty() {
        let _ = writeln!(s, "> **Incomplete cells.** {incomplete}\n");
    }
    let _ = writeln!(
        s,
        "| method | n | final return (mean ± SD) | 95% CI (t) | 95% CI (bootstrap) | IQM | AUC (mean ± SD) | AUC 95% CI (t) | TAC (mean ± SD) |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for m in &env.methods {
        let f = &m.final_return;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            m.method,
            m.counts.done,
            mean_sd(f),
            interval(f.ci_low, f.ci_high),
            interval(f.boot_low, f.boot_high),
            num(f.iqm),
            mean_sd(&m.auc),
            interval(m.auc.ci_low, m.auc.ci_high),
            m.tac.as_ref().map(mean_sd).unwrap_or_else(|| "—".into()),
        );
    }
    for &metric in &opts.metrics {
        let rows: Vec<&Comparison> = env
            .comparisons
            .iter()
            .filter(|c| c.metric == metric)
            .collect();
        if rows.is_empty() {
            continue;
        }
        let _ = writeln!(
            s,
            "\n**{} vs each method: {}.** {} t-test, two-sided, α = {}; {} correction over the m comparisons in the family.\n",
            opts.baseline,
            metric_label(metric, env, opts),
            super::analysis::test_name(opts.test),
            opts.alpha,
            opts.correction.name(),
        );
        let _ = writeln!(
            s,
            "| method | difference | 95% CI | t | df | p | adjusted p (m) | significant | Hedges' g [95% CI] | P(baseline > method) | MDE (SD units) |"
        );
        let _ = writeln!(
            s,
            "|---|---:|---:|---:|---:|---:|---:|:---:|---:|---:|---:|"
        );
        for c in rows {
            let adjusted = match c.p_adjusted {
                Some(p) => format!("{} (m = {})", pval(p), c.family),
                None => "not in family".into(),
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} {} | {} | {} |",
                c.method,
                num(c.diff),
                interval(c.ci_low, c.ci_high),
                num(c.t),
                num(c.df),
                pval(c.p),
                adjusted,
                match (c.p.is_nan(), c.significant) {
                    (true, _) => "—",
                    (false, true) => "yes",
                    (false, false) => "no",
                },
                num(c.hedges_g),
                interval(c.g_low, c.g_high),
                num(c.p_improvement),
                num(c.min_detectable_effect),
            );
        }
        equivalence_table(&mut s, env, opts, metric);
    }
    s
}

/// With `--equivalence`: the baseline against each method, shown
/// equivalent or not.
fn equivalence_table(s: &mut String, env: &EnvReport, opts: &Options, metric: Metric) {
    let rows: Vec<(&Comparison, &super::analysis::Equivalence)> = env
        .comparisons
        .iter()
        .filter(|c| c.metric == metric)
        .filter_map(|c| Some((c, c.equivalence.as_ref()?)))
        .collect();
    let Some((_, first)) = rows.first() else {
        return;
    };
    let level = plain(100.0 * (1.0 - 2.0 * opts.alpha));
    let _ = writeln!(
        s,
        "\n**{} equivalent to each method? {}.** Two one-sided {} t-tests, α = {} each (not corrected: \
         equivalence needs both); margin ±{} SD of `{}` (δ = {}); equivalent when the {level}% interval lies inside ±δ.\n",
        opts.baseline,
        metric_label(metric, env, opts),
        super::analysis::test_name(opts.test),
        opts.alpha,
        plain(first.margin_sd),
        opts.baseline,
        num(first.margin),
    );
    let _ = writeln!(
        s,
        "| method | difference | {level}% CI | p (lower) | p (upper) | p (TOST) | equivalent |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|:---:|");
    for (c, e) in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            c.method,
            num(c.diff),
            interval(e.ci_low, e.ci_high),
            pval(e.p_lower),
            pval(e.p_upper),
            pval(e.p),
            if e.equivalent {
                "yes"
            } else if e.p.is_nan() {
                "— (undefined: no spread in the baseline, or too few runs)"
            } else {
                "no"
            },
        );
    }
}

fn tex_escape(s: &str) -> String {
    s.replace('\\', "\\textbackslash{}")
        .replace('_', "\\_")
        .replace('%', "\\%")
        .replace('&', "\\&")
        .replace('#', "\\#")
}

fn tex_num(text: &str) -> String {
    text.replace('—', "--")
        .replace('−', "-")
        .replace('∞', "\\infty")
}

/// One booktabs table per environment: mean ± SD of each metric, the
/// baseline's row in bold, a dagger where the baseline differs
/// significantly after correction.
pub fn latex(analysis: &Analysis, opts: &Options) -> String {
    let mut s = String::from("% Generated by `sweep report`. Needs \\usepackage{booktabs}.\n");
    for env in &analysis.envs {
        let _ = writeln!(
            s,
            "\\begin{{table}}[t]\n\\centering\n\\begin{{tabular}}{{lrrrr}}\n\\toprule"
        );
        let _ = writeln!(s, "Method & $n$ & Final return & AUC & TAC \\\\\n\\midrule");
        for m in &env.methods {
            let mark = |metric: Metric| {
                let sig = env
                    .comparisons
                    .iter()
                    .any(|c| c.metric == metric && c.method == m.method && c.significant);
                if sig { "$^\\dagger$" } else { "" }
            };
            let cell = |s: &Summary| {
                if s.n == 0 {
                    "--".to_string()
                } else {
                    let (mean, sd) = pair(s.mean, s.sd);
                    format!("${} \\pm {}$", tex_num(&mean), tex_num(&sd))
                }
            };
            let bold = |x: String| {
                if m.method == opts.baseline {
                    format!("\\textbf{{{x}}}")
                } else {
                    x
                }
            };
            let _ = writeln!(
                s,
                "{} & {} & {}{} & {}{} & {} \\\\",
                bold(tex_escape(&m.method)),
                m.counts.done,
                cell(&m.final_return),
                mark(Metric::Final),
                cell(&m.auc),
                mark(Metric::Auc),
                m.tac.as_ref().map(cell).unwrap_or_else(|| "--".into()),
            );
        }
        let _ = writeln!(
            s,
            "\\bottomrule\n\\end{{tabular}}\n\\caption{{{}: mean $\\pm$ sample SD over seeds. Final return: mean of the last {} episodes; AUC on the {} axis. $^\\dagger$: differs from {} ({} t-test, {} over $m = {}$ comparisons, $\\alpha = {}$).}}\n\\end{{table}}\n",
            tex_escape(&env.env),
            opts.last,
            env.auc_axis,
            tex_escape(&opts.baseline),
            super::analysis::test_name(opts.test),
            opts.correction.name(),
            env.comparisons.iter().map(|c| c.family).max().unwrap_or(0),
            opts.alpha,
        );
    }
    s
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Long format, one row per (env, method, metric), then one per
/// comparison, then (with `--equivalence`) one per equivalence test, whose
/// `ci_low`/`ci_high` are its 1 − 2α interval, `p` its TOST p and
/// `significant` whether equivalence is shown; the AUC's metric names its
/// axis (`auc_episode`, `auc_step`).
pub fn csv(analysis: &Analysis) -> String {
    let mut s = String::from(
        "kind,env,method,metric,n,mean,sd,se,median,iqm,ci_low,ci_high,boot_low,boot_high,baseline,diff,t,df,p,p_adjusted,family,significant,hedges_g,p_improvement,mde,margin\n",
    );
    let f = |x: f64| {
        if x.is_nan() {
            String::new()
        } else {
            format!("{x}")
        }
    };
    for env in &analysis.envs {
        let auc = format!("auc_{}", env.auc_axis);
        let metric_name = |metric: Metric| match metric {
            Metric::Final => "final",
            Metric::Auc => auc.as_str(),
        };
        for m in &env.methods {
            let metrics = [
                ("final", Some(&m.final_return)),
                (auc.as_str(), Some(&m.auc)),
                ("tac", m.tac.as_ref()),
            ];
            for (name, summary) in metrics {
                let Some(x) = summary else { continue };
                let _ = writeln!(
                    s,
                    "summary,{},{},{},{},{},{},{},{},{},{},{},{},{},,,,,,,,,,,,",
                    csv_field(&env.env),
                    csv_field(&m.method),
                    name,
                    x.n,
                    f(x.mean),
                    f(x.sd),
                    f(x.se),
                    f(x.median),
                    f(x.iqm),
                    f(x.ci_low),
                    f(x.ci_high),
                    f(x.boot_low),
                    f(x.boot_high)
                );
            }
        }
        for c in &env.comparisons {
            let _ = writeln!(
                s,
                "comparison,{},{},{},,,,,,,{},{},,,{},{},{},{},{},{},{},{},{},{},{},",
                csv_field(&env.env),
                csv_field(&c.method),
                metric_name(c.metric),
                f(c.ci_low),
                f(c.ci_high),
                csv_field(&c.baseline),
                f(c.diff),
                f(c.t),
                f(c.df),
                f(c.p),
                c.p_adjusted.map(f).unwrap_or_default(),
                c.family,
                c.significant,
                f(c.hedges_g),
                f(c.p_improvement),
                f(c.min_detectable_effect)
            );
        }
        for c in &env.comparisons {
            let Some(e) = &c.equivalence else { continue };
            let _ = writeln!(
                s,
                "equivalence,{},{},{},,,,,,,{},{},,,{},{},,{},{},,,{},,,,{}",
                csv_field(&env.env),
                csv_field(&c.method),
                metric_name(c.metric),
                f(e.ci_low),
                f(e.ci_high),
                csv_field(&c.baseline),
                f(c.diff),
                f(c.df),
                f(e.p),
                e.equivalent,
                f(e.margin)
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_together_share_a_notation() {
        let p = |a, b| {
            let (a, b) = pair(a, b);
            format!("{a}, {b}")
        };
        // sac-backends' AUC interval, as it printed before.
        assert_eq!(p(-9.690e6, 851486.0), "-9.690e6, 8.515e5");
        assert_eq!(p(1.818e8, 9.964e6), "1.818e8, 9.964e6");
        assert_eq!(p(9351.0, 1.078), "9351, 1.078");
        // A zero or an undefined end keeps its own reading.
        assert_eq!(p(0.0, 2.0e6), "0, 2.000e6");
        assert_eq!(p(f64::NAN, 2.0e6), "—, 2.000e6");
    }
}
