//! `attune bench stream`: camera-to-frame latency, measured as a browser would see it. A server
//! on loopback (temporary SQLite, the demo study, the server's default limits), one participant
//! walked to their first query over HTTP, then a WebSocket client that sends a camera change and
//! waits for the frame's bytes, one change at a time; with `--flood-sockets`, measured again
//! while a second participant floods the stream from many sockets.
//!
//! `attune bench connections`: `/api/health` on fresh connections, without and then with
//! thousands of half-open connections held against the same server.

use crate::cli::bench::{BenchConnectionsArgs, BenchStreamArgs};
use anyhow::{Context, bail};
use attune_http::stream::{FrameMeta, ServerMessage};
use attune_http::{AppState, serve_on};
use attune_service::rendering::Rendering;
use attune_store::Store;
use attune_study::protocol::Protocol;
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::time::Instant;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

pub fn run(a: BenchStreamArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(bench(a))
}

pub fn connections(a: BenchConnectionsArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(bench_connections(a))
}

/// A server on loopback over a scratch SQLite file; its address and the folder to remove.
pub(crate) async fn server(
    studies: &std::path::Path,
    rendering: Rendering,
    frame_cache_bytes: u64,
    limits: attune_http::limits::Limits,
) -> anyhow::Result<(std::net::SocketAddr, std::path::PathBuf, AppState)> {
    let dir = std::env::temp_dir().join(format!("attune-bench-stream-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let store = Store::open(&format!("sqlite://{}", dir.join("bench.db").display())).await?;
    // A bench of a launch measures the server under the whole burst: the study's own join rate
    // would spread it over minutes.
    let protocols =
        Protocol::load_dir(studies)?.into_iter().map(|p| Protocol { joins_per_minute: u32::MAX, ..p }).collect();
    let state = AppState::new(store, protocols)
        .await?
        .with_rendering(rendering)
        .with_limits(limits)
        .with_frame_cache(frame_cache_bytes);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    tokio::spawn(serve_on(listener, state.clone(), std::future::pending()));
    Ok((addr, dir, state))
}

/// The default limits, but joins and connections unlimited (every bench client comes from
/// 127.0.0.1), and nothing scaled down or drawn ahead: a bench of the stream itself.
pub(crate) fn bench_limits() -> attune_http::limits::Limits {
    attune_http::limits::Limits {
        joins_per_minute: 0,
        max_connections_per_address: 0,
        overload_backlog: 0,
        draw_ahead: 0,
        ..Default::default()
    }
}

/// Joins the demo study and completes the steps before its first query (the shared walk); the
/// session token.
pub(crate) async fn participant_at_query(http: &reqwest::Client, base: &str) -> anyhow::Result<String> {
    use attune_http::participant::{CurrentStep, Joined};
    use attune_http::walk::{Move, Steady, next_move};
    let joined: Joined =
        http.post(format!("{base}/api/studies/demo/join")).json(&serde_json::json!({})).send().await?.json().await?;
    loop {
        let step: CurrentStep =
            http.get(format!("{base}/api/session/step")).bearer_auth(&joined.token).send().await?.json().await?;
        match next_move(&step.step, &mut Steady) {
            Move::Answer => return Ok(joined.token),
            Move::Complete(c) => {
                let url = format!("{base}/api/session/steps");
                http.post(url).bearer_auth(&joined.token).json(&c).send().await?.error_for_status()?;
            }
            other => bail!("the demo study reached {other:?} before its first query"),
        }
    }
}

/// Opens the render stream and authenticates: the socket, or the server's refusal.
pub(crate) async fn open(addr: std::net::SocketAddr, token: &str) -> anyhow::Result<Result<Ws, ServerMessage>> {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/stream")).await?;
    if let tokio_tungstenite::MaybeTlsStream::Plain(tcp) = ws.get_ref() {
        tcp.set_nodelay(true)?;
    }
    ws.send(Message::text(json!({ "type": "auth", "token": token }).to_string())).await?;
    match ws.next().await.context("the stream closed")?? {
        Message::Text(t) => {
            let m: ServerMessage = serde_json::from_str(&t)?;
            Ok(if matches!(m, ServerMessage::Ready { .. }) { Ok(ws) } else { Err(m) })
        }
        other => bail!("the stream answered the auth with {other:?}"),
    }
}

/// Sends a view and waits for its picture: the frame's metadata and its size in bytes.
pub(crate) async fn frame(ws: &mut Ws, view: Value) -> anyhow::Result<(FrameMeta, usize)> {
    ws.send(Message::text(view.to_string())).await?;
    let mut meta = None;
    loop {
        match ws.next().await.context("the stream closed")?? {
            Message::Text(t) => match serde_json::from_str(&t)? {
                ServerMessage::Frame(m) => meta = Some(m),
                other => bail!("the stream answered {other:?}"),
            },
            Message::Binary(b) => return Ok((meta.context("a frame's bytes before its description")?, b.len())),
            _ => {}
        }
    }
}

/// Camera change to frame received, `n` times (after one warm-up): latencies and render times
/// (ms), mean bytes.
async fn camera_to_frame(
    ws: &mut Ws,
    n: u64,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<(Vec<f64>, Vec<f64>, usize)> {
    let mut latencies = Vec::new();
    let mut render_ms = Vec::new();
    let mut bytes = 0usize;
    for i in 0..=n {
        let view = json!({ "type": "view", "seq": i, "show": { "kind": "state", "which": 1 + i % 2 },
            "camera": { "yaw": -20.0 + (i % 40) as f64, "pitch": 30.0, "distance": 2.4 }, "width": 960, "height": 540 });
        let sent = Instant::now();
        let (meta, size) = frame(ws, view).await?;
        if i > 0 {
            latencies.push(sent.elapsed().as_secs_f64() * 1e3);
            render_ms.push(meta.render_ms);
            bytes += size;
            bar.inc(1);
        }
    }
    latencies.sort_by(f64::total_cmp);
    render_ms.sort_by(f64::total_cmp);
    Ok((latencies, render_ms, bytes / n.max(1) as usize))
}

pub(crate) fn q(v: &[f64], p: f64) -> f64 {
    attune_study::stats::quantile_sorted(v, p).unwrap_or(0.0)
}

async fn bench(a: BenchStreamArgs) -> anyhow::Result<()> {
    let rendering = tokio::task::spawn_blocking(|| Rendering::start(None)).await?;
    let adapter = match &rendering {
        Rendering::Ready { adapter, .. } => adapter.clone(),
        Rendering::Unavailable(hint) => bail!("no renderer: {hint}"),
    };
    // No frame cache and no smaller frames under load: its views repeat, and what it measures
    // is drawing them as asked.
    let (addr, dir, _state) = server(&a.studies, rendering.clone(), 0, bench_limits()).await?;
    let base = format!("http://{addr}");
    let http = reqwest::Client::new();
    let token = participant_at_query(&http, &base).await?;
    let mut ws = open(addr, &token).await?.map_err(|m| anyhow::anyhow!("the stream refused: {m:?}"))?;
    let runs = if a.flood_sockets > 0 { 2 } else { 1 };
    let bar = super::progress_bar(a.frames * runs, "camera changes");
    let (alone, render_alone, bytes) = camera_to_frame(&mut ws, a.frames, &bar).await?;
    let print = |what: &str, l: &[f64], r: &[f64]| {
        println!(
            "{what}: camera message to frame received p50 {:.2} ms, p95 {:.2} ms, max {:.2} ms (render thread p50 {:.2} ms)",
            q(l, 0.5),
            q(l, 0.95),
            q(l, 1.0),
            q(r, 0.5)
        );
    };
    if a.flood_sockets == 0 {
        bar.finish_and_clear();
        println!("stream on loopback, {adapter}, 960x540 JPEG q80, {} camera changes:", alone.len());
        print("alone", &alone, &render_alone);
        println!("mean frame {bytes} bytes");
    } else {
        let flooder = participant_at_query(&http, &base).await?;
        let (mut accepted, mut refused) = (Vec::new(), 0);
        for _ in 0..a.flood_sockets {
            match open(addr, &flooder).await? {
                Ok(ws) => accepted.push(ws),
                Err(_) => refused += 1,
            }
        }
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let drawn = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let (width, format) = (a.flood_width, a.flood_format.image_format());
        let mut floods = Vec::new();
        for (k, mut ws) in accepted.into_iter().enumerate() {
            let (stop, drawn) = (stop.clone(), drawn.clone());
            floods.push(tokio::spawn(async move {
                let mut seq = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let view = json!({ "type": "view", "seq": seq, "show": { "kind": "state", "which": 1 + (seq + k as u64) % 2 },
                        "camera": { "yaw": (seq % 90) as f64, "pitch": 30.0, "distance": 2.4 },
                        "width": width, "height": width * 9 / 16, "format": format });
                    if frame(&mut ws, view).await.is_err() {
                        return;
                    }
                    drawn.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    seq += 1;
                }
            }));
        }
        let started = Instant::now();
        let (flooded, render_flooded, _) = camera_to_frame(&mut ws, a.frames, &bar).await?;
        let seconds = started.elapsed().as_secs_f64();
        // Counted now: each flood socket still finishes the frame it waits for.
        let drawn = drawn.load(std::sync::atomic::Ordering::Relaxed);
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for f in floods {
            let _ = f.await;
        }
        bar.finish_and_clear();
        println!("stream on loopback, {adapter}, 960x540 JPEG q80, {} camera changes each run:", alone.len());
        print("alone", &alone, &render_alone);
        print(
            &format!(
                "while one other participant floods {} sockets ({} accepted, {refused} refused) with {}x{} {}",
                a.flood_sockets,
                a.flood_sockets as usize - refused,
                a.flood_width,
                a.flood_width * 9 / 16,
                a.flood_format.name().to_uppercase()
            ),
            &flooded,
            &render_flooded,
        );
        println!(
            "the flood's frames drawn meanwhile: {drawn} ({:.1} a second); p95 ratio flooded / alone: {:.2}x",
            drawn as f64 / seconds,
            q(&flooded, 0.95) / q(&alone, 0.95)
        );
    }
    rendering.stop().await;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// `/api/health` on a fresh connection: the time to the whole answer (ms).
async fn health(addr: std::net::SocketAddr) -> anyhow::Result<f64> {
    let start = Instant::now();
    let mut tcp = tokio::net::TcpStream::connect(addr).await?;
    tcp.set_nodelay(true)?;
    tcp.write_all(b"GET /api/health HTTP/1.1\r\nHost: bench\r\nConnection: close\r\n\r\n").await?;
    let mut answer = Vec::new();
    tcp.read_to_end(&mut answer).await?;
    if !answer.starts_with(b"HTTP/1.1 200") {
        bail!("/api/health answered {}", String::from_utf8_lossy(&answer[..answer.len().min(80)]));
    }
    Ok(start.elapsed().as_secs_f64() * 1e3)
}

async fn bench_connections(a: BenchConnectionsArgs) -> anyhow::Result<()> {
    let (addr, dir, _state) =
        server(&a.studies, Rendering::Unavailable("not needed".into()), 0, bench_limits()).await?;
    let measure = |n: u64, bar: indicatif::ProgressBar| async move {
        let mut l = Vec::new();
        for _ in 0..n {
            l.push(health(addr).await?);
            bar.inc(1);
        }
        l.sort_by(f64::total_cmp);
        anyhow::Ok(l)
    };
    let bar = super::progress_bar(a.requests * 2, "health requests");
    let quiet = measure(a.requests, bar.clone()).await?;
    // Half a request's headers on each, then nothing (what a slowloris client does); held until
    // the measurement ends, within the server's 10 s header timeout.
    let mut held = Vec::new();
    let opened = Instant::now();
    for _ in 0..a.half_open {
        let mut tcp = tokio::net::TcpStream::connect(addr).await?;
        tcp.write_all(b"GET /api/health HTTP/1.1\r\nHost: bench\r\nX-Slow: ").await?;
        held.push(tcp);
    }
    let opening = opened.elapsed().as_secs_f64();
    let started = Instant::now();
    let loaded = measure(a.requests, bar.clone()).await?;
    let measured = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    // How many the server still held when the measurement ended (none should have been cut yet).
    let mut open_after = 0;
    for tcp in &mut held {
        let mut b = [0u8; 1];
        // Nothing to read within a millisecond: still open (a closed one reads EOF at once).
        if tokio::time::timeout(std::time::Duration::from_millis(1), tcp.read(&mut b)).await.is_err() {
            open_after += 1;
        }
    }
    println!("/api/health on a fresh connection each, {} requests one at a time, loopback:", a.requests);
    let print = |what: &str, l: &[f64]| {
        println!("{what}: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms", q(l, 0.5), q(l, 0.99), q(l, 1.0));
    };
    print("no other connections", &quiet);
    print(
        &format!(
            "{} half-open connections held (opened in {opening:.1} s; measured over {measured:.1} s; {open_after} still open after)",
            a.half_open
        ),
        &loaded,
    );
    drop(held);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
