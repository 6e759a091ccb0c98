//! Figures, each as PNG and SVG, drawn with plotters and a bundled font
//! (DejaVu Sans), so they render the same on a headless node.
//!
//! What a paper needs of them, each asserted on the SVG in
//! `tests/report_figures.rs`: tick labels as a person writes them (`20`,
//! not `20.0`; `20k` and `1.5M` on step axes), a light minor grid under a
//! darker major one, the smoothing window and band named in the caption,
//! and one colour and one place in the legend per method across every
//! figure of a report.

use std::collections::BTreeMap;
use std::error::Error;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::chart::MeshStyle;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::analysis::{Ablation, Analysis, EnvReport};
use super::load::{Loaded, Run};

type Result<T> = std::result::Result<T, Box<dyn Error>>;

/// The family name the SVGs reference; `report.html` embeds the font under
/// this name, so a browser draws the same glyphs the PNGs have.
pub const FONT: &str = "DejaVu Sans";
const SIZE: (u32, u32) = (960, 600);

/// One colour per method for a whole report: the paper's for its three
/// methods (offline or online), the remaining tab10 colours for the others
/// in order of first appearance across the report, so a method keeps its
/// colour from figure to figure and environment to environment.
pub struct Palette(BTreeMap<String, RGBColor>);

impl Palette {
    pub fn new<'a>(methods: impl IntoIterator<Item = &'a str>) -> Palette {
        const REST: [RGBColor; 7] = [
            RGBColor(0xff, 0x7f, 0x0e),
            RGBColor(0x2c, 0xa0, 0x2c),
            RGBColor(0xd6, 0x27, 0x28),
            RGBColor(0x94, 0x67, 0xbd),
            RGBColor(0x8c, 0x56, 0x4b),
            RGBColor(0x7f, 0x7f, 0x7f),
            RGBColor(0x17, 0xbe, 0xcf),
        ];
        let mut map = BTreeMap::new();
        let mut next = 0;
        for m in methods {
            if map.contains_key(m) {
                continue;
            }
            let c = match m {
                "r4" | "r4_online" => RGBColor(0x1f, 0x77, 0xb4),
                "rbrl" | "rbrl_online" => RGBColor(0xe3, 0x77, 0xc2),
                "env_reward" => RGBColor(0xbc, 0xbd, 0x22),
                _ => {
                    next += 1;
                    REST[(next - 1) % REST.len()]
                }
            };
            map.insert(m.to_string(), c);
        }
        Palette(map)
    }

    pub fn of(&self, method: &str) -> RGBColor {
        self.0.get(method).copied().unwrap_or(BLACK)
    }
}

/// How an axis writes its ticks.
#[derive(Clone, Copy)]
enum Ticks {
    Plain,
    /// Environment steps: thousands as `k`, millions as `M`.
    Steps,
}

/// A tick value as a person writes it: no `.0` on integers, no float
/// noise (`0.30000000000000004`), `20k` and `1.5M` on step axes.
fn tick_label(v: f64, ticks: Ticks) -> String {
    let scaled = |div: f64, unit: &str| format!("{}{unit}", plain_number(v / div));
    match ticks {
        Ticks::Steps if v.abs() >= 1e6 => scaled(1e6, "M"),
        Ticks::Steps if v.abs() >= 1e3 => scaled(1e3, "k"),
        _ => plain_number(v),
    }
}

fn plain_number(v: f64) -> String {
    if !v.is_finite() {
        return v.to_string();
    }
    if (v - v.round()).abs() <= 1e-9 * v.abs().max(1.0) {
        // `+ 0.0` turns -0 into 0.
        return format!("{}", v.round() + 0.0);
    }
    // Five significant digits at most: ticks are round numbers, and this
    // drops the float noise of their arithmetic.
    let decimals = (4 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let text = format!("{v:.decimals$}");
    text.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Grid lines: a darker major grid at the ticks, at most four light minor
/// lines between two majors.
fn mesh_style<'m, 'a, 'b, X: Ranged, Y: Ranged, DB: DrawingBackend>(
    mesh: &'m mut MeshStyle<'a, 'b, X, Y, DB>,
) -> &'m mut MeshStyle<'a, 'b, X, Y, DB> {
    mesh.bold_line_style(BLACK.mix(GRID_MAJOR))
        .light_line_style(BLACK.mix(GRID_MINOR))
        .max_light_lines(4)
        .label_style((FONT, 14))
}

