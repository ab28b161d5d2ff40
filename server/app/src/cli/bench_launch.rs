//! `attune bench launch`: a recruiting launch on this machine. N participants arrive within a
//! few seconds at a real server (in this process, over loopback, SQLite, the demo study), each
//! walks to their first query, opens the render stream and, for every query, looks at it as
//! people do (state 1 and state 2 at the front camera, toggled back and forth, then a small
//! orbit of their own: seven views a query, spread over the query's seconds) and answers it.
//! Like the browser, a participant does not ask again for a view it was sent (state 1 and 2 at
//! the front camera the second time), unless `--browser-keeps false`.
//! Printed per N: views a second, camera-to-frame latency over all views (p50, p95, p99; a view
//! the browser kept is on screen at once and counts as 0 ms), answer acknowledgement latency
//! (p50, p99), the share of views the browser kept, the frame cache's hit rate, and the frames
//! drawn ahead and how many were asked for.

use crate::cli::bench_stream::{bench_limits, frame, open, participant_at_query, q, server};
use anyhow::{Context, bail};
use attune_http::participant::{AnswerAck, CurrentStep, QueryView};
use attune_http::walk::{Move, Steady, answer_body, next_move};
use attune_service::rendering::Rendering;
use clap::Args;
use rand::{RngExt, SeedableRng};
use serde_json::json;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Arguments of `attune bench launch`.
#[derive(Debug, Args)]
pub struct BenchLaunchArgs {
    /// Participants at once; several (comma-separated) run one after another, each on a fresh
    /// server.
    #[arg(long, value_delimiter = ',', default_value = "50,100")]
    pub participants: Vec<u64>,
    /// Queries each participant answers.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub queries: u64,
    /// Seconds a participant spends on a query (its seven views are spread over them).
    #[arg(long, default_value_t = 6.0)]
    pub query_seconds: f64,
    /// Seconds over which the participants arrive.
    #[arg(long, default_value_t = 5.0)]
    pub arrival_seconds: f64,
    /// The server's frame cache (MB; 0: every view drawn afresh, as before the cache).
    #[arg(long, default_value_t = attune_service::FRAME_CACHE_BYTES >> 20)]
    pub frame_cache_mb: u64,
    /// The server's `--overload-backlog` (0: live views always drawn at the size asked).
    #[arg(long, default_value_t = attune_http::limits::Limits::default().overload_backlog as u64)]
    pub overload_backlog: u64,
    /// The server's `--overload-min-scale` (0.25 to 1).
    #[arg(long, default_value_t = attune_http::limits::Limits::default().overload_min_scale)]
    pub overload_min_scale: f64,
    /// The server's `--draw-ahead` (0: nothing drawn ahead).
    #[arg(long, default_value_t = attune_http::limits::Limits::default().draw_ahead as u64)]
    pub draw_ahead: u64,
    /// Whether a participant's browser shows the frames it was sent when it goes back to a view,
    /// as web/viewer.js does (false: every view is asked for, as before it did).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub browser_keeps: bool,
    /// Folder of study protocols (the demo study is used).
    #[arg(long, default_value = "studies")]
    pub studies: std::path::PathBuf,
    /// Seed of the arrivals and the participants' orbits.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(a: BenchLaunchArgs) -> anyhow::Result<()> {
    if !(a.query_seconds > 0.0 && a.arrival_seconds >= 0.0) {
        bail!("--query-seconds must be above 0 and --arrival-seconds at least 0");
    }
    if !(0.25..=1.0).contains(&a.overload_min_scale) {
        bail!("--overload-min-scale must be within 0.25..=1, got {}", a.overload_min_scale);
    }
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(bench(a))
}

#[derive(Default)]
struct Tally {
    camera_to_frame_ms: Vec<f64>,
    ack_ms: Vec<f64>,
    /// Views shown from the frames the browser kept (no request).
    kept: u64,
    failures: Vec<String>,
}

