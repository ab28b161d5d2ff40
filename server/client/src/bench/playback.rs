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

use super::loopback::{Loopback, bench_limits, frame, open_accepted, q, start_rendering};
use crate::{BenchError, NewBar};
use attune_http::participant::{CurrentStep, Joined, QueryView, RewardQueryView};
use attune_http::walk::{Move, Steady, answer_body, next_move, reward_answer_body};
use attune_service::rendering::Rendering;
use attune_sim::Answer;
use attune_study::screen::StepScreen;
use rand::{RngExt, SeedableRng};
use serde_json::json;
use std::path::Path;
use std::time::{Duration, Instant};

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

/// What one run measured.
#[derive(Clone, Debug)]
pub struct Loaded {
    /// How the run drew its frames.
    pub what: &'static str,
    /// Whether frames were drawn ahead in the break.
    pub ahead_drawn: bool,
    /// Per participant: seconds to load both behaviours, sorted.
    pub seconds: Vec<f64>,
    /// Per frame: request to bytes (ms), sorted.
    pub latencies: Vec<f64>,
    /// Frames found in the frame cache (render time 0), of all.
    pub cached: usize,
    /// Frames loaded.
    pub frames: usize,
    /// Render-thread time spent while loading (ms).
    pub busy_ms: u64,
    /// Render-thread time spent before the load, all of it drawing ahead in the breaks (no
    /// viewer has a stream open then) (ms), and the frames drawn so.
    pub ahead: (u64, u64),
    /// Seconds the load took.
    pub wall: f64,
}

/// What `attune bench playback` measured; shown as its report.
#[derive(Clone, Debug)]
pub struct PlaybackReport {
    /// Participants loading at once.
    pub participants: u64,
    /// The renderer's adapter.
    pub adapter: String,
    /// Nothing drawn ahead, then drawn in the break.
    pub runs: Vec<Loaded>,
}

/// Runs `attune bench playback` from the repository's root (it reads `studies/demo.toml`).
pub async fn playback(participants: u64, new_bar: &NewBar) -> Result<PlaybackReport, BenchError> {
    let studies = playback_study()?;
    let (rendering, adapter) = start_rendering().await?;
    let mut runs = Vec::new();
    for (what, ahead) in [("nothing drawn ahead", false), ("drawn in the break", true)] {
        let limits =
            if ahead { attune_http::limits::Limits { draw_ahead: 64, ..bench_limits() } } else { bench_limits() };
        runs.push(once(&studies, rendering.clone(), limits, participants, (what, ahead), new_bar).await?);
    }
    rendering.stop().await;
    let _ = std::fs::remove_dir_all(&studies);
    Ok(PlaybackReport { participants, adapter, runs })
}

/// A scratch folder with the demo study and a reward round, as study `playback`.
fn playback_study() -> Result<std::path::PathBuf, BenchError> {
    let demo = std::fs::read_to_string("studies/demo.toml")
        .map_err(|e| BenchError::Unexpected(format!("reading studies/demo.toml (run from the repository): {e}")))?;
    let at = demo
        .find("[counterbalance]")
        .ok_or_else(|| BenchError::Unexpected("the demo study has a [counterbalance] table".to_string()))?;
    let text =
        format!("{}{REWARD_ROUND}\n{}", &demo[..at], &demo[at..]).replacen("slug = \"demo\"", "slug = \"playback\"", 1);
    let studies = std::env::temp_dir().join(format!("attune-bench-playback-{}", std::process::id()));
    std::fs::create_dir_all(&studies)?;
    std::fs::write(studies.join("playback.toml"), text)?;
    Ok(studies)
}

