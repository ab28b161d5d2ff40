//! `attune bench stream`: camera-to-frame latency, measured as a browser would see it. A server
//! on loopback (temporary SQLite, the demo study, the server's default limits), one participant
//! walked to their first query over HTTP, then a WebSocket client that sends a camera change and
//! waits for the frame's bytes, one change at a time; with a flood, measured again while a
//! second participant floods the stream from many sockets.
//!
//! `attune bench connections`: `/api/health` on fresh connections, without and then with
//! thousands of half-open connections held against the same server.

use super::loopback::{
    Loopback, Ws, bench_limits, frame, open, open_accepted, participant_at_query, q, start_rendering,
};
use crate::{BenchError, NewBar};
use attune_service::rendering::{ImageFormat, Rendering};
use serde_json::json;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// What `attune bench stream` measures.
#[derive(Clone, Debug)]
pub struct StreamBench {
    /// Camera changes sent (one at a time: each waits for its frame).
    pub frames: u64,
    /// Folder of study protocols (the demo study is used).
    pub studies: PathBuf,
    /// Then again while another participant floods the stream, if set.
    pub flood: Option<Flood>,
}

/// Another participant flooding the stream while the camera changes are timed again.
#[derive(Clone, Debug)]
pub struct Flood {
    /// Sockets they open (the server's own limits, 4 sockets a session, apply).
    pub sockets: u64,
    /// Width of the flood's frames (16:9).
    pub width: u32,
    /// Encoding of the flood's frames.
    pub format: ImageFormat,
}

/// Camera change to frame received: sorted latencies and render times (ms).
#[derive(Clone, Debug)]
pub struct Latencies {
    /// Camera message to frame received (ms), sorted.
    pub latencies: Vec<f64>,
    /// The render thread's time for each (ms), sorted.
    pub render_ms: Vec<f64>,
}

/// What `attune bench stream` measured; shown as its report.
#[derive(Clone, Debug)]
pub struct StreamReport {
    /// The renderer's adapter.
    pub adapter: String,
    /// With no other load.
    pub alone: Latencies,
    /// The mean frame's size alone (bytes).
    pub mean_bytes: usize,
    /// Under the flood, if there was one.
    pub flooded: Option<FloodReport>,
}

/// The measurement under a flood.
#[derive(Clone, Debug)]
pub struct FloodReport {
    /// What flooded.
    pub flood: Flood,
    /// Flood sockets the server refused.
    pub refused: usize,
    /// The timed camera changes meanwhile.
    pub latencies: Latencies,
    /// The flood's frames drawn while they were timed.
    pub drawn: u64,
    /// How long the timing took (s).
    pub seconds: f64,
}

/// Runs `attune bench stream` on a server of its own.
pub async fn stream(bench: &StreamBench, new_bar: &NewBar) -> Result<StreamReport, BenchError> {
    let (rendering, adapter) = start_rendering().await?;
    // No frame cache and no smaller frames under load: its views repeat, and what it measures
    // is drawing them as asked.
    let server = Loopback::start(&bench.studies, rendering.clone(), 0, bench_limits()).await?;
    let http = reqwest::Client::new();
    let token = participant_at_query(&http, &server.base()).await?;
    let mut ws = open_accepted(server.addr, &token).await?;
    let runs = if bench.flood.is_some() { 2 } else { 1 };
    let bar = new_bar(bench.frames * runs, "camera changes");
    let (alone, mean_bytes) = camera_to_frame(&mut ws, bench.frames, &bar).await?;
    let flooded = match &bench.flood {
        None => None,
        Some(flood) => Some(flooded(&server, &http, &mut ws, bench.frames, flood, &bar).await?),
    };
    bar.finish_and_clear();
    rendering.stop().await;
    server.remove_scratch();
    Ok(StreamReport { adapter, alone, mean_bytes, flooded })
}

