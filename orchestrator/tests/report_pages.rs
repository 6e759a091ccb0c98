//! What a reader sees of `sweep report`: the figures' SVG (tick labels,
//! captions, grid, one colour per method across figures) and `report.html`
//! opened in a real headless Chromium (`tests/browser/check_page.py`).
//!
//! The browser test needs Debian's `chromium` (`.ci/test.sh` installs it
//! and sets `SWEEP_BROWSER_TESTS=require`, which turns a missing browser
//! into a failure); elsewhere it is skipped with the reason printed.

mod common;
use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The paper's methods put first on purpose: a colour must follow the
/// method, not its position (pebble is the first method without a paper
/// colour, so it takes tab10's first free colour).
const METHODS: [&str; 4] = ["r4", "pebble", "surf", "env_reward"];

/// Two environments, four methods, 3 seeds, 30 episodes of 1,000 steps;
/// returns differ by method, seed and episode; r4 and pebble log learned
/// returns (for the scatter figure).
fn store() -> Sandbox {
    let mut overrides = String::new();
    for (m, method) in METHODS.iter().enumerate() {
        for seed in 0..3 {
            let returns: Vec<String> = (0..30)
                .map(|i| format!("{}", 10 * m as i64 + 3 * seed + i * (m as i64 + 1)))
                .collect();
            let learned = if m < 2 {
                format!(", learned: [{}]", returns.join(", "))
            } else {
                String::new()
            };
            overrides.push_str(&format!(
                "  - {{when: {{method: {method}, seed: {seed}}}, params: {{returns: [{}]{learned}}}}}\n",
                returns.join(", ")
            ));
        }
    }
    let sb = Sandbox::new();
    sb.experiment(&format!(
        "name: pages
seeds: [0, 1, 2]
envs: [hopper, walker]
methods: [{}]
params: {{episode_length: 1000}}
overrides:
{overrides}{{worker}}
",
        METHODS.join(", ")
    ));
    let out = sb.sweep_run(&["--jobs", "2"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    sb
}

fn report(sb: &Sandbox, out: &Path, extra: &[&str]) {
    let store = sb.store();
    let mut args = vec![
        "report",
        store.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--last",
        "5",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let o = sb.run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

/// Attribute `name` of the element starting at `tag` (`<line …/>`).
fn attr<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let start = tag.find(&key)? + key.len();
    Some(&tag[start..start + tag[start..].find('"')?])
}

/// Every `<kind …>` start tag of the SVG, in document order.
fn tags<'a>(svg: &'a str, kind: &str) -> Vec<&'a str> {
    let open = format!("<{kind} ");
    svg.match_indices(&open)
        .map(|(i, _)| &svg[i..i + svg[i..].find('>').unwrap()])
        .collect()
}

/// Every `<text>`'s content, trimmed, with its start tag.
fn texts(svg: &str) -> Vec<(&str, String)> {
    svg.match_indices("<text ")
        .map(|(i, _)| {
            let rest = &svg[i..];
            let open = &rest[..rest.find('>').unwrap()];
            let body = &rest[open.len() + 1..rest.find("</text>").unwrap()];
            (open, body.trim().to_string())
        })
        .collect()
}

fn read(path: PathBuf) -> String {
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The legend of a learning-curve figure: each label (method name before
/// " (n = …)") with the colour of the short line drawn beside it.
fn curve_legend(svg: &str) -> Vec<(String, String)> {
    let labels: Vec<String> = texts(svg)
        .into_iter()
        .filter_map(|(_, t)| Some(t.split_once(" (n = ")?.0.to_string()))
        .collect();
    let glyphs: Vec<String> = tags(svg, "polyline")
        .into_iter()
        .filter(|t| {
            attr(t, "stroke-width") == Some("3")
                && attr(t, "points").is_some_and(|p| p.split_whitespace().count() == 2)
        })
        .map(|t| attr(t, "stroke").unwrap().to_string())
        .collect();
    assert_eq!(labels.len(), glyphs.len(), "one glyph per label");
    labels.into_iter().zip(glyphs).collect()
}

#[test]
fn figures_read_as_a_paper_needs_them() {
    let sb = store();
    let out = sb.path().join("report");
    report(&sb, &out, &["--auc-axis", "step", "--smooth", "5"]);
    let fig = |name: &str| read(out.join(format!("figures/{name}.svg")));

    // The tab10 colours in order after the paper's three (an independent
    // expectation: matplotlib's default cycle), the paper's for its own.
    let want: Vec<(String, String)> = [
        ("r4", "#1F77B4"),
        ("pebble", "#FF7F0E"),
        ("surf", "#2CA02C"),
        ("env_reward", "#BCBD22"),
    ]
    .iter()
    .map(|(m, c)| (m.to_string(), c.to_string()))
    .collect();
    for env in ["hopper", "walker"] {
        let curves = fig(&format!("curves-{env}"));
        assert_eq!(curve_legend(&curves), want, "legend of curves-{env}");

        let all = texts(&curves);
        let caption = &all[0].1;
        assert!(
            caption.contains("moving average of 5 episodes") && caption.contains("band ± 1 SE"),
            "{caption}"
        );
        let labels: Vec<&str> = all.iter().map(|(_, t)| t.as_str()).collect();
        // 30 episodes of 1,000 steps: the step axis runs to 30k.
        for tick in ["10k", "20k", "30k"] {
            assert!(labels.contains(&tick), "{tick} in {labels:?}");
        }
        assert!(!labels.contains(&"10000"), "{labels:?}");

        // The final-return figure: methods in the legend's order, each
        // run's point in its method's colour.
        let finals = fig(&format!("final-{env}"));
        let names: Vec<String> = texts(&finals)
            .into_iter()
            .map(|(_, t)| t)
            .filter(|t| METHODS.contains(&t.as_str()))
            .collect();
        assert_eq!(names, METHODS.map(String::from).to_vec());
        let mut points: Vec<(f64, String)> = tags(&finals, "circle")
            .into_iter()
            .map(|t| {
                (
                    attr(t, "cx").unwrap().parse().unwrap(),
                    attr(t, "fill").unwrap().to_string(),
                )
            })
            .collect();
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        let by_position: Vec<String> = points.chunks(3).map(|c| c[0].1.clone()).collect();
        assert!(points.chunks(3).all(|c| c.iter().all(|p| p.1 == c[0].1)));
        assert_eq!(
            by_position,
            want.iter().map(|w| w.1.clone()).collect::<Vec<_>>()
        );

        // The scatter's legend circles, for the two methods with learned returns.
        let scatter = fig(&format!("learned-vs-true-{env}"));
        let glyphs: Vec<&str> = tags(&scatter, "circle")
            .into_iter()
            .filter(|t| attr(t, "r") == Some("4"))
            .map(|t| attr(t, "fill").unwrap())
            .collect();
        assert_eq!(glyphs, ["#1F77B4", "#FF7F0E"]);
    }

    for entry in std::fs::read_dir(out.join("figures")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "svg") {
            continue;
        }
        let svg = read(path.clone());
        for (open, text) in texts(&svg) {
            assert_eq!(attr(open, "font-family"), Some("DejaVu Sans"), "{path:?}");
            let integer_with_point = text.strip_suffix(".0").is_some_and(|t| {
                !t.is_empty()
                    && t.trim_start_matches('-')
                        .chars()
                        .all(|c| c.is_ascii_digit())
            });
            assert!(!integer_with_point, "{path:?}: tick label {text:?}");
        }
        // A light minor grid under a darker major one: between two
        // neighbouring vertical major lines, one to four minor lines.
        let vertical = |opacity: &str| -> Vec<f64> {
            let mut xs: Vec<f64> = tags(&svg, "line")
                .into_iter()
                .filter(|t| attr(t, "opacity") == Some(opacity) && attr(t, "x1") == attr(t, "x2"))
                .map(|t| attr(t, "x1").unwrap().parse().unwrap())
                .collect();
            xs.sort_by(f64::total_cmp);
            xs
        };
        let (major, minor) = (vertical("0.2"), vertical("0.07"));
        if path
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .starts_with("final-")
        {
            assert!(major.is_empty(), "no vertical grid between methods");
            continue;
        }
        assert!(major.len() >= 3, "{path:?}: {major:?}");
        for w in major.windows(2) {
            let between = minor.iter().filter(|x| **x > w[0] && **x < w[1]).count();
            assert!(
                (1..=4).contains(&between),
                "{path:?}: {between} minor lines"
            );
        }
    }

    // Without the band the caption says so.
    let plain = sb.path().join("plain");
    report(&sb, &plain, &["--no-band"]);
    let curves = read(plain.join("figures/curves-hopper.svg"));
    let caption = &texts(&curves)[0].1;
    assert!(
        caption.contains("moving average of 10 episodes") && !caption.contains("band"),
        "{caption}"
    );
    let md = read(plain.join("report.md"));
    assert!(
        md.contains("each a trailing moving average over 10 episodes.*"),
        "the caption under the figure: {md}"
    );
}

/// The browser to test with, or why there is none.
fn chromium() -> Result<PathBuf, String> {
    if let Some(path) = std::env::var_os("SWEEP_CHROMIUM") {
        return Ok(PathBuf::from(path));
    }
    let path = Path::new("/usr/bin/chromium");
    if path.exists() {
        return Ok(path.to_path_buf());
    }
    Err("no /usr/bin/chromium (Debian's `chromium` package) and no SWEEP_CHROMIUM".into())
}

#[test]
fn report_html_loads_offline_in_a_real_browser() {
    let browser = match chromium() {
        Ok(b) => b,
        Err(why) if std::env::var("SWEEP_BROWSER_TESTS").as_deref() != Ok("require") => {
            eprintln!("skipped: {why}");
            return;
        }
        Err(why) => panic!("SWEEP_BROWSER_TESTS=require, but {why}"),
    };
    let sb = store();
    let out = sb.path().join("report");
    report(&sb, &out, &[]);
    let page = out.join("report.html");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/browser/check_page.py");
    let o = std::process::Command::new("python3")
        .arg(&script)
        .arg(&browser)
        .arg(&page)
        .output()
        .expect("python3 runs");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let seen: Value = serde_json::from_slice(&o.stdout).unwrap();

    // Nothing fetched but the page itself (the embedded font is a data: URL).
    let requests: Vec<&str> = seen["requests"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_str().unwrap())
        .collect();
    let page_url = seen["page"].as_str().unwrap();
    let fetched: Vec<&&str> = requests
        .iter()
        .filter(|r| !r.starts_with("data:"))
        .collect();
    assert_eq!(fetched, [&page_url], "{requests:?}");
    for what in ["console", "exceptions", "log"] {
        assert_eq!(seen[what], serde_json::json!([]), "{what}: {seen}");
    }

    let dom = &seen["dom"];
    let svg_files = std::fs::read_dir(out.join("figures"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "svg")
        })
        .count();
    // Two environments × curves, final return, learned vs true.
    assert_eq!(svg_files, 6);
    assert_eq!(dom["svg"], svg_files, "{dom}");
    assert_eq!(dom["svg_rendered"], svg_files, "{dom}");
    assert_eq!(dom["figures"], svg_files, "{dom}");
    assert_eq!(dom["figcaptions"].as_array().unwrap().len(), svg_files);

    // Every table of report.md (a header row, then its |---| row).
    let md = read(out.join("report.md"));
    let lines: Vec<&str> = md.lines().collect();
    let md_tables = lines
        .windows(2)
        .filter(|w| {
            w[0].starts_with('|')
                && w[1].starts_with('|')
                && w[1].chars().all(|c| "|-: ".contains(c))
        })
        .count();
    assert!(md_tables >= 6, "{md}");
    assert_eq!(dom["tables"], md_tables, "{dom}");
    let rows: Vec<u64> = dom["table_rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_u64().unwrap())
        .collect();
    assert!(rows.iter().all(|r| *r >= 2), "{rows:?}");

    let headings: Vec<&str> = dom["headings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h.as_str().unwrap())
        .collect();
    for h in ["hopper", "walker", "Runs not in the numbers", "Provenance"] {
        assert!(headings.contains(&h), "{h} in {headings:?}");
    }
    assert!(headings[0].starts_with("Report: pages"), "{headings:?}");

    // The figures' text is drawn in the embedded font, whatever the machine has.
    assert!(
        dom["fonts_loaded"]
            .as_array()
            .unwrap()
            .contains(&Value::from("DejaVu Sans")),
        "{dom}"
    );
    assert_eq!(dom["svg_text_font"], serde_json::json!(["DejaVu Sans"]));
    assert!(seen["pdf_pages"].as_u64().unwrap() >= 2, "{seen}");
}
