//! The documents of the paper's sweep (`attune experiment`, Exp. 1 and 2): `results.csv`,
//! `curves.csv`, the figures (reward accuracy, frozen against fine-tuned, induced trajectory
//! reward, the calibrated features' learning curves and slices) and `summary.md`.

use super::FigureError;
use crate::csv_document;
use crate::figures::colour::{BLUE, GREEN, GREY, ORANGE, PURPLE, RED};
use crate::figures::{Frame, Legend, PlotError, canvas, chart_on, drawing, legend};
use attune_learn::experiment::{ExperimentConfig, ExperimentResults, FeatureSet, Method, Metric, Variant};
use attune_sim::{Environment, visualisation_set};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

const COLOURS: [RGBColor; 6] = [RED, BLUE, GREEN, PURPLE, ORANGE, GREY];

/// Writes every figure into `out`.
/// Every figure of the sweep, into the folder `out`.
pub fn write_figures(r: &ExperimentResults, config: &ExperimentConfig, out: &Path) -> Result<(), FigureError> {
    reward_accuracy(r, config, &out.join("reward_accuracy.svg"), false)?;
    reward_accuracy(r, config, &out.join("frozen_vs_finetuned.svg"), true)?;
    trajectories(r, config, &out.join("trajectory_reward.svg"))?;
    curves(r, config, &out.join("calibrated_feature_curves.svg"))?;
    slices(r, &out.join("calibrated_feature_slices.svg"))?;
    Ok(())
}

/// The mean over seeds of one cell and its 95% interval (Student's t over seeds; the mean itself
/// for a single seed), as every plot draws it.
fn interval(
    r: &ExperimentResults,
    env: Environment,
    fs: FeatureSet,
    method: Method,
    variant: Variant,
    m: usize,
    metric: Metric,
) -> Option<(f64, f64, f64)> {
    let v = cell_values(r, env, fs, method, variant, m, metric);
    match v.len() {
        0 => None,
        1 => Some((v[0], v[0], v[0])),
        _ => attune_study::stats::mean_ci95(&v),
    }
}

fn reward_accuracy(
    r: &ExperimentResults,
    config: &ExperimentConfig,
    path: &Path,
    both_variants: bool,
) -> Result<(), PlotError> {
    let root = canvas(path, (1600, 1150))?;
    let cells = root.split_evenly((config.envs.len(), 4));
    let max_m = *config.m_rew.iter().max().unwrap_or(&50) as f64;
    for (row, env) in config.envs.iter().enumerate() {
        for (col, fs) in FeatureSet::EVERY.into_iter().enumerate() {
            let title = match fs {
                FeatureSet::All => format!("{}: all calibrated (Exp. 2)", env.title()),
                FeatureSet::Single(_) => format!("{}: {} (Exp. 1)", env.title(), fs.name(*env)),
            };
            let mut chart =
                chart_on(&cells[row * 4 + col], title, Frame { caption_px: 16, margin: 6, x_labels: 26, y_labels: 38 })
                    .build_cartesian_2d(0.0..max_m, 0.4..1.0)
                    .map_err(drawing)?;
            chart
                .configure_mesh()
                .x_desc("M_REW")
                .y_desc("reward accuracy")
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(drawing)?;
            for (k, &m) in config.methods.iter().enumerate() {
                let label = m.label();
                let variants =
                    if both_variants { vec![Variant::Frozen, Variant::FineTuned] } else { vec![m.reported_variant()] };
                for v in variants {
                    let with_ci: Vec<(f64, f64, f64, f64)> = config
                        .m_rew
                        .iter()
                        .filter_map(|&mr| {
                            interval(r, *env, fs, m, v, mr, Metric::RewardAccuracy).map(|c| (mr as f64, c.0, c.1, c.2))
                        })
                        .collect();
                    let pts: Vec<(f64, f64)> = with_ci.iter().map(|p| (p.0, p.1)).collect();
                    let colour = COLOURS[k % COLOURS.len()];
                    // the 95% interval over seeds as a band behind the line
                    let band: Vec<(f64, f64)> = with_ci
                        .iter()
                        .map(|p| (p.0, p.3.min(1.0)))
                        .chain(with_ci.iter().rev().map(|p| (p.0, p.2.max(0.4))))
                        .collect();
                    chart.draw_series(std::iter::once(Polygon::new(band, colour.mix(0.12)))).map_err(drawing)?;
                    let style = if v == Variant::Frozen && both_variants {
                        colour.mix(0.45).stroke_width(2)
                    } else {
                        colour.stroke_width(2)
                    };
                    let name = if both_variants { format!("{label}, {v}") } else { label.clone() };
                    let series = chart.draw_series(LineSeries::new(pts.clone(), style)).map_err(drawing)?;
                    if row == 0 && col == 0 {
                        series.label(name).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
                    }
                    chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled()))).map_err(drawing)?;
                }
            }
            if row == 0 && col == 0 {
                legend(&mut chart, SeriesLabelPosition::LowerRight, Legend::BOXED)?;
            }
        }
    }
    root.present().map_err(drawing)?;
    Ok(())
}

