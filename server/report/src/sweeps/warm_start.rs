//! The documents of a warm-start sweep (`attune experiment warm-start`): `curves.csv` (the best
//! kind of prior beside from scratch and the population feature), `kinds.csv` (every kind),
//! `priors.csv` (the time to train each prior), the MSE and Spearman figures per group and human,
//! and `summary.md` with paired gains over from scratch and 95% intervals.

use crate::csv_document;
use crate::figures::colour::{BLUE, GREEN, GREY};
use crate::figures::{Frame, PlotError, canvas, chart_on, curve_with_intervals, drawing, sweep_legend};
use crate::paired::{Measure, by_seed, mean, paired};
use attune_learn::queries_to_reach;
use attune_learn::selection::experiment::rationality_label;
use attune_learn::warm_start::PriorKind;
use attune_learn::warm_start::experiment::{Arm, Group, WarmStartPoint, WarmStartResults, WarmStartSweep};
use attune_sim::{BaseFeature, Environment};
use attune_study::stats::mean_ci95;
use std::fmt::Write as _;
use std::path::Path;

/// The personal query count within which the shared group is to reach from-scratch quality at
/// [`REFERENCE_K`].
pub const REACH_WITHIN: f64 = 30.0;
/// The from-scratch query count whose quality is the target.
pub const REFERENCE_K: usize = 100;

/// The columns of `curves.csv` and `kinds.csv`.
const HEAD: [&str; 9] = ["rationality", "env", "feature", "group", "method", "seed", "k", "mse", "spearman"];

/// One point as a row of `curves.csv` or `kinds.csv`, named `method`.
fn row(p: &WarmStartPoint, method: &str) -> Vec<String> {
    vec![
        p.rationality.clone(),
        p.env.name().to_string(),
        p.feature.name().to_string(),
        p.group.name().to_string(),
        method.to_string(),
        p.seed.to_string(),
        p.k.to_string(),
        p.mse.to_string(),
        p.spearman.to_string(),
    ]
}

/// `curves.csv`: from scratch, the population feature and the `best` kind of prior (as `warm`).
pub fn curves_csv(results: &WarmStartResults, best: PriorKind) -> Result<String, crate::RowError> {
    csv_document(
        &HEAD,
        results.points.iter().filter_map(|p| match p.arm {
            Arm::Warm(kind) if kind == best => Some(row(p, "warm")),
            Arm::Warm(_) => None,
            other => Some(row(p, other.name())),
        }),
    )
}

/// `kinds.csv`: every kind of prior's warm start.
pub fn kinds_csv(results: &WarmStartResults) -> Result<String, crate::RowError> {
    csv_document(&HEAD, results.points.iter().filter(|p| matches!(p.arm, Arm::Warm(_))).map(|p| row(p, p.arm.name())))
}

/// `priors.csv`: how long each kind of prior took to train over the crowd.
pub fn priors_csv(results: &WarmStartResults, sweep: &WarmStartSweep) -> Result<String, crate::RowError> {
    csv_document(
        &["kind", "crowd", "answers", "seconds"],
        results.prior_seconds.iter().map(|(kind, s)| {
            vec![
                kind.name().to_string(),
                sweep.crowd.to_string(),
                (sweep.crowd * sweep.crowd_answers).to_string(),
                format!("{s:.4}"),
            ]
        }),
    )
}

/// A cell's values over seeds, in seed order.
fn seed_values(
    points: &[WarmStartPoint],
    (rationality, env, feature, group): (&str, Environment, BaseFeature, Group),
    arm: Arm,
    k: usize,
    measure: Measure,
) -> Vec<(u64, f64)> {
    let v = points
        .iter()
        .filter(|p| {
            p.rationality == rationality
                && p.env == env
                && p.feature == feature
                && p.group == group
                && p.arm == arm
                && p.k == k
        })
        .map(|p| (p.seed, measure.pick(p.mse, p.spearman)));
    by_seed(v)
}

fn mean_of(v: &[(u64, f64)]) -> Option<f64> {
    mean(&v.iter().map(|x| x.1).collect::<Vec<_>>())
}