/// Opacity of the major and the minor grid lines.
pub const GRID_MAJOR: f64 = 0.2;
pub const GRID_MINOR: f64 = 0.07;

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .unwrap_or_else(|_| panic!("the bundled DejaVu Sans is a valid font"));
    });
}

/// What one figure function needs, generic over the backend.
trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static;
}

fn render(stem: &Path, fig: &impl Figure) -> Result<(PathBuf, PathBuf)> {
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    {
        let root = BitMapBackend::new(&png, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        fig.draw(&root)?;
        root.present()?;
    }
    {
        let root = SVGBackend::new(&svg, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        fig.draw(&root)?;
        root.present()?;
    }
    Ok((png, svg))
}

/// The axes every figure shares: a caption, margins, label areas.
fn frame<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    caption: String,
    caption_size: u32,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>>
where
    DB::ErrorType: 'static,
{
    Ok(ChartBuilder::on(root)
        .caption(caption, (FONT, caption_size))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)?)
}

fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    position: SeriesLabelPosition,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(position)
        .draw()?;
    Ok(())
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        (hi - lo) * 0.05
    } else {
        lo.abs().max(1.0) * 0.05
    };
    (lo - pad, hi + pad)
}

/// Trailing moving average over `window` episodes.
fn smooth(y: &[f64], window: usize) -> Vec<f64> {
    let w = window.max(1);
    let mut out = Vec::with_capacity(y.len());
    let mut sum = 0.0;
    for i in 0..y.len() {
        sum += y[i];
        if i >= w {
            sum -= y[i - w];
        }
        out.push(sum / (i + 1).min(w) as f64);
    }
    out
}

/// A run's smoothed curve on a shared x grid: on the episode axis the
/// episode numbers, on the step axis the last episode finished by x.
fn on_grid(run: &Run, axis: &str, grid: &[f64], window: usize) -> Vec<Option<f64>> {
    let y = smooth(
        &run.episodes
            .iter()
            .map(|e| e.env_return)
            .collect::<Vec<_>>(),
        window,
    );
    if axis == "episode" {
        return grid
            .iter()
            .map(|x| y.get((*x as usize).wrapping_sub(1)).copied())
            .collect();
    }
    let steps: Vec<f64> = run
        .episodes
        .iter()
        .map(|e| e.step.unwrap_or(f64::NAN))
        .collect();
    grid.iter()
        .map(|x| {
            let k = steps.partition_point(|s| s <= x);
            (k > 0 && *x <= *steps.last()?).then(|| y[k - 1])
        })
        .collect()
}

struct Curves<'a> {
    env: &'a EnvReport,
    runs: Vec<&'a Run>,
    window: usize,
    /// Shade mean ± 1 SE across seeds.
    band: bool,
    palette: &'a Palette,
    /// `--per KEY`: a thin line is one value's mean over its seeds.
    per: Option<&'a str>,
}

impl Curves<'_> {
    fn caption(&self) -> String {
        let (thin, across) = match self.per {
            Some(key) => (
                format!("of each value of `{key}` (thin lines: the mean of its seeds)"),
                format!("their mean over the values of `{key}`"),
            ),
            None => (
                "of every run (thin lines)".to_string(),
                "their mean over seeds".to_string(),
            ),
        };
        format!(
            "Learning curves on {}: the true return per {} {thin} and {across} (thick), each a trailing moving \
             average over {} episodes{}.",
            self.env.env,
            if self.env.auc_axis == "episode" {
                "episode"
            } else {
                "environment step"
            },
            self.window,
            if self.band {
                "; the band is the mean ± 1 standard error across seeds"
            } else {
                ""
            }
        )
    }
}

