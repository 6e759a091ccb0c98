//! `sweep audit claims FILE`: published comparisons checked against their
//! own summary statistics (`stats::claims` does the arithmetic).
//!
//! The file lists comparisons as printed:
//!
//! ```yaml
//! comparisons:
//!   - name: IDP final return, R4 vs RbRL
//!     a: {label: R4, mean: 1395, sd: 61, n: 5}
//!     b: {label: RbRL, mean: 1292, sd: 98, n: 5}
//!     t: 1.99                 # optional, as are df and p
//!     df: 6.7
//!     p: 0.088                # or "< 0.001"
//!     test: welch             # what the paper says it ran: welch | student
//!     decimals: {mean: 0, sd: 0, t: 2, df: 1, p: 3}
//!     integer_data: false     # true: also GRIM/GRIMMER the means and SDs
//! ```
//!
//! Decimals are given, not read off the numbers, because YAML drops
//! trailing zeros (`0.030` is `0.03`).

use std::path::Path;

use serde_json::{Value as Json, json};
use stats::Variance;
use stats::claims::{self, Claim, GroupStats, Printed, PrintedP, Reading, SdConvention};

use crate::config::yaml::{self, Node, Value};
use crate::config::{ConfigError, ConfigErrors};

/// One comparison of the file.
#[derive(Debug, Clone)]
pub struct Row {
    pub name: String,
    pub labels: (String, String),
    pub claim: Claim,
    /// The test the paper names, if it does.
    pub test: Option<Variance>,
    pub integer_data: bool,
}

/// The checks of one row.
#[derive(Debug, Clone)]
pub struct Checked {
    pub row: Row,
    pub verdict: claims::Verdict,
    /// Possible p under Welch with sample SDs, the convention most papers mean.
    pub welch_p: (f64, f64),
    /// GRIM and GRIMMER per group, when the data are integers.
    pub grim: Option<[(bool, bool); 2]>,
}

impl Checked {
    pub fn consistent(&self) -> bool {
        !self.verdict.consistent_under.is_empty()
            && self.grim.is_none_or(|g| g.iter().all(|(m, s)| *m && *s))
    }
}

struct Reader<'a> {
    source: &'a str,
    errors: Vec<ConfigError>,
}

