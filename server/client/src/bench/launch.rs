//! `attune bench launch`: a recruiting launch on this machine. N participants arrive within a
//! few seconds at a real server (in this process, over loopback, SQLite, the demo study), each
//! walks to their first query, opens the render stream and, for every query, looks at it as
//! people do (state 1 and state 2 at the front camera, toggled back and forth, then a small
//! orbit of their own: seven views a query, spread over the query's seconds) and answers it.
//! Like the browser, a participant does not ask again for a view it was sent (state 1 and 2 at
//! the front camera the second time), unless told the browser keeps nothing.
//! Reported per N: views a second, camera-to-frame latency over all views (p50, p95, p99; a view
//! the browser kept is on screen at once and counts as 0 ms), answer acknowledgement latency
//! (p50, p99), the share of views the browser kept, the frame cache's hit rate, and the frames
//! drawn ahead and how many were asked for.

use super::loopback::{Loopback, bench_limits, frame, open, participant_at_query, q, start_rendering};
use crate::BenchError;
use attune_http::participant::{AnswerAck, CurrentStep, QueryView};
use attune_http::walk::{Move, Steady, answer_body, next_move};
use attune_service::rendering::Rendering;
use rand::{RngExt, SeedableRng};
use serde_json::json;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What `attune bench launch` measures: the launch and the server's settings.
#[derive(Clone, Debug)]
pub struct LaunchBench {
    /// Participants at once; each count runs after the last, on a fresh server.
    pub participants: Vec<u64>,
    /// Queries each participant answers.
    pub queries: u64,
    /// Seconds a participant spends on a query (its seven views are spread over them).
    pub query_seconds: f64,
    /// Seconds over which the participants arrive.
    pub arrival_seconds: f64,
    /// The server's frame cache (MB).
    pub frame_cache_mb: u64,
    /// The server's overload backlog (0: live views always drawn at the size asked).
    pub overload_backlog: u64,
    /// The server's smallest scale under overload (0.25 to 1).
    pub overload_min_scale: f64,
    /// The server's frames drawn ahead (0: none).
    pub draw_ahead: u64,
    /// Whether a participant's browser shows the frames it was sent when it goes back to a view.
    pub browser_keeps: bool,
    /// Folder of study protocols (the demo study is used).
    pub studies: std::path::PathBuf,
    /// Seed of the arrivals and the participants' orbits.
    pub seed: u64,
}

/// One launch's row of the report.
#[derive(Clone, Debug)]
pub struct LaunchRow {
    /// Participants at once.
    pub participants: u64,
    /// Views a second over the launch.
    pub views_per_second: f64,
    /// Camera to frame (ms, sorted; 0 for the views the browser kept).
    pub camera_to_frame_ms: Vec<f64>,
    /// Answer to acknowledgement (ms, sorted).
    pub ack_ms: Vec<f64>,
    /// Views shown from the frames the browser kept (no request).
    pub kept: u64,
    /// The frame cache's hits and lookups.
    pub cache: (u64, u64),
    /// Frames drawn ahead, and how many of them were asked for.
    pub ahead: (u64, u64),
}

/// What `attune bench launch` measured; shown as its table.
#[derive(Clone, Debug)]
pub struct LaunchReport {
    /// What was measured.
    pub bench: LaunchBench,
    /// One row per count of participants.
    pub rows: Vec<LaunchRow>,
}

#[derive(Default)]
struct Tally {
    camera_to_frame_ms: Vec<f64>,
    ack_ms: Vec<f64>,
    /// Views shown from the frames the browser kept (no request).
    kept: u64,
    failures: Vec<String>,
}

/// Runs every launch of `bench`, each on a fresh server.
pub async fn launch(bench: &LaunchBench) -> Result<LaunchReport, BenchError> {
    if !(bench.query_seconds > 0.0 && bench.arrival_seconds >= 0.0) {
        return Err(BenchError::Settings(
            "--query-seconds must be above 0 and --arrival-seconds at least 0".to_string(),
        ));
    }
    if !(0.25..=1.0).contains(&bench.overload_min_scale) {
        return Err(BenchError::Settings(format!(
            "--overload-min-scale must be within 0.25..=1, got {}",
            bench.overload_min_scale
        )));
    }
    let (rendering, _) = start_rendering().await?;
    let mut rows = Vec::new();
    for &n in &bench.participants {
        rows.push(one_launch(bench, n, &rendering).await?);
    }
    rendering.stop().await;
    Ok(LaunchReport { bench: bench.clone(), rows })
}

