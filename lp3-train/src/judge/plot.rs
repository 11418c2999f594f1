//! `lp3 plot RUN_DIR`: a run's figures, as SVG and PNG in `RUN_DIR/plots/`.
//!
//! * `curves`: the episode return of each objective against environment steps, one panel per
//!   objective, with each constraint's threshold as a dashed line, and beside the exploring
//!   episodes the deterministic policy's evaluations of `eval.csv` when the run has them;
//! * `preference`: the learned preference of each constrained objective against learner steps;
//! * `preference-distribution` (runs with `preference.csv`): each learned p(ε) over learner
//!   steps, one row per support point coloured by its probability;
//! * `pareto` (runs with a learned p(ε)): task return against the first constrained objective's
//!   return for every evaluated percentile policy, with the region that meets the constraint
//!   shaded.
//!
//! Text is drawn with the DejaVu Sans font compiled into the binary (the `dejavu` crate through
//! plotters' `ab_glyph` backend): no system font is needed.

use crate::objective::{Constraint, ConstraintKind};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Why the figures could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// A run file is missing or unreadable.
    #[error("{path}: {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Drawing failed.
    #[error("drawing {0}")]
    Draw(String),
}

/// A run's CSV file (`metrics.csv`, `eval.csv`, `preference.csv`): the column names and rows
/// (empty cells as NaN).
struct Table {
    header: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Table {
    /// The objectives, from the `return/…` columns.
    fn objectives(&self) -> Vec<String> {
        self.header
            .iter()
            .filter_map(|h| h.strip_prefix("return/").map(str::to_owned))
            .collect()
    }

    fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// (x, y) points of two columns, skipping rows where either is empty.
    fn series(&self, x: usize, y: usize) -> Vec<(f64, f64)> {
        self.rows
            .iter()
            .filter(|r| r[x].is_finite() && r[y].is_finite())
            .map(|r| (r[x], r[y]))
            .collect()
    }
}

fn read(path: &Path) -> Result<String, PlotError> {
    std::fs::read_to_string(path).map_err(|e| PlotError::Read {
        path: path.to_owned(),
        reason: e.to_string(),
    })
}

fn register_font() {
    // Registering twice is harmless; plotters keeps the last.
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
}

/// Extent of values with a margin (never empty).
fn extent(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-3 * hi.abs().max(1.0));
    (lo - pad, hi + pad)
}

/// One line of a panel: its points, colour and legend entry (`None`: not in the legend).
struct Series<'a> {
    points: &'a [(f64, f64)],
    colour: RGBColor,
    label: Option<String>,
}

impl<'a> Series<'a> {
    /// The blue series without a legend entry.
    fn plain(points: &'a [(f64, f64)]) -> Self {
        Series {
            points,
            colour: BLUE,
            label: None,
        }
    }
}