type Cell<'a> = (&'a str, Environment, BaseFeature, Group);

/// Per-seed differences `arm - scratch` at one k, as a quality (positive: `arm` is better).
fn paired_gain(points: &[WarmStartPoint], cell: Cell, arm: Arm, k: usize, measure: Measure) -> Vec<f64> {
    let base = seed_values(points, cell, Arm::Scratch, k, measure);
    paired(&seed_values(points, cell, arm, k, measure), &base)
        .into_iter()
        .map(|(v, b)| measure.rising(v) - measure.rising(b))
        .collect()
}

/// The personal queries `arm` needs, on its mean curve, to reach from scratch's mean at
/// [`REFERENCE_K`] (or the largest k).
fn reach(points: &[WarmStartPoint], sweep: &WarmStartSweep, cell: Cell, arm: Arm, measure: Measure) -> Option<f64> {
    let target = mean_of(&seed_values(points, cell, Arm::Scratch, reference_k(sweep), measure))?;
    let curve: Vec<(usize, f64)> = sweep
        .k
        .iter()
        .filter_map(|&k| mean_of(&seed_values(points, cell, arm, k, measure)).map(|x| (k, measure.rising(x))))
        .collect();
    queries_to_reach(&curve, measure.rising(target))
}

fn reference_k(sweep: &WarmStartSweep) -> usize {
    REFERENCE_K.min(sweep.k.iter().copied().max().unwrap_or(REFERENCE_K))
}

fn reach_limit(sweep: &WarmStartSweep) -> f64 {
    REACH_WITHIN * reference_k(sweep) as f64 / REFERENCE_K as f64
}

/// Whether `arm` is worse than from scratch beyond the 95% interval of the per-seed paired
/// difference at some k, on either measure; with the k and measure of its largest mean deficit.
fn worst(
    points: &[WarmStartPoint],
    sweep: &WarmStartSweep,
    cell: Cell,
    arm: Arm,
) -> (bool, Option<(usize, Measure, f64)>) {
    let mut worse = false;
    let mut deepest: Option<(usize, Measure, f64)> = None;
    for &k in &sweep.k {
        for measure in [Measure::Mse, Measure::Spearman] {
            let d = paired_gain(points, cell, arm, k, measure);
            if let Some((m, _, hi)) = mean_ci95(&d) {
                worse |= hi < 0.0;
                if m < 0.0 && deepest.is_none_or(|x| m < x.2) && measure == Measure::Mse {
                    deepest = Some((k, measure, m));
                }
            }
        }
    }
    (worse, deepest)
}

fn features(sweep: &WarmStartSweep) -> Vec<(Environment, BaseFeature)> {
    sweep.envs.iter().flat_map(|&e| e.features().into_iter().map(move |f| (e, f))).collect()
}

/// One kind's standing against the targets over every rationality: shared features reaching
/// scratch's quality on both measures within [`REACH_WITHIN`] queries, variant features never
/// worse than scratch, and its mean MSE over every point.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Standing {
    /// Shared-group features (x rationality) reaching from-scratch-at-100 MSE and Spearman within 30.
    pub reach: usize,
    /// Variant-group features (x rationality) never worse than from scratch.
    pub never_worse: usize,
    /// Mean MSE over every point of the kind.
    pub mse: f64,
}

/// How `arm` stands against the targets over every human and feature.
pub fn standing(points: &[WarmStartPoint], sweep: &WarmStartSweep, arm: Arm) -> Standing {
    let limit = reach_limit(sweep);
    let mut out = Standing::default();
    for &r in &sweep.rationalities {
        let label = rationality_label(r);
        for (env, feature) in features(sweep) {
            let shared = (label.as_str(), env, feature, Group::Shared);
            let within = |m| reach(points, sweep, shared, arm, m).is_some_and(|q| q <= limit);
            out.reach += (within(Measure::Mse) && within(Measure::Spearman)) as usize;
            out.never_worse += !worst(points, sweep, (label.as_str(), env, feature, Group::Variant), arm).0 as usize;
        }
    }
    let mse: Vec<f64> = points.iter().filter(|p| p.arm == arm).map(|p| p.mse).collect();
    out.mse = mean(&mse).unwrap_or(f64::INFINITY);
    out
}