/// `n` participants arriving at a fresh server.
async fn one_launch(bench: &LaunchBench, n: u64, rendering: &Rendering) -> Result<LaunchRow, BenchError> {
    let limits = attune_http::limits::Limits {
        overload_backlog: bench.overload_backlog as usize,
        overload_min_scale: bench.overload_min_scale,
        draw_ahead: bench.draw_ahead as usize,
        ..bench_limits()
    };
    let server = Loopback::start(&bench.studies, rendering.clone(), bench.frame_cache_mb << 20, limits).await?;
    let addr = server.addr;
    let tally = Arc::new(Mutex::new(Tally::default()));
    let started = Instant::now();
    let mut tasks = Vec::new();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(bench.seed ^ n);
    for i in 0..n {
        let arrive = Duration::from_secs_f64(rng.random_range(0.0..=bench.arrival_seconds.max(1e-9)));
        let orbit: f64 = rng.random_range(4.0..12.0) * if rng.random::<bool>() { 1.0 } else { -1.0 };
        let tally = tally.clone();
        let (queries, query_s, keeps) = (bench.queries, bench.query_seconds, bench.browser_keeps);
        tasks.push(tokio::spawn(async move {
            tokio::time::sleep(arrive).await;
            if let Err(e) = participant(addr, i, queries, query_s, orbit, keeps, &tally).await
                && let Ok(mut t) = tally.lock()
            {
                t.failures.push(crate::error::with_causes(&e));
            }
        }));
    }
    for t in tasks {
        t.await?;
    }
    let elapsed = started.elapsed().as_secs_f64();
    let stats = server.state.frames.stats();
    let mut t = std::mem::take(&mut *tally.lock().map_err(|_| BenchError::Poisoned)?);
    if let Some(first) = t.failures.first() {
        return Err(BenchError::Participants { failed: t.failures.len(), of: n, first: first.clone() });
    }
    t.camera_to_frame_ms.sort_by(f64::total_cmp);
    t.ack_ms.sort_by(f64::total_cmp);
    let load = server.state.rendering.load();
    server.state.begin_stopping();
    server.remove_scratch();
    Ok(LaunchRow {
        participants: n,
        views_per_second: t.camera_to_frame_ms.len() as f64 / elapsed,
        camera_to_frame_ms: t.camera_to_frame_ms,
        ack_ms: t.ack_ms,
        kept: t.kept,
        cache: (stats.hits, stats.hits + stats.misses),
        ahead: (load.drawn_ahead, stats.ahead_used),
    })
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
) -> Result<(), BenchError> {
    let http = reqwest::Client::new();
    let base = format!("http://{addr}");
    let token = participant_at_query(&http, &base).await?;
    let mut ws = match open(addr, &token).await? {
        Ok(ws) => ws,
        Err(refused) => return Err(BenchError::StreamRefused(format!("participant {i}: {refused:?}"))),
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
        answer(&http, &base, &token, tally).await?;
        if !to_next_query(&http, &base, &token).await? {
            return Ok(());
        }
    }
    Ok(())
}

/// Answers the query on screen, timing its acknowledgement.
async fn answer(http: &reqwest::Client, base: &str, token: &str, tally: &Mutex<Tally>) -> Result<(), BenchError> {
    let url = format!("{base}/api/session/query");
    let query: QueryView = http.get(url).bearer_auth(token).send().await?.error_for_status()?.json().await?;
    let body = answer_body(&query, attune_sim::Answer::State1, 3000);
    let sent = Instant::now();
    let url = format!("{base}/api/session/answer");
    let _: AnswerAck = http.post(url).bearer_auth(token).json(&body).send().await?.error_for_status()?.json().await?;
    if let Ok(mut t) = tally.lock() {
        t.ack_ms.push(sent.elapsed().as_secs_f64() * 1e3);
    }
    Ok(())
}

/// On to the next query, completing any page between; false if the study has no more.
async fn to_next_query(http: &reqwest::Client, base: &str, token: &str) -> Result<bool, BenchError> {
    loop {
        let step: CurrentStep =
            http.get(format!("{base}/api/session/step")).bearer_auth(token).send().await?.json().await?;
        match next_move(&step.step, &mut Steady) {
            Move::Answer => return Ok(true),
            Move::Complete(c) => {
                http.post(format!("{base}/api/session/steps"))
                    .bearer_auth(token)
                    .json(&c)
                    .send()
                    .await?
                    .error_for_status()?;
            }
            _ => return Ok(false),
        }
    }
}

impl std::fmt::Display for LaunchReport {
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let a = &self.bench;
        writeln!(
            out,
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
        )?;
        writeln!(
            out,
            "| participants | views/s | camera-to-frame p50 | p95 | p99 | answer ack p50 | p99 | kept by the browser | cache hits | drawn ahead (asked for) |"
        )?;
        writeln!(out, "|---|---|---|---|---|---|---|---|---|---|")?;
        for r in &self.rows {
            let (c, ack) = (&r.camera_to_frame_ms, &r.ack_ms);
            writeln!(
                out,
                "| {} | {:.0} | {:.0} ms | {:.0} ms | {:.0} ms | {:.1} ms | {:.1} ms | {:.0}% | {:.0}% | {} ({}) |",
                r.participants,
                r.views_per_second,
                q(c, 0.5),
                q(c, 0.95),
                q(c, 0.99),
                q(ack, 0.5),
                q(ack, 0.99),
                100.0 * r.kept as f64 / c.len().max(1) as f64,
                100.0 * r.cache.0 as f64 / r.cache.1.max(1) as f64,
                r.ahead.0,
                r.ahead.1,
            )?;
        }
        Ok(())
    }
}
