//! The documents of a selection sweep (`attune experiment --selection uniform,...`):
//! calibrated-feature learning curves under each query selection strategy (`curves.csv` with
//! MSE, Spearman and the monotone-fit MSE; one `curves-RATIONALITY.svg` and
//! `spearman-RATIONALITY.svg` each), the reward accuracy of features from 50 and 100 queries of
//! every strategy (`rewards.csv`) and `summary.md`: the targets per strategy, the queries each
//! needs to reach uniform's 100-query quality, paired differences with 95% intervals, and the
//! best strategy by those targets.

use crate::csv_document;
use crate::figures::colour::{BLUE, GREEN, GREY, ORANGE, PURPLE, RED};
use crate::figures::{Frame, PlotError, canvas, chart_on, curve_with_intervals, drawing, sweep_legend};
use crate::paired::{Measure, by_seed, mean, paired};
use attune_learn::queries_to_reach;
use attune_learn::selection::Strategy;
use attune_learn::selection::experiment::{SelectionCurvePoint, SelectionResults, SelectionSweep};
use attune_sim::{BaseFeature, Environment};
use attune_study::stats::mean_ci95;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// `curves.csv`: every point of every strategy's learning curve.
pub fn curves_csv(results: &SelectionResults) -> Result<String, crate::RowError> {
    csv_document(
        &["rationality", "env", "feature", "selection", "seed", "m", "mse", "spearman", "fitted_mse"],
        results.curves.iter().map(|p| {
            vec![
                p.rationality.clone(),
                p.env.name().to_string(),
                p.feature.name().to_string(),
                p.selection.name().to_string(),
                p.seed.to_string(),
                p.m.to_string(),
                p.mse.to_string(),
                p.spearman.to_string(),
                p.fitted_mse.to_string(),
            ]
        }),
    )
}

/// `rewards.csv`: the reward accuracy of each strategy's features.
pub fn rewards_csv(results: &SelectionResults) -> Result<String, crate::RowError> {
    csv_document(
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
    )
}

/// One cell's values over seeds, in seed order.
fn seed_values(
    points: &[SelectionCurvePoint],
    rationality: &str,
    env: Environment,
    feature: BaseFeature,
    s: Strategy,
    m: usize,
    measure: Measure,
) -> Vec<(u64, f64)> {
    let v = points
        .iter()
        .filter(|p| {
            p.rationality == rationality && p.env == env && p.feature == feature && p.selection == s && p.m == m
        })
        .map(|p| (p.seed, measure.pick(p.mse, p.spearman)));
    by_seed(v)
}

/// The per-seed differences `s - uniform` at one M (seeds both have).
fn paired_with_uniform(
    points: &[SelectionCurvePoint],
    rationality: &str,
    env: Environment,
    feature: BaseFeature,
    s: Strategy,
    m: usize,
    measure: Measure,
) -> Vec<f64> {
    let base = seed_values(points, rationality, env, feature, Strategy::Uniform, m, measure);
    paired(&seed_values(points, rationality, env, feature, s, m, measure), &base)
        .into_iter()
        .map(|(v, b)| v - b)
        .collect()
}

/// How the paired difference at one M stands: better or worse than uniform beyond its 95%
/// interval, or within it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Verdict {
    Better,
    Worse,
    Within,
}

fn verdict(differences: &[f64], measure: Measure) -> Verdict {
    match mean_ci95(differences) {
        Some((_, lo, hi)) if measure.rising(lo).min(measure.rising(hi)) > 0.0 => Verdict::Better,
        Some((_, lo, hi)) if measure.rising(lo).max(measure.rising(hi)) < 0.0 => Verdict::Worse,
        _ => Verdict::Within,
    }
}

