//! `attune bench playback`: what a reward round's animations cost with N participants at once.
//! A server on loopback (temporary SQLite, the renderer, the trainer) with the demo study
//! followed by a reward round; N participants walk it over HTTP to their first behaviour
//! comparison (each answering at random, seeded, so that their rewards differ), then all load
//! both behaviours' frames at once, as the page does: 960x540 JPEG from the front camera, one
//! frame at a time per participant over their render stream.
//!
//! Run twice: with nothing drawn ahead (every frame drawn when asked), and with the frames drawn
//! in the break (the server queues every behaviour frame when the participant's reward job is
//! stored and draws them in idle render time, so the page finds them in the frame cache). The
//! page plays from the frames it loaded, so playback is smooth once they are in; what decides
//! the experience is how long the load takes, and whether frames arrive at 12 a second or more
//! while it does.

use crate::cli::bench_stream::{bench_limits, frame, open, q, server};
use anyhow::{Context, bail};
use attune_http::participant::{CurrentStep, Joined, QueryView, RewardQueryView};
use attune_http::walk::{Move, Steady, answer_body, next_move, reward_answer_body};
use attune_service::rendering::Rendering;
use attune_sim::Answer;
use attune_study::screen::StepScreen;
use clap::Args;
use serde_json::json;
use std::time::{Duration, Instant};

/// Arguments of `attune bench playback`.
#[derive(Debug, Args)]
pub struct BenchPlaybackArgs {
    /// Participants loading their behaviours at once.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=200))]
    pub participants: u64,
}

/// The demo study with a reward round after its stove round: 5 reward queries, two contexts.
const REWARD_ROUND: &str = r#"
[[rounds]]
kind = "reward"
id = "reward"
environment = "utensil"
features_from = ["stove"]
base_features = ["human", "point"]
queries = 5
inspection_contexts = [{ heat = 0.0, sharpness = 1.0 }, { heat = 1.0, sharpness = 0.0 }]
"#;

pub fn run(a: BenchPlaybackArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(bench(a))
}

/// What one run measured.
struct Loaded {
    /// Per participant: seconds to load both behaviours.
    seconds: Vec<f64>,
    /// Per frame: request to bytes (ms).
    latencies: Vec<f64>,
    /// Frames found in the frame cache (render time 0), of all.
    cached: usize,
    frames: usize,
    /// Render-thread time spent while loading (ms).
    busy_ms: u64,
    /// Render-thread time spent before the load, all of it drawing ahead in the breaks (no
    /// viewer has a stream open then) (ms), and the frames drawn so.
    ahead: (u64, u64),
    wall: f64,
}

async fn bench(a: BenchPlaybackArgs) -> anyhow::Result<()> {
    let demo =
        std::fs::read_to_string("studies/demo.toml").context("reading studies/demo.toml (run from the repository)")?;
    let at = demo.find("[counterbalance]").context("the demo study has a [counterbalance] table")?;
    let text =
        format!("{}{REWARD_ROUND}\n{}", &demo[..at], &demo[at..]).replacen("slug = \"demo\"", "slug = \"playback\"", 1);
    let studies = std::env::temp_dir().join(format!("attune-bench-playback-{}", std::process::id()));
    std::fs::create_dir_all(&studies)?;
    std::fs::write(studies.join("playback.toml"), text)?;
    let rendering = tokio::task::spawn_blocking(|| Rendering::start(None)).await?;
    let adapter = match &rendering {
        Rendering::Ready { adapter, .. } => adapter.clone(),
        Rendering::Unavailable(hint) => bail!("no renderer: {hint}"),
    };
    let frames_each = 2 * attune_study::protocol::BEHAVIOUR_FRAMES;
    println!(
        "{} participants at once, each loading 2 behaviours x {} frames at 960x540 JPEG, {adapter}:",
        a.participants,
        attune_study::protocol::BEHAVIOUR_FRAMES
    );
    for (what, ahead) in [("nothing drawn ahead", false), ("drawn in the break", true)] {
        let limits =
            if ahead { attune_http::limits::Limits { draw_ahead: 64, ..bench_limits() } } else { bench_limits() };
        let r = once(&studies, rendering.clone(), limits, a.participants, ahead).await?;
        let mut s = r.seconds.clone();
        s.sort_by(f64::total_cmp);
        let mut l = r.latencies.clone();
        l.sort_by(f64::total_cmp);
        let slowest = s.last().copied().unwrap_or(0.0);
        println!(
            "  {what}: load p50 {:.2} s, slowest {:.2} s ({:.0} frames a second for the slowest participant); frame p50 {:.1} ms, p99 {:.1} ms; {} of {} frames from the cache; render thread {:.2} s busy during the load of {:.2} s",
            q(&s, 0.5),
            slowest,
            frames_each as f64 / slowest.max(1e-9),
            q(&l, 0.5),
            q(&l, 0.99),
            r.cached,
            r.frames,
            r.busy_ms as f64 / 1e3,
            r.wall
        );
        if ahead {
            println!(
                "    drawn ahead in the breaks: {} frames, {:.2} s of render time ({:.1} ms a frame)",
                r.ahead.1,
                r.ahead.0 as f64 / 1e3,
                r.ahead.0 as f64 / r.ahead.1.max(1) as f64
            );
        }
    }
    rendering.stop().await;
    let _ = std::fs::remove_dir_all(&studies);
    Ok(())
}

