//! The numbers of a report, computed from loaded runs with the `stats`
//! crate: per-run metrics, per-method summaries, the baseline against
//! every other method with the correction family stated, TAC, and the
//! metric against a swept parameter for ablations.

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::Value as Json;
use stats::{Correction, Variance};

use super::load::{Loaded, Run, leaves};

/// What to compute, from the command line.
#[derive(Debug, Clone)]
pub struct Options {
    pub baseline: String,
    /// The true-reward method: shown, but outside the correction family
    /// unless `oracle_in_family`.
    pub oracle: String,
    pub oracle_in_family: bool,
    pub metrics: Vec<Metric>,
    pub alpha: f64,
    pub correction: Correction,
    pub test: Variance,
    /// K of "mean of the last K episodes".
    pub last: usize,
    pub auc_axis: AucAxis,
    pub bootstrap_resamples: usize,
    pub seed: u64,
    pub tac: TacDefinition,
    /// `--per KEY`: runs were averaged per value of this parameter before
    /// anything else ([`super::load::per_unit`]); n counts its values.
    pub per: Option<String>,
    /// `--equivalence K`: also test equivalence within K SDs of the
    /// baseline's runs.
    pub equivalence: Option<f64>,
}

/// What a run's TAC is. Reports since version 2 ([`REPORT_VERSION`]) use
/// the final model's; version 1 used the episodes' logged learned returns,
/// which for online runs mixes the models of every moment of the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TacDefinition {
    /// The worker's `tac` metric: Kendall's τ-b between true and learned
    /// returns under its final reward model (offline: over the episodes SAC
    /// played on that fixed model; online: over a reservoir of the run's
    /// episodes, rescored at the end).
    FinalModel,
    /// τ-b over the `learned_return` each episode event carried (report
    /// version 1; online, each under the model of its moment).
    Episodes,
}

/// The version of what `summary.json` means; `sweep audit` recomputes an
/// older store's report by that store's definitions.
/// 1: TAC over the episodes' logged learned returns. 2: the final model's.
/// 3: the options are recorded in the flags' words (`welch`, not
/// `Welch's`), with the AUC axis asked for.
pub const REPORT_VERSION: u32 = 3;

impl TacDefinition {
    /// The definition a report of `version` used.
    pub fn of_version(version: u32) -> TacDefinition {
        if version >= 2 {
            TacDefinition::FinalModel
        } else {
            TacDefinition::Episodes
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    Final,
    Auc,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AucAxis {
    /// Episodes when every run of the env has as many, else env steps.
    Auto,
    Episode,
    Step,
}

/// An option's words, the same on the command line and in `summary.json`:
/// one table per option, by which `sweep report` parses its flags, the
/// report records the options it was made with, and `sweep audit` reads
/// them back to recompute it.
pub trait Word: Sized + Copy + PartialEq + 'static {
    const WORDS: &'static [(&'static str, Self)];

    fn word(self) -> &'static str {
        Self::WORDS
            .iter()
            .find(|(_, v)| *v == self)
            .map(|(w, _)| *w)
            .expect("every value has a word in its table")
    }

    /// The value `word` names, or a message listing the words there are.
    fn from_word(word: &str) -> Result<Self, String> {
        Self::WORDS
            .iter()
            .find(|(w, _)| *w == word)
            .map(|(_, v)| *v)
            .ok_or_else(|| {
                let words: Vec<&str> = Self::WORDS.iter().map(|(w, _)| *w).collect();
                format!("`{word}` is not one of: {}", words.join(", "))
            })
    }
}

impl Word for Metric {
    const WORDS: &'static [(&'static str, Self)] =
        &[("final", Metric::Final), ("auc", Metric::Auc)];
}

impl Word for AucAxis {
    const WORDS: &'static [(&'static str, Self)] = &[
        ("auto", AucAxis::Auto),
        ("episode", AucAxis::Episode),
        ("step", AucAxis::Step),
    ];
}