/// The queries strategy `s` needs, on its mean curve, to reach uniform's mean at 100 queries:
/// `None` when it does not within the curve.
fn reach(
    results: &SelectionResults,
    sweep: &SelectionSweep,
    rationality: &str,
    env: Environment,
    feature: BaseFeature,
    s: Strategy,
    measure: Measure,
) -> Option<f64> {
    let reference = reference_m(sweep);
    let target = mean(
        &seed_values(&results.curves, rationality, env, feature, Strategy::Uniform, reference, measure)
            .iter()
            .map(|x| x.1)
            .collect::<Vec<_>>(),
    )?;
    let curve: Vec<(usize, f64)> = sweep
        .m
        .iter()
        .filter_map(|&m| {
            let v: Vec<f64> =
                seed_values(&results.curves, rationality, env, feature, s, m, measure).iter().map(|x| x.1).collect();
            mean(&v).map(|x| (m, measure.rising(x)))
        })
        .collect();
    queries_to_reach(&curve, measure.rising(target))
}

/// The query count whose uniform quality the strategies are to reach: 100, or the largest M.
fn reference_m(sweep: &SelectionSweep) -> usize {
    100.min(sweep.m.iter().copied().max().unwrap_or(100))
}

/// The query count a strategy must reach it in: 60 (of 100), scaled to a smaller sweep.
fn reach_limit(sweep: &SelectionSweep) -> f64 {
    reference_m(sweep) as f64 * 0.6
}

/// A reward cell's accuracies over seeds, in seed order.
fn reward_values(
    results: &SelectionResults,
    rationality: &str,
    env: Environment,
    feature: BaseFeature,
    s: Strategy,
    queries: usize,
    m_rew: usize,
) -> Vec<(u64, f64)> {
    let mut v: Vec<(u64, f64)> = results
        .rewards
        .iter()
        .filter(|p| {
            p.rationality == rationality
                && p.env == env
                && p.feature == feature
                && p.selection == s
                && p.queries == queries
                && p.m_rew == m_rew
        })
        .map(|p| (p.seed, p.accuracy))
        .collect();
    v.sort_by_key(|x| x.0);
    v
}

/// Per-seed differences of reward accuracy: `s` at `few` queries less `t` at `many`.
fn reward_paired(
    results: &SelectionResults,
    rationality: &str,
    env: Environment,
    feature: BaseFeature,
    (s, few): (Strategy, usize),
    (t, many): (Strategy, usize),
    m_rew: usize,
) -> Vec<f64> {
    let base = reward_values(results, rationality, env, feature, t, many, m_rew);
    reward_values(results, rationality, env, feature, s, few, m_rew)
        .into_iter()
        .filter_map(|(seed, v)| base.iter().find(|b| b.0 == seed).map(|b| v - b.1))
        .collect()
}

/// One strategy's standing against the targets for one human.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Standing {
    /// Features that reach uniform's 100-query Spearman within 60 queries.
    pub reach_spearman: usize,
    /// Features that reach its MSE within 60.
    pub reach_mse: usize,
    /// Features that reach both within 60.
    pub reach_both: usize,
    /// Features worse than uniform beyond the 95% interval at some M, in MSE or Spearman.
    pub worse: usize,
    /// (feature, M_REW) cells where rewards over 50 of its queries are, on average over the
    /// seeds, at least as accurate as over 100 uniform ones.
    pub rewards_as_good: usize,
    /// Cells where they are less accurate beyond the 95% interval.
    pub rewards_worse: usize,
}

fn features(sweep: &SelectionSweep) -> Vec<(Environment, BaseFeature)> {
    sweep.envs.iter().flat_map(|&e| e.features().into_iter().map(move |f| (e, f))).collect()
}

/// The (few, many) feature budgets of the reward comparison.
fn budgets(sweep: &SelectionSweep) -> (usize, usize) {
    let few = sweep.reward_features.iter().copied().min().unwrap_or(0);
    let many = sweep.reward_features.iter().copied().max().unwrap_or(0);
    (few, many)
}

