//! `attune bench ...`: throughput figures for BENCHMARKS.md.

use crate::cli::states::parse_env;
use attune_sim::{Environment, StateSet};
use clap::{Args, Subcommand};
use std::time::Instant;

/// Benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// States per second of the full pipeline (target draw, IK with restarts, collision checks,
    /// context draw, normalisation).
    States(BenchStatesArgs),
    /// Time to train one calibrated feature (Table 1 settings) on M simulated answers, one thread.
    Calibrated(super::bench_calibrated::BenchCalibratedArgs),
    /// Frame time (render + readback, JPEG, PNG) of a query state with a point cloud.
    Render(BenchRenderArgs),
    /// Camera-to-frame latency of the render stream: a server on loopback, one WebSocket client
    /// sending camera changes one at a time.
    Stream(BenchStreamArgs),
    /// `/api/health` latency on fresh connections, with none and then with N half-open
    /// connections (each sent half a request's headers) held against the server.
    Connections(BenchConnectionsArgs),
    /// Frame time of the largest frame each screen of the browser test's matrix gets (the sizes
    /// the browser asked for, as the end-to-end test recorded them), and of the largest frame the
    /// server draws at all.
    Screens(BenchScreensArgs),
    /// Latency of every view the researcher's console polls, and the server's memory while it
    /// exports the bundle, for a study of N participants copied from one simulated walk.
    Console(super::bench_console::BenchConsoleArgs),
    /// Time to choose one query of an active round, per strategy, as the study runs it.
    Choice(super::bench_choice::BenchChoiceArgs),
    /// A recruiting launch: N participants at once looking at and answering queries; frames a
    /// second, camera-to-frame and answer latencies, the frame cache's hit rate.
    Launch(super::bench_launch::BenchLaunchArgs),
    /// Time to train a population prior of N earlier participants (each kind of start) and one
    /// person's warm start from it, as a study's trainer does.
    Prior(super::bench_prior::BenchPriorArgs),
    /// What a reward round costs in the break: a participant's reward over their calibrated
    /// features and over the base features, one context's trajectory set and its induced
    /// trajectory.
    Reward(super::bench_reward::BenchRewardArgs),
    /// A reward round's animations: N participants loading both behaviours of a comparison at
    /// once, with nothing drawn ahead and with the frames drawn in the break.
    Playback(super::bench_playback::BenchPlaybackArgs),
}

/// Arguments of `attune bench screens`.
#[derive(Debug, Args)]
pub struct BenchScreensArgs {
    /// The screens and the frames they got: `screens.json` as the end-to-end test writes it
    /// (`ATTUNE_UPDATE_SCREENSHOTS=1 cargo test -p attune --test browser` updates the committed one).
    #[arg(long, default_value = "docs/ui/screens.json")]
    pub from: std::path::PathBuf,
    /// Frames timed per screen.
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub frames: u64,
}

/// One screen of the browser test, as `web/tests/e2e.mjs` records it.
#[derive(Debug, serde::Deserialize)]
struct ScreenFrames {
    screen: String,
    viewport: String,
    dpr: f64,
    view_css: String,
    /// The query view's frame, `WxH`.
    frame: String,
    /// The inspection view's frame, `WxH`.
    inspect_frame: Option<String>,
}

fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s.split_once('x').ok_or_else(|| anyhow::anyhow!("`{s}` is not a size WxH"))?;
    Ok((w.parse()?, h.parse()?))
}

/// Arguments of `attune bench render`.
#[derive(Debug, Args)]
pub struct BenchRenderArgs {
    /// Points in the cloud.
    #[arg(long, default_value_t = 8000, value_parser = clap::value_parser!(u64).range(0..=10_000))]
    pub points: u64,
    /// Frames timed.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub frames: u64,
    /// Image width (px).
    #[arg(long, default_value_t = 960)]
    pub width: u32,
    /// Image height (px).
    #[arg(long, default_value_t = 540)]
    pub height: u32,
    /// Time every way of smoothing edges in the same run (none, FXAA, 4x MSAA), twice each in
    /// turn, instead of the renderer's default alone.
    #[arg(long)]
    pub compare_antialiasing: bool,
}

/// Arguments of `attune bench stream`.
#[derive(Debug, Args)]
pub struct BenchStreamArgs {
    /// Camera changes sent (one at a time: each waits for its frame).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub frames: u64,
    /// Folder of study protocols (the demo study is used).
    #[arg(long, default_value = "studies")]
    pub studies: std::path::PathBuf,
    /// Then again while another participant floods the stream from this many sockets (0: no
    /// flood); the server's own limits (4 sockets a session) apply.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=1000))]
    pub flood_sockets: u64,
    /// Width of the flood's frames (16:9).
    #[arg(long, default_value_t = 1920)]
    pub flood_width: u32,
    /// Encoding of the flood's frames.
    #[arg(long, value_enum, default_value_t = FloodFormat::Png)]
    pub flood_format: FloodFormat,
}