fn trajectories(r: &ExperimentResults, config: &ExperimentConfig, path: &Path) -> Result<(), PlotError> {
    let root = canvas(path, (1500, 420))?;
    let cells = root.split_evenly((1, config.envs.len()));
    let n_methods = config.methods.len();
    for (i, env) in config.envs.iter().enumerate() {
        let sets = FeatureSet::EVERY;
        let mut chart = chart_on(
            &cells[i],
            format!("{}: induced trajectory reward (M_REW = {})", env.title(), config.trajectory_m_rew),
            Frame::PANEL,
        )
        .build_cartesian_2d(0.0..sets.len() as f64, 0.0..1.35)
        .map_err(drawing)?;
        let labels: Vec<String> = sets.iter().map(|fs| fs.name(*env)).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(sets.len() * 2 + 1)
            .x_label_formatter(&move |x| {
                let k = (x - 0.5).round();
                if ((x - 0.5) - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < labels.len() {
                    labels[k as usize].clone()
                } else {
                    String::new()
                }
            })
            .y_desc("normalised GT reward of the top trajectory")
            .draw()
            .map_err(drawing)?;
        let w = 0.8 / n_methods as f64;
        for (k, &m) in config.methods.iter().enumerate() {
            let label = m.label();
            let colour = COLOURS[k % COLOURS.len()];
            let at: Vec<(f64, (f64, f64, f64))> = sets
                .iter()
                .enumerate()
                .filter_map(|(g, &fs)| {
                    interval(r, *env, fs, m, m.reported_variant(), config.trajectory_m_rew, Metric::TrajectoryReward)
                        .map(|c| (g as f64 + 0.1 + k as f64 * w, c))
                })
                .collect();
            let bars = at.iter().map(|&(x0, c)| Rectangle::new([(x0, 0.0), (x0 + w * 0.9, c.0)], colour.filled()));
            let s = chart.draw_series(bars).map_err(drawing)?;
            if i == 0 {
                s.label(label).legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
            }
            // the 95% interval over seeds as a whisker on each bar
            let whiskers = at.iter().map(|&(x0, c)| {
                let x = x0 + w * 0.45;
                PathElement::new(vec![(x, c.1), (x, c.2)], BLACK.stroke_width(1))
            });
            chart.draw_series(whiskers).map_err(drawing)?;
        }
        if i == 0 {
            legend(&mut chart, SeriesLabelPosition::LowerLeft, Legend::BOXED)?;
        }
    }
    root.present().map_err(drawing)?;
    Ok(())
}

fn curves(r: &ExperimentResults, config: &ExperimentConfig, path: &Path) -> Result<(), PlotError> {
    let root = canvas(path, (1500, 420))?;
    let cells = root.split_evenly((1, config.envs.len()));
    let max_m = *config.curve_m.iter().max().unwrap_or(&300) as f64;
    // Mean over seeds (0 where there is none).
    let mean = |env: Environment, f: attune_sim::BaseFeature, m: usize| {
        let v: Vec<f64> =
            r.curves.iter().filter(|c| c.env == env && c.feature == f && c.m == m).map(|c| c.mse).collect();
        attune_study::stats::mean_sd(&v).map_or(0.0, |s| s.0)
    };
    let top = r.curves.iter().map(|c| mean(c.env, c.feature, c.m)).fold(0.05, f64::max) * 1.1;
    for (i, env) in config.envs.iter().enumerate() {
        let mut chart = chart_on(
            &cells[i],
            format!("{}: calibrated feature MSE", env.title()),
            Frame { caption_px: 15, margin: 8, x_labels: 26, y_labels: 44 },
        )
        .build_cartesian_2d(0.0..max_m, 0.0..top)
        .map_err(drawing)?;
        chart.configure_mesh().x_desc("contextual feature queries").y_desc("test MSE").draw().map_err(drawing)?;
        for (k, &f) in env.features().iter().enumerate() {
            let pts: Vec<(f64, f64)> = config.curve_m.iter().map(|&m| (m as f64, mean(*env, f, m))).collect();
            let colour = COLOURS[k];
            // the 95% interval over seeds as a band
            let ci: Vec<(f64, f64, f64)> = config
                .curve_m
                .iter()
                .filter_map(|&m| {
                    let v: Vec<f64> = r
                        .curves
                        .iter()
                        .filter(|c| c.env == *env && c.feature == f && c.m == m)
                        .map(|c| c.mse)
                        .collect();
                    attune_study::stats::mean_ci95(&v).map(|c| (m as f64, c.1.max(0.0), c.2.min(top)))
                })
                .collect();
            let band: Vec<(f64, f64)> =
                ci.iter().map(|p| (p.0, p.2)).chain(ci.iter().rev().map(|p| (p.0, p.1))).collect();
            chart.draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15)))).map_err(drawing)?;
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(drawing)?
                .label(f.name())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled()))).map_err(drawing)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, Legend { opacity: 0.85, font: None })?;
    }
    root.present().map_err(drawing)?;
    Ok(())
}