/// How strategy `s` stands against the targets for the human labelled `rationality`.
pub fn standing(results: &SelectionResults, sweep: &SelectionSweep, rationality: &str, s: Strategy) -> Standing {
    let limit = reach_limit(sweep);
    let mut out = Standing::default();
    let (few, many) = budgets(sweep);
    for (env, feature) in features(sweep) {
        let within = |measure| reach(results, sweep, rationality, env, feature, s, measure).is_some_and(|q| q <= limit);
        let (sp, ms) = (within(Measure::Spearman), within(Measure::Mse));
        out.reach_spearman += sp as usize;
        out.reach_mse += ms as usize;
        out.reach_both += (sp && ms) as usize;
        let worse = sweep.m.iter().any(|&m| {
            [Measure::Mse, Measure::Spearman].into_iter().any(|measure| {
                verdict(&paired_with_uniform(&results.curves, rationality, env, feature, s, m, measure), measure)
                    == Verdict::Worse
            })
        });
        out.worse += worse as usize;
        for &m_rew in &sweep.m_rew {
            let d = reward_paired(results, rationality, env, feature, (s, few), (Strategy::Uniform, many), m_rew);
            if mean(&d).is_some_and(|x| x >= 0.0) {
                out.rewards_as_good += 1;
            }
            if verdict(&d, Measure::Spearman) == Verdict::Worse {
                out.rewards_worse += 1;
            }
        }
    }
    out
}

/// The strategy that meets the targets best: the most features reaching uniform's quality on
/// both measures within 60 queries (over every human), then the fewest worse than uniform, then
/// the most reward cells as good; uniform when no strategy reaches any.
pub fn best(results: &SelectionResults, sweep: &SelectionSweep) -> Strategy {
    let labels: Vec<String> =
        sweep.rationalities.iter().map(|&r| attune_learn::selection::experiment::rationality_label(r)).collect();
    let key = |s: Strategy| {
        let total = labels
            .iter()
            .map(|l| standing(results, sweep, l, s))
            .fold((0, 0, 0), |acc, x| (acc.0 + x.reach_both, acc.1 + x.worse, acc.2 + x.rewards_as_good));
        (total.0, std::cmp::Reverse(total.1), total.2)
    };
    sweep
        .strategies
        .iter()
        .copied()
        .filter(|&s| s != Strategy::Uniform)
        .filter(|&s| key(s).0 > 0)
        // the first listed wins a tie
        .rev()
        .max_by_key(|&s| key(s))
        .unwrap_or(Strategy::Uniform)
}

fn ci(d: &[f64], digits: usize) -> String {
    match mean_ci95(d) {
        Some((m, lo, hi)) => format!("{m:+.digits$} [{lo:+.digits$}, {hi:+.digits$}]"),
        None => "-".to_string(),
    }
}

/// The summary: per human, each strategy's standing against the targets, the queries each needs
/// to reach uniform's 100-query Spearman and MSE, the equal-query verdicts, and the reward
/// comparison with its paired differences; then the best strategy.
pub fn summary(results: &SelectionResults, sweep: &SelectionSweep, command: &str, took: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Active selection of contextual feature queries\n\n`{command}` ({took}).\n");
    let active: Vec<Strategy> = sweep.strategies.iter().copied().filter(|&k| k != Strategy::Uniform).collect();
    let reference = reference_m(sweep);
    let limit = reach_limit(sweep);
    let (few, many) = budgets(sweep);
    let max_m = sweep.m.iter().copied().max().unwrap_or(0);
    let best = best(results, sweep);
    let _ = writeln!(s, "Best strategy by the targets: `{best}`.\n");
    for &r in &sweep.rationalities {
        let label = attune_learn::selection::experiment::rationality_label(r);
        let part = Summary { results, sweep, label: &label, active: &active, reference, limit, few, many, max_m, best };
        part.targets(&mut s);
        part.reach(&mut s);
        part.equal_queries(&mut s);
        part.paired(&mut s);
        part.rewards(&mut s);
        part.reward_paired(&mut s);
    }
    s
}

