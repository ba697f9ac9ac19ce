//! `hive plot`: learning curves from run directories, as a PNG.
//!
//! Each run directory holds the `metrics.csv` that [`hive_common::metrics::MetricsLog`] wrote. Runs are
//! grouped by config — the `name` key of the run's `config.toml` if it has one, else the directory name
//! without its trailing timestamp (`runs/<config-name>-<timestamp>/`) — and each group is drawn as the
//! mean over its runs with a ±1 standard deviation band, after interpolating every run onto a common grid
//! of env steps. A group of one run is drawn as it is.
//!
//! Text is drawn with a font compiled into the binary (DejaVu Sans, ASCII subset), so the command works on
//! a machine with no fonts installed.

use hive_common::metrics::{CSV_FILE, MetricsError, MetricsTable, csv::STEP_COLUMN, names, read_csv};
use plotters::prelude::*;

use crate::typeset::Typeset;
use std::path::{Path, PathBuf};

/// The size of the picture, in pixels.
pub const WIDTH: u32 = 1280;
pub const HEIGHT: u32 = 800;

/// How many points a group's mean curve is interpolated onto.
const GRID_POINTS: usize = 200;

/// Draw learning curves (a metric vs env steps) of one or more runs into a PNG.
///
/// Runs of the same config are drawn as one curve: mean ± standard deviation over the runs.
///
/// Example: hive plot runs/cartpole-ppo-* runs/cartpole-dqn-* --out cartpole.png
#[derive(clap::Args, Debug, Clone)]
pub struct PlotArgs {
    /// Run directories (each holding metrics.csv), or a directory of run directories such as `runs`.
    #[arg(required = true, value_name = "RUN_DIR")]
    pub run_dirs: Vec<PathBuf>,
    /// The PNG file to write.
    #[arg(long, value_name = "FILE.png", default_value = "plot.png")]
    pub out: PathBuf,
    /// The metric to plot: a column of metrics.csv (a unique suffix such as `value_loss` is enough).
    #[arg(long, value_name = "NAME", default_value = names::EPISODIC_RETURN)]
    pub metric: String,
    /// Smooth each run as TensorBoard's slider does (exponential moving average, 0 = raw, 0.9 = heavy)
    /// before averaging runs.
    #[arg(long, value_name = "WEIGHT", default_value_t = 0.0)]
    pub smooth: f64,
}

/// What was drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotReport {
    pub out: PathBuf,
    /// The metric drawn (the full column name).
    pub metric: String,
    /// Each curve's config name and how many runs it averages.
    pub groups: Vec<(String, usize)>,
}

impl std::fmt::Display for PlotReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "wrote {} ({} vs env steps):", self.out.display(), self.metric)?;
        for (name, runs) in &self.groups {
            write!(f, "\n  {name}: {runs} run{}", if *runs == 1 { "" } else { "s" })?;
        }
        Ok(())
    }
}

#[derive(Debug)]
pub enum PlotError {
    /// No run directory was given.
    NoRunDirs,
    /// The path given is not a directory.
    NotADirectory(PathBuf),
    /// A directory with no `metrics.csv` and no run directories in it.
    NoMetrics(PathBuf),
    /// Reading a `metrics.csv` failed.
    Metrics(MetricsError),
    /// The metric is not a column of this run's `metrics.csv`.
    UnknownMetric {
        metric: String,
        csv: PathBuf,
        available: Vec<String>,
    },
    /// A metric suffix that matches more than one column.
    AmbiguousMetric { metric: String, matches: Vec<String> },
    /// The column exists but holds no number yet (no episode finished, say).
    NoValues { metric: String, csv: PathBuf },
    /// `--out` is not a `.png` path in an existing directory.
    BadOut { path: PathBuf, reason: String },
    /// `--smooth` outside [0, 1).
    BadSmooth(f64),
    /// Drawing or encoding the picture failed.
    Draw { path: PathBuf, message: String },
}