/// Figure 2 as slices: learned calibrated value against the base feature at the lowest and the
/// highest discrete value of the feature's context element, with the ground truth.
fn slices(r: &ExperimentResults, path: &Path) -> Result<(), FigureError> {
    let envs: Vec<Environment> =
        Environment::ALL.into_iter().filter(|e| r.features.iter().any(|f| f.env == *e)).collect();
    let root = canvas(path, (1500, 380 * envs.len().max(1) as u32))?;
    let cells = root.split_evenly((envs.len().max(1), 3));
    for (row, env) in envs.iter().enumerate() {
        let poses = attune_sim::StateSet::sample(*env, 1500, 999, 1, |_| {})?;
        for cf in r.features.iter().filter(|f| f.env == *env) {
            let gt = env.ground_truth()[cf.feature];
            let element = gt.context();
            let values = element.discrete_values();
            // The lowest discrete value is 0, where several ground truths switch to their c = 0
            // special case; models trained on continuous contexts see its limit, so the
            // second-lowest value is the informative low end.
            let (lo, hi) = (values[1], values[values.len() - 1]);
            let mut chart = chart_on(
                &cells[row * 3 + cf.feature],
                format!("{}: {} by {} (seed 0, M = 100)", env.title(), gt.name(), element.name()),
                Frame::PANEL,
            )
            .build_cartesian_2d(0.0..1.0, -0.1..1.1)
            .map_err(drawing)?;
            chart
                .configure_mesh()
                .x_desc(format!("normalised {}", gt.name()))
                .y_desc("calibrated value")
                .draw()
                .map_err(drawing)?;
            for (c, colour, name) in [(lo, BLUE, "low"), (hi, RED, "highest")] {
                let states = visualisation_set(*env, &poses.states, element, c).unwrap_or_default();
                let learned = cf.evaluate(&states);
                let pts: Vec<(f64, f64)> = states
                    .iter()
                    .zip(&learned)
                    .map(|(s, &v)| (cf.inputs.normalization.normalized(s)[cf.feature], v as f64))
                    .collect();
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 1, colour.mix(0.5).filled())))
                    .map_err(drawing)?
                    .label(format!("learned, {name} {} ({c:.2})", element.name()))
                    .legend(move |(x, y)| Circle::new((x + 6, y), 3, colour.filled()));
                let line: Vec<(f64, f64)> = (0..=100).map(|k| k as f64 / 100.0).map(|p| (p, gt.value(p, c))).collect();
                chart.draw_series(LineSeries::new(line, colour.stroke_width(2))).map_err(drawing)?;
            }
            legend(&mut chart, SeriesLabelPosition::LowerRight, Legend::BOXED)?;
        }
    }
    root.present().map_err(drawing)?;
    Ok(())
}