/// Draws one line panel: the series, and for a constrained objective the values that meet its
/// rule shaded with a dashed line at each boundary; a legend when any of them is labelled.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    series: &[Series],
    rule: Option<&Constraint>,
) -> Result<(), String> {
    let all = || series.iter().flat_map(|s| s.points.iter());
    let lines = rule.map(|c| boundaries(&c.kind)).unwrap_or_default();
    let (x0, x1) = extent(all().map(|p| p.0));
    let (y0, y1) = extent(all().map(|p| p.1).chain(lines.iter().copied()));
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    if let Some(c) = rule {
        let band = |(lo, hi)| Rectangle::new([(x0, lo), (x1, hi)], GREEN.mix(0.15).filled());
        chart
            .draw_series(met_spans(&c.kind, y0, y1).into_iter().map(band))
            .map_err(|e| e.to_string())?
            .label(format!("meets {c}"))
            .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], GREEN.mix(0.3).filled()));
    }
    for s in series {
        let colour = s.colour;
        let line = chart
            .draw_series(LineSeries::new(s.points.iter().copied(), colour.stroke_width(2)))
            .map_err(|e| e.to_string())?;
        if let Some(label) = &s.label {
            line.label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
        }
        chart
            .draw_series(s.points.iter().map(|p| Circle::new(*p, 2, colour.filled())))
            .map_err(|e| e.to_string())?;
    }
    // Dashed: short segments along each boundary.
    let n = 60;
    let step = (x1 - x0) / n as f64;
    for t in &lines {
        chart
            .draw_series((0..n).step_by(2).map(|i| {
                let a = x0 + i as f64 * step;
                PathElement::new(vec![(a, *t), (a + step, *t)], RED.stroke_width(2))
            }))
            .map_err(|e| e.to_string())?;
    }
    if rule.is_some() || series.iter().any(|s| s.label.is_some()) {
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The threshold to draw for a constraint (the bound; the nearer end of an interval).
/// A percentile policy's label: its percentile with one constraint ("10 %"); with several, the
/// percentiles that are not at the median ("forward 10 %"), or "median".
fn percentile_label(percentiles: &serde_json::Value, constraints: usize) -> String {
    let Some(map) = percentiles.as_object() else {
        return String::new();
    };
    let pct = |v: &serde_json::Value| format!("{:.0} %", v.as_f64().unwrap_or(f64::NAN) * 100.0);
    if constraints <= 1 {
        return map.values().next().map(pct).unwrap_or_default();
    }
    let varied: Vec<String> = map
        .iter()
        .filter(|(_, v)| v.as_f64() != Some(0.5))
        .map(|(k, v)| format!("{k} {}", pct(v)))
        .collect();
    if varied.is_empty() {
        "median".to_owned()
    } else {
        varied.join(", ")
    }
}

/// The finite ends of the values that meet `kind` (one for `>=` and `<=`, two for an equality's
/// tolerance band or an interval, two per piece of a union), in increasing order, each once.
fn boundaries(kind: &ConstraintKind) -> Vec<f64> {
    let mut ends: Vec<f64> = kind
        .satisfying_ranges()
        .iter()
        .flat_map(|b| [b.lo, b.hi])
        .filter(|v| v.is_finite())
        // Through the f32's shortest decimal form, so that -0.7 stays -0.7.
        .map(|v| v.to_string().parse().unwrap_or(f64::NAN))
        .collect();
    ends.sort_by(f64::total_cmp);
    ends.dedup();
    ends
}

/// The spans of `[lo, hi]` whose values meet `kind`, as the plots shade them; a single value
/// (`in [b,b]`) becomes a span 0.4 % of the axis wide, to be seen.
fn met_spans(kind: &ConstraintKind, lo: f64, hi: f64) -> Vec<(f64, f64)> {
    let least = 0.004 * (hi - lo);
    kind.satisfying_ranges()
        .into_iter()
        .map(|b| (f64::from(b.lo).max(lo), f64::from(b.hi).min(hi)))
        .filter(|(a, b)| a <= b)
        .map(|(a, b)| match b - a < least {
            true => ((a + b - least) / 2.0, (a + b + least) / 2.0),
            false => (a, b),
        })
        .collect()
}

/// Draws `$body` once on an SVG and once on a PNG backend at `$base.{svg,png}`.
macro_rules! both_backends {
    ($base:expr, $size:expr, |$root:ident| $body:block) => {{
        let svg = $base.with_extension("svg");
        {
            let $root = SVGBackend::new(&svg, $size).into_drawing_area();
            $root.fill(&WHITE).map_err(|e| PlotError::Draw(e.to_string()))?;
            let draw = || -> Result<(), String> { $body };
            let r = draw();
            r.map_err(|e| PlotError::Draw(format!("{}: {e}", svg.display())))?;
            $root.present().map_err(|e| PlotError::Draw(e.to_string()))?;
        }
        let png = $base.with_extension("png");
        {
            let $root = BitMapBackend::new(&png, $size).into_drawing_area();
            $root.fill(&WHITE).map_err(|e| PlotError::Draw(e.to_string()))?;
            let draw = || -> Result<(), String> { $body };
            let r = draw();
            r.map_err(|e| PlotError::Draw(format!("{}: {e}", png.display())))?;
            $root.present().map_err(|e| PlotError::Draw(e.to_string()))?;
        }
        vec![svg, png]
    }};
}

/// Draws the run's figures; returns the files written.
pub fn plot(run: &Path) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let metrics = read_table(&run.join("metrics.csv"))?;
    let (config, _) =
        crate::config::TrainConfig::from_toml(&read(&run.join("config.toml"))?).map_err(|e| {
            PlotError::Read {
                path: run.join("config.toml"),
                reason: e.to_string(),
            }
        })?;
    let constraints = judged_constraints(&config);
    let out = run.join("plots");
    std::fs::create_dir_all(&out).map_err(|e| PlotError::Read {
        path: out.clone(),
        reason: e.to_string(),
    })?;
    let eval = optional_table(&run.join("eval.csv"))?;
    let mut written = curves(&out, &metrics, eval.as_ref(), &config, &constraints)?;
    written.extend(preference(&out, &metrics, &config)?);
    if let Some(table) = optional_table(&run.join("preference.csv"))? {
        written.extend(preference_distribution(&out, &table)?);
    }
    let task = metrics.objectives().first().cloned().unwrap_or_default();
    if let (crate::config::Algorithm::MoMpoD, Some(summary)) =
        (config.algo, optional_json(&run.join("summary.json"))?)
    {
        written.extend(pareto_figures(
            &out,
            "pareto",
            &constraints,
            |c| {
                let title = format!(
                    "{}: percentile policies of p(ε), {task} vs {}",
                    config.task, c.objective
                );
                (title, pareto_points(&summary, c, &task, constraints.len()))
            },
            &task,
        )?);
    }
    if let Some(front) = optional_json(&run.join("front.json"))? {
        written.extend(pareto_figures(
            &out,
            "front",
            &constraints,
            |c| {
                let title = format!(
                    "{}: lp3 front, {task} vs {} (* non-dominated)",
                    config.task, c.objective
                );
                (title, front_points(&front, c, &task))
            },
            &task,
        )?);
    }
    Ok(written)
}

