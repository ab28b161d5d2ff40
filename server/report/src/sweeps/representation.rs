//! The documents of the representation sweep (`attune experiment representation`, Appendix
//! C.1.1 and C.2): `representation.csv`, `representation.svg` (each calibrated feature's test MSE
//! and each baseline's training-reward accuracy against its queries, per epsilon) and
//! `summary.md`.

use crate::csv_document;
use crate::figures::colour::{BLUE, GREEN, GREY, RED};
use crate::figures::{Frame, Legend, PlotError, canvas, chart_on, drawing, legend};
use attune_learn::representation::{Representation, RepresentationConfig, RepresentationPoint};
use attune_sim::Environment;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// `representation.csv`: every point of every representation's curve.
pub fn points_csv(points: &[RepresentationPoint]) -> Result<String, crate::RowError> {
    csv_document(
        &["env", "epsilon", "representation", "metric", "seed", "m", "value"],
        points.iter().map(|p| {
            vec![
                p.env.name().to_string(),
                p.epsilon.to_string(),
                p.representation.label(),
                p.representation.metric().to_string(),
                p.seed.to_string(),
                p.m.to_string(),
                p.value.to_string(),
            ]
        }),
    )
}

/// The representations of a sweep, in plot order: each environment's three calibrated
/// features, then the baselines.
fn representations(config: &RepresentationConfig, env: Environment) -> Vec<Representation> {
    env.features()
        .iter()
        .map(|&f| Representation::CalibratedFeature(f))
        .chain(config.baselines.iter().map(|&b| Representation::Baseline(b)))
        .collect()
}

/// The values over seeds of one curve point.
fn seed_values(
    points: &[RepresentationPoint],
    env: Environment,
    r: Representation,
    epsilon: f64,
    m: usize,
) -> Vec<f64> {
    points
        .iter()
        .filter(|p| p.env == env && p.representation == r && p.epsilon == epsilon && p.m == m)
        .map(|p| p.value)
        .collect()
}

/// Mean and standard deviation over seeds of one curve point.
fn mean_sd(
    points: &[RepresentationPoint],
    env: Environment,
    r: Representation,
    epsilon: f64,
    m: usize,
) -> Option<(f64, f64)> {
    attune_study::stats::mean_sd(&seed_values(points, env, r, epsilon, m))
}

/// The mean over seeds of one curve point and its 95% interval (Student's t over seeds).
fn mean_ci95(
    points: &[RepresentationPoint],
    env: Environment,
    r: Representation,
    epsilon: f64,
    m: usize,
) -> Option<(f64, f64, f64)> {
    attune_study::stats::mean_ci95(&seed_values(points, env, r, epsilon, m))
}

/// `summary.md`: each representation's value at each budget, per environment and epsilon.
pub fn summary(points: &[RepresentationPoint], config: &RepresentationConfig, command: &str, took: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Representation-learning curves\n\n`{command}`: {took}.\n");
    let _ = writeln!(
        s,
        "Mean over {} seeds. Calibrated features: test MSE against the ground truth (lower is better); \
         baselines: reward accuracy of the pre-training heads on their own training rewards, all three features \
         contextually affected (higher is better). M is queries per calibrated feature, and in all for a baseline.\n",
        config.seeds.len()
    );
    let header: Vec<String> = config.m.iter().map(|m| format!("M = {m}")).collect();
    let _ = writeln!(s, "| env | representation | epsilon | {} |", header.join(" | "));
    let _ = writeln!(s, "|---|---|---|{}", "---|".repeat(config.m.len()));
    for &env in &config.envs {
        for r in representations(config, env) {
            for &e in &config.epsilons {
                let cells: Vec<String> = config
                    .m
                    .iter()
                    .map(|&m| mean_sd(points, env, r, e, m).map_or("".into(), |(v, _)| format!("{v:.3}")))
                    .collect();
                let _ = writeln!(s, "| {} | {} | {e} | {} |", env.name(), r.label(), cells.join(" | "));
            }
        }
    }
    s
}

const COLOURS: [RGBColor; 4] = [RED, BLUE, GREEN, GREY];

/// One row per environment, one panel per representation, one line per epsilon with the 95%
/// interval over seeds as error bars.
/// `representation.svg`: per environment, one panel per representation, one line per epsilon.
pub fn plot(points: &[RepresentationPoint], config: &RepresentationConfig, path: &Path) -> Result<(), PlotError> {
    let columns = 3 + config.baselines.len();
    let rows = config.envs.len();
    let root = canvas(path, (260 * columns as u32, 250 * rows as u32))?;
    let cells = root.split_evenly((rows, columns));
    let max_m = config.m.iter().copied().max().unwrap_or(300) as f64;
    for (row, &env) in config.envs.iter().enumerate() {
        for (col, r) in representations(config, env).into_iter().enumerate() {
            let (y_range, y_desc) = match r {
                Representation::CalibratedFeature(_) => {
                    let top = points
                        .iter()
                        .filter(|p| p.env == env && p.representation == r)
                        .map(|p| p.value)
                        .fold(0.02, f64::max);
                    (0.0..top * 1.1, "test MSE")
                }
                Representation::Baseline(_) => (0.4..1.0, "training-reward accuracy"),
            };
            let mut chart = chart_on(
                &cells[row * columns + col],
                format!("{}: {}", env.title(), r.label()),
                Frame { caption_px: 13, margin: 6, x_labels: 24, y_labels: 40 },
            )
            .build_cartesian_2d(0.0..max_m * 1.03, y_range)
            .map_err(drawing)?;
            chart
                .configure_mesh()
                .x_desc("queries")
                .y_desc(y_desc)
                .x_label_formatter(&|x| format!("{x:.0}"))
                .label_style(("sans-serif", 10))
                .draw()
                .map_err(drawing)?;
            for (k, &epsilon) in config.epsilons.iter().enumerate() {
                let colour = COLOURS[k % COLOURS.len()];
                let stats: Vec<(f64, f64, f64, f64)> = config
                    .m
                    .iter()
                    .filter_map(|&m| mean_ci95(points, env, r, epsilon, m).map(|(v, lo, hi)| (m as f64, v, lo, hi)))
                    .collect();
                let line: Vec<(f64, f64)> = stats.iter().map(|&(m, v, _, _)| (m, v)).collect();
                chart
                    .draw_series(LineSeries::new(line, colour.stroke_width(2)))
                    .map_err(drawing)?
                    .label(format!("epsilon {epsilon}"))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
                chart
                    .draw_series(
                        stats
                            .iter()
                            .map(|&(m, v, lo, hi)| ErrorBar::new_vertical(m, lo, v, hi, colour.stroke_width(1), 5)),
                    )
                    .map_err(drawing)?;
            }
            if col == 0 || config.epsilons.len() > 1 {
                // out of the curves' way: MSE falls from the upper left, accuracy rises to the upper right
                let corner = match r {
                    Representation::CalibratedFeature(_) => SeriesLabelPosition::UpperRight,
                    Representation::Baseline(_) => SeriesLabelPosition::LowerRight,
                };
                legend(&mut chart, corner, Legend { opacity: 0.85, font: Some(10) })?;
            }
        }
    }
    root.present().map_err(drawing)?;
    Ok(())
}