/// `results.csv`: every result row of the sweep.
pub fn results_csv(r: &ExperimentResults) -> Result<String, crate::RowError> {
    let header = ["env", "experiment", "feature_set", "method", "variant", "seed", "m_rew", "metric", "value"];
    csv_document(
        &header,
        r.rows.iter().map(|row| {
            vec![
                row.env.to_string(),
                row.experiment.to_string(),
                row.feature_set.name(row.env),
                row.method.to_string(),
                row.variant.to_string(),
                row.seed.to_string(),
                row.m_rew.to_string(),
                row.metric.to_string(),
                row.value.to_string(),
            ]
        }),
    )
}

/// `curves.csv`: the calibrated features' learning curves.
pub fn curves_csv(r: &ExperimentResults) -> Result<String, crate::RowError> {
    csv_document(
        &["env", "feature", "seed", "m", "mse"],
        r.curves.iter().map(|c| {
            vec![c.env.to_string(), c.feature.to_string(), c.seed.to_string(), c.m.to_string(), c.mse.to_string()]
        }),
    )
}

/// The values over seeds of one cell, in the rows' order.
pub fn cell_values(
    r: &ExperimentResults,
    env: Environment,
    fs: FeatureSet,
    method: Method,
    variant: Variant,
    m: usize,
    metric: Metric,
) -> Vec<f64> {
    r.rows
        .iter()
        .filter(|x| {
            x.env == env
                && x.feature_set == fs
                && x.method == method
                && x.variant == variant
                && x.m_rew == m
                && x.metric == metric
        })
        .map(|x| x.value)
        .collect()
}

/// Mean and standard error over seeds of one cell.
pub fn cell(
    r: &ExperimentResults,
    env: Environment,
    fs: FeatureSet,
    method: Method,
    variant: Variant,
    m: usize,
    metric: Metric,
) -> Option<(f64, f64)> {
    let v = cell_values(r, env, fs, method, variant, m, metric);
    let (mean, sd) = attune_study::stats::mean_sd(&v)?;
    Some((mean, sd / (v.len() as f64).sqrt()))
}