/// The rule each constrained objective is judged by: its `certify_constraints` entry where it
/// has one (a run trained on `cost == -100` and certified for `cost >= -100` is judged, shaded
/// and dashed by the inequality), else its training constraint.
fn judged_constraints(config: &crate::config::TrainConfig) -> Vec<Constraint> {
    let certified: Vec<Constraint> = config
        .certify_constraints
        .iter()
        .filter_map(|c| c.parse().ok())
        .collect();
    config
        .constraints
        .iter()
        .filter_map(|c| c.parse::<Constraint>().ok())
        .map(|c| {
            certified
                .iter()
                .find(|r| r.objective == c.objective)
                .cloned()
                .unwrap_or(c)
        })
        .collect()
}

/// One figure per constraint, `STEM` for the first and `STEM-OBJECTIVE` for the others, each
/// with the title and points `figure` gives for it.
fn pareto_figures(
    out: &Path,
    stem: &str,
    constraints: &[Constraint],
    figure: impl Fn(&Constraint) -> (String, Vec<(f64, f64, String)>),
    task: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut written = Vec::new();
    for (ci, c) in constraints.iter().enumerate() {
        let name = if ci == 0 {
            stem.to_owned()
        } else {
            format!("{stem}-{}", c.objective)
        };
        let (title, points) = figure(c);
        written.extend(pareto(&out.join(name), &title, task, c, &points)?);
    }
    Ok(written)
}

/// A JSON file of the run parsed, or `None` when it is not there.
fn optional_json(path: &Path) -> Result<Option<serde_json::Value>, PlotError> {
    let Ok(text) = read(path) else {
        return Ok(None);
    };
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| PlotError::Read {
            path: path.to_owned(),
            reason: e.to_string(),
        })
}