/// What every part of the summary for one human's rationality reads.
#[derive(Clone, Copy)]
struct Summary<'a> {
    results: &'a SelectionResults,
    sweep: &'a SelectionSweep,
    /// The rationality's label.
    label: &'a str,
    /// The strategies other than uniform.
    active: &'a [Strategy],
    /// The M whose uniform quality the others must reach.
    reference: usize,
    /// The queries within which they must reach it.
    limit: f64,
    /// The reward comparison's budgets: `few` active queries against `many` uniform ones.
    few: usize,
    many: usize,
    max_m: usize,
    best: Strategy,
}

impl Summary<'_> {
    /// The strategies' standing against the targets.
    fn targets(&self, s: &mut String) {
        let Summary { results, sweep, label, active, reference, limit, few, many, .. } = *self;
        let _ = writeln!(s, "## Targets ({label})\n");
        let _ = writeln!(
            s,
            "Of {} features: reaching uniform's {reference}-query quality within {limit:.0} queries; worse than \
             uniform beyond the 95% interval at some M (MSE or Spearman); reward cells (feature x M_REW) where \
             {few} of its queries give rewards at least as accurate as {many} uniform ones on average, and where \
             less accurate beyond the interval.\n",
            features(sweep).len()
        );
        let _ = writeln!(
            s,
            "<!-- targets-{label}: docs/results/active/curves.csv, rewards.csv -->\n| selection | reach Spearman | reach MSE | reach both | worse | rewards as good | rewards worse |\n|---|---|---|---|---|---|---|"
        );
        for &k in active {
            let t = standing(results, sweep, label, k);
            let _ = writeln!(
                s,
                "| {k} | {} | {} | {} | {} | {} | {} |",
                t.reach_spearman, t.reach_mse, t.reach_both, t.worse, t.rewards_as_good, t.rewards_worse
            );
        }
        let _ = writeln!(s, "<!-- /targets-{label} -->\n");
    }

    /// The queries each strategy needs to reach uniform's Spearman and MSE.
    fn reach(&self, s: &mut String) {
        let Summary { results, sweep, label, active, reference, max_m, .. } = *self;
        let _ = writeln!(s, "## Queries to reach uniform's {reference}-query Spearman / MSE ({label})\n");
        let head: Vec<String> = active.iter().map(|k| k.to_string()).collect();
        let _ = writeln!(
            s,
            "<!-- reach-{label}: docs/results/active/curves.csv -->\n| env | feature | uniform Spearman / MSE at {reference} | {} |\n|---|---|---|{}",
            head.join(" | "),
            "---|".repeat(active.len())
        );
        for (env, feature) in features(sweep) {
            let at = |measure| {
                mean(
                    &seed_values(&results.curves, label, env, feature, Strategy::Uniform, reference, measure)
                        .iter()
                        .map(|x| x.1)
                        .collect::<Vec<_>>(),
                )
            };
            let (Some(sp), Some(ms)) = (at(Measure::Spearman), at(Measure::Mse)) else { continue };
            let show = |q: Option<f64>| q.map_or(format!(">{max_m}"), |q| format!("{q:.0}"));
            let cells: Vec<String> = active
                .iter()
                .map(|&k| {
                    format!(
                        "{} / {}",
                        show(reach(results, sweep, label, env, feature, k, Measure::Spearman)),
                        show(reach(results, sweep, label, env, feature, k, Measure::Mse))
                    )
                })
                .collect();
            let _ = writeln!(s, "| {} | {} | {sp:.3} / {ms:.4} | {} |", env.name(), feature.name(), cells.join(" | "));
        }
        let _ = writeln!(s, "<!-- /reach-{label} -->\n");
    }

    /// Per strategy and M, the features better and worse than uniform at equal queries.
    fn equal_queries(&self, s: &mut String) {
        let Summary { results, sweep, label, active, .. } = *self;
        let _ = writeln!(
            s,
            "## At equal queries ({label})\n\nFeatures (of {}) better / worse than uniform beyond the 95% interval of the per-seed paired difference:\n",
            features(sweep).len()
        );
        let ms: Vec<String> = sweep.m.iter().map(|m| format!("M {m}")).collect();
        let _ = writeln!(
            s,
            "<!-- equal-{label}: docs/results/active/curves.csv -->\n| selection | measure | {} |\n|---|---|{}",
            ms.join(" | "),
            "---|".repeat(sweep.m.len())
        );
        for &k in active {
            for measure in [Measure::Spearman, Measure::Mse] {
                let cells: Vec<String> = sweep
                    .m
                    .iter()
                    .map(|&m| {
                        let v: Vec<Verdict> = features(sweep)
                            .into_iter()
                            .map(|(e, f)| {
                                verdict(&paired_with_uniform(&results.curves, label, e, f, k, m, measure), measure)
                            })
                            .collect();
                        let n = |x: Verdict| v.iter().filter(|&&y| y == x).count();
                        format!("{} / {}", n(Verdict::Better), n(Verdict::Worse))
                    })
                    .collect();
                let _ = writeln!(s, "| {k} | {} | {} |", measure.label(), cells.join(" | "));
            }
        }
        let _ = writeln!(s, "<!-- /equal-{label} -->\n");
    }

    /// The best strategy's paired differences from uniform at equal queries.
    fn paired(&self, s: &mut String) {
        let Summary { results, sweep, label, reference, best, .. } = *self;
        if best != Strategy::Uniform {
            let _ = writeln!(
                s,
                "### `{best}` against uniform at equal queries ({label}): mean paired difference [95% interval]\n"
            );
            let shown: Vec<usize> = [reference / 2, reference].into_iter().filter(|m| sweep.m.contains(m)).collect();
            let mut head = String::new();
            for m in &shown {
                let _ = write!(head, " Spearman at {m} | MSE at {m} |");
            }
            let _ = writeln!(
                s,
                "<!-- paired-{label}: docs/results/active/curves.csv -->\n| env | feature |{head}\n|---|---|{}",
                "---|".repeat(2 * shown.len())
            );
            for (env, feature) in features(sweep) {
                let mut row = format!("| {} | {} |", env.name(), feature.name());
                for &m in &shown {
                    let _ = write!(
                        row,
                        " {} | {} |",
                        ci(&paired_with_uniform(&results.curves, label, env, feature, best, m, Measure::Spearman), 3),
                        ci(&paired_with_uniform(&results.curves, label, env, feature, best, m, Measure::Mse), 4)
                    );
                }
                let _ = writeln!(s, "{row}");
            }
            let _ = writeln!(s, "<!-- /paired-{label} -->\n");
        }
    }

    /// The reward accuracy per feature, M_REW and strategy.
    fn rewards(&self, s: &mut String) {
        let Summary { results, sweep, label, active, few, many, .. } = *self;
        let _ = writeln!(s, "## Reward accuracy ({label})\n");
        let mut head = vec![format!("uniform {few}"), format!("uniform {many}")];
        head.extend(active.iter().map(|k| format!("{k} {few}")));
        let _ = writeln!(
            s,
            "<!-- rewards-{label}: docs/results/active/rewards.csv -->\n| env | feature | M_REW | {} |\n|---|---|---|{}",
            head.join(" | "),
            "---|".repeat(head.len())
        );
        for (env, feature) in features(sweep) {
            for &m_rew in &sweep.m_rew {
                let cell = |k: Strategy, q: usize| {
                    let v: Vec<f64> =
                        reward_values(results, label, env, feature, k, q, m_rew).iter().map(|x| x.1).collect();
                    mean(&v).map_or("-".to_string(), |x| format!("{x:.3}"))
                };
                let mut cells = vec![cell(Strategy::Uniform, few), cell(Strategy::Uniform, many)];
                cells.extend(active.iter().map(|&k| cell(k, few)));
                let _ = writeln!(s, "| {} | {} | {m_rew} | {} |", env.name(), feature.name(), cells.join(" | "));
            }
        }
        let _ = writeln!(s, "<!-- /rewards-{label} -->\n");
    }

    /// The best strategy's reward accuracy less uniform's, paired.
    fn reward_paired(&self, s: &mut String) {
        let Summary { results, sweep, label, few, many, best, .. } = *self;
        if best != Strategy::Uniform {
            let _ = writeln!(
                s,
                "### `{best}` {few}: reward accuracy less uniform's, mean paired difference [95% interval] ({label})\n"
            );
            let _ = writeln!(
                s,
                "<!-- reward-paired-{label}: docs/results/active/rewards.csv -->\n| env | feature | M_REW | against uniform {few} | against uniform {many} |\n|---|---|---|---|---|"
            );
            for (env, feature) in features(sweep) {
                for &m_rew in &sweep.m_rew {
                    let a = reward_paired(results, label, env, feature, (best, few), (Strategy::Uniform, few), m_rew);
                    let b = reward_paired(results, label, env, feature, (best, few), (Strategy::Uniform, many), m_rew);
                    let _ = writeln!(
                        s,
                        "| {} | {} | {m_rew} | {} | {} |",
                        env.name(),
                        feature.name(),
                        ci(&a, 3),
                        ci(&b, 3)
                    );
                }
            }
            let _ = writeln!(s, "<!-- /reward-paired-{label} -->\n");
        }
    }
}