impl std::fmt::Display for PlotError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlotError::NoRunDirs => write!(f, "no run directory given; expected e.g. `hive plot runs`"),
            PlotError::NotADirectory(p) => {
                write!(
                    f,
                    "{} is not a directory; expected a run directory holding {CSV_FILE}",
                    p.display()
                )
            }
            PlotError::NoMetrics(p) => write!(
                f,
                "{} has no {CSV_FILE} and no run directories with one; expected a run directory \
                 written by `hive train` (or a directory of them, like `runs`)",
                p.display()
            ),
            PlotError::Metrics(e) => write!(f, "{e}"),
            PlotError::UnknownMetric {
                metric,
                csv,
                available,
            } => write!(
                f,
                "metric {metric:?} is not in {}; available metrics:\n  {}",
                csv.display(),
                available.join("\n  ")
            ),
            PlotError::AmbiguousMetric { metric, matches } => write!(
                f,
                "metric {metric:?} matches several columns; name one of:\n  {}",
                matches.join("\n  ")
            ),
            PlotError::NoValues { metric, csv } => {
                write!(
                    f,
                    "{} has a {metric:?} column but no values in it yet",
                    csv.display()
                )
            }
            PlotError::BadSmooth(w) => {
                write!(
                    f,
                    "--smooth {w}: expected a weight from 0 (no smoothing) up to, not including, 1"
                )
            }
            PlotError::BadOut { path, reason } => write!(f, "--out {}: {reason}", path.display()),
            PlotError::Draw { path, message } => write!(f, "drawing {} failed: {message}", path.display()),
        }
    }
}

impl std::error::Error for PlotError {}

impl From<MetricsError> for PlotError {
    fn from(e: MetricsError) -> Self {
        PlotError::Metrics(e)
    }
}

/// `hive plot`: reads the runs, draws the picture, says what it drew.
pub fn plot(args: &PlotArgs) -> Result<PlotReport, PlotError> {
    check_out(&args.out)?;
    if !(0.0..1.0).contains(&args.smooth) {
        return Err(PlotError::BadSmooth(args.smooth));
    }
    if args.run_dirs.is_empty() {
        return Err(PlotError::NoRunDirs);
    }
    let run_dirs = expand_run_dirs(&args.run_dirs)?;
    let tables: Vec<(PathBuf, MetricsTable)> = run_dirs
        .into_iter()
        .map(|dir| read_csv(&dir.join(CSV_FILE)).map(|table| (dir, table)))
        .collect::<Result<_, _>>()?;
    let metric = resolve_metric(&args.metric, &tables)?;

    let mut groups: Vec<Group> = Vec::new();
    for (dir, table) in &tables {
        let curve = smooth(run_curve(dir, table, &metric)?, args.smooth);
        let name = config_name(dir);
        match groups.iter_mut().find(|g| g.name == name) {
            Some(group) => group.runs.push(curve),
            None => groups.push(Group {
                name,
                runs: vec![curve],
            }),
        }
    }
    let curves: Vec<(String, usize, Summary)> = groups
        .iter()
        .map(|g| (g.name.clone(), g.runs.len(), summarise(&g.runs)))
        .collect();
    draw(&args.out, &metric, &curves).map_err(|message| PlotError::Draw {
        path: args.out.clone(),
        message,
    })?;
    Ok(PlotReport {
        out: args.out.clone(),
        metric,
        groups: groups.iter().map(|g| (g.name.clone(), g.runs.len())).collect(),
    })
}

/// One run's metric: (env steps, value) for every row with a number, in step order.
type Curve = Vec<(f64, f64)>;

struct Group {
    name: String,
    runs: Vec<Curve>,
}

/// A group's curve on its grid: (step, mean, std) per point; std is 0 for a single run.
type Summary = Vec<(f64, f64, f64)>;

fn check_out(out: &Path) -> Result<(), PlotError> {
    let bad = |reason: String| PlotError::BadOut {
        path: out.to_path_buf(),
        reason,
    };
    let is_png = out
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !is_png {
        return Err(bad(
            "the picture is written as PNG; expected a file name ending in .png".into(),
        ));
    }
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !parent.is_dir() {
        return Err(bad(format!("directory {} does not exist", parent.display())));
    }
    Ok(())
}

/// Each argument is a run directory, or (like `runs/`) a directory whose sub-directories are runs.
fn expand_run_dirs(args: &[PathBuf]) -> Result<Vec<PathBuf>, PlotError> {
    let mut runs = Vec::new();
    for dir in args {
        if !dir.is_dir() {
            return Err(PlotError::NotADirectory(dir.clone()));
        }
        if dir.join(CSV_FILE).is_file() {
            runs.push(dir.clone());
            continue;
        }
        let entries = std::fs::read_dir(dir).map_err(|source| {
            PlotError::Metrics(MetricsError::Io {
                path: dir.clone(),
                action: "read",
                source,
            })
        })?;
        let mut inner: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join(CSV_FILE).is_file())
            .collect();
        if inner.is_empty() {
            return Err(PlotError::NoMetrics(dir.clone()));
        }
        inner.sort();
        runs.extend(inner);
    }
    Ok(runs)
}