/// The kind that meets the targets best: the most targets met (reach and never worse
/// together), then the lowest mean MSE; the first listed wins a tie.
pub fn best_kind(points: &[WarmStartPoint], sweep: &WarmStartSweep) -> PriorKind {
    let mut best: Option<(PriorKind, Standing)> = None;
    for &kind in &sweep.kinds {
        let s = standing(points, sweep, Arm::Warm(kind));
        let better = match &best {
            None => true,
            Some((_, b)) => (s.reach + s.never_worse, -s.mse) > (b.reach + b.never_worse, -b.mse),
        };
        if better {
            best = Some((kind, s));
        }
    }
    best.map_or(PriorKind::Pretrained, |b| b.0)
}

fn ci(d: &[f64], digits: usize) -> String {
    match mean_ci95(d) {
        Some((m, lo, hi)) => format!("{m:+.digits$} [{lo:+.digits$}, {hi:+.digits$}]"),
        None => "-".to_string(),
    }
}

/// The summary: the kinds against the targets and the best, then per rationality the targets
/// per feature and the curves' means over every feature.
pub fn summary(
    results: &WarmStartResults,
    sweep: &WarmStartSweep,
    best: PriorKind,
    command: &str,
    took: &str,
) -> String {
    let points = &results.points;
    let mut s = String::new();
    let reference = reference_k(sweep);
    let _ = writeln!(s, "# Warm start from the crowd\n\n`{command}` ({took}).\n");
    let _ = writeln!(s, "Best kind of prior by the targets: `{best}`.\n");
    kinds_table(&mut s, points, sweep, reference);
    for &r in &sweep.rationalities {
        let label = rationality_label(r);
        targets_table(&mut s, points, sweep, &label, best, reference);
        means_table(&mut s, points, sweep, &label, Arm::Warm(best));
        gain_table(&mut s, points, sweep, &label, Arm::Warm(best), reference);
    }
    prior_times(&mut s, results, sweep);
    s
}

/// Every kind of prior against the targets.
fn kinds_table(s: &mut String, points: &[WarmStartPoint], sweep: &WarmStartSweep, reference: usize) {
    let limit = reach_limit(sweep);
    let n = features(sweep).len() * sweep.rationalities.len();
    let _ = writeln!(
        s,
        "<!-- kinds: docs/results/warm-start/kinds.csv, curves.csv -->\n| prior | shared: reach scratch-at-{reference} within {limit:.0} (of {n}) | variant: never worse than scratch (of {n}) | mean MSE |\n|---|---|---|---|"
    );
    for &kind in &sweep.kinds {
        let t = standing(points, sweep, Arm::Warm(kind));
        let _ = writeln!(s, "| {kind} | {} | {} | {:.4} |", t.reach, t.never_worse, t.mse);
    }
    let _ = writeln!(s, "<!-- /kinds -->\n");
}

