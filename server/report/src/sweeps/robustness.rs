//! The documents of the robustness sweep (`attune experiment robustness`): `results.csv`, the
//! gaps figure (`robustness.svg`), every comparison (`comparisons.svg`) and `summary.md` with 95%
//! intervals over seeds.

use crate::csv_document;
use crate::figures::colour::{BLUE, GREEN, GREY, ORANGE, PURPLE, RED};
use crate::figures::{Frame, Legend, PlotError, canvas, chart_on, drawing, legend};
use attune_learn::robustness::{Arm, RobustnessConfig, RobustnessRow, Scenario};
use attune_sim::{Environment, Rationality};
use attune_study::stats::mean_ci95;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// What the summary says of the command that made it.
#[derive(Clone, Copy, Debug)]
pub struct Invocation<'a> {
    /// The output folder.
    pub out: &'a Path,
    /// Seeds 0..N.
    pub seeds: u64,
    /// A smoke run.
    pub smoke: bool,
    /// The simulated human's rationality.
    pub rationality: Rationality,
}

/// `results.csv`: every row of the sweep.
pub fn results_csv(rows: &[RobustnessRow]) -> Result<String, crate::RowError> {
    csv_document(
        &["scenario", "env", "arm", "seed", "m_rew", "reward_accuracy"],
        rows.iter().map(|r| {
            vec![
                r.scenario.to_string(),
                r.env.to_string(),
                r.arm.to_string(),
                r.seed.to_string(),
                r.m_rew.to_string(),
                r.reward_accuracy.to_string(),
            ]
        }),
    )
}

/// The rows, looked up by (scenario, environment, arm, budget): per-seed values in seed order.
pub struct Cells<'a> {
    rows: &'a [RobustnessRow],
}