/// The column `metric` names: itself, or the one column ending in `/metric`.
fn resolve_metric(metric: &str, tables: &[(PathBuf, MetricsTable)]) -> Result<String, PlotError> {
    let (dir, first) = &tables[0]; // `plot` refuses an empty list; each argument adds at least one run
    if first.column_index(metric).is_some() {
        return Ok(metric.to_string());
    }
    let suffix = format!("/{metric}");
    let matches: Vec<String> = first
        .metric_names()
        .filter(|c| c.ends_with(&suffix))
        .map(str::to_string)
        .collect();
    match matches.len() {
        1 => Ok(matches.into_iter().next().expect("one match")),
        0 => Err(PlotError::UnknownMetric {
            metric: metric.to_string(),
            csv: dir.join(CSV_FILE),
            available: first.metric_names().map(str::to_string).collect(),
        }),
        _ => Err(PlotError::AmbiguousMetric {
            metric: metric.to_string(),
            matches,
        }),
    }
}

fn run_curve(dir: &Path, table: &MetricsTable, metric: &str) -> Result<Curve, PlotError> {
    let csv = dir.join(CSV_FILE);
    let (Some(step_col), Some(metric_col)) = (table.column_index(STEP_COLUMN), table.column_index(metric))
    else {
        return Err(PlotError::UnknownMetric {
            metric: if table.column_index(STEP_COLUMN).is_none() {
                STEP_COLUMN
            } else {
                metric
            }
            .into(),
            csv,
            available: table.columns.clone(),
        });
    };
    let mut curve: Curve = table
        .rows
        .iter()
        .map(|row| (row[step_col], row[metric_col]))
        .filter(|(s, v)| s.is_finite() && v.is_finite())
        .collect();
    if curve.is_empty() {
        return Err(PlotError::NoValues {
            metric: metric.to_string(),
            csv,
        });
    }
    curve.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(curve)
}

/// TensorBoard's smoothing: an exponential moving average, debiased so the first points are not pulled
/// towards zero.
fn smooth(mut curve: Curve, weight: f64) -> Curve {
    if weight == 0.0 {
        return curve;
    }
    let (mut ema, mut debias) = (0.0, 1.0);
    for point in &mut curve {
        ema = weight * ema + (1.0 - weight) * point.1;
        debias *= weight;
        point.1 = ema / (1.0 - debias);
    }
    curve
}

/// The config a run belongs to: `name` in its `config.toml`, else its directory name less a trailing
/// timestamp (`cartpole-ppo-20260101-120000` → `cartpole-ppo`).
pub fn config_name(run_dir: &Path) -> String {
    let from_config = std::fs::read_to_string(run_dir.join("config.toml"))
        .ok()
        .and_then(|text| text.parse::<toml::Table>().ok())
        .and_then(|table| table.get("name").and_then(|v| v.as_str()).map(str::to_string));
    if let Some(name) = from_config.filter(|n| !n.is_empty()) {
        return name;
    }
    let dir_name = run_dir
        .canonicalize()
        .unwrap_or_else(|_| run_dir.to_path_buf())
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| run_dir.display().to_string());
    strip_timestamp(&dir_name).to_string()
}

/// Cuts the longest tail that starts with `-` or `_` then a digit, holds only digits and `-_.:TZ`, and has
/// at least 6 digits: a date or a time, however formatted. Short numbers (`-v1`, `-3`) stay, and so does a
/// name that would be left without a letter.
fn strip_timestamp(name: &str) -> &str {
    for (i, c) in name.char_indices() {
        if i == 0 || (c != '-' && c != '_') {
            continue;
        }
        let tail = &name[i + 1..];
        let head_is_a_name = name[..i].chars().any(|c| c.is_alphabetic());
        let stamp_like = head_is_a_name
            && tail.starts_with(|c: char| c.is_ascii_digit())
            && tail.chars().all(|c| c.is_ascii_digit() || "-_.:TZ".contains(c))
            && tail.chars().filter(char::is_ascii_digit).count() >= 6;
        if stamp_like {
            return &name[..i];
        }
    }
    name
}