impl Reader<'_> {
    fn error(&mut self, node: &Node, key: &str, message: String) {
        let e = ConfigError {
            source: self.source.to_string(),
            pos: Some(node.pos),
            key: key.to_string(),
            message,
            hint: None,
        };
        // Both groups read the row's `decimals`: a problem there is one.
        if !self.errors.contains(&e) {
            self.errors.push(e);
        }
    }

    /// A number read, then held to the range such a number can have.
    fn number_in(
        &mut self,
        parent: &Node,
        key: &str,
        path: &str,
        ok: impl Fn(f64) -> bool,
        range: &str,
    ) -> Option<f64> {
        let value = self.number(parent, key, path)?;
        if ok(value) {
            return Some(value);
        }
        let node = parent.get(key).expect("read above");
        self.error(
            node,
            &format!("{path}.{key}"),
            format!("{value} is not {range}"),
        );
        None
    }

    /// A typo'd key is an error, not a silently dropped number.
    fn only(&mut self, node: &Node, allowed: &[&str], path: &str) {
        let Value::Map(entries) = &node.value else {
            return;
        };
        for (k, _) in entries {
            if !allowed.contains(&k.name.as_str()) {
                self.errors.push(ConfigError {
                    source: self.source.to_string(),
                    pos: Some(k.pos),
                    key: format!("{path}.{}", k.name),
                    message: format!("unknown key `{}`", k.name),
                    hint: crate::config::did_you_mean(&k.name, allowed.iter().copied())
                        .map(|s| format!("did you mean `{s}`?"))
                        .or_else(|| Some(format!("known keys: {}", allowed.join(", ")))),
                });
            }
        }
    }

    fn number(&mut self, parent: &Node, key: &str, path: &str) -> Option<f64> {
        let node = self.required(parent, key, path)?;
        match node.value {
            Value::Int(i) => Some(i as f64),
            Value::Float(f) => Some(f),
            _ => {
                self.error(
                    node,
                    &format!("{path}.{key}"),
                    format!("expected a number, found {}", node.type_name()),
                );
                None
            }
        }
    }

    fn required<'n>(&mut self, parent: &'n Node, key: &str, path: &str) -> Option<&'n Node> {
        let found = parent.get(key);
        if found.is_none() {
            self.error(parent, &format!("{path}.{key}"), format!("missing `{key}`"));
        }
        found
    }

    fn decimals(&mut self, row: &Node, field: &str, path: &str) -> Option<u32> {
        let Some(d) = row.get("decimals") else {
            self.error(
                row,
                &format!("{path}.decimals"),
                "missing `decimals` (how many decimals each number was printed with)".into(),
            );
            return None;
        };
        let node = self.required(d, field, &format!("{path}.decimals"))?;
        match node.value {
            Value::Int(i) if (0..=12).contains(&i) => Some(i as u32),
            _ => {
                self.error(
                    node,
                    &format!("{path}.decimals.{field}"),
                    "expected a whole number from 0 to 12".into(),
                );
                None
            }
        }
    }

    fn group(&mut self, row: &Node, key: &str, path: &str) -> Option<(String, GroupStats)> {
        let node = self.required(row, key, path)?;
        let here = format!("{path}.{key}");
        self.only(node, &["label", "mean", "sd", "n"], &here);
        let mean = self.number_in(node, "mean", &here, f64::is_finite, "a finite number");
        let sd = self.number_in(
            node,
            "sd",
            &here,
            |v| v.is_finite() && v >= 0.0,
            "a standard deviation (≥ 0)",
        );
        let n = match self.required(node, "n", &here) {
            Some(Node {
                value: Value::Int(n),
                ..
            }) if *n >= 2 => Some(*n as u32),
            Some(other) => {
                self.error(
                    other,
                    &format!("{here}.n"),
                    "expected a group size of at least 2".into(),
                );
                None
            }
            None => None,
        };
        let label = match node.get("label").map(|l| &l.value) {
            Some(Value::Str(s)) => s.clone(),
            _ => key.to_string(),
        };
        let (dm, ds) = (
            self.decimals(row, "mean", path),
            self.decimals(row, "sd", path),
        );
        Some((
            label,
            GroupStats {
                mean: Printed {
                    value: mean?,
                    decimals: dm?,
                },
                sd: Printed {
                    value: sd?,
                    decimals: ds?,
                },
                n: n?,
            },
        ))
    }

    fn optional_printed(&mut self, row: &Node, key: &str, path: &str) -> Option<Option<Printed>> {
        if row.get(key).is_none() {
            return Some(None);
        }
        let value = match key {
            "p" => self.number_in(
                row,
                key,
                path,
                |v| (0.0..=1.0).contains(&v),
                "a p-value (0 to 1)",
            ),
            "df" => self.number_in(
                row,
                key,
                path,
                |v| v.is_finite() && v > 0.0,
                "degrees of freedom (> 0)",
            ),
            _ => self.number_in(row, key, path, f64::is_finite, "a finite number"),
        }?;
        Some(Some(Printed {
            value,
            decimals: self.decimals(row, key, path)?,
        }))
    }

    fn p(&mut self, row: &Node, path: &str) -> Option<Option<PrintedP>> {
        let Some(node) = row.get("p") else {
            return Some(None);
        };
        if let Value::Str(s) = &node.value {
            let bound = s
                .trim()
                .strip_prefix('<')
                .and_then(|b| b.trim().parse::<f64>().ok());
            return match bound {
                Some(b) if b > 0.0 && b <= 1.0 => Some(Some(PrintedP::Below(b))),
                _ => {
                    self.error(
                        node,
                        &format!("{path}.p"),
                        format!("`{s}`: give a number, or \"< BOUND\" with a bound above 0 and at most 1"),
                    );
                    None
                }
            };
        }
        Some(self.optional_printed(row, "p", path)?.map(PrintedP::Equals))
    }

    fn row(&mut self, node: &Node, i: usize) -> Option<Row> {
        let path = format!("comparisons[{i}]");
        self.only(
            node,
            &[
                "name",
                "a",
                "b",
                "t",
                "df",
                "p",
                "test",
                "decimals",
                "integer_data",
            ],
            &path,
        );
        if let Some(d) = node.get("decimals") {
            self.only(
                d,
                &["mean", "sd", "t", "df", "p"],
                &format!("{path}.decimals"),
            );
        }
        let name = match node.get("name").map(|n| &n.value) {
            Some(Value::Str(s)) => s.clone(),
            _ => format!("comparison {}", i + 1),
        };
        let a = self.group(node, "a", &path);
        let b = self.group(node, "b", &path);
        let t = self.optional_printed(node, "t", &path);
        let df = self.optional_printed(node, "df", &path);
        let p = self.p(node, &path);
        let test = match node.get("test") {
            None => Some(None),
            Some(Node {
                value: Value::Str(s),
                ..
            }) if s == "welch" => Some(Some(Variance::Unequal)),
            Some(Node {
                value: Value::Str(s),
                ..
            }) if s == "student" => Some(Some(Variance::Pooled)),
            Some(other) => {
                self.error(
                    other,
                    &format!("{path}.test"),
                    "expected welch or student".into(),
                );
                None
            }
        };
        let integer_data = matches!(
            node.get("integer_data").map(|n| &n.value),
            Some(Value::Bool(true))
        );
        let ((la, a), (lb, b)) = (a?, b?);
        let (t, df, p) = (t?, df?, p?);
        if t.is_none() && p.is_none() {
            self.error(
                node,
                &path,
                "give at least `t` or `p`, the numbers to check".into(),
            );
            return None;
        }
        Some(Row {
            name,
            labels: (la, lb),
            claim: Claim { a, b, t, df, p },
            test: test?,
            integer_data,
        })
    }
}