/// One run on a fresh server: everyone walks to the comparison, then loads at once.
async fn once(
    studies: &std::path::Path,
    rendering: Rendering,
    limits: attune_http::limits::Limits,
    participants: u64,
    ahead: bool,
) -> anyhow::Result<Loaded> {
    let (addr, dir, state) = server(studies, rendering, 512 * 1024 * 1024, limits).await?;
    let _trainer =
        attune_service::trainer::spawn(state.service.clone(), attune_service::trainer::Training::with_workers(2));
    let base = format!("http://{addr}");
    let http = reqwest::Client::new();
    let bar = super::progress_bar(participants, "participants walking to their comparison");
    let mut walks = Vec::new();
    for k in 0..participants {
        let (http, base, bar) = (http.clone(), base.clone(), bar.clone());
        walks.push(tokio::spawn(async move {
            let t = to_behaviour(&http, &base, k).await;
            bar.inc(1);
            t
        }));
    }
    let mut tokens = Vec::new();
    for w in walks {
        tokens.push(w.await??);
    }
    bar.finish_and_clear();
    if ahead {
        // The frames queued in the breaks are drawn in idle render time: wait until they are.
        let until = Instant::now() + Duration::from_secs(600);
        while state.rendering.load().ahead_waiting > 0 && Instant::now() < until {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    let start_load = state.rendering.load();
    let started = Instant::now();
    let mut loads = Vec::new();
    for token in tokens {
        loads.push(tokio::spawn(async move { load(addr, &token).await }));
    }
    let (mut seconds, mut latencies, mut cached) = (Vec::new(), Vec::new(), 0);
    for l in loads {
        let (s, lat, c) = l.await??;
        seconds.push(s);
        latencies.extend(lat);
        cached += c;
    }
    let wall = started.elapsed().as_secs_f64();
    let end = state.rendering.load();
    let _ = std::fs::remove_dir_all(&dir);
    Ok(Loaded {
        frames: latencies.len(),
        seconds,
        latencies,
        cached,
        busy_ms: end.busy_ms - start_load.busy_ms,
        ahead: (start_load.busy_ms, start_load.drawn_ahead),
        wall,
    })
}

/// Joins the study and walks it (the shared walk) to the first comparison, answering every query
/// at random (seeded by `k`): participants who answer alike would learn the same rewards and
/// share every frame, which people do not.
async fn to_behaviour(http: &reqwest::Client, base: &str, k: u64) -> anyhow::Result<String> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(k);
    let joined: Joined =
        http.post(format!("{base}/api/studies/playback/join")).json(&json!({})).send().await?.json().await?;
    let token = joined.token;
    for _ in 0..500 {
        let step: CurrentStep =
            http.get(format!("{base}/api/session/step?wait_ms=10000")).bearer_auth(&token).send().await?.json().await?;
        if matches!(step.step.screen, StepScreen::Behaviour { .. }) {
            return Ok(token);
        }
        match next_move(&step.step, &mut Steady) {
            Move::Complete(c) => {
                http.post(format!("{base}/api/session/steps"))
                    .bearer_auth(&token)
                    .json(&c)
                    .send()
                    .await?
                    .error_for_status()?;
            }
            Move::Answer => {
                let q: QueryView =
                    http.get(format!("{base}/api/session/query")).bearer_auth(&token).send().await?.json().await?;
                let body = answer_body(&q, Answer::ALL[rng.random_range(0..3)], 1000);
                http.post(format!("{base}/api/session/answer"))
                    .bearer_auth(&token)
                    .json(&body)
                    .send()
                    .await?
                    .error_for_status()?;
            }
            Move::AnswerReward => {
                let url = format!("{base}/api/session/reward-query");
                let q: RewardQueryView = http.get(url).bearer_auth(&token).send().await?.json().await?;
                let body = reward_answer_body(&q, Answer::ALL[rng.random_range(0..3)], 1000);
                http.post(format!("{base}/api/session/answer"))
                    .bearer_auth(&token)
                    .json(&body)
                    .send()
                    .await?
                    .error_for_status()?;
            }
            Move::Wait => {}
            Move::Done { .. } => bail!("the study ended before a behaviour comparison"),
        }
    }
    bail!("no behaviour comparison within 500 steps")
}

/// Loads both behaviours' frames as the page does; seconds, per-frame latencies (ms) and the
/// frames that came from the cache.
async fn load(addr: std::net::SocketAddr, token: &str) -> anyhow::Result<(f64, Vec<f64>, usize)> {
    let mut ws = open(addr, token).await?.map_err(|m| anyhow::anyhow!("the stream refused: {m:?}"))?;
    let started = Instant::now();
    let (mut latencies, mut cached) = (Vec::new(), 0);
    let mut seq = 0u64;
    for which in [1, 2] {
        for f in 0..attune_study::protocol::BEHAVIOUR_FRAMES {
            let view = json!({ "type": "view", "seq": seq, "show": { "kind": "behaviour", "which": which, "frame": f },
                "preset": "front", "width": 960, "height": 540 });
            seq += 1;
            let sent = Instant::now();
            let (meta, _) = frame(&mut ws, view).await?;
            latencies.push(sent.elapsed().as_secs_f64() * 1e3);
            cached += usize::from(meta.render_ms == 0.0);
        }
    }
    Ok((started.elapsed().as_secs_f64(), latencies, cached))
}