async fn bench(a: BenchLaunchArgs) -> anyhow::Result<()> {
    let rendering = Rendering::start(None);
    if let Rendering::Unavailable(why) = &rendering {
        bail!("no renderer on this machine: {why}");
    }
    println!(
        "{} queries a participant, {} s a query, arrivals within {} s, frame cache {} MB, overload backlog {} (down to {} a side), draw ahead {}, browser keeps frames {}, seed {}",
        a.queries,
        a.query_seconds,
        a.arrival_seconds,
        a.frame_cache_mb,
        a.overload_backlog,
        a.overload_min_scale,
        a.draw_ahead,
        a.browser_keeps,
        a.seed
    );
    println!(
        "| participants | views/s | camera-to-frame p50 | p95 | p99 | answer ack p50 | p99 | kept by the browser | cache hits | drawn ahead (asked for) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for &n in &a.participants {
        let limits = attune_http::limits::Limits {
            overload_backlog: a.overload_backlog as usize,
            overload_min_scale: a.overload_min_scale,
            draw_ahead: a.draw_ahead as usize,
            ..bench_limits()
        };
        let (addr, dir, state) = server(&a.studies, rendering.clone(), a.frame_cache_mb << 20, limits).await?;
        let tally = Arc::new(Mutex::new(Tally::default()));
        let started = Instant::now();
        let mut tasks = Vec::new();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed ^ n);
        for i in 0..n {
            let arrive = Duration::from_secs_f64(rng.random_range(0.0..=a.arrival_seconds.max(1e-9)));
            let orbit: f64 = rng.random_range(4.0..12.0) * if rng.random::<bool>() { 1.0 } else { -1.0 };
            let tally = tally.clone();
            let (queries, query_s, keeps) = (a.queries, a.query_seconds, a.browser_keeps);
            tasks.push(tokio::spawn(async move {
                tokio::time::sleep(arrive).await;
                if let Err(e) = participant(addr, i, queries, query_s, orbit, keeps, &tally).await
                    && let Ok(mut t) = tally.lock()
                {
                    t.failures.push(format!("{e:#}"));
                }
            }));
        }
        for t in tasks {
            t.await.context("a participant task panicked")?;
        }
        let elapsed = started.elapsed().as_secs_f64();
        let stats = state.frames.stats();
        let mut t = std::mem::take(&mut *tally.lock().map_err(|_| anyhow::anyhow!("tally lock poisoned"))?);
        if let Some(first) = t.failures.first() {
            bail!("{} of {n} participants failed; first: {first}", t.failures.len());
        }
        t.camera_to_frame_ms.sort_by(f64::total_cmp);
        t.ack_ms.sort_by(f64::total_cmp);
        let lookups = (stats.hits + stats.misses).max(1);
        let load = state.rendering.load();
        println!(
            "| {n} | {:.0} | {:.0} ms | {:.0} ms | {:.0} ms | {:.1} ms | {:.1} ms | {:.0}% | {:.0}% | {} ({}) |",
            t.camera_to_frame_ms.len() as f64 / elapsed,
            q(&t.camera_to_frame_ms, 0.5),
            q(&t.camera_to_frame_ms, 0.95),
            q(&t.camera_to_frame_ms, 0.99),
            q(&t.ack_ms, 0.5),
            q(&t.ack_ms, 0.99),
            100.0 * t.kept as f64 / t.camera_to_frame_ms.len().max(1) as f64,
            100.0 * stats.hits as f64 / lookups as f64,
            load.drawn_ahead,
            stats.ahead_used,
        );
        state.begin_stopping();
        let _ = std::fs::remove_dir_all(dir);
    }
    rendering.stop().await;
    Ok(())
}

/// One participant: to the first query, then `queries` queries of seven views and an answer.
async fn participant(
    addr: std::net::SocketAddr,
    i: u64,
    queries: u64,
    query_s: f64,
    orbit: f64,
    browser_keeps: bool,
    tally: &Mutex<Tally>,
) -> anyhow::Result<()> {
    let http = reqwest::Client::new();
    let base = format!("http://{addr}");
    let token = participant_at_query(&http, &base).await?;
    let mut ws = match open(addr, &token).await? {
        Ok(ws) => ws,
        Err(refused) => bail!("participant {i}: the stream refused: {refused:?}"),
    };
    let front = attune_render::CameraPreset::Front.camera();
    let gap = Duration::from_secs_f64(query_s / 7.0);
    let mut seq = 0u64;
    for _ in 0..queries {
        // state 1, state 2, back and forth at the front camera, then a small orbit of state 2
        let views = [(1, 0.0), (2, 0.0), (1, 0.0), (2, 0.0), (2, orbit / 3.0), (2, orbit * 2.0 / 3.0), (2, orbit)];
        for (k, (which, yaw)) in views.into_iter().enumerate() {
            // The third and fourth views go back to what the first two showed.
            if browser_keeps && (k == 2 || k == 3) {
                if let Ok(mut t) = tally.lock() {
                    t.camera_to_frame_ms.push(0.0);
                    t.kept += 1;
                }
                tokio::time::sleep(gap).await;
                continue;
            }
            let began = Instant::now();
            seq += 1;
            let view = json!({ "type": "view", "seq": seq, "show": { "kind": "state", "which": which },
                "camera": { "yaw": f64::from(front.yaw) + yaw, "pitch": front.pitch, "distance": front.distance },
                "width": 960, "height": 540 });
            frame(&mut ws, view).await?;
            let took = began.elapsed();
            if let Ok(mut t) = tally.lock() {
                t.camera_to_frame_ms.push(took.as_secs_f64() * 1e3);
            }
            tokio::time::sleep(gap.saturating_sub(took)).await;
        }
        let query: QueryView = http
            .get(format!("{base}/api/session/query"))
            .bearer_auth(&token)
            .send()
            .await?
            .error_for_status()?
            .json()
            .await?;
        let body = answer_body(&query, attune_sim::Answer::State1, 3000);
        let sent = Instant::now();
        let _: AnswerAck = http
            .post(format!("{base}/api/session/answer"))
            .bearer_auth(&token)
            .json(&body)
            .send()
            .await?
            .error_for_status()?
            .json()
            .await?;
        if let Ok(mut t) = tally.lock() {
            t.ack_ms.push(sent.elapsed().as_secs_f64() * 1e3);
        }
        // on to the next query (completing any page between)
        loop {
            let step: CurrentStep =
                http.get(format!("{base}/api/session/step")).bearer_auth(&token).send().await?.json().await?;
            match next_move(&step.step, &mut Steady) {
                Move::Answer => break,
                Move::Complete(c) => {
                    http.post(format!("{base}/api/session/steps"))
                        .bearer_auth(&token)
                        .json(&c)
                        .send()
                        .await?
                        .error_for_status()?;
                }
                _ => return Ok(()),
            }
        }
    }
    Ok(())
}