/// Reads a claims file; every problem is reported with its line and key.
pub fn load(path: &Path) -> Result<Vec<Row>, ConfigErrors> {
    let source = path.display().to_string();
    let fail = |pos, message: String| {
        ConfigErrors(vec![ConfigError {
            source: source.clone(),
            pos,
            key: String::new(),
            message,
            hint: None,
        }])
    };
    let text = crate::config::read_text(path, "claims file")
        .map_err(|(pos, message)| fail(pos, message))?;
    let root = yaml::parse(&text)
        .map_err(|e| fail(Some(e.pos), format!("invalid YAML: {}", e.message)))?;
    let Some(Node {
        value: Value::Seq(items),
        ..
    }) = root.get("comparisons")
    else {
        return Err(fail(
            Some(root.pos),
            "expected `comparisons:`, a list of printed comparisons".into(),
        ));
    };
    let mut reader = Reader {
        source: &source,
        errors: Vec::new(),
    };
    let rows: Vec<Option<Row>> = items
        .iter()
        .enumerate()
        .map(|(i, n)| reader.row(n, i))
        .collect();
    if !reader.errors.is_empty() {
        return Err(ConfigErrors(reader.errors));
    }
    Ok(rows.into_iter().map(|r| r.expect("no errors")).collect())
}

pub fn check(rows: Vec<Row>) -> Vec<Checked> {
    rows.into_iter()
        .map(|row| {
            let c = &row.claim;
            let grim = row.integer_data.then(|| {
                [&c.a, &c.b].map(|g| {
                    (
                        claims::grim(g.mean, g.n),
                        claims::grimmer(g.mean, g.sd, g.n),
                    )
                })
            });
            Checked {
                verdict: claims::check(c),
                welch_p: claims::possible(&c.a, &c.b, claims::READINGS[0]).p,
                grim,
                row,
            }
        })
        .collect()
}

pub fn reading_name(r: Reading) -> &'static str {
    match (r.variance, r.sd) {
        (Variance::Unequal, SdConvention::Sample) => "Welch, SD ddof=1",
        (Variance::Unequal, SdConvention::Population) => "Welch, SD ddof=0",
        (Variance::Pooled, SdConvention::Sample) => "Student, SD ddof=1",
        (Variance::Pooled, SdConvention::Population) => "Student, SD ddof=0",
    }
}