/// `lp3 front`'s points as (constrained return, task return, label): the label is the
/// constrained objective's ε, starred where the point is non-dominated.
fn front_points(front: &serde_json::Value, c: &Constraint, task: &str) -> Vec<(f64, f64, String)> {
    front["points"]
        .as_array()
        .map(|ps| {
            ps.iter()
                .filter_map(|p| {
                    let x = p["returns"][&c.objective].as_f64()?;
                    let y = p["returns"][task].as_f64()?;
                    let eps = p["preference"][&c.objective].as_f64()?;
                    let star = if p["non_dominated"].as_bool() == Some(true) {
                        "*"
                    } else {
                        ""
                    };
                    Some((x, y, format!("{eps:.3}{star}")))
                })
                .collect()
        })
        .unwrap_or_default()
}

/// A CSV file of the run as numbers (empty cells as NaN).
fn read_table(path: &Path) -> Result<Table, PlotError> {
    let text = read(path)?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .ok_or_else(|| PlotError::Read {
            path: path.to_owned(),
            reason: "empty".into(),
        })?
        .split(',')
        .map(str::to_owned)
        .collect();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|c| c.parse().unwrap_or(f64::NAN)).collect())
        .collect();
    Ok(Table { header, rows })
}

/// [`read_table`], or `None` when the run has no such file (older runs).
fn optional_table(path: &Path) -> Result<Option<Table>, PlotError> {
    if path.exists() {
        read_table(path).map(Some)
    } else {
        Ok(None)
    }
}

/// Each objective's episode return against environment steps, its threshold dashed; with
/// `eval`, the deterministic policy's evaluated return beside the exploring episodes'.
fn curves(
    out: &Path,
    metrics: &Table,
    eval: Option<&Table>,
    config: &crate::config::TrainConfig,
    constraints: &[Constraint],
) -> Result<Vec<PathBuf>, PlotError> {
    let objectives = metrics.objectives();
    let env_steps = metrics.column("env_steps").unwrap_or(0);
    let rule = |name: &str| constraints.iter().find(|c| c.objective == name);
    let eval_label = format!("deterministic policy (eval every {} steps)", config.eval_every);
    let height = 260 * objectives.len().max(1) as u32;
    Ok(both_backends!(out.join("curves"), (900, height), |root| {
        let areas = root.split_evenly((objectives.len().max(1), 1));
        let mut r = Ok(());
        for (name, area) in objectives.iter().zip(&areas) {
            let col = metrics.column(&format!("return/{name}")).expect("column exists");
            let exploring = metrics.series(env_steps, col);
            let evaluated = eval.and_then(|t| Some(t.series(t.column("env_steps")?, t.column(name)?)));
            let mut series = vec![Series::plain(&exploring)];
            if let Some(points) = &evaluated {
                series[0].label = Some("exploring episodes".to_owned());
                series.push(Series {
                    points,
                    colour: RGBColor(0, 100, 0),
                    label: Some(eval_label.clone()),
                });
            }
            r = r.and(panel(
                area,
                &format!("{} — episode return of {name}", config.task),
                "environment steps",
                &series,
                rule(name),
            ));
        }
        r
    }))
}

/// `preference.csv`'s columns grouped by objective: each constrained objective's name with its
/// support points as (column, ε as written).
fn distributions(table: &Table) -> Vec<(String, Vec<(usize, String)>)> {
    let mut groups: Vec<(String, Vec<(usize, String)>)> = Vec::new();
    for (col, h) in table.header.iter().enumerate() {
        let Some((name, eps)) = h.strip_prefix("p/").and_then(|rest| rest.rsplit_once('/')) else {
            continue;
        };
        match groups.iter_mut().find(|g| g.0 == name) {
            Some(g) => g.1.push((col, eps.to_owned())),
            None => groups.push((name.to_owned(), vec![(col, eps.to_owned())])),
        }
    }
    groups
}

