//! A study server on loopback for the benchmarks, and a participant's side of it: joining,
//! walking to the first query, the render stream's socket and its frames.

use crate::BenchError;
use attune_http::stream::{FrameMeta, ServerMessage};
use attune_http::{AppState, serve_on};
use attune_service::rendering::Rendering;
use attune_store::Store;
use attune_study::protocol::Protocol;
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use tokio_tungstenite::tungstenite::Message;

/// The render stream's socket, as a browser holds it.
pub(crate) type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A server on loopback over a scratch SQLite file.
pub(crate) struct Loopback {
    pub(crate) addr: SocketAddr,
    /// The scratch folder, removed by [`Loopback::remove_scratch`].
    dir: PathBuf,
    pub(crate) state: AppState,
}

impl Loopback {
    /// Starts one with the protocols of `studies` (their join rates lifted), `rendering`, a frame
    /// cache of `frame_cache_bytes` and `limits`.
    pub(crate) async fn start(
        studies: &Path,
        rendering: Rendering,
        frame_cache_bytes: u64,
        limits: attune_http::limits::Limits,
    ) -> Result<Loopback, BenchError> {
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
        Ok(Loopback { addr, dir, state })
    }

    /// Its base URL.
    pub(crate) fn base(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Removes the scratch folder (the server keeps running until the runtime ends).
    pub(crate) fn remove_scratch(&self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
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

/// Starts the render thread, or says why there is none; the renderer's adapter.
pub(crate) async fn start_rendering() -> Result<(Rendering, String), BenchError> {
    let rendering = tokio::task::spawn_blocking(|| Rendering::start(None)).await?;
    match &rendering {
        Rendering::Ready { adapter, .. } => {
            let adapter = adapter.clone();
            Ok((rendering, adapter))
        }
        Rendering::Unavailable(hint) => Err(BenchError::NoRenderer(hint.clone())),
    }
}

/// Joins the demo study and completes the steps before its first query (the shared walk); the
/// session token.
pub(crate) async fn participant_at_query(http: &reqwest::Client, base: &str) -> Result<String, BenchError> {
    use attune_http::participant::{CurrentStep, Joined};
    use attune_http::walk::{Move, Steady, next_move};
    let joined: Joined =
        http.post(format!("{base}/api/studies/demo/join")).json(&json!({})).send().await?.json().await?;
    loop {
        let step: CurrentStep =
            http.get(format!("{base}/api/session/step")).bearer_auth(&joined.token).send().await?.json().await?;
        match next_move(&step.step, &mut Steady) {
            Move::Answer => return Ok(joined.token),
            Move::Complete(c) => {
                let url = format!("{base}/api/session/steps");
                http.post(url).bearer_auth(&joined.token).json(&c).send().await?.error_for_status()?;
            }
            other => {
                return Err(BenchError::Unexpected(format!("the demo study reached {other:?} before its first query")));
            }
        }
    }
}

/// Opens the render stream and authenticates: the socket, or the server's refusal.
pub(crate) async fn open(addr: SocketAddr, token: &str) -> Result<Result<Ws, ServerMessage>, BenchError> {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/stream")).await?;
    if let tokio_tungstenite::MaybeTlsStream::Plain(tcp) = ws.get_ref() {
        tcp.set_nodelay(true)?;
    }
    ws.send(Message::text(json!({ "type": "auth", "token": token }).to_string())).await?;
    match ws.next().await.ok_or(BenchError::StreamClosed)?? {
        Message::Text(t) => {
            let m: ServerMessage = serde_json::from_str(&t)?;
            Ok(if matches!(m, ServerMessage::Ready { .. }) { Ok(ws) } else { Err(m) })
        }
        other => Err(BenchError::StreamAnswered(format!("the auth with {other:?}"))),
    }
}

/// Opens the render stream, a refusal being an error.
pub(crate) async fn open_accepted(addr: SocketAddr, token: &str) -> Result<Ws, BenchError> {
    open(addr, token).await?.map_err(|m| BenchError::StreamRefused(format!("{m:?}")))
}

/// Sends a view and waits for its picture: the frame's metadata and its size in bytes.
pub(crate) async fn frame(ws: &mut Ws, view: Value) -> Result<(FrameMeta, usize), BenchError> {
    ws.send(Message::text(view.to_string())).await?;
    let mut meta = None;
    loop {
        match ws.next().await.ok_or(BenchError::StreamClosed)?? {
            Message::Text(t) => match serde_json::from_str(&t)? {
                ServerMessage::Frame(m) => meta = Some(m),
                other => return Err(BenchError::StreamAnswered(format!("{other:?}"))),
            },
            Message::Binary(b) => return Ok((meta.ok_or(BenchError::FrameBeforeMeta)?, b.len())),
            _ => {}
        }
    }
}

/// Quantile `p` of sorted values (0 when there are none).
pub(crate) fn q(v: &[f64], p: f64) -> f64 {
    attune_study::stats::quantile_sorted(v, p).unwrap_or(0.0)
}
