//! `attune bench stream`: camera-to-frame latency, measured as a browser would see it. A server
//! on loopback (temporary SQLite, the demo study), one participant walked to their first query
//! over HTTP, then a WebSocket client that sends a camera change and waits for the frame's bytes,
//! one change at a time.

use crate::cli::bench::BenchStreamArgs;
use anyhow::{Context, bail};
use attune_http::stream::Rendering;
use attune_http::{AppState, serve_on};
use attune_store::Store;
use attune_study::protocol::Protocol;
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::time::Instant;
use tokio_tungstenite::tungstenite::Message;

pub fn run(a: BenchStreamArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(bench(a))
}

async fn bench(a: BenchStreamArgs) -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("attune-bench-stream-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let store = Store::open(&format!("sqlite://{}", dir.join("bench.db").display())).await?;
    let rendering = tokio::task::spawn_blocking(|| Rendering::start(None)).await?;
    let adapter = match &rendering {
        Rendering::Ready { adapter, .. } => adapter.clone(),
        Rendering::Unavailable(hint) => bail!("no renderer: {hint}"),
    };
    let state = AppState::new(store, Protocol::load_dir(&a.studies)?).await?.with_rendering(rendering.clone());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    tokio::spawn(serve_on(listener, state, std::future::pending()));
    let base = format!("http://{addr}");
    let http = reqwest::Client::new();
    let joined: Value = http.post(format!("{base}/api/studies/demo/join")).send().await?.json().await?;
    let token = joined["token"].as_str().context("join gave no token")?.to_string();
    // consent, instructions, preference: then the first query is current
    loop {
        let step: Value = http.get(format!("{base}/api/session/step")).bearer_auth(&token).send().await?.json().await?;
        let kind = step["step"]["kind"].as_str().unwrap_or("").to_string();
        if kind == "query" {
            break;
        }
        let body = json!({ "kind": kind, "text": "far from the stove" });
        http.post(format!("{base}/api/session/steps")).bearer_auth(&token).json(&body).send().await?;
    }
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/stream")).await?;
    if let tokio_tungstenite::MaybeTlsStream::Plain(tcp) = ws.get_ref() {
        tcp.set_nodelay(true)?;
    }
    ws.send(Message::text(json!({ "type": "auth", "token": token }).to_string())).await?;
    match ws.next().await.context("the stream closed")?? {
        Message::Text(t) if serde_json::from_str::<Value>(&t)?["type"] == "ready" => {}
        other => bail!("the stream answered the auth with {other:?}"),
    }
    let bar = super::progress_bar(a.frames, "camera changes");
    let mut latencies = Vec::new();
    let mut render_ms = Vec::new();
    let mut bytes = 0usize;
    // one warm-up frame, then the timed ones
    for i in 0..=a.frames {
        let view = json!({ "type": "view", "seq": i, "show": { "kind": "state", "which": 1 + i % 2 },
            "camera": { "yaw": -20.0 + (i % 40) as f64, "pitch": 30.0, "distance": 2.4 }, "width": 960, "height": 540 });
        let sent = Instant::now();
        ws.send(Message::text(view.to_string())).await?;
        loop {
            match ws.next().await.context("the stream closed")?? {
                Message::Text(t) => {
                    let v: Value = serde_json::from_str(&t)?;
                    match v["type"].as_str() {
                        Some("frame") => render_ms.push(v["render_ms"].as_f64().unwrap_or(0.0)),
                        _ => bail!("the stream answered {v}"),
                    }
                }
                Message::Binary(b) => {
                    if i > 0 {
                        latencies.push(sent.elapsed().as_secs_f64() * 1e3);
                        bytes += b.len();
                        bar.inc(1);
                    }
                    break;
                }
                _ => {}
            }
        }
    }
    bar.finish_and_clear();
    latencies.sort_by(f64::total_cmp);
    render_ms.sort_by(f64::total_cmp);
    let q = |v: &[f64], p: f64| attune_study::stats::quantile_sorted(v, p).unwrap_or(0.0);
    println!("stream on loopback, {adapter}, 960x540 JPEG q80, {} camera changes:", latencies.len());
    println!(
        "camera message to frame received: p50 {:.2} ms, p95 {:.2} ms, max {:.2} ms",
        q(&latencies, 0.5),
        q(&latencies, 0.95),
        q(&latencies, 1.0)
    );
    println!("of which drawing + encoding on the render thread: p50 {:.2} ms", q(&render_ms, 0.5));
    println!("mean frame {} bytes", bytes / latencies.len().max(1));
    rendering.stop().await;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