/// Each learned p(ε) over learner steps: one panel per constrained objective, a row of cells
/// per support point, white at probability 0 to dark blue at 1.
fn preference_distribution(out: &Path, table: &Table) -> Result<Vec<PathBuf>, PlotError> {
    let groups = distributions(table);
    if groups.is_empty() || table.rows.is_empty() {
        return Ok(Vec::new());
    }
    let steps = table.column("steps").unwrap_or(0);
    let height = 260 * groups.len() as u32;
    Ok(both_backends!(
        out.join("preference-distribution"),
        (900, height),
        |root| {
            let areas = root.split_evenly((groups.len(), 1));
            let mut r = Ok(());
            for ((name, points), area) in groups.iter().zip(&areas) {
                r = r.and(heat_map(area, name, &table.rows, steps, points));
            }
            r
        }
    ))
}

/// The colour of probability `p`: white at 0, dark blue at 1.
fn probability_colour(p: f64) -> RGBColor {
    let p = if p.is_finite() { p.clamp(0.0, 1.0) } else { 0.0 };
    let mix = |white: f64, blue: f64| (white + (blue - white) * p).round() as u8;
    RGBColor(mix(255.0, 8.0), mix(255.0, 48.0), mix(255.0, 107.0))
}

/// Where each row's cells start: at the previous row's step, and the first one a row's gap
/// before its own step (at 0 for a run logged from its start; where a resumed run's file began
/// otherwise).
fn cell_starts(rows: &[Vec<f64>], steps: usize) -> Vec<f64> {
    let at = |i: usize| rows[i][steps];
    (0..rows.len())
        .map(|i| match i {
            0 if rows.len() > 1 => (2.0 * at(0) - at(1)).max(0.0),
            0 => 0.0,
            _ => at(i - 1),
        })
        .collect()
}