/// One run on a fresh server: everyone walks to the comparison, then loads at once.
async fn once(
    studies: &Path,
    rendering: Rendering,
    limits: attune_http::limits::Limits,
    participants: u64,
    (what, ahead): (&'static str, bool),
    new_bar: &NewBar,
) -> Result<Loaded, BenchError> {
    let server = Loopback::start(studies, rendering, 512 * 1024 * 1024, limits).await?;
    let state = &server.state;
    let _trainer =
        attune_service::trainer::spawn(state.service.clone(), attune_service::trainer::Training::with_workers(2));
    let tokens = everyone_to_behaviour(&server.base(), participants, new_bar).await?;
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
        let addr = server.addr;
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
    server.remove_scratch();
    seconds.sort_by(f64::total_cmp);
    latencies.sort_by(f64::total_cmp);
    Ok(Loaded {
        what,
        ahead_drawn: ahead,
        frames: latencies.len(),
        seconds,
        latencies,
        cached,
        busy_ms: end.busy_ms - start_load.busy_ms,
        ahead: (start_load.busy_ms, start_load.drawn_ahead),
        wall,
    })
}

/// Every participant walked to their comparison at once; their session tokens.
async fn everyone_to_behaviour(base: &str, participants: u64, new_bar: &NewBar) -> Result<Vec<String>, BenchError> {
    let http = reqwest::Client::new();
    let bar = new_bar(participants, "participants walking to their comparison");
    let mut walks = Vec::new();
    for k in 0..participants {
        let (http, base, bar) = (http.clone(), base.to_string(), bar.clone());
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
    Ok(tokens)
}

/// Joins the study and walks it (the shared walk) to the first comparison, answering every query
/// at random (seeded by `k`): participants who answer alike would learn the same rewards and
/// share every frame, which people do not.
async fn to_behaviour(http: &reqwest::Client, base: &str, k: u64) -> Result<String, BenchError> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(k);
    let joined: Joined =
        http.post(format!("{base}/api/studies/playback/join")).json(&json!({})).send().await?.json().await?;
    let token = joined.token;
    for _ in 0..500 {
        let url = format!("{base}/api/session/step?wait_ms=10000");
        let step: CurrentStep = http.get(url).bearer_auth(&token).send().await?.json().await?;
        if matches!(step.step.screen, StepScreen::Behaviour { .. }) {
            return Ok(token);
        }
        let answer = match next_move(&step.step, &mut Steady) {
            Move::Complete(c) => {
                let url = format!("{base}/api/session/steps");
                http.post(url).bearer_auth(&token).json(&c).send().await?.error_for_status()?;
                continue;
            }
            Move::Answer => {
                let q: QueryView =
                    http.get(format!("{base}/api/session/query")).bearer_auth(&token).send().await?.json().await?;
                serde_json::to_value(answer_body(&q, Answer::ALL[rng.random_range(0..3)], 1000))?
            }
            Move::AnswerReward => {
                let url = format!("{base}/api/session/reward-query");
                let q: RewardQueryView = http.get(url).bearer_auth(&token).send().await?.json().await?;
                serde_json::to_value(reward_answer_body(&q, Answer::ALL[rng.random_range(0..3)], 1000))?
            }
            Move::Wait => continue,
            Move::Done { .. } => {
                return Err(BenchError::Unexpected("the study ended before a behaviour comparison".into()));
            }
        };
        let url = format!("{base}/api/session/answer");
        http.post(url).bearer_auth(&token).json(&answer).send().await?.error_for_status()?;
    }
    Err(BenchError::Unexpected("no behaviour comparison within 500 steps".into()))
}

/// Loads both behaviours' frames as the page does; seconds, per-frame latencies (ms) and the
/// frames that came from the cache.
async fn load(addr: std::net::SocketAddr, token: &str) -> Result<(f64, Vec<f64>, usize), BenchError> {
    let mut ws = open_accepted(addr, token).await?;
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

impl std::fmt::Display for PlaybackReport {
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let frames_each = 2 * attune_study::protocol::BEHAVIOUR_FRAMES;
        writeln!(
            out,
            "{} participants at once, each loading 2 behaviours x {} frames at 960x540 JPEG, {}:",
            self.participants,
            attune_study::protocol::BEHAVIOUR_FRAMES,
            self.adapter
        )?;
        for r in &self.runs {
            let (s, l) = (&r.seconds, &r.latencies);
            let slowest = s.last().copied().unwrap_or(0.0);
            writeln!(
                out,
                "  {}: load p50 {:.2} s, slowest {:.2} s ({:.0} frames a second for the slowest participant); frame p50 {:.1} ms, p99 {:.1} ms; {} of {} frames from the cache; render thread {:.2} s busy during the load of {:.2} s",
                r.what,
                q(s, 0.5),
                slowest,
                frames_each as f64 / slowest.max(1e-9),
                q(l, 0.5),
                q(l, 0.99),
                r.cached,
                r.frames,
                r.busy_ms as f64 / 1e3,
                r.wall
            )?;
            if r.ahead_drawn {
                writeln!(
                    out,
                    "    drawn ahead in the breaks: {} frames, {:.2} s of render time ({:.1} ms a frame)",
                    r.ahead.1,
                    r.ahead.0 as f64 / 1e3,
                    r.ahead.0 as f64 / r.ahead.1.max(1) as f64
                )?;
            }
        }
        Ok(())
    }
}