/// The camera changes timed again while another participant floods the stream.
async fn flooded(
    server: &Loopback,
    http: &reqwest::Client,
    ws: &mut Ws,
    frames: u64,
    flood: &Flood,
    bar: &indicatif::ProgressBar,
) -> Result<FloodReport, BenchError> {
    let flooder = participant_at_query(http, &server.base()).await?;
    let (mut accepted, mut refused) = (Vec::new(), 0);
    for _ in 0..flood.sockets {
        match open(server.addr, &flooder).await? {
            Ok(ws) => accepted.push(ws),
            Err(_) => refused += 1,
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    let drawn = Arc::new(AtomicU64::new(0));
    let mut floods = Vec::new();
    for (k, ws) in accepted.into_iter().enumerate() {
        floods.push(tokio::spawn(flood_socket(ws, k as u64, flood.clone(), stop.clone(), drawn.clone())));
    }
    let started = Instant::now();
    let (latencies, _) = camera_to_frame(ws, frames, bar).await?;
    let seconds = started.elapsed().as_secs_f64();
    // Counted now: each flood socket still finishes the frame it waits for.
    let drawn = drawn.load(Ordering::Relaxed);
    stop.store(true, Ordering::Relaxed);
    for f in floods {
        let _ = f.await;
    }
    Ok(FloodReport { flood: flood.clone(), refused, latencies, drawn, seconds })
}

/// One flood socket: views as fast as they are drawn, until `stop`.
async fn flood_socket(mut ws: Ws, k: u64, flood: Flood, stop: Arc<AtomicBool>, drawn: Arc<AtomicU64>) {
    let mut seq = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let view = json!({ "type": "view", "seq": seq, "show": { "kind": "state", "which": 1 + (seq + k) % 2 },
            "camera": { "yaw": (seq % 90) as f64, "pitch": 30.0, "distance": 2.4 },
            "width": flood.width, "height": flood.width * 9 / 16, "format": flood.format });
        if frame(&mut ws, view).await.is_err() {
            return;
        }
        drawn.fetch_add(1, Ordering::Relaxed);
        seq += 1;
    }
}

/// Camera change to frame received, `n` times (after one warm-up): latencies and render times
/// (ms), mean bytes.
async fn camera_to_frame(ws: &mut Ws, n: u64, bar: &indicatif::ProgressBar) -> Result<(Latencies, usize), BenchError> {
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
    Ok((Latencies { latencies, render_ms }, bytes / n.max(1) as usize))
}

impl Latencies {
    fn line(&self, what: &str) -> String {
        let (l, r) = (&self.latencies, &self.render_ms);
        format!(
            "{what}: camera message to frame received p50 {:.2} ms, p95 {:.2} ms, max {:.2} ms (render thread p50 {:.2} ms)",
            q(l, 0.5),
            q(l, 0.95),
            q(l, 1.0),
            q(r, 0.5)
        )
    }
}

impl std::fmt::Display for StreamReport {
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (adapter, n) = (&self.adapter, self.alone.latencies.len());
        let Some(f) = &self.flooded else {
            writeln!(out, "stream on loopback, {adapter}, 960x540 JPEG q80, {n} camera changes:")?;
            writeln!(out, "{}", self.alone.line("alone"))?;
            return writeln!(out, "mean frame {} bytes", self.mean_bytes);
        };
        writeln!(out, "stream on loopback, {adapter}, 960x540 JPEG q80, {n} camera changes each run:")?;
        writeln!(out, "{}", self.alone.line("alone"))?;
        let format = match f.flood.format {
            ImageFormat::Png => "PNG",
            ImageFormat::Jpeg => "JPEG",
        };
        let what = format!(
            "while one other participant floods {} sockets ({} accepted, {} refused) with {}x{} {format}",
            f.flood.sockets,
            f.flood.sockets as usize - f.refused,
            f.refused,
            f.flood.width,
            f.flood.width * 9 / 16,
        );
        writeln!(out, "{}", f.latencies.line(&what))?;
        writeln!(
            out,
            "the flood's frames drawn meanwhile: {} ({:.1} a second); p95 ratio flooded / alone: {:.2}x",
            f.drawn,
            f.drawn as f64 / f.seconds,
            q(&f.latencies.latencies, 0.95) / q(&self.alone.latencies, 0.95)
        )
    }
}

