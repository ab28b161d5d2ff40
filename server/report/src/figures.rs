//! The figures people would rather look at than read, as SVG: the study's plots for the
//! researcher console and `attune analyze --figure`, and the colours and error type every
//! plotting command of attune shares.
//!
//! The console's plots, each from every participant so far:
//!
//! - `response-times.svg`: per round, the median server-measured response time at each query
//!   index across participants (does answering speed up as the round goes on?);
//! - `likert.svg`: per round, the mean rating of each Likert item for each model, with one
//!   standard deviation (S2 is negatively worded and plotted as given);
//! - `ranking.svg`: per round, the mean rank of each model (1 = best);
//! - `figure-6.svg`: the paper's Figure 6, the composite Likert score and the rank by query
//!   count, one colour per experimental round (feature), mean with one SD (the paper draws
//!   boxes; the analysis keeps means and SDs, which is what its tests report).

use attune_study::protocol::ModelVariant;
use attune_study::results::{Analysis, RoundAnalysis};
use attune_study::stats::{mean_sd, median};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::BTreeMap;

/// The named colours of attune's figures (Tableau's), so a strategy or representation keeps its
/// colour from one figure to the next.
pub mod colour {
    use plotters::style::RGBColor;
    /// Red.
    pub const RED: RGBColor = RGBColor(214, 39, 40);
    /// Blue.
    pub const BLUE: RGBColor = RGBColor(31, 119, 180);
    /// Green.
    pub const GREEN: RGBColor = RGBColor(44, 160, 44);
    /// Purple.
    pub const PURPLE: RGBColor = RGBColor(148, 103, 189);
    /// Orange.
    pub const ORANGE: RGBColor = RGBColor(255, 127, 14);
    /// Grey (the uniform baseline).
    pub const GREY: RGBColor = RGBColor(127, 127, 127);
}

/// The study plots' colours, one per round or model in order (Paul Tol's bright scheme, told
/// apart by colour-blind readers too).
const STUDY: [RGBColor; 6] = [
    RGBColor(68, 119, 170),
    RGBColor(238, 102, 119),
    RGBColor(34, 136, 51),
    RGBColor(204, 187, 68),
    RGBColor(102, 204, 238),
    RGBColor(170, 51, 119),
];

/// A figure that could not be drawn (the SVG backend failed).
#[derive(Debug, thiserror::Error)]
#[error("drawing a plot failed: {0}")]
pub struct PlotError(String);

/// For `map_err` on every plotters call: its error types differ by backend and call.
pub fn drawing<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError(format!("{e:?}"))
}

/// A figure's canvas: an SVG file at `path` of `size` px, on white. Every figure attune writes
/// to a file starts here, so they share their background.
pub fn canvas(path: &std::path::Path, size: (u32, u32)) -> Result<DrawingArea<SVGBackend<'_>, Shift>, PlotError> {
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(drawing)?;
    Ok(root)
}

/// [`canvas`] drawn into `svg` rather than a file (the console's plots, served as text).
pub fn canvas_in(svg: &mut String, size: (u32, u32)) -> Result<DrawingArea<SVGBackend<'_>, Shift>, PlotError> {
    let root = SVGBackend::with_string(svg, size).into_drawing_area();
    root.fill(&WHITE).map_err(drawing)?;
    Ok(root)
}

/// How a chart sits in its pane: the size of its caption and the space around the plot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame {
    /// The caption's size (px, sans-serif).
    pub caption_px: u32,
    /// The margin on every side (px).
    pub margin: u32,
    /// Height of the x axis's labels (px).
    pub x_labels: u32,
    /// Width of the y axis's labels (px).
    pub y_labels: u32,
}

impl Frame {
    /// A panel of a grid of small charts (one per environment and feature).
    pub const SMALL: Frame = Frame { caption_px: 13, margin: 6, x_labels: 24, y_labels: 44 };
    /// A panel of a row of charts (one per environment).
    pub const PANEL: Frame = Frame { caption_px: 15, margin: 8, x_labels: 26, y_labels: 38 };
}