/// Three significant digits; scientific below 0.001.
fn significant(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    if x.abs() < 1e-3 {
        return format!("{x:.2e}");
    }
    let decimals = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.decimals$}")
}

fn printed(p: Printed) -> String {
    format!("{:.*}", p.decimals as usize, p.value)
}

fn finding(c: &Checked) -> String {
    let v = &c.verdict;
    let mut parts = Vec::new();
    if v.consistent_under.is_empty() {
        parts.push(match v.reproduced_with_n {
            Some((n, r)) => format!(
                "**inconsistent**: no test on n = {}/{} gives the printed numbers; n = {n} per group would ({}), e.g. a test over pooled episodes",
                c.row.claim.a.n,
                c.row.claim.b.n,
                reading_name(r)
            ),
            None => "**inconsistent** under every test, SD convention and n up to 10,000".into(),
        });
    } else {
        let names: Vec<&str> = v
            .consistent_under
            .iter()
            .map(|r| reading_name(*r))
            .collect();
        parts.push(format!("consistent: {}", names.join("; ")));
        if let Some(test) = c.row.test
            && !v.consistent_under.iter().any(|r| r.variance == test)
        {
            let claimed = if test == Variance::Unequal {
                "Welch"
            } else {
                "Student"
            };
            parts.push(format!("but not with the {claimed} test the paper names"));
        }
    }
    if let Some(g) = c.grim {
        for ((ok_mean, ok_sd), label) in g.iter().zip([&c.row.labels.0, &c.row.labels.1]) {
            if !ok_mean {
                parts.push(format!(
                    "**{label}: the mean is impossible** for n integers (GRIM)"
                ));
            } else if !ok_sd {
                parts.push(format!(
                    "**{label}: the SD is impossible** with that mean for n integers (GRIMMER)"
                ));
            }
        }
    }
    parts.join("; ")
}

/// The table a reviewer can paste.
pub fn markdown(checked: &[Checked]) -> String {
    let mut s = String::from(
        "| # | comparison | printed (mean ± SD, n) | printed t / df / p | p possible (Welch, SD ddof=1) | finding |\n|---|---|---|---|---|---|\n",
    );
    for (i, c) in checked.iter().enumerate() {
        let cl = &c.row.claim;
        let group = |label: &str, g: &GroupStats| {
            format!("{label} {} ± {}, {}", printed(g.mean), printed(g.sd), g.n)
        };
        let p = match cl.p {
            Some(PrintedP::Equals(p)) => printed(p),
            Some(PrintedP::Below(b)) => format!("< {b}"),
            None => "–".into(),
        };
        let opt = |x: Option<Printed>| x.map(printed).unwrap_or_else(|| "–".into());
        s.push_str(&format!(
            "| {} | {} | {}; {} | {} / {} / {} | {} – {} | {} |\n",
            i + 1,
            c.row.name,
            group(&c.row.labels.0, &cl.a),
            group(&c.row.labels.1, &cl.b),
            opt(cl.t),
            opt(cl.df),
            p,
            significant(c.welch_p.0),
            significant(c.welch_p.1),
            finding(c)
        ));
    }
    s
}

pub fn json(checked: &[Checked]) -> Json {
    Json::Array(
        checked
            .iter()
            .map(|c| {
                json!({
                    "name": c.row.name,
                    "consistent": c.consistent(),
                    "consistent_under": c.verdict.consistent_under.iter().map(|r| reading_name(*r)).collect::<Vec<_>>(),
                    "reproduced_with_n": c.verdict.reproduced_with_n.map(|(n, r)| json!({"n": n, "reading": reading_name(r)})),
                    "welch_sample_p_range": [c.welch_p.0, c.welch_p.1],
                    "grim": c.grim.map(|g| g.iter().map(|(m, s)| json!({"mean": m, "sd": s})).collect::<Vec<_>>()),
                    "finding": finding(c),
                })
            })
            .collect(),
    )
}