/// Per feature: the queries the warm start and the population feature need to reach from
/// scratch's quality (shared), and the warm start's largest deficit (variant).
fn targets_table(
    s: &mut String,
    points: &[WarmStartPoint],
    sweep: &WarmStartSweep,
    label: &str,
    best: PriorKind,
    reference: usize,
) {
    let warm = Arm::Warm(best);
    let _ = writeln!(s, "## Targets ({label})\n");
    let _ = writeln!(
        s,
        "Shared: from scratch's mean at k = {reference}, and the personal queries the warm start (`{best}`) and the population feature alone need to reach it (Spearman / MSE; `>` past the curve). Variant: the warm start's largest mean MSE deficit against from scratch at equal k (none: never behind on average), and whether it is worse beyond the 95% interval at some k on either measure.\n"
    );
    let _ = writeln!(
        s,
        "<!-- targets-{label}: docs/results/warm-start/curves.csv -->\n| env | feature | scratch at {reference}: Spearman / MSE | warm reaches | population reaches | variant: largest MSE deficit | variant worse |\n|---|---|---|---|---|---|---|"
    );
    let max_k = sweep.k.iter().copied().max().unwrap_or(0);
    for (env, feature) in features(sweep) {
        let shared = (label, env, feature, Group::Shared);
        let variant = (label, env, feature, Group::Variant);
        let at = |m| mean_of(&seed_values(points, shared, Arm::Scratch, reference, m));
        let (Some(sp), Some(ms)) = (at(Measure::Spearman), at(Measure::Mse)) else { continue };
        let show = |q: Option<f64>| q.map_or(format!(">{max_k}"), |q| format!("{q:.0}"));
        let reaches = |arm| {
            format!(
                "{} / {}",
                show(reach(points, sweep, shared, arm, Measure::Spearman)),
                show(reach(points, sweep, shared, arm, Measure::Mse))
            )
        };
        let (worse, deepest) = worst(points, sweep, variant, warm);
        let deficit = deepest.map_or("none".to_string(), |(k, _, m)| format!("{:.4} at k {k}", -m));
        let _ = writeln!(
            s,
            "| {} | {} | {sp:.3} / {ms:.4} | {} | {} | {deficit} | {} |",
            env.name(),
            feature.name(),
            reaches(warm),
            reaches(Arm::Population),
            if worse { "yes" } else { "no" }
        );
    }
    let _ = writeln!(s, "<!-- /targets-{label} -->\n");
}

/// The curves' means over every feature and seed, per group, arm and measure.
fn means_table(s: &mut String, points: &[WarmStartPoint], sweep: &WarmStartSweep, label: &str, warm: Arm) {
    let _ = writeln!(s, "## Mean over every feature and seed ({label})\n");
    let ks: Vec<String> = sweep.k.iter().map(|k| format!("k {k}")).collect();
    let _ = writeln!(
        s,
        "<!-- means-{label}: docs/results/warm-start/curves.csv -->\n| group | method | measure | {} |\n|---|---|---|{}",
        ks.join(" | "),
        "---|".repeat(sweep.k.len())
    );
    for group in [Group::Shared, Group::Variant] {
        for (arm, name) in [(warm, "warm"), (Arm::Scratch, "scratch"), (Arm::Population, "population")] {
            for measure in [Measure::Mse, Measure::Spearman] {
                let cells: Vec<String> = sweep
                    .k
                    .iter()
                    .map(|&k| {
                        let v: Vec<f64> = points
                            .iter()
                            .filter(|p| p.rationality == label && p.group == group && p.arm == arm && p.k == k)
                            .map(|p| measure.pick(p.mse, p.spearman))
                            .collect();
                        mean(&v).map_or("-".into(), |x| format!("{x:.3}"))
                    })
                    .collect();
                let _ = writeln!(s, "| {} | {name} | {} | {} |", group.name(), measure.label(), cells.join(" | "));
            }
        }
    }
    let _ = writeln!(s, "<!-- /means-{label} -->\n");
}

/// The warm start's paired gain in MSE over from scratch, per feature and group.
fn gain_table(
    s: &mut String,
    points: &[WarmStartPoint],
    sweep: &WarmStartSweep,
    label: &str,
    warm: Arm,
    reference: usize,
) {
    let _ = writeln!(
        s,
        "### Warm less scratch, as a gain in MSE (positive: warm is better), mean over seeds [95% interval] ({label})\n"
    );
    let shown: Vec<usize> = [5, 30, reference].into_iter().filter(|k| sweep.k.contains(k)).collect();
    let head: Vec<String> = shown.iter().map(|k| format!("k {k}")).collect();
    let _ = writeln!(
        s,
        "<!-- gain-{label}: docs/results/warm-start/curves.csv -->\n| env | feature | group | {} |\n|---|---|---|{}",
        head.join(" | "),
        "---|".repeat(shown.len())
    );
    for (env, feature) in features(sweep) {
        for group in [Group::Shared, Group::Variant] {
            let cell = (label, env, feature, group);
            let cells: Vec<String> =
                shown.iter().map(|&k| ci(&paired_gain(points, cell, warm, k, Measure::Mse), 4)).collect();
            let _ = writeln!(s, "| {} | {} | {} | {} |", env.name(), feature.name(), group.name(), cells.join(" | "));
        }
    }
    let _ = writeln!(s, "<!-- /gain-{label} -->\n");
}