/// A chart on `area` captioned `caption` and framed by `frame`: the one place a chart of attune's
/// figures is set up, before its axes are chosen (`build_cartesian_2d`).
pub fn chart_on<'a, 'b, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: impl AsRef<str>,
    frame: Frame,
) -> ChartBuilder<'a, 'b, DB> {
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(caption, ("sans-serif", frame.caption_px))
        .margin(frame.margin)
        .x_label_area_size(frame.x_labels)
        .y_label_area_size(frame.y_labels);
    builder
}

/// How a figure's legend is boxed: a white background of `opacity` over the lines (so that they
/// show through a little) with a black border, labels in sans-serif of `font` px (`None`: the
/// plotting library's default size).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Legend {
    /// The background's opacity.
    pub opacity: f64,
    /// The labels' size (px).
    pub font: Option<u32>,
}

impl Legend {
    /// The legend most figures draw.
    pub const BOXED: Legend = Legend { opacity: 0.85, font: Some(11) };
    /// [`Legend::BOXED`] with the plotting library's own label size.
    pub const PLAIN: Legend = Legend { opacity: 0.85, font: None };
}

/// Draws `chart`'s series labels at `position` in the `style` of every figure's legend.
pub fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    style: Legend,
) -> Result<(), PlotError> {
    let mut labels = chart.configure_series_labels();
    labels.position(position).background_style(WHITE.mix(style.opacity)).border_style(BLACK);
    if let Some(px) = style.font {
        labels.label_font(("sans-serif", px));
    }
    labels.draw().map_err(drawing)
}

/// A sweep's curve on `chart`: a line through the means of `stats` (x, mean, lower, upper), a
/// bar of the interval at each point, and `name` in the legend: how every sweep figure (the
/// selection strategies, the warm-start arms) draws a series against queries.
pub fn curve_with_intervals<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    name: &str,
    colour: RGBColor,
    stats: &[(f64, f64, f64, f64)],
) -> Result<(), PlotError> {
    let line: Vec<(f64, f64)> = stats.iter().map(|&(x, v, _, _)| (x, v)).collect();
    chart
        .draw_series(LineSeries::new(line, colour.stroke_width(2)))
        .map_err(drawing)?
        .label(name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
    chart
        .draw_series(
            stats.iter().map(|&(x, v, lo, hi)| ErrorBar::new_vertical(x, lo, v, hi, colour.stroke_width(1), 5)),
        )
        .map_err(drawing)?;
    Ok(())
}

/// The legend of a sweep figure's first column, placed where a measure's curves are not: low
/// on the right for a rank correlation (its curves rise to 1), high on the right for an error.
pub fn sweep_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    measure: crate::paired::Measure,
) -> Result<(), PlotError> {
    let position = if measure == crate::paired::Measure::Spearman {
        SeriesLabelPosition::LowerRight
    } else {
        SeriesLabelPosition::UpperRight
    };
    legend(chart, position, Legend { opacity: 0.8, font: Some(10) })
}