/// Mean and standard deviation over the runs, on a grid spanning the steps every run has reached (all
/// runs' steps if they do not overlap). One run is returned as it is.
fn summarise(runs: &[Curve]) -> Summary {
    if let [run] = runs {
        return run.iter().map(|&(s, v)| (s, v, 0.0)).collect();
    }
    let first = |c: &Curve| c[0].0;
    let last = |c: &Curve| c[c.len() - 1].0;
    let (mut lo, mut hi) = (
        runs.iter().map(first).fold(f64::MIN, f64::max),
        runs.iter().map(last).fold(f64::MAX, f64::min),
    );
    if lo >= hi {
        lo = runs.iter().map(first).fold(f64::MAX, f64::min);
        hi = runs.iter().map(last).fold(f64::MIN, f64::max);
    }
    let points = if lo < hi { GRID_POINTS } else { 1 };
    (0..points)
        .filter_map(|i| {
            let step = if points == 1 {
                lo
            } else {
                lo + (hi - lo) * i as f64 / (points - 1) as f64
            };
            let values: Vec<f64> = runs.iter().filter_map(|run| interpolate(run, step)).collect();
            if values.is_empty() {
                return None;
            }
            let n = values.len() as f64;
            let mean = values.iter().sum::<f64>() / n;
            let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            Some((step, mean, var.sqrt()))
        })
        .collect()
}

/// The run's value at `step`, linear between its rows; `None` outside the steps it covers.
fn interpolate(run: &Curve, step: f64) -> Option<f64> {
    let after = run.partition_point(|&(s, _)| s < step);
    match (after.checked_sub(1).map(|i| run[i]), run.get(after)) {
        (_, Some(&(s, v))) if s == step => Some(v),
        (Some((s0, v0)), Some(&(s1, v1))) => Some(v0 + (v1 - v0) * (step - s0) / (s1 - s0)),
        _ => None,
    }
}

/// Tableau's ten colours, as matplotlib's default cycle: familiar to anyone who has read an RL paper.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

pub(crate) static FONT: &[u8] = include_bytes!("../assets/DejaVuSans-subset.ttf");

/// Registers the embedded font under the usual family names (once per process); `render` uses it too.
pub(crate) fn register_font() -> Result<(), String> {
    static ONCE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        for family in ["sans-serif", "serif", "monospace"] {
            plotters::style::register_font(family, FontStyle::Normal, FONT)
                .map_err(|_| "the embedded font could not be read".to_string())?;
        }
        Ok(())
    })
    .clone()
}

fn draw(out: &Path, metric: &str, curves: &[(String, usize, Summary)]) -> Result<(), String> {
    register_font()?;
    let err = |e: DrawingAreaErrorKind<_>| e.to_string();
    let (mut x_max, mut y_min, mut y_max) = (0f64, f64::MAX, f64::MIN);
    for (_, _, summary) in curves {
        for &(s, m, sd) in summary {
            x_max = x_max.max(s);
            y_min = y_min.min(m - sd);
            y_max = y_max.max(m + sd);
        }
    }
    if x_max <= 0.0 {
        x_max = 1.0;
    }
    let pad = if y_max > y_min {
        0.05 * (y_max - y_min)
    } else {
        1.0
    };
    let (y_lo, y_hi) = (y_min - pad, y_max + pad);

    // Typeset: plotters' own text path misplaces glyphs (see typeset.rs).
    let root = Typeset::new(BitMapBackend::new(out, (WIDTH, HEIGHT)), FONT)?.into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(metric, ("sans-serif", 30))
        .margin(24)
        .x_label_area_size(60)
        .y_label_area_size(90)
        .build_cartesian_2d(0f64..x_max * 1.02, y_lo..y_hi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("env steps")
        .y_desc(metric)
        .axis_desc_style(("sans-serif", 20))
        .label_style(("sans-serif", 16))
        .x_labels(10)
        .y_labels(10)
        .x_label_formatter(&|x| format_steps(*x))
        .y_label_formatter(&|y| format_value(*y, y_hi - y_lo))
        .max_light_lines(1)
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()
        .map_err(err)?;

    // Every band before any line, so no band veils another config's line.
    for (i, (_, runs, summary)) in curves.iter().enumerate() {
        if *runs > 1 {
            let color = PALETTE[i % PALETTE.len()];
            // The ±1 std band: the upper edge left to right, then the lower edge back.
            let band: Vec<(f64, f64)> = summary
                .iter()
                .map(|&(s, m, sd)| (s, m + sd))
                .chain(summary.iter().rev().map(|&(s, m, sd)| (s, m - sd)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, color.mix(0.18).filled())))
                .map_err(err)?;
        }
    }
    for (i, (name, runs, summary)) in curves.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let label = if *runs > 1 {
            format!("{name} ({runs} runs, mean ± std)")
        } else {
            format!("{name} (1 run)")
        };
        chart
            .draw_series(LineSeries::new(
                summary.iter().map(|&(s, m, _)| (s, m)),
                color.stroke_width(2),
            ))
            .map_err(err)?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3)));
    }

    // Put the legend where the curves are not: learning curves rise, losses fall.
    let ends_high = curves
        .iter()
        .filter_map(|(_, _, s)| s.last())
        .map(|&(_, m, _)| m)
        .sum::<f64>()
        / curves.len().max(1) as f64
        > (y_lo + y_hi) / 2.0;
    chart
        .configure_series_labels()
        .position(if ends_high {
            SeriesLabelPosition::LowerRight
        } else {
            SeriesLabelPosition::UpperRight
        })
        .margin(16)
        .label_font(("sans-serif", 18))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(180, 180, 180))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// Env steps as people say them: 0, 500, 20k, 1.5M.