impl<'a> Cells<'a> {
    /// The rows to look up.
    pub fn new(rows: &'a [RobustnessRow]) -> Cells<'a> {
        Cells { rows }
    }

    fn seeds(&self, s: Scenario, env: Environment, arm: Arm, m: usize) -> Vec<(u64, f64)> {
        let mut v: Vec<(u64, f64)> = self
            .rows
            .iter()
            .filter(|r| r.scenario == s && r.env == env && r.arm == arm && r.m_rew == m)
            .map(|r| (r.seed, r.reward_accuracy))
            .collect();
        v.sort_by_key(|p| p.0);
        v
    }

    fn mean(&self, s: Scenario, env: Environment, arm: Arm, m: usize) -> Option<f64> {
        let v = self.seeds(s, env, arm, m);
        (!v.is_empty()).then(|| v.iter().map(|p| p.1).sum::<f64>() / v.len() as f64)
    }

    /// The baseline with the highest mean over seeds, and that mean.
    fn best_baseline(&self, s: Scenario, env: Environment, m: usize, config: &RobustnessConfig) -> Option<(Arm, f64)> {
        s.arms(&config.baselines)
            .into_iter()
            .filter(|a| a.is_baseline())
            .filter_map(|a| self.mean(s, env, a, m).map(|v| (a, v)))
            .max_by(|x, y| x.1.total_cmp(&y.1))
    }

    /// Per seed, calibrated features minus `other`, for seeds both have.
    fn gaps(&self, s: Scenario, env: Environment, other: Arm, m: usize) -> Vec<f64> {
        let theirs = self.seeds(s, env, other, m);
        self.seeds(s, env, Arm::Calibrated, m)
            .into_iter()
            .filter_map(|(seed, v)| theirs.iter().find(|t| t.0 == seed).map(|t| v - t.1))
            .collect()
    }
}

fn interval(values: &[f64]) -> String {
    match mean_ci95(values) {
        Some((m, lo, hi)) => format!("{m:.3} [{lo:.3}, {hi:.3}]"),
        None => "-".into(),
    }
}

fn signed_interval(values: &[f64]) -> String {
    match mean_ci95(values) {
        Some((m, lo, hi)) => format!("{m:+.3} [{lo:+.3}, {hi:+.3}]"),
        None => "-".into(),
    }
}

fn values(v: Vec<(u64, f64)>) -> Vec<f64> {
    v.into_iter().map(|p| p.1).collect()
}

fn grid(config: &RobustnessConfig, s: Scenario) -> &[usize] {
    if s == Scenario::Paper { &config.paper_m_rew } else { &config.m_rew }
}

/// `summary.md`: per scenario and environment, the method's gaps to the best baseline.
pub fn summary(cells: &Cells, config: &RobustnessConfig, args: &Invocation, took: &str) -> String {
    let mut out = String::new();
    let human = match args.rationality {
        Rationality::Perfect => "perfect".to_string(),
        Rationality::BradleyTerry { beta } => format!("Bradley-Terry beta {beta}"),
    };
    let _ = writeln!(
        out,
        "# Robustness of calibrated features\n\n`attune experiment robustness --out {} --seeds {}{}`: {} seeds, human {human}, {took}.\n\
         Reward accuracy, mean over seeds with its 95% interval (Student's t over seeds). The gap is \
         calibrated features minus the best baseline (the baseline with the highest mean in that cell), \
         per seed.\n",
        args.out.display(),
        args.seeds,
        if args.smoke { " --smoke" } else { "" },
        config.seeds.len(),
    );
    let _ = writeln!(out, "<!-- gaps: {}/results.csv -->", args.out.display());
    let _ = writeln!(
        out,
        "| scenario | env | M_REW | Calibrated Features | best baseline | gap | Base features | Ground-truth features |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
    for &s in &config.scenarios {
        for &env in &config.envs {
            for &m in &config.m_rew {
                let Some((best, _)) = cells.best_baseline(s, env, m, config) else { continue };
                let _ = writeln!(
                    out,
                    "| {s} | {env} | {m} | {} | {best} | {} | {} | {} |",
                    interval(&values(cells.seeds(s, env, Arm::Calibrated, m))),
                    signed_interval(&cells.gaps(s, env, best, m)),
                    interval(&values(cells.seeds(s, env, Arm::BaseFeatures, m))),
                    interval(&values(cells.seeds(s, env, Arm::GroundTruthFeatures, m))),
                );
            }
        }
    }
    let _ = writeln!(out, "<!-- /gaps -->\n");
    if config.scenarios.contains(&Scenario::Paper) {
        let s = Scenario::Paper;
        let arms = s.arms(&config.baselines);
        let _ = writeln!(
            out,
            "## The paper's scenario, every comparison\n\n<!-- comparisons: {}/results.csv -->",
            args.out.display()
        );
        let _ = write!(out, "| env | arm |");
        for m in grid(config, s) {
            let _ = write!(out, " {m} |");
        }
        let _ = write!(out, "\n|---|---|");
        for _ in grid(config, s) {
            let _ = write!(out, "---|");
        }
        let _ = writeln!(out);
        for &env in &config.envs {
            for &arm in &arms {
                let _ = write!(out, "| {env} | {arm} |");
                for &m in grid(config, s) {
                    let _ = write!(out, " {} |", interval(&values(cells.seeds(s, env, arm, m))));
                }
                let _ = writeln!(out);
            }
        }
        let _ = writeln!(out, "<!-- /comparisons -->\n");
        let _ = writeln!(
            out,
            "## Query savings on the longer grid\n\nThe reward queries the best baseline (the best mean at each budget) needs to reach \
             the calibrated features' mean accuracy at M_REW = m, interpolated on the grid, over m.\n\n<!-- savings: {}/results.csv -->",
            args.out.display()
        );
        let _ = writeln!(out, "| env | m | Calibrated Features at m | best baseline reaches it at | savings |");
        let _ = writeln!(out, "|---|---|---|---|---|");
        for &env in &config.envs {
            for &(m, at, factor) in &savings(cells, config, env) {
                let ours = cells.mean(s, env, Arm::Calibrated, m).unwrap_or(f64::NAN);
                let (at, factor) = match at {
                    Some(q) => (format!("{q:.1}"), format!("{factor:.1}x")),
                    None => (format!("> {}", grid(config, s).last().copied().unwrap_or(0)), format!("> {factor:.1}x")),
                };
                let _ = writeln!(out, "| {env} | {m} | {ours:.3} | {at} | {factor} |");
            }
        }
        let _ = writeln!(out, "<!-- /savings -->");
    }
    out
}

/// Per budget m of the paper's grid up to a quarter of its largest: where the best-baseline
/// envelope reaches the calibrated mean at m (`None`: not within the grid), and the factor
/// (a lower bound when not reached).
fn savings(cells: &Cells, config: &RobustnessConfig, env: Environment) -> Vec<(usize, Option<f64>, f64)> {
    let s = Scenario::Paper;
    let g = grid(config, s);
    let top = g.last().copied().unwrap_or(0);
    let envelope: Vec<(usize, f64)> =
        g.iter().filter_map(|&m| cells.best_baseline(s, env, m, config).map(|b| (m, b.1))).collect();
    g.iter()
        .filter(|&&m| m > 0 && 4 * m <= top)
        .filter_map(|&m| {
            let ours = cells.mean(s, env, Arm::Calibrated, m)?;
            Some(match attune_learn::queries_to_reach(&envelope, ours) {
                Some(q) => (m, Some(q), q / m as f64),
                None => (m, None, top as f64 / m as f64),
            })
        })
        .collect()
}

/// One colour per arm of the paper's scenario (ten).
const COLOURS: [RGBColor; 10] = [
    RED,
    GREY,
    BLACK,
    BLUE,
    GREEN,
    PURPLE,
    ORANGE,
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Per scenario and environment, the gap over the best baseline against M_REW, with its 95%
/// interval as bars and zero marked.
/// `robustness.svg`: per scenario and environment, the gap to the best baseline by M_REW.
pub fn gaps_plot(cells: &Cells, config: &RobustnessConfig, path: &Path) -> Result<(), PlotError> {
    let rows = config.scenarios.len().max(1);
    let root = canvas(path, (1200, 230 * rows as u32))?;
    let panes = root.split_evenly((rows, config.envs.len().max(1)));
    let max_m = config.m_rew.iter().copied().max().unwrap_or(50) as f64;
    for (r, &s) in config.scenarios.iter().enumerate() {
        for (c, &env) in config.envs.iter().enumerate() {
            let points: Vec<(f64, f64, f64, f64)> = config
                .m_rew
                .iter()
                .filter_map(|&m| {
                    let (best, _) = cells.best_baseline(s, env, m, config)?;
                    let (mean, lo, hi) = mean_ci95(&cells.gaps(s, env, best, m))?;
                    Some((m as f64, mean, lo, hi))
                })
                .collect();
            let mut chart = chart_on(
                &panes[r * config.envs.len() + c],
                format!("{s}: {}", env.title()),
                Frame { caption_px: 15, margin: 6, x_labels: 24, y_labels: 44 },
            )
            .build_cartesian_2d(0.0..max_m * 1.05, -0.3..0.4)
            .map_err(drawing)?;
            chart
                .configure_mesh()
                .x_desc("M_REW")
                .y_desc("gap over best baseline")
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(drawing)?;
            chart
                .draw_series(LineSeries::new([(0.0, 0.0), (max_m * 1.05, 0.0)], BLACK.stroke_width(1)))
                .map_err(drawing)?;
            chart
                .draw_series(
                    points.iter().map(|&(x, _, lo, hi)| PathElement::new(vec![(x, lo), (x, hi)], RED.stroke_width(2))),
                )
                .map_err(drawing)?;
            chart
                .draw_series(LineSeries::new(points.iter().map(|p| (p.0, p.1)), RED.stroke_width(2)))
                .map_err(drawing)?;
            chart
                .draw_series(points.iter().map(|&(x, y, _, _)| Circle::new((x, y), 3, RED.filled())))
                .map_err(drawing)?;
        }
    }
    root.present().map_err(drawing)?;
    Ok(())
}

/// The paper's scenario, every arm against M_REW on the long grid, the 95% interval as a band.
/// `comparisons.svg`: per environment, every arm's accuracy by M_REW.
pub fn comparisons_plot(cells: &Cells, config: &RobustnessConfig, path: &Path) -> Result<(), PlotError> {
    let s = Scenario::Paper;
    if !config.scenarios.contains(&s) {
        return Ok(());
    }
    let root = canvas(path, (1500, 480))?;
    let panes = root.split_evenly((1, config.envs.len().max(1)));
    let g = grid(config, s);
    let max_m = g.last().copied().unwrap_or(200) as f64;
    let arms = s.arms(&config.baselines);
    for (c, &env) in config.envs.iter().enumerate() {
        let mut chart = chart_on(
            &panes[c],
            format!("{}: every comparison", env.title()),
            Frame { caption_px: 16, margin: 6, x_labels: 26, y_labels: 40 },
        )
        .build_cartesian_2d(0.0..max_m * 1.02, 0.4..1.0)
        .map_err(drawing)?;
        chart
            .configure_mesh()
            .x_desc("M_REW")
            .y_desc("reward accuracy")
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(drawing)?;
        for (k, &arm) in arms.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let pts: Vec<(f64, f64, f64, f64)> = g
                .iter()
                .filter_map(|&m| {
                    let (mean, lo, hi) = mean_ci95(&values(cells.seeds(s, env, arm, m)))?;
                    Some((m as f64, mean, lo, hi))
                })
                .collect();
            let band: Vec<(f64, f64)> =
                pts.iter().map(|p| (p.0, p.3)).chain(pts.iter().rev().map(|p| (p.0, p.2))).collect();
            chart.draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15)))).map_err(drawing)?;
            let style = colour.stroke_width(2);
            let series = chart.draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), style)).map_err(drawing)?;
            if c == 0 {
                series.label(arm.label()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
            }
        }
        if c == 0 {
            legend(&mut chart, SeriesLabelPosition::LowerRight, Legend::BOXED)?;
        }
    }
    root.present().map_err(drawing)?;
    Ok(())
}