/// `response-times.svg`: per round (`times`: round -> query index -> seconds), the median at
/// each query index over `people` participants.
pub fn response_times(
    rounds: &[String],
    times: &BTreeMap<String, BTreeMap<i64, Vec<f64>>>,
    people: usize,
) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = canvas_in(&mut svg, (900, 420))?;
        let max_i = times.values().flat_map(|m| m.keys()).max().copied().unwrap_or(10).max(1) as f64;
        let medians: Vec<(usize, Vec<(f64, f64)>)> = rounds
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let pts = times
                    .get(r)
                    .map(|m| m.iter().map(|(i, v)| (*i as f64 + 1.0, median(v).unwrap_or(0.0))).collect())
                    .unwrap_or_default();
                (k, pts)
            })
            .collect();
        let max_t = medians.iter().flat_map(|(_, p)| p.iter().map(|p| p.1)).fold(1.0f64, f64::max) * 1.1;
        let frame = Frame { caption_px: 18, margin: 10, x_labels: 36, y_labels: 50 };
        let mut chart = chart_on(&root, format!("Response time by query (median over {people} participants)"), frame)
            .build_cartesian_2d(0.5..max_i + 1.5, 0.0..max_t)
            .map_err(drawing)?;
        chart
            .configure_mesh()
            .x_desc("query")
            .y_desc("seconds")
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(drawing)?;
        for (k, pts) in medians {
            let colour = STUDY[k % STUDY.len()];
            chart
                .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                .map_err(drawing)?
                .label(rounds[k].clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
        }
        legend(&mut chart, SeriesLabelPosition::MiddleRight, Legend::PLAIN)?;
        root.present().map_err(drawing)?;
    }
    Ok(svg)
}

/// `likert.svg` and `ranking.svg`: one panel per round (`data`: round -> model -> item ->
/// values), a group per item, a bar per model with one SD, on `range`.
pub fn bars(
    rounds: &[String],
    data: &BTreeMap<String, BTreeMap<ModelVariant, Vec<Vec<f64>>>>,
    items: &[String],
    range: (f64, f64),
    y_desc: &str,
    people: usize,
) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = canvas_in(&mut svg, (360 * rounds.len().max(1) as u32, 420))?;
        let panels = root.split_evenly((1, rounds.len().max(1)));
        for (panel, round) in panels.iter().zip(rounds) {
            // in the protocol's order: the base feature, then by answers trained on
            let models: Vec<(&ModelVariant, &Vec<Vec<f64>>)> =
                data.get(round).map(|m| m.iter().collect()).unwrap_or_default();
            let n_models = models.len().max(1) as f64;
            let frame = Frame { caption_px: 16, margin: 8, x_labels: 30, y_labels: 40 };
            let mut chart = chart_on(panel, format!("{round} ({people} participants)"), frame)
                .build_cartesian_2d(0.0..items.len() as f64, range.0..range.1)
                .map_err(drawing)?;
            let labels = items.to_vec();
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(items.len() * 2 + 1)
                .x_label_formatter(&move |x| {
                    let k = x.floor() as usize;
                    if (x - x.floor() - 0.5).abs() < 0.26 {
                        labels.get(k).cloned().unwrap_or_default()
                    } else {
                        String::new()
                    }
                })
                .y_desc(y_desc)
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(drawing)?;
            for (m, (model, values)) in models.iter().enumerate() {
                let colour = STUDY[m % STUDY.len()];
                let width = 0.8 / n_models;
                let mut rects = Vec::new();
                let mut whiskers = Vec::new();
                for (k, v) in values.iter().enumerate().filter(|(_, v)| !v.is_empty()) {
                    let (mean, sd) = mean_sd(v).unwrap_or((0.0, 0.0));
                    let x0 = k as f64 + 0.1 + m as f64 * width;
                    rects.push(Rectangle::new([(x0, range.0), (x0 + width * 0.9, mean)], colour.filled()));
                    let xc = x0 + width * 0.45;
                    whiskers.push(PathElement::new(
                        vec![(xc, (mean - sd).max(range.0)), (xc, (mean + sd).min(range.1))],
                        BLACK,
                    ));
                }
                chart
                    .draw_series(rects)
                    .map_err(drawing)?
                    .label(model.to_string())
                    .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
                chart.draw_series(whiskers).map_err(drawing)?;
            }
            if !models.is_empty() {
                legend(&mut chart, SeriesLabelPosition::UpperRight, Legend::BOXED)?;
            }
        }
        root.present().map_err(drawing)?;
    }
    Ok(svg)
}