/// The query-savings table: per cell, the reward queries calibrated features (frozen) need to
/// reach the accuracy the best baseline (fine-tuned) has at the largest budget, interpolated
/// linearly over the budgets measured, and the largest budget over that.
fn savings(s: &mut String, r: &ExperimentResults, config: &ExperimentConfig) {
    let Some(&top) = config.m_rew.iter().max() else { return };
    let methods = &config.methods;
    let _ = writeln!(
        s,
        "Query savings: the reward queries Calibrated Features need to reach the best baseline's accuracy at \
         M_REW = {top} (interpolated between the budgets measured), and {top} over that:\n"
    );
    let _ = writeln!(s, "| env | feature set | best baseline at {top} | Calibrated Features reach it at | savings |");
    let _ = writeln!(s, "|---|---|---|---|---|");
    for &env in &config.envs {
        for fs in FeatureSet::EVERY {
            let best = methods[1..]
                .iter()
                .filter_map(|&b| {
                    cell(r, env, fs, b, b.reported_variant(), top, Metric::RewardAccuracy).map(|c| (b, c.0))
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let curve: Vec<(usize, f64)> = config
                .m_rew
                .iter()
                .filter_map(|&m| {
                    cell(r, env, fs, methods[0], Variant::Frozen, m, Metric::RewardAccuracy).map(|c| (m, c.0))
                })
                .collect();
            let Some((baseline, target)) = best else { continue };
            let (at, factor) = match attune_learn::queries_to_reach(&curve, target) {
                Some(m) if m > 0.0 => (format!("{m:.1}"), format!("{:.1}x", top as f64 / m)),
                Some(_) => ("0".into(), "-".into()),
                None => (format!("not within {top}"), "< 1x".to_string()),
            };
            let _ = writeln!(s, "| {} | {} | {target:.3} ({baseline}) | {at} | {factor} |", env.title(), fs.name(env));
        }
    }
    let _ = writeln!(s);
}

/// `summary.md`, for the command run with `(out, seeds, rationality)`.
pub fn summary(r: &ExperimentResults, config: &ExperimentConfig, command: (&Path, u64, &str), took: &str) -> String {
    let (out, seeds, rationality) = command;
    let mut s = String::new();
    let _ = writeln!(s, "# Simulated experiments: summary\n");
    let _ = writeln!(
        s,
        "`attune experiment --out {} --seeds {} --rationality {}`: {} environments x {} seeds, M_REW {:?}, {} test rewards, {} test pairs; {took}.\n",
        out.display(),
        seeds,
        rationality,
        config.envs.len(),
        config.seeds.len(),
        config.m_rew,
        config.test_rewards,
        config.eval_pairs,
    );
    let methods = &config.methods;
    let labels: Vec<String> = methods.iter().map(|m| m.label()).collect();
    let _ = writeln!(
        s,
        "Reward accuracy (mean over seeds; ours frozen, baselines fine-tuned), and the gap to the best baseline:\n"
    );
    let _ = writeln!(s, "| env | feature set | M_REW | Calibrated Features | best baseline | gap |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    let mut wins = 0;
    let mut cells = 0;
    for &env in &config.envs {
        for fs in FeatureSet::EVERY {
            for m in [5usize, 10, 50] {
                let ours = cell(r, env, fs, methods[0], Variant::Frozen, m, Metric::RewardAccuracy);
                let best = methods[1..]
                    .iter()
                    .filter_map(|&b| {
                        cell(r, env, fs, b, b.reported_variant(), m, Metric::RewardAccuracy).map(|c| (b, c.0))
                    })
                    .max_by(|a, b| a.1.total_cmp(&b.1));
                if let (Some((o, _)), Some((name, b))) = (ours, best) {
                    if m != 50 {
                        cells += 1;
                        if o > b {
                            wins += 1;
                        }
                    }
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} | {:.3} | {:.3} ({}) | {:+.3} |",
                        env.title(),
                        fs.name(env),
                        m,
                        o,
                        b,
                        name,
                        o - b
                    );
                }
            }
        }
    }
    let _ =
        writeln!(s, "\nCalibrated features beat the best baseline in {wins} of {cells} cells at M_REW = 5 and 10.\n");
    savings(&mut s, r, config);
    let _ = writeln!(
        s,
        "Induced-trajectory reward at M_REW = {} (normalised within each set, 1 = best trajectory):\n",
        config.trajectory_m_rew
    );
    let _ = writeln!(s, "| env | feature set | {} |", labels.join(" | "));
    let _ = writeln!(s, "|---|---|{}", "---|".repeat(methods.len()));
    for &env in &config.envs {
        for fs in FeatureSet::EVERY {
            let vals: Vec<String> = methods
                .iter()
                .map(|&m| {
                    cell(r, env, fs, m, m.reported_variant(), config.trajectory_m_rew, Metric::TrajectoryReward)
                        .map(|c| format!("{:.3}", c.0))
                        .unwrap_or_else(|| "-".into())
                })
                .collect();
            let _ = writeln!(s, "| {} | {} | {} |", env.title(), fs.name(env), vals.join(" | "));
        }
    }
    s
}