fn format_steps(x: f64) -> String {
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    match x.abs() {
        a if a >= 1e9 => format!("{}G", trim(format!("{:.2}", x / 1e9))),
        a if a >= 1e6 => format!("{}M", trim(format!("{:.2}", x / 1e6))),
        a if a >= 1e3 => format!("{}k", trim(format!("{:.1}", x / 1e3))),
        _ => format!("{x:.0}"),
    }
}

/// A tick label with the decimals the tick spacing needs (plotters puts about ten ticks on an axis of
/// `span`); scientific notation for tiny spans such as learning rates.
fn format_value(y: f64, span: f64) -> String {
    if span > 0.0 && span < 1e-3 {
        return format!("{y:.2e}");
    }
    let tick = span / 10.0;
    let decimals = if tick > 0.0 {
        (-tick.log10().floor()).clamp(0.0, 6.0) as usize
    } else {
        2
    };
    let s = format!("{y:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        "0".into()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_are_cut_from_run_names() {
        assert_eq!(strip_timestamp("cartpole-ppo-20261215-045300"), "cartpole-ppo");
        assert_eq!(
            strip_timestamp("cartpole-ppo-2026-12-15T04:53:00Z"),
            "cartpole-ppo"
        );
        assert_eq!(strip_timestamp("lunar_v3_1734230000"), "lunar_v3");
        assert_eq!(
            strip_timestamp("cartpole-v1-3"),
            "cartpole-v1-3",
            "a seed number is not a stamp"
        );
        assert_eq!(
            strip_timestamp("20261215-045300"),
            "20261215-045300",
            "nothing left to name it"
        );
    }

    #[test]
    fn interpolation_and_mean_std() {
        let a: Curve = vec![(0.0, 0.0), (10.0, 10.0)];
        assert_eq!(interpolate(&a, 2.5), Some(2.5));
        assert_eq!(interpolate(&a, 10.0), Some(10.0));
        assert_eq!(interpolate(&a, 0.0), Some(0.0));
        assert_eq!(interpolate(&a, 11.0), None);
        let b: Curve = vec![(0.0, 2.0), (5.0, 2.0), (20.0, 2.0)];
        let summary = summarise(&[a, b]);
        assert_eq!(summary.len(), GRID_POINTS);
        assert_eq!(
            summary.last().unwrap().0,
            10.0,
            "grid ends where both runs have data"
        );
        let (_, mean, std) = summary[summary.len() - 1];
        assert!(
            (mean - 6.0).abs() < 1e-12 && (std - 4.0).abs() < 1e-12,
            "{mean} {std}"
        );
    }

    #[test]
    fn smoothing_is_a_debiased_moving_average() {
        let raw: Curve = vec![(0.0, 4.0), (1.0, 4.0), (2.0, 0.0)];
        assert_eq!(smooth(raw.clone(), 0.0), raw);
        let s = smooth(raw, 0.5);
        assert_eq!(s[0].1, 4.0, "a constant start stays put");
        assert_eq!(s[1].1, 4.0);
        assert!(
            (s[2].1 - 12.0 / 7.0).abs() < 1e-12,
            "(0.5·3 + 0) / (1 - 0.5³), got {}",
            s[2].1
        );
    }

    #[test]
    fn tick_labels_read_well() {
        assert_eq!(format_steps(0.0), "0");
        assert_eq!(format_steps(20_000.0), "20k");
        assert_eq!(format_steps(1_500_000.0), "1.5M");
        assert_eq!(format_value(250.0, 500.0), "250");
        assert_eq!(format_value(50.0, 52.0), "50");
        assert_eq!(format_value(0.3, 1.0), "0.3");
        assert_eq!(format_value(0.015, 0.03), "0.015");
        assert_eq!(format_value(-0.0001, 1.0), "0");
        assert_eq!(format_value(1e-4, 2.5e-4), "1.00e-4");
    }
}