impl Figure for Curves<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let axis = self.env.auc_axis;
        let x_max = self
            .runs
            .iter()
            .map(|r| {
                if axis == "episode" {
                    r.episodes.len() as f64
                } else {
                    r.episodes.last().and_then(|e| e.step).unwrap_or(0.0)
                }
            })
            .fold(1.0, f64::max);
        let points = 200usize;
        let grid: Vec<f64> = if axis == "episode" {
            let step = (x_max / points as f64).ceil().max(1.0);
            (1..)
                .map(|i| i as f64 * step)
                .take_while(|x| *x <= x_max)
                .collect()
        } else {
            (1..=points)
                .map(|i| x_max * i as f64 / points as f64)
                .collect()
        };
        let grid_ref = &grid;
        let curves: Vec<(usize, &str, Vec<Option<f64>>)> = self
            .env
            .methods
            .iter()
            .enumerate()
            .flat_map(|(i, m)| {
                self.runs
                    .iter()
                    .filter(move |r| r.method == m.method)
                    .map(move |r| {
                        (
                            i,
                            m.method.as_str(),
                            on_grid(r, axis, grid_ref, self.window),
                        )
                    })
            })
            .collect();
        let (y_lo, y_hi) = bounds(curves.iter().flat_map(|c| c.2.iter().flatten().copied()));
        let mut chart = frame(
            root,
            format!(
                "{}: true return, moving average of {} episodes; thick: mean of seeds{}",
                self.env.env,
                self.window,
                if self.band { ", band ± 1 SE" } else { "" }
            ),
            22,
            0.0..x_max,
            y_lo..y_hi,
        )?;
        let x_ticks = if axis == "episode" {
            Ticks::Plain
        } else {
            Ticks::Steps
        };
        let x_label = |x: &f64| tick_label(*x, x_ticks);
        let y_label = |y: &f64| tick_label(*y, Ticks::Plain);
        mesh_style(
            chart
                .configure_mesh()
                .x_desc(if axis == "episode" {
                    "episode"
                } else {
                    "environment steps"
                })
                .y_desc("true return")
                .x_label_formatter(&x_label)
                .y_label_formatter(&y_label),
        )
        .draw()?;
        for (i, m) in self.env.methods.iter().enumerate() {
            let c = self.palette.of(&m.method);
            let mine: Vec<&Vec<Option<f64>>> =
                curves.iter().filter(|x| x.0 == i).map(|x| &x.2).collect();
            for curve in &mine {
                chart.draw_series(LineSeries::new(
                    grid.iter()
                        .zip(curve.iter())
                        .filter_map(|(x, y)| Some((*x, (*y)?))),
                    c.mix(0.25).stroke_width(1),
                ))?;
            }
            // (x, mean, SE) where at least one seed has a value.
            let across: Vec<(f64, f64, f64)> = grid
                .iter()
                .enumerate()
                .filter_map(|(k, x)| {
                    let ys: Vec<f64> = mine.iter().filter_map(|cv| cv[k]).collect();
                    let se = stats::sample_sd(&ys) / (ys.len() as f64).sqrt();
                    (!ys.is_empty()).then(|| (*x, stats::mean(&ys), se))
                })
                .collect();
            if self.band && across.iter().any(|p| p.2.is_finite()) {
                let upper = across.iter().map(|p| (p.0, p.1 + p.2.max(0.0)));
                let lower = across.iter().rev().map(|p| (p.0, p.1 - p.2.max(0.0)));
                chart.draw_series([Polygon::new(
                    upper.chain(lower).collect::<Vec<_>>(),
                    c.mix(0.15).filled(),
                )])?;
            }
            let mean: Vec<(f64, f64)> = across.iter().map(|p| (p.0, p.1)).collect();
            chart
                .draw_series(LineSeries::new(mean, c.stroke_width(3)))?
                .label(format!("{} (n = {})", m.method, m.counts.done))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                });
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    }
}

struct Scatter<'a> {
    env: &'a EnvReport,
    runs: Vec<&'a Run>,
    palette: &'a Palette,
}

