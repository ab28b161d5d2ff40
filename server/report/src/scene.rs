//! The environments report (`attune scene-report`, docs/environments.md): for each environment's
//! sampled state set, the range of every base feature (a Markdown table), histograms of the
//! environment's three features, and the end-effector positions seen from above and from the
//! side, with the scene's objects marked.

use crate::figures::{Frame, PlotError, canvas, chart_on, drawing};
use attune_sim::{BaseFeature, FeatureRange, Scene, StateSet, TABLE_TOP_Z};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// Bars of a histogram.
const BINS: usize = 30;

/// `feature_ranges.md`: every raw base feature's minimum, mean and maximum per environment.
pub fn ranges_table(sets: &[StateSet]) -> String {
    let mut t = String::new();
    let n = sets.first().map(|s| s.len()).unwrap_or(0);
    let seed = sets.first().map(|s| s.seed).unwrap_or(0);
    let _ = writeln!(
        t,
        "Raw base features over {n} states per environment (seed {seed}); `*` marks the environment's own three.\n"
    );
    let _ = writeln!(
        t,
        "| feature | {} |",
        sets.iter().map(|s| format!("{} min / mean / max", s.env.title())).collect::<Vec<_>>().join(" | ")
    );
    let _ = writeln!(t, "|---|{}", "---|".repeat(sets.len()));
    for f in BaseFeature::ALL {
        let cells: Vec<String> = sets
            .iter()
            .map(|s| {
                let vals: Vec<f64> = s.states.iter().map(|st| f.raw(&st.state)).collect();
                let r = FeatureRange::of(vals.iter().copied()).unwrap_or(FeatureRange { min: 0.0, max: 0.0 });
                let mean = vals.iter().sum::<f64>() / vals.len().max(1) as f64;
                let own = if s.env.features().contains(&f) { "*" } else { "" };
                format!("{:.3} / {:.3} / {:.3}{own}", r.min, mean, r.max)
            })
            .collect();
        let _ = writeln!(t, "| {} | {} |", f.name(), cells.join(" | "));
    }
    t
}

/// `histograms.svg`: each environment's three features.
pub fn histograms(sets: &[StateSet], path: &Path) -> Result<(), PlotError> {
    let root = canvas(path, (1200, 900))?;
    let cells = root.split_evenly((sets.len(), 3));
    for (row, set) in sets.iter().enumerate() {
        for (col, f) in set.env.features().iter().enumerate() {
            let vals: Vec<f64> = set.states.iter().map(|s| f.raw(&s.state)).collect();
            let r = FeatureRange::of(vals.iter().copied()).unwrap_or(FeatureRange { min: 0.0, max: 1.0 });
            let span = (r.max - r.min).max(1e-9);
            let mut counts = [0u32; BINS];
            for v in &vals {
                let b = (((v - r.min) / span) * BINS as f64) as usize;
                counts[b.min(BINS - 1)] += 1;
            }
            let top = *counts.iter().max().unwrap_or(&1) as f64 * 1.1;
            let area = &cells[row * 3 + col];
            let mut chart = chart_on(
                area,
                format!("{}: {}", set.env.title(), f.name()),
                Frame { caption_px: 18, margin: 8, x_labels: 28, y_labels: 44 },
            )
            .build_cartesian_2d(r.min..r.max, 0.0..top)
            .map_err(drawing)?;
            chart.configure_mesh().disable_mesh().x_labels(5).y_labels(4).draw().map_err(drawing)?;
            let w = span / BINS as f64;
            chart
                .draw_series(counts.iter().enumerate().map(|(i, &c)| {
                    let x0 = r.min + i as f64 * w;
                    Rectangle::new([(x0, 0.0), (x0 + w, c as f64)], RGBColor(59, 82, 139).filled())
                }))
                .map_err(drawing)?;
        }
    }
    root.present().map_err(drawing)?;
    Ok(())
}

/// Viridis, sampled at five stops and interpolated; enough for a height cue.
fn viridis(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] =
        [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let t = t.clamp(0.0, 1.0) * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// `ee_positions.svg`: the sampled end-effector positions from above and from the front, the
/// scene's objects marked.
pub fn ee_positions(sets: &[StateSet], path: &Path) -> Result<(), PlotError> {
    let scene = Scene::TABLETOP;
    let root = canvas(path, (1200, 1100))?;
    let cells = root.split_evenly((sets.len(), 2));
    let shown = 1_200;
    for (row, set) in sets.iter().enumerate() {
        let pts: Vec<[f64; 3]> = set.states.iter().take(shown).map(|s| s.state.ee_position.map(|v| v as f64)).collect();
        let (zlo, zhi) = (TABLE_TOP_Z, 0.7);
        // top view
        let mut top = chart_on(
            &cells[row * 2],
            format!("{}: EE positions from above (colour = height)", set.env.title()),
            Frame { caption_px: 16, margin: 8, x_labels: 28, y_labels: 40 },
        )
        .build_cartesian_2d(-1.0..1.0, -1.15..0.25)
        .map_err(drawing)?;
        top.configure_mesh().x_desc("x (m)").y_desc("y (m)").light_line_style(WHITE).draw().map_err(drawing)?;
        top.draw_series(pts.iter().map(|p| Circle::new((p[0], p[1]), 1, viridis((p[2] - zlo) / (zhi - zlo)).filled())))
            .map_err(drawing)?;
        let marks = [("laptop", scene.laptop, RED), ("stove", scene.stove, MAGENTA), ("human", scene.human, BLACK)];
        for (name, p, colour) in marks {
            top.draw_series([Cross::new((p.x, p.y), 7, colour.stroke_width(3))]).map_err(drawing)?;
            top.draw_series([Text::new(name, (p.x + 0.04, p.y + 0.03), ("sans-serif", 14).into_font())])
                .map_err(drawing)?;
        }
        top.draw_series([Cross::new((0.0, 0.0), 7, BLUE.stroke_width(3))]).map_err(drawing)?;
        // side view
        let mut side = chart_on(
            &cells[row * 2 + 1],
            format!("{}: EE positions from the front (x-z)", set.env.title()),
            Frame { caption_px: 16, margin: 8, x_labels: 28, y_labels: 40 },
        )
        .build_cartesian_2d(-1.0..1.0, (TABLE_TOP_Z - 0.05)..0.75)
        .map_err(drawing)?;
        side.configure_mesh().x_desc("x (m)").y_desc("z (m)").light_line_style(WHITE).draw().map_err(drawing)?;
        side.draw_series(
            pts.iter().map(|p| Circle::new((p[0], p[2]), 1, viridis((p[2] - zlo) / (zhi - zlo)).filled())),
        )
        .map_err(drawing)?;
        side.draw_series(LineSeries::new([(-1.0, TABLE_TOP_Z), (1.0, TABLE_TOP_Z)], BLACK.stroke_width(2)))
            .map_err(drawing)?;
    }
    root.present().map_err(drawing)?;
    Ok(())
}