impl Word for TacDefinition {
    const WORDS: &'static [(&'static str, Self)] = &[
        ("final_model", TacDefinition::FinalModel),
        ("episodes", TacDefinition::Episodes),
    ];
}

impl Word for Correction {
    const WORDS: &'static [(&'static str, Self)] = &[
        ("bonferroni", Correction::Bonferroni),
        ("holm", Correction::Holm),
        ("none", Correction::None),
    ];
}

impl Word for Variance {
    const WORDS: &'static [(&'static str, Self)] =
        &[("welch", Variance::Unequal), ("student", Variance::Pooled)];
}

/// Serde by an option's word, for fields of the types above
/// (`#[serde(with = "word")]`), whichever crate defines the type.
pub mod word {
    use super::Word;

    pub fn serialize<T: Word, S: serde::Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(v.word())
    }

    pub fn deserialize<'de, T: Word, D: serde::Deserializer<'de>>(d: D) -> Result<T, D::Error> {
        let text = <std::borrow::Cow<'de, str> as serde::Deserialize>::deserialize(d)?;
        T::from_word(&text).map_err(serde::de::Error::custom)
    }
}

// The local enums serialize by their words wherever they appear.
macro_rules! serde_by_word {
    ($($t:ty),*) => {$(
        impl Serialize for $t {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                word::serialize(self, s)
            }
        }

        impl<'de> serde::Deserialize<'de> for $t {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                word::deserialize(d)
            }
        }
    )*};
}
serde_by_word!(Metric, AucAxis, TacDefinition);

/// `--metric`: one metric's word, or `both`.
pub fn parse_metrics(word: &str) -> Result<Vec<Metric>, String> {
    match word {
        "both" => Ok(vec![Metric::Final, Metric::Auc]),
        one => Metric::from_word(one)
            .map(|m| vec![m])
            .map_err(|e| format!("{e}, both")),
    }
}

/// The test in a sentence's words.
pub fn test_name(test: Variance) -> &'static str {
    match test {
        Variance::Unequal => "Welch's",
        Variance::Pooled => "Student's",
    }
}

/// One run's numbers.
#[derive(Debug, Clone, Serialize)]
pub struct RunNumbers {
    pub id: String,
    pub seed: u64,
    pub episodes: usize,
    pub final_return: f64,
    pub auc: f64,
    pub tac: Option<f64>,
}

/// A group summary, `stats::Summary`'s fields (reached through `Deref`)
/// plus a bootstrap interval.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Summary {
    #[serde(flatten)]
    pub stats: stats::Summary,
    pub boot_low: f64,
    pub boot_high: f64,
}

impl std::ops::Deref for Summary {
    type Target = stats::Summary;

    fn deref(&self) -> &stats::Summary {
        &self.stats
    }
}

/// How many of a cell's planned runs are in each condition.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Counts {
    pub planned: usize,
    pub done: usize,
    pub failed: usize,
    pub running: usize,
    /// pending, interrupted or incomplete.
    pub missing: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct MethodRow {
    pub method: String,
    pub counts: Counts,
    pub final_return: Summary,
    pub auc: Summary,
    /// Over the runs that logged learned returns.
    pub tac: Option<Summary>,
    pub runs: Vec<RunNumbers>,
}

/// The baseline against one other method on one metric.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub metric: Metric,
    pub baseline: String,
    pub method: String,
    pub diff: f64,
    pub t: f64,
    pub df: f64,
    pub p: f64,
    /// `None` for comparisons outside the correction family.
    pub p_adjusted: Option<f64>,
    /// The family's size m (0 outside it).
    pub family: usize,
    pub significant: bool,
    pub ci_low: f64,
    pub ci_high: f64,
    pub hedges_g: f64,
    pub g_low: f64,
    pub g_high: f64,
    /// P(a baseline run beats a run of the method).
    pub p_improvement: f64,
    /// In pooled SDs, at this n, α/m and 80% power.
    pub min_detectable_effect: f64,
    /// With `--equivalence`: whether the two are shown equivalent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub equivalence: Option<Equivalence>,
}