/// What `attune bench connections` measures.
#[derive(Clone, Debug)]
pub struct ConnectionsBench {
    /// Half-open connections held during the second measurement.
    pub half_open: u64,
    /// Requests timed in each measurement (one at a time, each on a new connection).
    pub requests: u64,
    /// Folder of study protocols.
    pub studies: PathBuf,
}

/// What `attune bench connections` measured; shown as its report.
#[derive(Clone, Debug)]
pub struct ConnectionsReport {
    /// What was measured.
    pub bench: ConnectionsBench,
    /// `/api/health` with no other connections (ms, sorted).
    pub quiet: Vec<f64>,
    /// With the half-open connections held (ms, sorted).
    pub loaded: Vec<f64>,
    /// Seconds to open the half-open connections, and to measure under them.
    pub opening: f64,
    /// Seconds the loaded measurement took.
    pub measured: f64,
    /// Half-open connections the server still held when it ended.
    pub open_after: usize,
}

/// `/api/health` on a fresh connection: the time to the whole answer (ms).
async fn health(addr: std::net::SocketAddr) -> Result<f64, BenchError> {
    let start = Instant::now();
    let mut tcp = tokio::net::TcpStream::connect(addr).await?;
    tcp.set_nodelay(true)?;
    tcp.write_all(b"GET /api/health HTTP/1.1\r\nHost: bench\r\nConnection: close\r\n\r\n").await?;
    let mut answer = Vec::new();
    tcp.read_to_end(&mut answer).await?;
    if !answer.starts_with(b"HTTP/1.1 200") {
        let start = String::from_utf8_lossy(&answer[..answer.len().min(80)]).to_string();
        return Err(BenchError::Unexpected(format!("/api/health answered {start}")));
    }
    Ok(start.elapsed().as_secs_f64() * 1e3)
}

/// `n` health requests one at a time (ms, sorted).
async fn health_times(
    addr: std::net::SocketAddr,
    n: u64,
    bar: &indicatif::ProgressBar,
) -> Result<Vec<f64>, BenchError> {
    let mut l = Vec::new();
    for _ in 0..n {
        l.push(health(addr).await?);
        bar.inc(1);
    }
    l.sort_by(f64::total_cmp);
    Ok(l)
}

/// Runs `attune bench connections` on a server of its own.
pub async fn connections(bench: &ConnectionsBench, new_bar: &NewBar) -> Result<ConnectionsReport, BenchError> {
    let rendering = Rendering::Unavailable("not needed".into());
    let server = Loopback::start(&bench.studies, rendering, 0, bench_limits()).await?;
    let addr = server.addr;
    let bar = new_bar(bench.requests * 2, "health requests");
    let quiet = health_times(addr, bench.requests, &bar).await?;
    // Half a request's headers on each, then nothing (what a slowloris client does); held until
    // the measurement ends, within the server's 10 s header timeout.
    let mut held = Vec::new();
    let opened = Instant::now();
    for _ in 0..bench.half_open {
        let mut tcp = tokio::net::TcpStream::connect(addr).await?;
        tcp.write_all(b"GET /api/health HTTP/1.1\r\nHost: bench\r\nX-Slow: ").await?;
        held.push(tcp);
    }
    let opening = opened.elapsed().as_secs_f64();
    let started = Instant::now();
    let loaded = health_times(addr, bench.requests, &bar).await?;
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
    drop(held);
    server.remove_scratch();
    Ok(ConnectionsReport { bench: bench.clone(), quiet, loaded, opening, measured, open_after })
}

impl std::fmt::Display for ConnectionsReport {
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            out,
            "/api/health on a fresh connection each, {} requests one at a time, loopback:",
            self.bench.requests
        )?;
        let line = |out: &mut std::fmt::Formatter<'_>, what: &str, l: &[f64]| {
            writeln!(out, "{what}: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms", q(l, 0.5), q(l, 0.99), q(l, 1.0))
        };
        line(out, "no other connections", &self.quiet)?;
        let what = format!(
            "{} half-open connections held (opened in {:.1} s; measured over {:.1} s; {} still open after)",
            self.bench.half_open, self.opening, self.measured, self.open_after
        );
        line(out, &what, &self.loaded)
    }
}