/// A panel of a figure.
type Panel<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// The paper's Figure 6 from an analysis: for the experimental rounds (those showing the
/// study's largest set of models), the composite Likert score (left, 1-7, S2 reversed) and the
/// rank (right, 1 = best) of each model by the answers it was trained on (0: the base feature),
/// a colour per round, mean with one SD. `attune analyze --figure` draws the same from a bundle.
pub fn figure_6(analysis: &Analysis) -> Result<String, PlotError> {
    let most = analysis.rounds.iter().map(|r| r.models.len()).max().unwrap_or(0);
    let rounds: Vec<&RoundAnalysis> = analysis.rounds.iter().filter(|r| r.models.len() == most && most > 0).collect();
    // the query counts across the rounds, in the protocol's order
    let mut models: Vec<ModelVariant> = rounds.iter().flat_map(|r| r.models.iter().copied()).collect();
    models.sort();
    models.dedup();
    let count = |m: &ModelVariant| match m {
        ModelVariant::Trained(n) => n.to_string(),
        ModelVariant::BaseFeature => "0 (base)".to_string(),
    };
    let mut svg = String::new();
    {
        let root = canvas_in(&mut svg, (960, 420))?;
        let (left, right) = root.split_horizontally(480);
        let panels: [(&Panel, &str, (f64, f64)); 2] = [
            (&left, "composite Likert score (1-7)", (1.0, 7.0)),
            (&right, "rank (1 = best)", (0.5, most as f64 + 0.5)),
        ];
        for (k, (panel, y_desc, range)) in panels.into_iter().enumerate() {
            let n = models.len().max(1);
            let caption =
                format!("{} ({} participants)", if k == 0 { "Likert" } else { "Ranking" }, analysis.participants);
            let frame = Frame { caption_px: 16, margin: 10, x_labels: 36, y_labels: 44 };
            let mut chart =
                chart_on(panel, caption, frame).build_cartesian_2d(0.0..n as f64, range.0..range.1).map_err(drawing)?;
            let labels: Vec<String> = models.iter().map(&count).collect();
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(n * 2 + 1)
                .x_label_formatter(&move |x| {
                    let i = x.floor() as usize;
                    if (x - x.floor() - 0.5).abs() < 0.26 {
                        labels.get(i).cloned().unwrap_or_default()
                    } else {
                        String::new()
                    }
                })
                .x_desc("queries the model was trained on")
                .y_desc(y_desc)
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(drawing)?;
            let width = 0.7 / rounds.len().max(1) as f64;
            for (j, round) in rounds.iter().enumerate() {
                let colour = STUDY[j % STUDY.len()];
                let samples = if k == 0 { &round.composite } else { &round.ranking };
                let points: Vec<(f64, f64, f64)> = models
                    .iter()
                    .enumerate()
                    .filter_map(|(i, m)| {
                        let s = samples.get(m)?;
                        let x = i as f64 + 0.15 + width * (j as f64 + 0.5);
                        Some((x, s.mean?, s.sd.unwrap_or(0.0)))
                    })
                    .collect();
                chart
                    .draw_series(points.iter().map(|&(x, mean, sd)| {
                        ErrorBar::new_vertical(
                            x,
                            (mean - sd).max(range.0),
                            mean,
                            (mean + sd).min(range.1),
                            colour.stroke_width(2),
                            8,
                        )
                    }))
                    .map_err(drawing)?
                    .label(round.round.to_string())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
                chart
                    .draw_series(points.iter().map(|&(x, mean, _)| Circle::new((x, mean), 4, colour.filled())))
                    .map_err(drawing)?;
            }
            if !rounds.is_empty() {
                legend(
                    &mut chart,
                    if k == 0 { SeriesLabelPosition::LowerRight } else { SeriesLabelPosition::UpperRight },
                    Legend::BOXED,
                )?;
            }
        }
        root.present().map_err(drawing)?;
    }
    Ok(svg)
}