impl Scatter<'_> {
    fn caption(&self) -> String {
        format!(
            "Learned against true return of the episodes on {} (at most 3,000 points a method, evenly \
             thinned); the legend gives each method's mean TAC.",
            self.env.env
        )
    }
}

impl Figure for Scatter<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        // At most 3,000 points a method: a denser cloud shows nothing more.
        let pairs: Vec<(usize, Vec<(f64, f64)>)> = self
            .env
            .methods
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let all: Vec<(f64, f64)> = self
                    .runs
                    .iter()
                    .filter(|r| r.method == m.method)
                    .flat_map(|r| {
                        r.episodes
                            .iter()
                            .filter_map(|e| Some((e.env_return, e.learned_return?)))
                    })
                    .collect();
                let stride = all.len().div_ceil(3000).max(1);
                (i, all.into_iter().step_by(stride).collect::<Vec<_>>())
            })
            .filter(|(_, p)| !p.is_empty())
            .collect();
        let (x_lo, x_hi) = bounds(pairs.iter().flat_map(|p| p.1.iter().map(|q| q.0)));
        let (y_lo, y_hi) = bounds(pairs.iter().flat_map(|p| p.1.iter().map(|q| q.1)));
        let mut chart = frame(
            root,
            format!("{}: learned vs true return per episode", self.env.env),
            22,
            x_lo..x_hi,
            y_lo..y_hi,
        )?;
        let label = |v: &f64| tick_label(*v, Ticks::Plain);
        mesh_style(
            chart
                .configure_mesh()
                .x_desc("true return")
                .y_desc("learned return")
                .x_label_formatter(&label)
                .y_label_formatter(&label),
        )
        .draw()?;
        for (i, points) in &pairs {
            let m = &self.env.methods[*i];
            let c = self.palette.of(&m.method);
            let tac = m
                .tac
                .map(|t| format!(", TAC {:.3}", t.mean))
                .unwrap_or_default();
            chart
                .draw_series(
                    points
                        .iter()
                        .map(|p| Circle::new(*p, 2, c.mix(0.5).filled())),
                )?
                .label(format!("{}{tac}", m.method))
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    }
}

struct Finals<'a> {
    env: &'a EnvReport,
    last: usize,
    palette: &'a Palette,
}

impl Finals<'_> {
    fn caption(&self) -> String {
        format!(
            "Final return on {}: one point per run (the mean true return of its last {} episodes), \
             with the mean over seeds and its 95% t-interval in black.",
            self.env.env, self.last
        )
    }
}

impl Figure for Finals<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let methods = &self.env.methods;
        let (y_lo, y_hi) = bounds(methods.iter().flat_map(|m| {
            m.runs
                .iter()
                .map(|r| r.final_return)
                .chain([m.final_return.ci_low, m.final_return.ci_high])
        }));
        let n = methods.len().max(1) as f64;
        let mut chart = frame(
            root,
            format!(
                "{}: final return per run (mean of last {} episodes), mean and 95% t-interval",
                self.env.env, self.last
            ),
            20,
            -0.5..n - 0.5,
            y_lo..y_hi,
        )?;
        let names: Vec<String> = methods.iter().map(|m| m.method.clone()).collect();
        let y_label = |y: &f64| tick_label(*y, Ticks::Plain);
        mesh_style(
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(methods.len())
                .x_label_formatter(&|x| {
                    let i = x.round();
                    if (x - i).abs() < 1e-6 && i >= 0.0 {
                        names.get(i as usize).cloned().unwrap_or_default()
                    } else {
                        String::new()
                    }
                })
                .y_desc("final return")
                .y_label_formatter(&y_label),
        )
        .draw()?;
        for (i, m) in methods.iter().enumerate() {
            let c = self.palette.of(&m.method);
            let x = i as f64;
            let k = m.runs.len().max(1) as f64;
            chart.draw_series(m.runs.iter().enumerate().map(|(j, r)| {
                // Spread the points sideways so equal values stay visible.
                let dx = if k > 1.0 {
                    -0.15 + 0.3 * j as f64 / (k - 1.0)
                } else {
                    0.0
                };
                Circle::new((x + dx, r.final_return), 5, c.filled())
            }))?;
            let s = &m.final_return;
            if s.n >= 2 {
                chart.draw_series([
                    PathElement::new(
                        vec![(x + 0.25, s.ci_low), (x + 0.25, s.ci_high)],
                        BLACK.stroke_width(2),
                    ),
                    PathElement::new(
                        vec![(x + 0.2, s.mean), (x + 0.3, s.mean)],
                        BLACK.stroke_width(3),
                    ),
                ])?;
            }
        }
        Ok(())
    }
}

