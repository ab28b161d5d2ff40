//! `attune experiment --selection uniform,...`: calibrated-feature learning curves under each
//! query selection strategy (`curves.csv`, one `curves-RATIONALITY.svg` each), the reward
//! accuracy of 50 active against 100 uniform queries (`rewards.csv`) and `summary.md` with the
//! queries each strategy needs to reach uniform's 100-query MSE.

use anyhow::Context;
use attune_learn::queries_to_reach;
use attune_learn::selection::Strategy;
use attune_learn::selection::experiment::{self, SelectionCurvePoint, SelectionResults, SelectionSweep};
use attune_report::csv_document;
use attune_report::figures::colour::{BLUE, GREEN, GREY, RED};
use attune_report::figures::drawing;
use attune_sim::{BaseFeature, Environment, Rationality};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// What `attune experiment` was given for a selection sweep.
pub struct SelectionArgs<'a> {
    pub out: &'a Path,
    pub strategies: Vec<Strategy>,
    pub rationalities: Vec<Rationality>,
    pub seeds: u64,
    pub smoke: bool,
    pub threads: usize,
}

pub fn run(args: SelectionArgs) -> anyhow::Result<()> {
    if !args.strategies.contains(&Strategy::Uniform) {
        anyhow::bail!("--selection: include `uniform`, the baseline every strategy is measured against");
    }
    let mut sweep = if args.smoke {
        SelectionSweep::smoke(args.strategies.clone(), args.rationalities.clone(), args.threads)
    } else {
        SelectionSweep::full(args.strategies.clone(), args.rationalities.clone(), args.threads)
    };
    if !args.smoke {
        sweep.seeds = (0..args.seeds).collect();
    }
    std::fs::create_dir_all(args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let bar = super::progress_bar(sweep.progress_units() as u64, "selection curves (state sets, then curves)");
    let start = std::time::Instant::now();
    let results = experiment::run(&sweep, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let took = format!("{:.0} s on {} threads", start.elapsed().as_secs_f64(), args.threads);
    let curves = csv_document(
        &["rationality", "env", "feature", "selection", "seed", "m", "mse"],
        results.curves.iter().map(|p| {
            vec![
                p.rationality.clone(),
                p.env.name().to_string(),
                p.feature.name().to_string(),
                p.selection.name().to_string(),
                p.seed.to_string(),
                p.m.to_string(),
                p.mse.to_string(),
            ]
        }),
    );
    super::write_atomically(&args.out.join("curves.csv"), curves.as_bytes())?;
    let rewards = csv_document(
        &["rationality", "env", "feature", "selection", "queries", "seed", "m_rew", "accuracy"],
        results.rewards.iter().map(|p| {
            vec![
                p.rationality.clone(),
                p.env.name().to_string(),
                p.feature.name().to_string(),
                p.selection.name().to_string(),
                p.queries.to_string(),
                p.seed.to_string(),
                p.m_rew.to_string(),
                p.accuracy.to_string(),
            ]
        }),
    );
    super::write_atomically(&args.out.join("rewards.csv"), rewards.as_bytes())?;
    for &r in &sweep.rationalities {
        let label = experiment::rationality_label(r);
        plot(&results, &sweep, &label, &args.out.join(format!("curves-{label}.svg")))?;
    }
    let command = format!(
        "attune experiment --selection {} --rationality {} --seeds {} --out {}{}",
        args.strategies.iter().map(|s| s.name()).collect::<Vec<_>>().join(","),
        sweep.rationalities.iter().map(|&r| experiment::rationality_label(r)).collect::<Vec<_>>().join(","),
        sweep.seeds.len(),
        args.out.display(),
        if args.smoke { " --smoke" } else { "" }
    );
    super::write_atomically(&args.out.join("summary.md"), summary(&results, &sweep, &command, &took).as_bytes())?;
    eprintln!(
        "wrote curves.csv, rewards.csv, {} plot(s) and summary.md to {} ({took})",
        sweep.rationalities.len(),
        args.out.display()
    );
    Ok(())
}

/// Mean and standard deviation over seeds of one curve point.
fn mean_sd(
    points: &[SelectionCurvePoint],
    rationality: &str,
    env: Environment,
    feature: BaseFeature,
    s: Strategy,
    m: usize,
) -> Option<(f64, f64)> {
    let v: Vec<f64> = points
        .iter()
        .filter(|p| {
            p.rationality == rationality && p.env == env && p.feature == feature && p.selection == s && p.m == m
        })
        .map(|p| p.mse)
        .collect();
    if v.is_empty() {
        return None;
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
    Some((mean, sd))
}

/// The mean curve of one strategy: (M, mean MSE) for every M.
fn mean_curve(
    results: &SelectionResults,
    sweep: &SelectionSweep,
    rationality: &str,
    env: Environment,
    feature: BaseFeature,
    s: Strategy,
) -> Vec<(usize, f64)> {
    sweep
        .m
        .iter()
        .filter_map(|&m| mean_sd(&results.curves, rationality, env, feature, s, m).map(|(v, _)| (m, v)))
        .collect()
}

/// The summary: per rationality, each feature's uniform MSE at 100 queries and the queries each
/// strategy needs to reach it (interpolated on the mean curve; `>300` if it never does), then the
/// reward accuracies.
pub fn summary(results: &SelectionResults, sweep: &SelectionSweep, command: &str, took: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Active selection of contextual feature queries\n\n`{command}` ({took}).\n");
    let active: Vec<Strategy> = sweep.strategies.iter().copied().filter(|&k| k != Strategy::Uniform).collect();
    let reference = 100.min(sweep.m.iter().copied().max().unwrap_or(100));
    for &r in &sweep.rationalities {
        let label = experiment::rationality_label(r);
        let _ = writeln!(s, "## Queries to reach uniform's {reference}-query MSE ({label})\n");
        let head: Vec<String> = active.iter().map(|k| format!("{k} queries")).collect();
        let _ = writeln!(s, "| env | feature | uniform MSE at {reference} | {} |", head.join(" | "));
        let _ = writeln!(s, "|---|---|---|{}", "---|".repeat(active.len()));
        for &env in &sweep.envs {
            for &feature in &env.features() {
                let Some((target, _)) = mean_sd(&results.curves, &label, env, feature, Strategy::Uniform, reference)
                else {
                    continue;
                };
                let cells: Vec<String> = active
                    .iter()
                    .map(|&k| {
                        // MSE falls where accuracy rises: the first crossing of the negated curve.
                        let curve: Vec<(usize, f64)> = mean_curve(results, sweep, &label, env, feature, k)
                            .into_iter()
                            .map(|(m, v)| (m, -v))
                            .collect();
                        match queries_to_reach(&curve, -target) {
                            Some(q) => format!("{q:.0}"),
                            None => format!(">{}", sweep.m.iter().max().unwrap_or(&0)),
                        }
                    })
                    .collect();
                let _ = writeln!(s, "| {} | {} | {target:.4} | {} |", env.name(), feature.name(), cells.join(" | "));
            }
        }
        let _ = writeln!(s);
    }
    let (few, many) = sweep.reward_features;
    for &r in &sweep.rationalities {
        let label = experiment::rationality_label(r);
        let _ = writeln!(s, "## Reward accuracy: {few} active against {many} uniform queries ({label})\n");
        let mut head = vec![format!("uniform {many}")];
        head.extend(active.iter().map(|k| format!("{k} {few}")));
        let _ = writeln!(s, "| env | feature | M_REW | {} |", head.join(" | "));
        let _ = writeln!(s, "|---|---|---|{}", "---|".repeat(head.len()));
        for &env in &sweep.envs {
            for &feature in &env.features() {
                for &m_rew in &sweep.m_rew {
                    let cell = |k: Strategy| {
                        let v: Vec<f64> = results
                            .rewards
                            .iter()
                            .filter(|p| {
                                p.rationality == label
                                    && p.env == env
                                    && p.feature == feature
                                    && p.selection == k
                                    && p.m_rew == m_rew
                            })
                            .map(|p| p.accuracy)
                            .collect();
                        if v.is_empty() {
                            "-".to_string()
                        } else {
                            format!("{:.3}", v.iter().sum::<f64>() / v.len() as f64)
                        }
                    };
                    let mut cells = vec![cell(Strategy::Uniform)];
                    cells.extend(active.iter().map(|&k| cell(k)));
                    let _ = writeln!(s, "| {} | {} | {m_rew} | {} |", env.name(), feature.name(), cells.join(" | "));
                }
            }
        }
        let _ = writeln!(s);
    }
    s
}

/// Uniform in grey, then the active strategies.
const COLOURS: [RGBColor; 4] = [GREY, RED, BLUE, GREEN];

/// One row per environment, one panel per feature, one line per strategy with the seeds'
/// standard deviation as error bars.
fn plot(results: &SelectionResults, sweep: &SelectionSweep, rationality: &str, path: &Path) -> anyhow::Result<()> {
    let rows = sweep.envs.len();
    let root = SVGBackend::new(path, (3 * 280, 250 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(drawing)?;
    let cells = root.split_evenly((rows, 3));
    let max_m = sweep.m.iter().copied().max().unwrap_or(300) as f64;
    for (row, &env) in sweep.envs.iter().enumerate() {
        for (col, feature) in env.features().into_iter().enumerate() {
            let top = results
                .curves
                .iter()
                .filter(|p| p.rationality == rationality && p.env == env && p.feature == feature)
                .map(|p| p.mse)
                .fold(0.02, f64::max);
            let mut chart = ChartBuilder::on(&cells[row * 3 + col])
                .caption(format!("{}: {} ({rationality})", env.title(), feature.name()), ("sans-serif", 13))
                .margin(6)
                .x_label_area_size(24)
                .y_label_area_size(44)
                .build_cartesian_2d(0.0..max_m * 1.03, 0.0..top * 1.05)
                .map_err(drawing)?;
            chart
                .configure_mesh()
                .x_desc("queries")
                .y_desc("test MSE")
                .x_label_formatter(&|x| format!("{x:.0}"))
                .label_style(("sans-serif", 10))
                .draw()
                .map_err(drawing)?;
            for (k, &strategy) in sweep.strategies.iter().enumerate() {
                let colour = COLOURS[k % COLOURS.len()];
                let stats: Vec<(f64, f64, f64)> = sweep
                    .m
                    .iter()
                    .filter_map(|&m| {
                        mean_sd(&results.curves, rationality, env, feature, strategy, m)
                            .map(|(v, sd)| (m as f64, v, sd))
                    })
                    .collect();
                let line: Vec<(f64, f64)> = stats.iter().map(|&(m, v, _)| (m, v)).collect();
                chart
                    .draw_series(LineSeries::new(line, colour.stroke_width(2)))
                    .map_err(drawing)?
                    .label(strategy.name())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
                chart
                    .draw_series(
                        stats
                            .iter()
                            .map(|&(m, v, sd)| ErrorBar::new_vertical(m, v - sd, v, v + sd, colour.stroke_width(1), 5)),
                    )
                    .map_err(drawing)?;
            }
            if col == 0 {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperRight)
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 10))
                    .draw()
                    .map_err(drawing)?;
            }
        }
    }
    root.present().map_err(drawing)?;
    Ok(())
}