/// An equivalence test of the baseline against one method (difference =
/// baseline − method, as in [`Comparison`]): Welch's (or Student's) two
/// one-sided tests at α each, outside any correction family — a claim of
/// equivalence needs each of its tests to pass, which is its own
/// intersection–union guard.
#[derive(Debug, Clone, Serialize)]
pub struct Equivalence {
    /// K of "within K SDs of the baseline".
    pub margin_sd: f64,
    /// δ = K × the baseline's sample SD on this metric.
    pub margin: f64,
    pub p_lower: f64,
    pub p_upper: f64,
    /// max(p_lower, p_upper).
    pub p: f64,
    /// The 1 − 2α interval of the difference (90% at α = 0.05).
    pub ci_low: f64,
    pub ci_high: f64,
    pub equivalent: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct EnvReport {
    pub env: String,
    /// "episode" or "step".
    pub auc_axis: &'static str,
    pub methods: Vec<MethodRow>,
    pub comparisons: Vec<Comparison>,
    pub notes: Vec<String>,
}

/// A metric against a parameter that differs between variants of one
/// worker method (e.g. `rater.noise` across `r4-noise0` … `r4-noise80`).
#[derive(Debug, Clone, Serialize)]
pub struct Ablation {
    pub env: String,
    pub worker_method: String,
    pub parameter: String,
    /// (value, method name, final return summary), by value.
    pub points: Vec<(f64, String, Summary)>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    pub envs: Vec<EnvReport>,
    pub ablations: Vec<Ablation>,
    /// (run id, why) for every failed run of the plan.
    pub failed: Vec<(String, String)>,
}

pub fn analyze(loaded: &Loaded, opts: &Options) -> Analysis {
    let mut envs: Vec<String> = Vec::new();
    for r in &loaded.runs {
        if !envs.contains(&r.env) {
            envs.push(r.env.clone());
        }
    }
    // Environments are independent (their bootstrap streams are salted by
    // name), so they are analysed on every core, in order.
    use rayon::prelude::*;
    let env_reports: Vec<EnvReport> = envs
        .par_iter()
        .map(|env| {
            let runs: Vec<&Run> = loaded.runs.iter().filter(|r| &r.env == env).collect();
            analyze_env(env, &runs, opts)
        })
        .collect();
    let ablations = envs
        .iter()
        .flat_map(|env| {
            let runs: Vec<&Run> = loaded.runs.iter().filter(|r| &r.env == env).collect();
            let report = env_reports
                .iter()
                .find(|e| &e.env == env)
                .expect("same envs");
            ablations(env, &runs, report)
        })
        .collect();
    let failed = loaded
        .runs
        .iter()
        .filter(|r| r.condition == crate::store::Condition::Failed)
        .map(|r| (r.id.clone(), r.failure.clone().unwrap_or_default()))
        .collect();
    Analysis {
        envs: env_reports,
        ablations,
        failed,
    }
}

fn summary(xs: &[f64], opts: &Options, salt: &str) -> Summary {
    let (boot_low, boot_high) =
        stats::bootstrap_mean_interval(xs, 0.95, opts.bootstrap_resamples, opts.seed ^ fnv(salt));
    Summary {
        stats: stats::summarize(xs),
        boot_low,
        boot_high,
    }
}

/// FNV-1a, to give every bootstrap its own stable seed.
fn fnv(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

fn analyze_env(env: &str, runs: &[&Run], opts: &Options) -> EnvReport {
    let mut notes = Vec::new();
    let done: Vec<&&Run> = runs.iter().filter(|r| r.is_done()).collect();
    let lengths: Vec<usize> = done.iter().map(|r| r.episodes.len()).collect();
    let same_length = lengths.windows(2).all(|w| w[0] == w[1]);
    let have_steps = done
        .iter()
        .all(|r| r.episodes.iter().all(|e| e.step.is_some()));
    let axis = match opts.auc_axis {
        AucAxis::Episode => "episode",
        AucAxis::Step if have_steps => "step",
        AucAxis::Auto if same_length || !have_steps => "episode",
        AucAxis::Auto => "step",
        AucAxis::Step => {
            notes.push("AUC on episodes: some runs logged no env steps".into());
            "episode"
        }
    };
    // `--last` is a request; a run shorter than it gives its whole curve,
    // which the table's "mean of last K episodes" would not say.
    if let Some(&shortest) = lengths.iter().min()
        && shortest < opts.last
    {
        let longest = *lengths.iter().max().expect("not empty");
        notes.push(if shortest == longest {
            format!(
                "runs have {shortest} episodes, fewer than --last {}: each final return is the mean of all {shortest}",
                opts.last
            )
        } else {
            format!(
                "runs have {shortest}–{longest} episodes: a run with fewer than --last {} gives the mean of all its episodes as its final return",
                opts.last
            )
        });
    }
    if axis == "episode" && !same_length {
        notes.push(format!(
            "runs have {}–{} episodes: AUC on the episode axis compares unequal lengths",
            lengths.iter().min().unwrap_or(&0),
            lengths.iter().max().unwrap_or(&0)
        ));
    }

    let mut methods: Vec<String> = Vec::new();
    for r in runs {
        if !methods.contains(&r.method) {
            methods.push(r.method.clone());
        }
    }
    let rows: Vec<MethodRow> = methods
        .iter()
        .map(|m| {
            let cell: Vec<&&Run> = runs.iter().filter(|r| &r.method == m).collect();
            let mut counts = Counts {
                planned: cell.len(),
                ..Counts::default()
            };
            for r in &cell {
                use crate::store::Condition;
                match r.condition {
                    Condition::Done => counts.done += 1,
                    Condition::Failed => counts.failed += 1,
                    Condition::Running => counts.running += 1,
                    _ => counts.missing += 1,
                }
            }
            let numbers: Vec<RunNumbers> = cell
                .iter()
                .filter(|r| r.is_done())
                .map(|r| run_numbers(r, axis, opts.last, opts.tac))
                .collect();
            let finals: Vec<f64> = numbers.iter().map(|n| n.final_return).collect();
            let aucs: Vec<f64> = numbers.iter().map(|n| n.auc).collect();
            let tacs: Vec<f64> = numbers.iter().filter_map(|n| n.tac).collect();
            MethodRow {
                method: m.clone(),
                final_return: summary(&finals, opts, &format!("{env}/{m}/final")),
                auc: summary(&aucs, opts, &format!("{env}/{m}/auc")),
                tac: (!tacs.is_empty()).then(|| summary(&tacs, opts, &format!("{env}/{m}/tac"))),
                counts,
                runs: numbers,
            }
        })
        .collect();

    // A t-test, a t-interval and an SD need two runs a group: with fewer
    // the tables print `—`, which should not read as a missing number.
    let few: Vec<String> = rows
        .iter()
        .filter(|r| r.runs.len() < 2)
        .map(|r| format!("`{}` ({})", r.method, r.runs.len()))
        .collect();
    if !few.is_empty() {
        notes.push(format!(
            "fewer than 2 finished runs: {}; their SDs, t-intervals and tests are undefined (`—`)",
            few.join(", ")
        ));
    }
    let mut comparisons = Vec::new();
    match rows.iter().find(|r| r.method == opts.baseline) {
        None => notes.push(format!(
            "no baseline `{}` in this environment: no tests",
            opts.baseline
        )),
        Some(base) => {
            for &metric in &opts.metrics {
                comparisons.extend(compare(base, &rows, metric, opts));
            }
        }
    }
    EnvReport {
        env: env.to_string(),
        auc_axis: axis,
        methods: rows,
        comparisons,
        notes,
    }
}

fn run_numbers(run: &Run, axis: &str, last: usize, tac: TacDefinition) -> RunNumbers {
    let returns: Vec<f64> = run.episodes.iter().map(|e| e.env_return).collect();
    let auc = if axis == "step" {
        let x: Vec<f64> = run
            .episodes
            .iter()
            .map(|e| e.step.unwrap_or(f64::NAN))
            .collect();
        stats::auc(&x, &returns)
    } else {
        stats::auc_episodes(&returns)
    };
    let tac = match tac {
        TacDefinition::FinalModel => run.final_tac.unwrap_or(f64::NAN),
        TacDefinition::Episodes => {
            let (t, l): (Vec<f64>, Vec<f64>) = run
                .episodes
                .iter()
                .filter_map(|e| e.learned_return.map(|l| (e.env_return, l)))
                .unzip();
            stats::tau_b(&t, &l)
        }
    };
    RunNumbers {
        id: run.id.clone(),
        seed: run.seed,
        episodes: returns.len(),
        final_return: stats::final_return(&returns, last),
        auc,
        tac: (!tac.is_nan()).then_some(tac),
    }
}

fn values(row: &MethodRow, metric: Metric) -> Vec<f64> {
    row.runs
        .iter()
        .map(|r| match metric {
            Metric::Final => r.final_return,
            Metric::Auc => r.auc,
        })
        .collect()
}

/// The baseline against every other method on `metric`; the family is
/// every competitor but the oracle (unless asked), as in the paper.
fn compare(
    base: &MethodRow,
    rows: &[MethodRow],
    metric: Metric,
    opts: &Options,
) -> Vec<Comparison> {
    let a = values(base, metric);
    let others: Vec<&MethodRow> = rows.iter().filter(|r| r.method != base.method).collect();
    let in_family = |r: &MethodRow| opts.oracle_in_family || r.method != opts.oracle;
    let tests: Vec<_> = others
        .iter()
        .map(|r| stats::t_test(&a, &values(r, metric), opts.test))
        .collect();
    let family_p: Vec<f64> = others
        .iter()
        .zip(&tests)
        .filter(|(r, _)| in_family(r))
        .map(|(_, t)| t.p)
        .collect();
    let m = family_p.len();
    let mut adjusted = stats::adjust(&family_p, opts.correction).into_iter();
    others
        .iter()
        .zip(tests)
        .map(|(r, test)| {
            let b = values(r, metric);
            let member = in_family(r);
            let p_adjusted = if member { adjusted.next() } else { None };
            let g = stats::hedges_g(&a, &b);
            let alpha_m = if member && m > 0 {
                opts.alpha / m as f64
            } else {
                opts.alpha
            };
            Comparison {
                metric,
                baseline: base.method.clone(),
                method: r.method.clone(),
                diff: test.diff,
                t: test.t,
                df: test.df,
                p: test.p,
                significant: p_adjusted.unwrap_or(test.p) < opts.alpha,
                p_adjusted,
                family: if member { m } else { 0 },
                ci_low: test.ci_low,
                ci_high: test.ci_high,
                hedges_g: g.value,
                g_low: g.ci_low,
                g_high: g.ci_high,
                p_improvement: stats::probability_of_improvement(&a, &b),
                min_detectable_effect: min_detectable_effect(a.len(), b.len(), alpha_m),
                equivalence: opts.equivalence.map(|k| {
                    let margin = k * stats::sample_sd(&a);
                    let e = stats::tost(&a, &b, margin, opts.test, opts.alpha);
                    Equivalence {
                        margin_sd: k,
                        margin,
                        p_lower: e.p_lower,
                        p_upper: e.p_upper,
                        p: e.p,
                        ci_low: e.ci_low,
                        ci_high: e.ci_high,
                        equivalent: e.equivalent(),
                    }
                }),
            }
        })
        .collect()
}

/// `stats::min_detectable_effect` at 80% power, remembered: every
/// comparison of a balanced grid asks the same few (n_a, n_b, α/m), and
/// each answer costs a root search over the noncentral t.
fn min_detectable_effect(na: usize, nb: usize, alpha: f64) -> f64 {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    /// (n_a, n_b, α's bits) → effect.
    type Answers = Mutex<HashMap<(usize, usize, u64), f64>>;
    static SEEN: OnceLock<Answers> = OnceLock::new();
    let seen = SEEN.get_or_init(Default::default);
    let key = (na, nb, alpha.to_bits());
    if let Some(d) = seen.lock().expect("not poisoned").get(&key) {
        return *d;
    }
    let d = stats::min_detectable_effect(na, nb, alpha, 0.8);
    seen.lock().expect("not poisoned").insert(key, d);
    d
}

/// Variants of one worker method that differ in exactly one numeric param.
fn ablations(env: &str, runs: &[&Run], report: &EnvReport) -> Vec<Ablation> {
    let mut by_worker: BTreeMap<&str, Vec<&MethodRow>> = BTreeMap::new();
    for row in &report.methods {
        let worker = runs
            .iter()
            .find(|r| r.method == row.method)
            .and_then(|r| r.worker_method.as_deref())
            .unwrap_or(&row.method);
        by_worker.entry(worker).or_default().push(row);
    }
    let mut out = Vec::new();
    for (worker, rows) in by_worker {
        if rows.len() < 3 {
            continue; // two points make a comparison, not a sweep
        }
        let params: Vec<BTreeMap<String, Json>> = rows
            .iter()
            .map(|row| {
                let mut m = BTreeMap::new();
                if let Some(r) = runs.iter().find(|r| r.method == row.method) {
                    leaves("", &r.params, &mut m);
                }
                m
            })
            .collect();
        let keys: std::collections::BTreeSet<&String> =
            params.iter().flat_map(|p| p.keys()).collect();
        let differing: Vec<&String> = keys
            .into_iter()
            .filter(|k| params.iter().any(|p| p.get(*k) != params[0].get(*k)))
            .collect();
        let [parameter] = differing.as_slice() else {
            continue;
        };
        let Some(mut points) = rows
            .iter()
            .zip(&params)
            .map(|(row, p)| {
                Some((
                    p.get(*parameter)?.as_f64()?,
                    row.method.clone(),
                    row.final_return,
                ))
            })
            .collect::<Option<Vec<_>>>()
        else {
            continue;
        };
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        out.push(Ablation {
            env: env.to_string(),
            worker_method: worker.to_string(),
            parameter: (*parameter).clone(),
            points,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value of every option has one word that reads back to it, and
    /// the serialized form is that word.
    #[test]
    fn every_option_value_has_one_word() {
        fn check<T: Word + std::fmt::Debug>(all: &[T]) {
            assert_eq!(all.len(), T::WORDS.len(), "{all:?}");
            for &v in all {
                assert_eq!(T::from_word(v.word()), Ok(v));
            }
        }
        // Exhaustive matches: a new variant stops this compiling until it
        // is listed, and then fails until its table has it.
        let _ = |v: Metric| match v {
            Metric::Final | Metric::Auc => (),
        };
        let _ = |v: AucAxis| match v {
            AucAxis::Auto | AucAxis::Episode | AucAxis::Step => (),
        };
        let _ = |v: TacDefinition| match v {
            TacDefinition::FinalModel | TacDefinition::Episodes => (),
        };
        let _ = |v: Correction| match v {
            Correction::None | Correction::Bonferroni | Correction::Holm => (),
        };
        let _ = |v: Variance| match v {
            Variance::Unequal | Variance::Pooled => (),
        };
        check(&[Metric::Final, Metric::Auc]);
        check(&[AucAxis::Auto, AucAxis::Episode, AucAxis::Step]);
        check(&[TacDefinition::FinalModel, TacDefinition::Episodes]);
        check(&[Correction::None, Correction::Bonferroni, Correction::Holm]);
        check(&[Variance::Unequal, Variance::Pooled]);
        assert_eq!(serde_json::to_value(Metric::Auc).unwrap(), "auc");
        assert_eq!(
            serde_json::to_value(TacDefinition::FinalModel).unwrap(),
            "final_model"
        );
        assert_eq!(parse_metrics("both"), Ok(vec![Metric::Final, Metric::Auc]));
        assert_eq!(
            parse_metrics("mean"),
            Err("`mean` is not one of: final, auc, both".to_string())
        );
    }
}