/// The mean time to train one prior of each kind.
fn prior_times(s: &mut String, results: &WarmStartResults, sweep: &WarmStartSweep) {
    let times: Vec<String> = sweep
        .kinds
        .iter()
        .map(|&kind| {
            let v: Vec<f64> = results.prior_seconds.iter().filter(|x| x.0 == kind).map(|x| x.1).collect();
            format!("{kind} {:.2} s", mean(&v).unwrap_or(0.0))
        })
        .collect();
    let _ = writeln!(
        s,
        "Training one prior ({} participants x {} answers), mean over cells while the sweep ran on {} threads: {}.",
        sweep.crowd,
        sweep.crowd_answers,
        sweep.threads,
        times.join(", ")
    );
}

/// One row per environment, one panel per feature; the warm start, from scratch and the
/// population feature, with the 95% interval of each mean over seeds as error bars.
/// One figure: per environment and feature, the arms' curves in `measure` for `group`.
pub fn plot(
    results: &WarmStartResults,
    sweep: &WarmStartSweep,
    best: PriorKind,
    rationality: &str,
    group: Group,
    measure: Measure,
    path: &Path,
) -> Result<(), PlotError> {
    let rows = sweep.envs.len();
    let root = canvas(path, (3 * 280, 250 * rows as u32))?;
    let cells = root.split_evenly((rows, 3));
    let max_k = sweep.k.iter().copied().max().unwrap_or(100) as f64;
    let arms =
        [(Arm::Warm(best), "warm", BLUE), (Arm::Scratch, "scratch", GREY), (Arm::Population, "population", GREEN)];
    for (row, &env) in sweep.envs.iter().enumerate() {
        for (col, feature) in env.features().into_iter().enumerate() {
            let cell = (rationality, env, feature, group);
            let values: Vec<f64> = results
                .points
                .iter()
                .filter(|p| p.rationality == rationality && p.env == env && p.feature == feature && p.group == group)
                .map(|p| measure.pick(p.mse, p.spearman))
                .collect();
            let (bottom, top) = match measure {
                Measure::Spearman => (values.iter().copied().fold(1.0, f64::min).max(-1.0), 1.0),
                Measure::Mse => (0.0, values.iter().copied().fold(0.02, f64::max) * 1.05),
            };
            let mut chart = chart_on(
                &cells[row * 3 + col],
                format!("{}: {} ({}, {rationality})", env.title(), feature.name(), group.name()),
                Frame::SMALL,
            )
            .build_cartesian_2d(-2.0..max_k * 1.03, bottom..top)
            .map_err(drawing)?;
            chart
                .configure_mesh()
                .x_desc("personal queries")
                .y_desc(measure.label())
                .x_label_formatter(&|x| format!("{x:.0}"))
                .label_style(("sans-serif", 10))
                .draw()
                .map_err(drawing)?;
            for (arm, name, colour) in arms {
                let stats: Vec<(f64, f64, f64, f64)> = sweep
                    .k
                    .iter()
                    .filter_map(|&k| {
                        let v: Vec<f64> =
                            seed_values(&results.points, cell, arm, k, measure).iter().map(|x| x.1).collect();
                        let (m, lo, hi) = mean_ci95(&v).or_else(|| mean(&v).map(|x| (x, x, x)))?;
                        Some((k as f64, m, lo, hi))
                    })
                    .collect();
                curve_with_intervals(&mut chart, name, colour, &stats)?;
            }
            if col == 0 {
                sweep_legend(&mut chart, measure)?;
            }
        }
    }
    root.present().map_err(drawing)?;
    Ok(())
}