/// The encoding of the flood's frames (`--flood-format`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FloodFormat {
    /// Lossless, the larger frames.
    Png,
    /// Lossy, as the live view streams.
    Jpeg,
}

impl FloodFormat {
    /// The stream's own name of the encoding.
    pub fn image_format(self) -> attune_service::rendering::ImageFormat {
        match self {
            FloodFormat::Png => attune_service::rendering::ImageFormat::Png,
            FloodFormat::Jpeg => attune_service::rendering::ImageFormat::Jpeg,
        }
    }
}

/// Arguments of `attune bench connections`.
#[derive(Debug, Args)]
pub struct BenchConnectionsArgs {
    /// Half-open connections held during the second measurement.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(0..=100_000))]
    pub half_open: u64,
    /// Requests timed in each measurement (one at a time, each on a new connection).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub requests: u64,
    /// Folder of study protocols.
    #[arg(long, default_value = "studies")]
    pub studies: std::path::PathBuf,
}

/// Arguments of `attune bench states`.
#[derive(Debug, Args)]
pub struct BenchStatesArgs {
    /// Environment (default: all three).
    #[arg(long, value_parser = parse_env)]
    pub env: Option<Environment>,
    /// States per run.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub n: u64,
    /// Runs per environment; the median is reported.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub repeat: u64,
    /// Worker threads (1 measures one core).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: u64,
    /// Seed of the first run; run k uses seed + k.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(cmd: BenchCommand) -> anyhow::Result<()> {
    match cmd {
        BenchCommand::States(a) => states(a),
        BenchCommand::Calibrated(a) => super::bench_calibrated::run(a),
        BenchCommand::Console(a) => super::bench_console::run(a),
        BenchCommand::Choice(a) => super::bench_choice::run(a),
        BenchCommand::Launch(a) => super::bench_launch::run(a),
        BenchCommand::Prior(a) => super::bench_prior::run(a),
        BenchCommand::Reward(a) => super::bench_reward::run(a),
        BenchCommand::Playback(a) => super::bench_playback::run(a),
        BenchCommand::Render(a) => render(a),
        BenchCommand::Stream(a) => super::bench_stream::run(a),
        BenchCommand::Connections(a) => super::bench_stream::connections(a),
        BenchCommand::Screens(a) => screens(a),
    }
}

fn screens(a: BenchScreensArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&a.from).map_err(|e| anyhow::anyhow!("--from {}: {e}", a.from.display()))?;
    let screens: Vec<ScreenFrames> = serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("--from {}: not the browser test's screens.json: {e}", a.from.display()))?;
    let frame = heaviest_frame(8000)?;
    let renderer = attune_render::Renderer::new()?;
    let limits = attune_service::rendering::FrameLimits::for_adapter(renderer.is_software(), renderer.max_side());
    println!(
        "{} ({}), {} shapes and {} points, {} frames each; target: under {} ms",
        renderer.adapter_info(),
        if renderer.is_software() { "a CPU rasteriser" } else { "a GPU" },
        frame.shapes.len(),
        frame.points.as_ref().map_or(0, |p| p.positions.len()),
        a.frames,
        attune_service::rendering::FRAME_BUDGET_MS
    );
    println!(
        "| screen | viewport | density | view (CSS px) | largest frame | Mpx | render + readback (ms) | JPEG q80 (ms) | frame median (ms) | frame p95 (ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    /// A table row: what the screen is, and the frame to time.
    struct Row {
        name: String,
        viewport: String,
        dpr: String,
        css: String,
        size: (u32, u32),
    }
    let mut rows = Vec::new();
    for s in &screens {
        let mut size = parse_size(&s.frame)?;
        if let Some(i) = &s.inspect_frame {
            let other = parse_size(i)?;
            if u64::from(other.0) * u64::from(other.1) > u64::from(size.0) * u64::from(size.1) {
                size = other;
            }
        }
        rows.push(Row {
            name: s.screen.clone(),
            viewport: s.viewport.clone(),
            dpr: format!("{}x", s.dpr),
            css: s.view_css.clone(),
            size,
        });
    }
    let full = limits.fit(1920, 1080).map_err(anyhow::Error::msg)?;
    let dash = || "-".to_string();
    rows.push(Row {
        name: "largest frame drawn (a snapshot)".into(),
        viewport: dash(),
        dpr: dash(),
        css: dash(),
        size: full,
    });
    let bar = super::progress_bar(rows.len() as u64, "screens");
    let mut lines = Vec::new();
    for Row { name, viewport, dpr, css, size: (w, h) } in rows {
        let t = attune_render::bench::frame_times(&renderer, &frame, w, h, a.frames as usize)?;
        let total = |p: fn(&attune_render::bench::StageTimes) -> f64| p(&t.render) + p(&t.jpeg);
        lines.push(format!(
            "| {name} | {viewport} | {dpr} | {css} | {w}x{h} | {:.2} | {:.1} | {:.1} | {:.1} | {:.1} |",
            f64::from(w * h) / 1e6,
            t.render.median_ms,
            t.jpeg.median_ms,
            total(|s| s.median_ms),
            total(|s| s.p95_ms)
        ));
        bar.inc(1);
    }
    bar.finish_and_clear();
    for l in lines {
        println!("{l}");
    }
    Ok(())
}