/// One p(ε) panel: row `i` of `rows` (logged at learner step `rows[i][steps]`) covers the steps
/// since the previous row; support point `j` (column `points[j].0`) is the band `[j − ½, j + ½]`,
/// labelled with its ε.
fn heat_map<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    name: &str,
    rows: &[Vec<f64>],
    steps: usize,
    points: &[(usize, String)],
) -> Result<(), String> {
    let starts = cell_starts(rows, steps);
    let first = starts.first().copied().unwrap_or(0.0);
    let last = rows.last().map_or(1.0, |r| r[steps]).max(first + 1.0);
    let n = points.len();
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!("p(ε_{name}) over learner steps (colour: probability)"),
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(first..last, -0.5..n as f64 - 0.5)
        .map_err(|e| e.to_string())?;
    let label = |v: &f64| {
        let j = v.round();
        let at = (v - j).abs() < 1e-6 && j >= 0.0;
        at.then(|| points.get(j as usize).map(|p| p.1.clone()))
            .flatten()
            .unwrap_or_default()
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("learner steps")
        .y_desc("ε")
        .y_labels(n + 1)
        .y_label_formatter(&label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    let cells = rows.iter().zip(starts).flat_map(|(row, from)| {
        points.iter().enumerate().map(move |(j, (col, _))| {
            let band = (j as f64 - 0.5, j as f64 + 0.5);
            let colour = probability_colour(row[*col]);
            Rectangle::new([(from, band.0), (row[steps], band.1)], colour.filled())
        })
    });
    chart.draw_series(cells).map_err(|e| e.to_string())?;
    Ok(())
}

/// The learned preference of each constrained objective against learner steps.
fn preference(
    out: &Path,
    metrics: &Table,
    config: &crate::config::TrainConfig,
) -> Result<Vec<PathBuf>, PlotError> {
    let steps = metrics.column("steps").unwrap_or(0);
    let prefs: Vec<String> = metrics
        .header
        .iter()
        .filter_map(|h| h.strip_prefix("preference/").map(str::to_owned))
        .collect();
    if prefs.is_empty() {
        return Ok(Vec::new());
    }
    {
        let height = 260 * prefs.len() as u32;
        Ok(both_backends!(out.join("preference"), (900, height), |root| {
            let areas = root.split_evenly((prefs.len(), 1));
            let mut r = Ok(());
            for (name, area) in prefs.iter().zip(&areas) {
                let col = metrics
                    .column(&format!("preference/{name}"))
                    .expect("column exists");
                let points = metrics.series(steps, col);
                r = r.and(panel(
                    area,
                    &format!("preference of {name} ({})", config.algo.name()),
                    "learner steps",
                    &[Series::plain(&points)],
                    None,
                ));
            }
            r
        }))
    }
}

/// The evaluated percentile policies as (constrained return, task return, label); percentiles
/// that select the same support point give the same policy: one point, their labels joined.
fn pareto_points(
    summary: &serde_json::Value,
    c: &Constraint,
    task: &str,
    constraints: usize,
) -> Vec<(f64, f64, String)> {
    let points: Vec<(f64, f64, String)> = summary["evaluation"]["policies"]
        .as_array()
        .map(|ps| {
            ps.iter()
                .filter_map(|p| {
                    let x = p["returns"][&c.objective].as_f64()?;
                    let y = p["returns"][&task].as_f64()?;
                    Some((x, y, percentile_label(&p["percentiles"], constraints)))
                })
                .collect()
        })
        .unwrap_or_default();
    // Percentiles that select the same support point give the same policy: one marker,
    // their labels joined.
    let mut merged: Vec<(f64, f64, String)> = Vec::new();
    for (x, y, label) in points {
        match merged.iter_mut().find(|(mx, my, _)| *mx == x && *my == y) {
            Some(m) if m.2.split(", ").any(|l| l == label) => {}
            Some(m) => m.2 = format!("{}, {label}", m.2),
            None => merged.push((x, y, label)),
        }
    }
    merged
}

/// Task return against `c`'s return for each point, the satisfying region shaded, under
/// `title`.
fn pareto(
    base: &Path,
    title: &str,
    task: &str,
    c: &Constraint,
    points: &[(f64, f64, String)],
) -> Result<Vec<PathBuf>, PlotError> {
    let lines = boundaries(&c.kind);
    Ok(both_backends!(base, (800, 600), |root| {
        let (x0, x1) = extent(points.iter().map(|p| p.0).chain(lines.iter().copied()));
        // Room on the right for the labels.
        let x1 = x1 + 0.3 * (x1 - x0);
        let (y0, y1) = extent(points.iter().map(|p| p.1));
        // The legend goes in the corner with the fewest markers near it.
        let near = |fx: f64, fy: f64| {
            points
                .iter()
                .filter(|(x, y, _)| {
                    ((x - x0) / (x1 - x0) - fx).abs() < 0.35 && ((y - y0) / (y1 - y0) - fy).abs() < 0.25
                })
                .count()
        };
        let legend_at = [
            (SeriesLabelPosition::LowerLeft, near(0.0, 0.0)),
            (SeriesLabelPosition::LowerRight, near(1.0, 0.0)),
            (SeriesLabelPosition::UpperLeft, near(0.0, 1.0)),
            (SeriesLabelPosition::UpperRight, near(1.0, 1.0)),
        ]
        .into_iter()
        .min_by_key(|(_, n)| *n)
        .map(|(p, _)| p)
        .unwrap_or(SeriesLabelPosition::LowerLeft);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(format!("{} return", c.objective))
            .y_desc(format!("{task} return"))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| e.to_string())?;
        // The values that meet the constraint, shaded (one side of a bound, a band for
        // an equality or an interval), clipped to the chart.
        let shaded = met_spans(&c.kind, x0, x1);
        chart
            .draw_series(
                shaded
                    .iter()
                    .map(|(a, b)| Rectangle::new([(*a, y0), (*b, y1)], GREEN.mix(0.15).filled())),
            )
            .map_err(|e| e.to_string())?
            .label("meets the constraint")
            .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], GREEN.mix(0.3).filled()));
        chart
            .draw_series(
                lines
                    .iter()
                    .map(|t| PathElement::new(vec![(*t, y0), (*t, y1)], RED.stroke_width(2))),
            )
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(points.iter().map(|(x, y, label)| {
                EmptyElement::at((*x, *y))
                    + Circle::new((0, 0), 6, BLUE.filled())
                    + Text::new(label.clone(), (8, -8), ("sans-serif", 14))
            }))
            .map_err(|e| e.to_string())?;
        chart
            .configure_series_labels()
            .position(legend_at)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        Ok(())
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run trained on the equality and certified for the inequality is drawn by the
    /// inequality; a constraint without a certification rule by itself.
    #[test]
    fn figures_judge_by_the_certified_rule() {
        let mut cfg = crate::config::TrainConfig::for_task("walker-run-mo", crate::config::Algorithm::MoMpoD);
        cfg.constraints = vec!["forward==100".into(), "energy>=-1500".into()];
        cfg.certify_constraints = vec!["forward>=100".into()];
        let judged = judged_constraints(&cfg);
        assert_eq!(judged.len(), 2);
        assert_eq!(judged[0].kind, ConstraintKind::AtLeast(100.0));
        assert_eq!(judged[1].kind, ConstraintKind::AtLeast(-1500.0));
    }

    /// The value of attribute `name` in one SVG element's text.
    fn attribute<'a>(element: &'a str, name: &str) -> Option<&'a str> {
        let start = element.find(&format!(" {name}=\""))? + name.len() + 3;
        element[start..].split('"').next()
    }

    /// The elements of `tag` in `svg` whose attributes include every (name, value) of `with`.
    fn elements<'a>(svg: &'a str, tag: &str, with: &[(&str, &str)]) -> Vec<&'a str> {
        svg.split(&format!("<{tag}"))
            .skip(1)
            .filter(|e| e.starts_with(' '))
            .map(|e| e.split('>').next().unwrap_or(""))
            .filter(|e| with.iter().all(|(n, v)| attribute(e, n) == Some(v)))
            .collect()
    }

    /// Returns on both sides of every rule below, and the rules: `>=`, `<=`, `==`, an interval, a
    /// union and a single value.
    const RETURNS: [f64; 10] = [
        -200.0, -180.0, -160.0, -135.0, -125.0, -100.0, -90.0, -50.0, -20.0, 0.0,
    ];
    const RULES: [&str; 6] = [
        ">=-100",
        "<=-100",
        "==-100",
        " in [-150,-120]",
        " in [-190,-170]|[-60,-40]",
        " in [-100,-100]",
    ];
    /// How many finite boundaries each of [`RULES`] has (an equality's tolerance band has two).
    const ENDS: [usize; 6] = [1, 1, 2, 2, 4, 1];

    /// The (start, end) of each shaded rectangle in `svg` along `x` or `y`.
    fn shaded_spans(svg: &str, along: &str) -> Vec<(f64, f64)> {
        let size = if along == "x" { "width" } else { "height" };
        let shade = [("fill", "#00FF00"), ("opacity", "0.15")];
        elements(svg, "rect", &shade)
            .iter()
            .map(|r| {
                let at: f64 = attribute(r, along).unwrap().parse().unwrap();
                (at, at + attribute(r, size).unwrap().parse::<f64>().unwrap())
            })
            .collect()
    }

    /// A learning-curve panel shades exactly the returns `lp3 eval` judges as meeting the rule
    /// (each marker's centre over a shaded band if and only if `ConstraintKind::meets`), draws
    /// a dashed line at each of the rule's boundaries, and names the whole rule in its legend.
    #[test]
    fn each_curve_panel_draws_its_rule_whole() {
        register_font();
        let dir = std::env::temp_dir().join(format!("lp3-plot-curve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let points: Vec<(f64, f64)> = RETURNS.iter().enumerate().map(|(i, y)| (i as f64, *y)).collect();
        for (k, rule) in RULES.iter().enumerate() {
            let c: Constraint = format!("cost{rule}").parse().unwrap();
            let path = dir.join("panel.svg");
            {
                let root = SVGBackend::new(&path, (900, 400)).into_drawing_area();
                root.fill(&WHITE).unwrap();
                panel(&root, "t", "steps", &[Series::plain(&points)], Some(&c)).unwrap();
                root.present().unwrap();
            }
            let svg = std::fs::read_to_string(&path).unwrap();
            let spans = shaded_spans(&svg, "y");
            assert!(!spans.is_empty(), "{rule}: nothing shaded");
            let markers = elements(&svg, "circle", &[("fill", "#0000FF")]);
            assert_eq!(markers.len(), RETURNS.len(), "{rule}");
            for (marker, y) in markers.iter().zip(RETURNS) {
                let cy: f64 = attribute(marker, "cy").unwrap().parse().unwrap();
                let shaded = spans.iter().any(|(a, b)| *a <= cy && cy <= *b);
                assert_eq!(
                    shaded,
                    c.kind.meets(y as f32),
                    "{rule}: {y} (pixel {cy}) in {spans:?}"
                );
            }
            // Each dashed boundary: 30 red segments of one pixel row.
            let mut rows: Vec<&str> = elements(&svg, "polyline", &[("stroke", "#FF0000")])
                .iter()
                .filter_map(|l| attribute(l, "points")?.split([',', ' ']).nth(1))
                .collect();
            rows.sort_unstable();
            rows.dedup();
            assert_eq!(rows.len(), ENDS[k], "{rule}: {rows:?}");
            let named = format!("meets {c}").replace('<', "&lt;").replace('>', "&gt;");
            assert!(svg.contains(&named), "{rule}: the legend does not name {c}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The Pareto figure shades exactly the values `lp3 eval` judges as meeting the rule, read
    /// back from the SVG: each point's marker lies over a shaded rectangle if and only if
    /// `ConstraintKind::meets` says its return meets the rule, for `>=`, `<=`, `==`, an interval,
    /// a union and a single value; every rule has points on both sides.
    #[test]
    fn the_shaded_side_is_the_side_eval_judges_met() {
        register_font();
        let dir = std::env::temp_dir().join(format!("lp3-plot-shade-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let xs = RETURNS;
        let points: Vec<(f64, f64, String)> = xs
            .iter()
            .enumerate()
            .map(|(i, x)| (*x, 100.0 + 10.0 * i as f64, String::new()))
            .collect();
        for rule in RULES {
            let c: Constraint = format!("cost{rule}").parse().unwrap();
            let base = dir.join("pareto");
            pareto(&base, "t", "task", &c, &points).unwrap();
            let svg = std::fs::read_to_string(base.with_extension("svg")).unwrap();
            let spans = shaded_spans(&svg, "x");
            assert!(!spans.is_empty(), "{rule}: nothing shaded");
            let markers = elements(&svg, "circle", &[("fill", "#0000FF")]);
            assert_eq!(markers.len(), xs.len(), "{rule}");
            let mut sides = [0, 0];
            for (marker, x) in markers.iter().zip(xs) {
                let cx: f64 = attribute(marker, "cx").unwrap().parse().unwrap();
                let shaded = spans.iter().any(|(a, b)| *a <= cx && cx <= *b);
                let met = c.kind.meets(x as f32);
                assert_eq!(shaded, met, "{rule}: the point at {x} (pixel {cx}) in {spans:?}");
                sides[usize::from(met)] += 1;
            }
            assert!(sides[0] > 0 && sides[1] > 0, "{rule}: {sides:?}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