/// Uniform in grey, then the active strategies.
const COLOURS: [RGBColor; 8] = [GREY, RED, BLUE, GREEN, PURPLE, ORANGE, RGBColor(140, 86, 75), RGBColor(227, 119, 194)];

/// One row per environment, one panel per feature, one line per strategy with the 95% interval
/// of its mean over seeds as error bars.
pub fn plot(
    results: &SelectionResults,
    sweep: &SelectionSweep,
    rationality: &str,
    measure: Measure,
    path: &Path,
) -> Result<(), PlotError> {
    let rows = sweep.envs.len();
    let root = canvas(path, (3 * 280, 250 * rows as u32))?;
    let cells = root.split_evenly((rows, 3));
    let max_m = sweep.m.iter().copied().max().unwrap_or(300) as f64;
    for (row, &env) in sweep.envs.iter().enumerate() {
        for (col, feature) in env.features().into_iter().enumerate() {
            let values: Vec<f64> = results
                .curves
                .iter()
                .filter(|p| p.rationality == rationality && p.env == env && p.feature == feature)
                .map(|p| measure.pick(p.mse, p.spearman))
                .collect();
            let (bottom, top) = match measure {
                Measure::Spearman => (values.iter().copied().fold(1.0, f64::min).max(-1.0), 1.0),
                _ => (0.0, values.iter().copied().fold(0.02, f64::max) * 1.05),
            };
            let mut chart = chart_on(
                &cells[row * 3 + col],
                format!("{}: {} ({rationality})", env.title(), feature.name()),
                Frame::SMALL,
            )
            .build_cartesian_2d(0.0..max_m * 1.03, bottom..top)
            .map_err(drawing)?;
            chart
                .configure_mesh()
                .x_desc("queries")
                .y_desc(measure.label())
                .x_label_formatter(&|x| format!("{x:.0}"))
                .label_style(("sans-serif", 10))
                .draw()
                .map_err(drawing)?;
            for (k, &strategy) in sweep.strategies.iter().enumerate() {
                let colour = COLOURS[k % COLOURS.len()];
                let stats: Vec<(f64, f64, f64, f64)> = sweep
                    .m
                    .iter()
                    .filter_map(|&m| {
                        let v: Vec<f64> = seed_values(&results.curves, rationality, env, feature, strategy, m, measure)
                            .iter()
                            .map(|x| x.1)
                            .collect();
                        let (mean, lo, hi) = mean_ci95(&v).or_else(|| mean(&v).map(|x| (x, x, x)))?;
                        Some((m as f64, mean, lo, hi))
                    })
                    .collect();
                curve_with_intervals(&mut chart, strategy.name(), colour, &stats)?;
            }
            if col == 0 {
                sweep_legend(&mut chart, measure)?;
            }
        }
    }
    root.present().map_err(drawing)?;
    Ok(())
}