/// The heaviest frame the study shows: the Utensil scene with the arm and `points` workspace
/// points of the stove feature on top.
fn heaviest_frame(points: usize) -> anyhow::Result<attune_render::Frame> {
    let env = Environment::Utensil;
    let set = StateSet::sample(env, points.max(1), 0, super::default_threads(), |_| {})?;
    let states: Vec<attune_sim::State> = set.states.iter().take(points).map(|s| s.state).collect();
    let values: Vec<f32> = states.iter().map(|s| set.normalization.normalized(s)[2] as f32).collect();
    let mut frame =
        attune_view::feature_frame(env, &states, &values, (attune_sim::ContextElement::Heat, 1.0), "stove", &[]);
    frame.shapes.extend(attune_view::arm_shapes(env, &set.states[0]));
    Ok(frame)
}

fn states(a: BenchStatesArgs) -> anyhow::Result<()> {
    let envs = a.env.map(|e| vec![e]).unwrap_or_else(|| Environment::ALL.to_vec());
    println!(
        "| environment | states | threads | median (s) | min (s) | states/s (median) | targets per state | IK starts per state |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for env in envs {
        let mut times = Vec::new();
        let (mut drawn, mut starts) = (0.0, 0.0);
        for k in 0..a.repeat {
            let t = Instant::now();
            let set = StateSet::sample(env, a.n as usize, a.seed + k, a.threads as usize, |_| {})?;
            times.push(t.elapsed().as_secs_f64());
            drawn = set.states.iter().map(|s| s.targets_drawn as f64).sum::<f64>() / set.len() as f64;
            starts = set.states.iter().map(|s| s.ik_starts as f64).sum::<f64>() / set.len() as f64;
        }
        times.sort_by(f64::total_cmp);
        let median = attune_study::stats::quantile_sorted(&times, 0.5).unwrap_or(0.0);
        println!(
            "| {} | {} | {} | {:.3} | {:.3} | {:.0} | {:.2} | {:.2} |",
            env.title(),
            a.n,
            a.threads,
            median,
            times[0],
            a.n as f64 / median,
            drawn,
            starts
        );
    }
    Ok(())
}

fn render(a: BenchRenderArgs) -> anyhow::Result<()> {
    let frame = heaviest_frame(a.points as usize)?;
    let points = frame.points.as_ref().map_or(0, |p| p.positions.len());
    println!("{} shapes, {points} points, {}x{}:", frame.shapes.len(), a.width, a.height);
    if !a.compare_antialiasing {
        let renderer = attune_render::Renderer::new()?;
        let times = attune_render::bench::frame_times(&renderer, &frame, a.width, a.height, a.frames as usize)?;
        println!("{} ({:?})", renderer.adapter_info(), renderer.antialiasing());
        println!("{times}");
        let total = times.render.median_ms + times.jpeg.median_ms;
        println!("frame (render + readback + JPEG q80), median: {total:.2} ms");
        return Ok(());
    }
    use attune_render::{Antialiasing, Renderer, RendererOptions};
    let backends = RendererOptions::from_env().backends;
    let modes = [Antialiasing::Off, Antialiasing::Fxaa, Antialiasing::Msaa4];
    let renderers: Vec<Renderer> = modes
        .iter()
        .map(|&antialiasing| Renderer::with_options(RendererOptions { backends, antialiasing }))
        .collect::<Result<_, _>>()?;
    println!("{}; each mode twice, in turn", renderers[0].adapter_info());
    println!("| edges | run | render + readback median (p95) | JPEG q80 median | frame median |");
    println!("|---|---|---|---|---|");
    let mut medians = vec![Vec::new(); modes.len()];
    for run in 1..=2 {
        for (k, r) in renderers.iter().enumerate() {
            let t = attune_render::bench::frame_times(r, &frame, a.width, a.height, a.frames as usize)?;
            let total = t.render.median_ms + t.jpeg.median_ms;
            medians[k].push(total);
            println!(
                "| {:?} | {run} | {:.2} ms ({:.2}) | {:.2} ms | {total:.2} ms |",
                r.antialiasing(),
                t.render.median_ms,
                t.render.p95_ms,
                t.jpeg.median_ms
            );
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    for (k, r) in renderers.iter().enumerate().skip(1) {
        println!(
            "{:?} / {:?}: {:.2}x the frame time",
            r.antialiasing(),
            renderers[0].antialiasing(),
            mean(&medians[k]) / mean(&medians[0])
        );
    }
    Ok(())
}