struct Sweep<'a> {
    ablation: &'a Ablation,
    last: usize,
    palette: &'a Palette,
}

impl Sweep<'_> {
    fn caption(&self) -> String {
        let a = self.ablation;
        format!(
            "{} on {}: final return (mean of the last {} episodes) against `{}`, mean over seeds with its \
             95% t-interval.",
            a.worker_method, a.env, self.last, a.parameter
        )
    }
}

impl Figure for Sweep<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let a = self.ablation;
        let (x_lo, x_hi) = bounds(a.points.iter().map(|p| p.0));
        let (y_lo, y_hi) = bounds(
            a.points
                .iter()
                .flat_map(|p| [p.2.ci_low, p.2.ci_high, p.2.mean]),
        );
        let mut chart = frame(
            root,
            format!(
                "{} {}: final return (last {} episodes) vs {}",
                a.env, a.worker_method, self.last, a.parameter
            ),
            20,
            x_lo..x_hi,
            y_lo..y_hi,
        )?;
        let label = |v: &f64| tick_label(*v, Ticks::Plain);
        mesh_style(
            chart
                .configure_mesh()
                .x_desc(a.parameter.as_str())
                .y_desc("final return, mean and 95% t-interval")
                .x_label_formatter(&label)
                .y_label_formatter(&label),
        )
        .draw()?;
        let c = self.palette.of(&a.worker_method);
        chart.draw_series(LineSeries::new(
            a.points.iter().map(|p| (p.0, p.2.mean)),
            c.stroke_width(2),
        ))?;
        for p in &a.points {
            chart.draw_series([Circle::new((p.0, p.2.mean), 5, c.filled())])?;
            if p.2.n >= 2 {
                chart.draw_series([PathElement::new(
                    vec![(p.0, p.2.ci_low), (p.0, p.2.ci_high)],
                    c.stroke_width(2),
                )])?;
            }
        }
        Ok(())
    }
}

/// One figure as written: its files, the section of the report it belongs
/// to, and the caption that goes under it in `report.md` and `report.html`.
pub struct Drawn {
    pub png: PathBuf,
    pub svg: PathBuf,
    /// The environment (or, for a sweep figure, its environment).
    pub env: String,
    pub caption: String,
}

/// Every figure of the report under `dir`, in the order the report shows
/// them.
pub fn draw_all(
    loaded: &Loaded,
    analysis: &Analysis,
    dir: &Path,
    last: usize,
    window: usize,
    band: bool,
    per: Option<&str>,
) -> Result<Vec<Drawn>> {
    register_font();
    std::fs::create_dir_all(dir)?;
    let palette = Palette::new(
        analysis
            .envs
            .iter()
            .flat_map(|e| e.methods.iter().map(|m| m.method.as_str()))
            .chain(analysis.ablations.iter().map(|a| a.worker_method.as_str())),
    );
    let palette = &palette;
    // What to draw, in the report's order; drawn after on every core (each
    // figure is its own PNG and SVG, so they do not wait on each other).
    let mut figures: Vec<(String, &str, String, AnyFigure)> = Vec::new();
    for env in &analysis.envs {
        let runs: Vec<&Run> = loaded
            .runs
            .iter()
            .filter(|r| r.env == env.env && r.is_done())
            .collect();
        if runs.is_empty() {
            continue;
        }
        let curves = Curves {
            env,
            runs: runs.clone(),
            window,
            band,
            palette,
            per,
        };
        let caption = curves.caption();
        figures.push((
            format!("curves-{}", env.env),
            &env.env,
            caption,
            AnyFigure::Curves(curves),
        ));
        let finals = Finals { env, last, palette };
        let caption = finals.caption();
        figures.push((
            format!("final-{}", env.env),
            &env.env,
            caption,
            AnyFigure::Finals(finals),
        ));
        if runs
            .iter()
            .any(|r| r.episodes.iter().any(|e| e.learned_return.is_some()))
        {
            let scatter = Scatter { env, runs, palette };
            let caption = scatter.caption();
            figures.push((
                format!("learned-vs-true-{}", env.env),
                &env.env,
                caption,
                AnyFigure::Scatter(scatter),
            ));
        }
    }
    for a in &analysis.ablations {
        let sweep = Sweep {
            ablation: a,
            last,
            palette,
        };
        let caption = sweep.caption();
        figures.push((
            format!("sweep-{}-{}", a.env, a.worker_method),
            &a.env,
            caption,
            AnyFigure::Sweep(sweep),
        ));
    }
    use rayon::prelude::*;
    figures
        .into_par_iter()
        .map(|(stem, env, caption, figure)| {
            // plotters' errors are not `Send`: their text crosses threads.
            let (png, svg) = figure.render(&dir.join(stem)).map_err(|e| e.to_string())?;
            Ok(Drawn {
                png,
                svg,
                env: env.to_string(),
                caption,
            })
        })
        .collect::<std::result::Result<Vec<_>, String>>()
        .map_err(Into::into)
}

/// One of the report's figures, whichever kind.
enum AnyFigure<'a> {
    Curves(Curves<'a>),
    Finals(Finals<'a>),
    Scatter(Scatter<'a>),
    Sweep(Sweep<'a>),
}

impl AnyFigure<'_> {
    fn render(&self, stem: &Path) -> Result<(PathBuf, PathBuf)> {
        match self {
            AnyFigure::Curves(f) => render(stem, f),
            AnyFigure::Finals(f) => render(stem, f),
            AnyFigure::Scatter(f) => render(stem, f),
            AnyFigure::Sweep(f) => render(stem, f),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_read_as_a_person_writes_them() {
        let plain = |v| tick_label(v, Ticks::Plain);
        let steps = |v| tick_label(v, Ticks::Steps);
        assert_eq!(plain(20.0), "20");
        assert_eq!(plain(-15.0), "-15");
        assert_eq!(plain(-0.0), "0");
        assert_eq!(plain(0.1 + 0.2), "0.3");
        assert_eq!(plain(0.065), "0.065");
        assert_eq!(plain(1.5e-5), "0.000015");
        assert_eq!(plain(1395.0), "1395");
        assert_eq!(plain(-12.5), "-12.5");
        assert_eq!(steps(0.0), "0");
        assert_eq!(steps(500.0), "500");
        assert_eq!(steps(2500.0), "2.5k");
        assert_eq!(steps(20000.0), "20k");
        assert_eq!(steps(1e6), "1M");
        assert_eq!(steps(1.5e6), "1.5M");
        assert_eq!(steps(3.0 * 0.1 * 1e6), "300k");
    }

    #[test]
    fn a_method_keeps_its_colour_whatever_comes_before_it() {
        let a = Palette::new(["r4", "pebble", "surf", "env_reward"]);
        let b = Palette::new(["surf", "r4", "pebble"]);
        // The paper's colours for its methods; tab10 after them in order.
        assert_eq!(a.of("r4"), RGBColor(0x1f, 0x77, 0xb4));
        assert_eq!(a.of("pebble"), RGBColor(0xff, 0x7f, 0x0e));
        assert_eq!(a.of("surf"), RGBColor(0x2c, 0xa0, 0x2c));
        assert_eq!(a.of("env_reward"), RGBColor(0xbc, 0xbd, 0x22));
        assert_eq!(b.of("surf"), RGBColor(0xff, 0x7f, 0x0e));
    }

    #[test]
    fn moving_average_warms_up() {
        assert_eq!(smooth(&[1.0, 3.0, 5.0, 7.0], 2), vec![1.0, 2.0, 4.0, 6.0]);
    }
}
