//! The render stream: `GET /api/stream`, a WebSocket on which the browser says what it wants to
//! see (a query's state 1 or 2, a model in a context, a camera) and gets JPEG (or PNG) frames.
//!
//! Protocol (text messages are JSON):
//! - client, first: `{"type":"auth","token":T}` (a session or a researcher token; browsers cannot
//!   set headers on a WebSocket, and a token in the URL would end up in logs);
//! - client, on every change: `{"type":"view","seq":N,"camera":{"yaw","pitch","distance"}` or
//!   `"preset":"front"|"side"|"top"`, `"show":SHOW,"width":W,"height":H,"format":"jpeg"|"png"}`;
//!   SHOW is `{"kind":"state","which":1|2}` or `{"kind":"model","position":k,"context":j}` for a
//!   participant (their current query, their current round's k-th model in their order), and
//!   `{"kind":"model","study","participant","round","n_answers","context"}` or
//!   `{"kind":"base","study","round","context"}` for a researcher;
//! - server, once the token is accepted: `{"type":"ready","limits":LIMITS,"frame_budget_ms"}`, the largest frame it
//!   draws and the pixel budget of a live view on its adapter ([`FrameLimits`]); the client sizes
//!   its views within them and lets the browser scale the picture. A token that has its most
//!   sockets open (`streams_per_token`) gets `{"type":"error"}` instead, and close code 1013;
//! - server, per frame: `{"type":"frame","seq":N,"width","height",...}` (the size drawn; with
//!   `"clamped":true` and `"requested":{"width","height"}` when a request beyond the limits was
//!   scaled down to them) then one binary message with the image;
//!   `{"type":"error","message"}` for a bad view, `{"type":"unavailable","message"}` when this
//!   server has no graphics adapter (the message says what to install);
//! - server, before it closes a socket: `{"type":"closing","message","retry_ms"}`; a socket that
//!   has shown nothing for a minute (no frame since it authenticated, or since a view found
//!   nothing to draw) is closed so (reason `nothing shown`), and one whose last frame is 15
//!   minutes old (reason `idle`).
//!
//! Only the latest view is rendered: views that arrive while a frame is being drawn or sent
//! replace each other, so a drag or a slow socket never builds a backlog. Frames are drawn on a
//! dedicated render thread that takes them in turns by viewer (a participant or a researcher
//! token), not by socket ([`attune_service::rendering::FairQueue`]): one viewer with many sockets waits its turn like any
//! other, and its large frames (snapshots: PNG, or beyond the live pixel budget) are drawn at
//! most one per [`attune_service::rendering::SNAPSHOT_EVERY`], so a flood of full-HD pictures cannot take the render thread
//! from the participants orbiting their views. Handlers only await.

use crate::AppState;
use crate::error::AppError;
use attune_render::{Camera, CameraPreset};
use attune_service::frames::{AHEAD_AFTER, Ahead, AheadCamera, Framed, Looking};
use attune_service::rendering::{FRAME_BUDGET_MS, FrameLimits, ImageFormat};
use attune_study::protocol::RoundId;
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::response::{IntoResponse, Response};
use futures_util::{FutureExt, SinkExt, StreamExt};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The render stream, a WebSocket. The first message is `{type: auth, token}` (a session or
/// researcher token), answered by a [`ServerMessage`]: `ready` with the frame limits (or an
/// `error`); then each `{type: view, seq, camera | preset, show, width, height, format}` is
/// answered by a `frame` and the picture as a binary JPEG or PNG message, or by an `error`.
///
/// Not an operation of the OpenAPI document, which has no words for a WebSocket: offered there as
/// a plain GET, every schema-valid request would be refused for want of an upgrade. The document
/// describes it in its introduction and carries [`ServerMessage`] among its schemas.
pub async fn stream(
    State(app): State<AppState>,
    places: Option<axum::Extension<crate::limits::ConnectionPlaces>>,
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Response {
    match ws {
        // A view message is a few hundred bytes: nothing larger is read, before authentication
        // or after it. The socket keeps its connection's places under the connection caps
        // until it closes (the HTTP connection it came on ends at the upgrade).
        Ok(ws) => ws.max_message_size(MAX_MESSAGE).max_frame_size(MAX_MESSAGE).on_upgrade(move |socket| async move {
            session(app, socket).await;
            drop(places);
        }),
        // A plain request, or one a proxy stripped the upgrade from: said in JSON like every
        // other failure, with the status axum chose (400, 405 or 426).
        Err(e) => AppError::Rejected(e.status(), format!("the render stream is a WebSocket: {}", e.body_text()))
            .into_response(),
    }
}

/// Who is on the other end.
enum Viewer {
    Participant(Box<crate::Session>),
    Researcher(crate::auth::Researcher),
}

/// What the client sends on the render stream: JSON text messages told apart by `type`. In the
/// OpenAPI document as the `ClientMessage` schema, with one schema per message
/// ([`crate::openapi`] writes them: a WebSocket's messages are no operation's).
#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub(crate) enum ClientMessage {
    /// The first message: a session or researcher token.
    Auth {
        /// The token.
        token: String,
    },
    /// A view to draw, answered by a frame or an error.
    View(ViewRequest),
}

/// What the client wants to see.
#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ViewRequest {
    /// Echoed in the frame, so the client can tell which view a frame answers.
    #[serde(default)]
    pub seq: u64,
    /// Orbit angles and distance.
    pub camera: Option<CameraRequest>,
    /// A named camera (overrides `camera`); a name that is none is refused by name, with the view.
    #[schema(schema_with = crate::openapi::camera_preset_or_null)]
    pub preset: Option<String>,
    /// What to draw.
    pub show: Show,
    /// Image width (px); signed so that a negative one is refused by name, not as a type error.
    #[serde(default = "default_width")]
    pub width: i64,
    /// Image height (px).
    #[serde(default = "default_height")]
    pub height: i64,
    /// Encoding.
    #[serde(default = "default_format")]
    pub format: ImageFormat,
}

fn default_width() -> i64 {
    960
}
fn default_height() -> i64 {
    540
}
fn default_format() -> ImageFormat {
    ImageFormat::Jpeg
}

/// A camera from the client (degrees, metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraRequest {
    /// Degrees about world z.
    pub yaw: f32,
    /// Degrees above the horizontal.
    pub pitch: f32,
    /// Metres from the target.
    pub distance: f32,
}

/// What a view shows.
#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Show {
    /// State 1 or 2 of the participant's current query.
    State {
        /// 1 or 2.
        #[schema(minimum = 1, maximum = 2)]
        which: u8,
    },
    /// A learned model (participant: by position in their order; researcher: by participant,
    /// round and answers) in one of the round's inspection contexts.
    Model {
        /// Participant view: 0-based position in the current round's model order.
        position: Option<usize>,
        /// Researcher view: the study.
        study: Option<String>,
        /// Researcher view: the participant's number.
        participant: Option<i64>,
        /// Researcher view: the round id.
        round: Option<RoundId>,
        /// Researcher view: trained on this many answers.
        n_answers: Option<i64>,
        /// Index into the round's inspection contexts (`context_values` of its step or overview).
        context: usize,
    },
    /// A frame of a reward round's behaviour: for a participant, the behaviour shown `which`
    /// (1 or 2) on their current comparison; for a researcher, a participant's behaviour by
    /// round, context and reward.
    Behaviour {
        /// Participant view: 1 or 2, in the order shown.
        #[schema(minimum = 1, maximum = 2)]
        which: Option<u8>,
        /// Researcher view: the study.
        study: Option<String>,
        /// Researcher view: the participant's number.
        participant: Option<i64>,
        /// Researcher view: the reward round's id.
        round: Option<RoundId>,
        /// Researcher view: the inspection context (0-based).
        context: Option<usize>,
        /// Researcher view: which reward's behaviour.
        reward: Option<attune_study::step_payload::RewardVariant>,
        /// The frame (0-based, below the screen's `frames`).
        frame: usize,
    },
    /// The base feature of a round (researcher view).
    Base {
        /// The study.
        study: String,
        /// The round id.
        round: RoundId,
        /// Index into the round's inspection contexts (`context_values` of its step or overview).
        context: usize,
    },
}

/// What the server sends on the render stream: JSON text messages told apart by `type`. A
/// `frame` is followed at once by the image itself, as one binary message.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum ServerMessage {
    /// This server cannot draw; the hint says what to install. The stream closes.
    Unavailable {
        /// What is missing.
        message: String,
    },
    /// Authenticated: views may be asked for, within these limits.
    Ready {
        /// What the server draws.
        limits: FrameLimits,
        /// The frame time the live view's pixel budget is chosen for (ms).
        frame_budget_ms: f64,
    },
    /// A frame's description; its image is the next (binary) message.
    Frame(FrameMeta),
    /// A view or a message that could not be served; the stream stays open unless it was the
    /// authentication that failed.
    Error {
        /// The view's `seq`, when the error answers a view.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        seq: Option<u64>,
        /// What went wrong, for the viewer.
        message: String,
    },
    /// The server closes the stream: idle too long, or restarting.
    Closing {
        /// Why.
        message: String,
        /// Reconnect after this long (ms); `null`: only when the viewer comes back.
        retry_ms: Option<u64>,
    },
}

/// The description of a drawn frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FrameMeta {
    /// The view's `seq`, so the client can tell which view the frame answers.
    pub seq: u64,
    /// The image's encoding.
    pub format: ImageFormat,
    /// Width drawn (px).
    pub width: u32,
    /// Height drawn (px).
    pub height: u32,
    /// The camera the frame was drawn from (degrees, metres).
    pub camera: CameraRequest,
    /// Time on the render thread (ms).
    pub render_ms: f64,
    /// True when the frame was not drawn at the size asked for (scaled to the limits, or up to
    /// the smallest side).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub clamped: bool,
    /// The size asked for, when it was not the size drawn.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub requested: Option<RequestedSize>,
    /// True when the frame was drawn smaller because the render thread was overloaded: the same
    /// view asked for later may be drawn sharper, so a browser should not keep this one for it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub reduced: bool,
}

/// A view's size as the client asked for it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct RequestedSize {
    /// Width asked for (px).
    pub width: i64,
    /// Height asked for (px).
    pub height: i64,
}

impl ServerMessage {
    fn error(message: impl Into<String>) -> ServerMessage {
        ServerMessage::Error { seq: None, message: message.into() }
    }
}

async fn send(tx: &mut futures_util::stream::SplitSink<WebSocket, Message>, m: &ServerMessage) -> bool {
    // Serialising plain strings and numbers cannot fail; a message that somehow did is dropped
    // like a closed socket rather than sent half-made.
    match serde_json::to_string(m) {
        Ok(text) => tx.send(Message::Text(text.into())).await.is_ok(),
        Err(_) => false,
    }
}

type Sender = futures_util::stream::SplitSink<WebSocket, Message>;

/// Says why, then closes the socket with `code` and `reason`.
async fn close(tx: &mut Sender, message: ServerMessage, code: u16, reason: &str) {
    let _ = send(tx, &message).await;
    let close = axum::extract::ws::CloseFrame { code, reason: reason.to_string().into() };
    let _ = tx.send(Message::Close(Some(close))).await;
}

/// What one socket keeps between views.
struct Watching {
    /// The camera of the last frame drawn (a view's camera is kept only once drawn).
    camera: Camera,
    /// Only a drawn frame keeps the stream open for long: views that are refused (nothing to
    /// show at this step, a model that is not theirs) do not hold a socket for ever.
    shown: Shown,
    /// The views to draw ahead once the viewer settles (no new view for [`AHEAD_AFTER`]), with
    /// the size and format of the last frame: during a drag every frame has a camera of its
    /// own, and drawing the other state at each would spend the render thread on pictures
    /// nobody sees.
    ahead: Vec<Ahead>,
    ahead_of: (Camera, (u32, u32), ImageFormat),
    ahead_at: tokio::time::Instant,
    looking: Looking,
}

/// One frame drawn (or found drawn) for a view: its bytes, time on the render thread, the size
/// drawn, and whether it was drawn smaller for the load.
type Drawn = ((axum::body::Bytes, f64), (u32, u32), bool);

/// The viewer a socket's first message authenticates, within [`AUTH_WITHIN`], and the place it
/// takes among its viewer's streams; `None` once the socket was told why not.
async fn opening(
    app: &AppState,
    tx: &mut Sender,
    rx: &mut futures_util::stream::SplitStream<WebSocket>,
) -> Option<(Viewer, String, String, crate::limits::StreamSlot)> {
    // The first message must authenticate, and soon: a socket that never does would hold its
    // task forever.
    let (viewer, token) = match tokio::time::timeout(AUTH_WITHIN, first_auth(app, rx)).await {
        Ok(Ok(v)) => v,
        Ok(Err(Some(m))) => {
            let _ = send(tx, &ServerMessage::error(m)).await;
            return None;
        }
        Ok(Err(None)) => return None,
        Err(_) => {
            let m = format!("no auth message within {} s", AUTH_WITHIN.as_secs());
            let _ = send(tx, &ServerMessage::error(m)).await;
            return None;
        }
    };
    // Counted per participant (or researcher token): one who opens many tabs or sockets gets a
    // few, and the render thread's turns are shared by viewer, not by socket.
    let who = match &viewer {
        Viewer::Participant(s) => format!("participant-{}", s.participant.id),
        Viewer::Researcher(r) => format!("researcher-{}", r.token_id),
    };
    // The socket counts under its viewer's few from the moment it authenticates, drawing or not,
    // so that one which never asks for a drawable view is not free to open. It holds one of the
    // server's limited places only while it has something to draw: one whose viewer has nothing
    // to show (a participant at consent, a view that is refused) holds none, so sockets opened
    // early, or by a crowd of fake participants, cannot crowd out the participants at a query;
    // and it is closed once it has shown nothing for a minute.
    match app.streams.admit(crate::limits::StreamKind::Render, &who, &app.limits) {
        Ok(place) => Some((viewer, token, who, place)),
        Err(e) => {
            close(tx, ServerMessage::error(e.public_message()), 1013, "too many render streams").await;
            None
        }
    }
}

async fn session(app: AppState, socket: WebSocket) {
    let (mut tx, mut rx) = socket.split();
    if let attune_service::rendering::Rendering::Unavailable(hint) = &app.rendering {
        let _ = send(&mut tx, &ServerMessage::Unavailable { message: hint.clone() }).await;
        let _ = tx.close().await;
        return;
    }
    let Some((viewer, token, who, place)) = opening(&app, &mut tx, &mut rx).await else { return };
    let attune_service::rendering::Rendering::Ready { limits, .. } = &app.rendering else { return };
    let limits = *limits;
    if !send(&mut tx, &ServerMessage::Ready { limits, frame_budget_ms: FRAME_BUDGET_MS }).await {
        return;
    }
    let camera = CameraPreset::Front.camera();
    let mut w = Watching {
        camera,
        shown: Shown::Nothing { since: tokio::time::Instant::now() },
        ahead: Vec::new(),
        ahead_of: (camera, (0, 0), ImageFormat::Jpeg),
        ahead_at: tokio::time::Instant::now(),
        looking: Looking::default(),
    };
    let mut recheck = tokio::time::interval(crate::participant::CREDENTIAL_RECHECK);
    recheck.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    recheck.tick().await;
    loop {
        // Wait for a view; then take whatever else already arrived, keeping only the latest.
        // A stopping server says so and closes: the viewer reconnects after a moment.
        let quiet = w.shown.closes(&app.limits);
        let next = tokio::select! {
            v = tokio::time::timeout_at(quiet.at, next_view(&mut rx, &mut tx)) => match v {
                Ok(v) => v,
                Err(_) => {
                    close(&mut tx, ServerMessage::Closing { message: quiet.message, retry_ms: None }, 1000, quiet.reason).await;
                    return;
                }
            },
            // A revoked or expired researcher token, or a participant's token replaced by a
            // resumed join, loses its stream within one recheck.
            _ = recheck.tick() => {
                if let Err(why) = still_holds(&app, &token, &viewer).await {
                    let message = why.public_message();
                    close(&mut tx, ServerMessage::Closing { message, retry_ms: None }, 1008, "credentials ended").await;
                    return;
                }
                continue;
            },
            _ = tokio::time::sleep_until(w.ahead_at), if !w.ahead.is_empty() => {
                draw_ahead(&app, &mut w);
                continue;
            },
            _ = app.stopping() => {
                let message = "the server is restarting; reconnect";
                let retry_ms = Some(crate::participant::RECONNECT_AFTER.as_millis() as u64);
                close(&mut tx, ServerMessage::Closing { message: message.into(), retry_ms }, 1012, message).await;
                return;
            }
        };
        let Some(mut latest) = next else { return };
        // A new view: what was to be drawn ahead of the last one is for the viewer's next pause.
        w.ahead.clear();
        while let Some(Some(message)) = rx.next().now_or_never() {
            match read(message, &mut tx).await {
                Read::View(v) => latest = v,
                Read::Nothing => {}
                Read::Closed => return,
            }
        }
        let ok = match draw(&app, (&viewer, &who, &place), limits, &mut w, &latest).await {
            Ok(drawn) => send_frame(&mut tx, &mut w, &latest, drawn).await,
            Err(Refusal::View(m)) => send(&mut tx, &ServerMessage::Error { seq: Some(latest.seq), message: m }).await,
            Err(Refusal::Full(m)) => {
                let refused = ServerMessage::Error { seq: Some(latest.seq), message: m };
                close(&mut tx, refused, 1013, "too many render streams").await;
                return;
            }
        };
        if !ok {
            return;
        }
    }
}

/// Queues what the viewer's last view would have them ask for next, now that they settled.
fn draw_ahead(app: &AppState, w: &mut Watching) {
    let (at, size, format) = w.ahead_of;
    for a in w.ahead.drain(..) {
        let camera = match a.camera {
            AheadCamera::InUse if w.looking.other_state_ahead(&at) => at,
            AheadCamera::InUse => continue,
            AheadCamera::Front => CameraPreset::Front.camera(),
        };
        let key = a.content.view(&camera, size, format);
        app.rendering.draw_ahead(&app.frames, a.build, (camera, size, format), key, app.limits.draw_ahead);
    }
}

/// Draws `latest` for the viewer (or finds it drawn), checked before any work; the camera is
/// kept only once a frame was drawn with it.
async fn draw(
    app: &AppState,
    (viewer, who, place): (&Viewer, &str, &crate::limits::StreamSlot),
    limits: FrameLimits,
    w: &mut Watching,
    latest: &ViewRequest,
) -> Result<Drawn, Refusal> {
    let fitted = limits.fit(latest.width, latest.height).map_err(Refusal::View)?;
    // A behaviour's frames are loaded before they play, at one size, much of it drawn in the
    // break: drawn smaller under load they would miss those and cost more.
    let size = match latest.show {
        Show::Behaviour { .. } => fitted,
        _ => app.limits.overload().size(fitted, latest.format, app.rendering.backlog()),
    };
    let next = view_camera(latest, w.camera).map_err(|e| Refusal::View(e.public_message()))?;
    let Framed { build, content, ahead: around } = match frame_of(app, viewer, latest).await {
        Ok(found) => found,
        Err(refused) => {
            place.release();
            w.shown = w.shown.nothing_to_draw(tokio::time::Instant::now());
            return Err(refused);
        }
    };
    // None yet, or given to another stream while this one was idle: take one again.
    if !place.held() {
        place.claim(&app.limits).map_err(|e| Refusal::Full(e.public_message()))?;
    }
    // A view drawn before, for anyone, is sent again without the render thread.
    let key = content.view(&next, size, latest.format);
    let frame = match app.frames.get(&key) {
        Some(bytes) => (bytes, 0.0),
        None => {
            let drawn = app.rendering.render(who, build, next, size, latest.format).await.map_err(Refusal::View)?;
            let bytes = axum::body::Bytes::from(drawn.bytes);
            app.frames.insert(key, bytes.clone());
            (bytes, drawn.render_ms)
        }
    };
    place.used();
    if let Show::State { which } = latest.show {
        w.looking.saw(which, next);
    }
    w.camera = next;
    w.ahead = around;
    w.ahead_of = (next, size, latest.format);
    Ok((frame, size, size != fitted))
}

/// Sends a drawn frame: its `frame` message, then the picture; false once the socket is gone.
async fn send_frame(tx: &mut Sender, w: &mut Watching, latest: &ViewRequest, drawn: Drawn) -> bool {
    let ((bytes, render_ms), (width, height), reduced) = drawn;
    w.shown = Shown::Frame { at: tokio::time::Instant::now() };
    w.ahead_at = tokio::time::Instant::now() + AHEAD_AFTER;
    let clamped = (i64::from(width), i64::from(height)) != (latest.width, latest.height);
    let camera = w.camera;
    let meta = ServerMessage::Frame(FrameMeta {
        seq: latest.seq,
        format: latest.format,
        width,
        height,
        camera: CameraRequest { yaw: camera.yaw, pitch: camera.pitch, distance: camera.distance },
        render_ms,
        clamped,
        requested: clamped.then_some(RequestedSize { width: latest.width, height: latest.height }),
        reduced,
    });
    // Both messages in one write: a small write followed by another would wait on the client's
    // delayed ACK (Nagle), adding ~40 ms to every frame.
    match serde_json::to_string(&meta) {
        Ok(text) => tx.feed(Message::Text(text.into())).await.is_ok() && tx.send(Message::Binary(bytes)).await.is_ok(),
        Err(_) => false,
    }
}

/// What a render socket has shown, which decides how long it may wait for its next view: one that
/// has drawn is left open for `stream_idle_timeout` (its picture is on the participant's screen,
/// and the page keeps it across screens), one that has drawn nothing for only
/// `stream_show_within`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Shown {
    /// Nothing since `since`: it authenticated then, or a view of it found nothing to draw.
    Nothing {
        /// Since when.
        since: tokio::time::Instant,
    },
    /// A frame, the last one at `at`.
    Frame {
        /// When it was sent.
        at: tokio::time::Instant,
    },
}

/// When a quiet socket is closed, and what it is told.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Quiet {
    /// Closed at this instant unless a view comes first.
    at: tokio::time::Instant,
    /// The `closing` message's words.
    message: String,
    /// The close frame's reason.
    reason: &'static str,
}

impl Shown {
    /// A view found nothing to draw at `now`: nothing is shown since then, or since the socket
    /// last showed nothing if it has not drawn since (refused views one after another do not
    /// keep a socket open).
    fn nothing_to_draw(self, now: tokio::time::Instant) -> Shown {
        match self {
            Shown::Nothing { since } => Shown::Nothing { since },
            Shown::Frame { .. } => Shown::Nothing { since: now },
        }
    }

    /// When a socket that shows this is closed if no view comes first.
    fn closes(self, limits: &crate::limits::Limits) -> Quiet {
        match self {
            Shown::Nothing { since } => Quiet {
                at: since + limits.stream_show_within,
                message: format!(
                    "nothing shown on this render stream in {}; it opens again when there is a view to draw",
                    spoken(limits.stream_show_within)
                ),
                reason: "nothing shown",
            },
            Shown::Frame { at } => Quiet {
                at: at + limits.stream_idle_timeout,
                message: format!("no frame drawn in {}; reopen to go on", spoken(limits.stream_idle_timeout)),
                reason: "idle",
            },
        }
    }
}

/// A span of time as a message says it: `15 minutes`, `1 minute`, `90 s`, `250 ms`.
fn spoken(d: std::time::Duration) -> String {
    match d.as_secs() {
        60 => "1 minute".into(),
        s if s > 60 && s % 60 == 0 => format!("{} minutes", s / 60),
        0 => format!("{} ms", d.as_millis()),
        s => format!("{s} s"),
    }
}

/// Why a view drew nothing.
enum Refusal {
    /// This view cannot be drawn (its size, its camera, what it shows); the stream goes on.
    View(String),
    /// No place for another stream (this viewer's, or the server's): the stream closes.
    Full(String),
}

/// The camera a view asks for (a preset, or orbit values kept in range).
fn view_camera(v: &ViewRequest, current: Camera) -> Result<Camera, AppError> {
    match (&v.preset, v.camera) {
        (Some(p), _) => {
            p.parse::<CameraPreset>().map(Camera::from).map_err(|e| AppError::BadRequest(format!("preset: {e}")))
        }
        (None, Some(c)) => Ok(Camera { yaw: c.yaw, pitch: c.pitch, distance: c.distance, ..current }.clamped()),
        (None, None) => Ok(current),
    }
}

enum Read {
    View(ViewRequest),
    Nothing,
    Closed,
}

async fn read(
    message: Result<Message, axum::Error>,
    tx: &mut futures_util::stream::SplitSink<WebSocket, Message>,
) -> Read {
    match message {
        Ok(Message::Text(t)) => match serde_json::from_str::<ClientMessage>(&t) {
            Ok(ClientMessage::View(v)) => Read::View(v),
            Ok(ClientMessage::Auth { .. }) => Read::Nothing,
            Err(e) => {
                let m = format!("not a view message: {e}");
                if send(tx, &ServerMessage::error(m)).await { Read::Nothing } else { Read::Closed }
            }
        },
        Ok(Message::Close(_)) | Err(_) => Read::Closed,
        Ok(_) => Read::Nothing,
    }
}

async fn next_view(
    rx: &mut futures_util::stream::SplitStream<WebSocket>,
    tx: &mut futures_util::stream::SplitSink<WebSocket, Message>,
) -> Option<ViewRequest> {
    loop {
        match read(rx.next().await?, tx).await {
            Read::View(v) => return Some(v),
            Read::Nothing => continue,
            Read::Closed => return None,
        }
    }
}

/// Largest message (and frame) a client may send on the render stream (bytes).
pub const MAX_MESSAGE: usize = 8 * 1024;

/// How long a new socket has to send its auth message.
pub const AUTH_WITHIN: std::time::Duration = std::time::Duration::from_secs(10);

/// Whether the token a stream authenticated with still names its viewer: `Err` says why not.
async fn still_holds(app: &AppState, token: &str, viewer: &Viewer) -> Result<(), AppError> {
    match (authenticate(app, token).await, viewer) {
        (Ok(Viewer::Participant(now)), Viewer::Participant(then)) if now.participant.id == then.participant.id => {
            Ok(())
        }
        (Ok(Viewer::Researcher(now)), Viewer::Researcher(then)) if now.token_id == then.token_id => Ok(()),
        (_, Viewer::Participant(_)) => {
            Err(AppError::Unauthorized("this session goes on elsewhere; it ended here".into()))
        }
        (_, Viewer::Researcher(_)) => {
            Err(AppError::Unauthorized("this researcher token was revoked or has expired".into()))
        }
    }
}

/// Reads the auth message: the viewer and its token, or what to tell the client (`None`: it left).
async fn first_auth(
    app: &AppState,
    rx: &mut futures_util::stream::SplitStream<WebSocket>,
) -> Result<(Viewer, String), Option<String>> {
    loop {
        match rx.next().await {
            Some(Ok(Message::Text(t))) => {
                return match serde_json::from_str::<ClientMessage>(&t) {
                    Ok(ClientMessage::Auth { token }) => {
                        authenticate(app, &token).await.map(|v| (v, token)).map_err(|e| Some(e.public_message()))
                    }
                    _ => Err(Some("the first message must be {\"type\":\"auth\",\"token\":...}".into())),
                };
            }
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
            _ => return Err(None),
        }
    }
}

async fn authenticate(app: &AppState, token: &str) -> Result<Viewer, AppError> {
    if let Ok(s) = app.session_of_token(token).await {
        return Ok(Viewer::Participant(Box::new(s)));
    }
    match crate::auth::researcher_of(app, token).await {
        Ok(r) => Ok(Viewer::Researcher(r)),
        Err(AppError::Unauthorized(why)) if why.starts_with("not a researcher token") => {
            Err(AppError::Unauthorized("unknown token: neither a participant's session nor a researcher token".into()))
        }
        Err(e) => Err(e),
    }
}

/// What to draw for a view, checked against who asks: a participant sees only their own current
/// query and their own models, in their order. With it, what the frame shows, for the frame
/// cache, and what to draw ahead.
async fn frame_of(app: &AppState, viewer: &Viewer, v: &ViewRequest) -> Result<Framed, Refusal> {
    use attune_service::frames as f;
    let study_of =
        |slug: &str| app.studies.get(slug).cloned().ok_or_else(|| Refusal::View(format!("study: no study `{slug}`")));
    let framed = match (viewer, &v.show) {
        (Viewer::Participant(s), Show::State { which }) => f::query_state(app, s, *which).await,
        (Viewer::Participant(s), Show::Model { position: Some(k), context, .. }) => {
            f::participant_model(app, s, *k, *context).await
        }
        (
            Viewer::Participant(s),
            Show::Behaviour { which: Some(which), frame, study: None, participant: None, round: None, context: None, reward: None },
        ) => f::participant_behaviour(app, s, *which, *frame).await,
        (
            Viewer::Researcher(r),
            Show::Model { study: Some(slug), participant: Some(number), round: Some(round), n_answers: Some(n), context, .. },
        ) => {
            r.may_open(slug).map_err(|e| Refusal::View(e.public_message()))?;
            // A participant's model is what their answers taught: an analyst's or owner's to see.
            r.may::<crate::auth::Read>().map_err(|e| Refusal::View(e.public_message()))?;
            f::researcher_model(app, &study_of(slug)?, *number, round, *n, *context).await
        }
        (
            Viewer::Researcher(r),
            Show::Behaviour {
                which: None,
                study: Some(slug),
                participant: Some(number),
                round: Some(round),
                context: Some(context),
                reward: Some(variant),
                frame,
            },
        ) => {
            r.may_open(slug).map_err(|e| Refusal::View(e.public_message()))?;
            // What a participant's answers taught the robot: an analyst's or owner's to see.
            r.may::<crate::auth::Read>().map_err(|e| Refusal::View(e.public_message()))?;
            f::researcher_behaviour(app, &study_of(slug)?, *number, round, (*context, *variant, *frame)).await
        }
        (Viewer::Researcher(r), Show::Base { study: slug, round, context }) => {
            r.may_open(slug).map_err(|e| Refusal::View(e.public_message()))?;
            f::base(&study_of(slug)?, round, *context)
        }
        (Viewer::Participant(_), _) => return Err(Refusal::View("show: a participant may view `state`, `model` with a position or `behaviour` with which and frame".into())),
        (Viewer::Researcher(_), _) => return Err(Refusal::View("show: a researcher views `model` (study, participant, round, n_answers, context), `base` (study, round, context) or `behaviour` (study, participant, round, context, reward, frame)".into())),
    };
    framed.map_err(|e| match e {
        f::FrameError::Refused(m) => Refusal::View(m),
        f::FrameError::Service(e) => Refusal::View(AppError::from(e).public_message()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use attune_service::rendering::MIN_SIDE;

    fn overload_size(
        size: (u32, u32),
        format: ImageFormat,
        backlog: usize,
        limits: &crate::limits::Limits,
    ) -> (u32, u32) {
        limits.overload().size(size, format, backlog)
    }

    #[test]
    fn a_socket_that_has_shown_nothing_is_closed_after_a_minute_and_one_that_drew_after_its_idle_time() {
        use std::time::Duration;
        let limits = crate::limits::Limits::default();
        let t0 = tokio::time::Instant::now();
        // authenticated, nothing drawn yet
        let fresh = Shown::Nothing { since: t0 };
        let quiet = fresh.closes(&limits);
        assert_eq!((quiet.at, quiet.reason), (t0 + Duration::from_secs(60), "nothing shown"));
        assert!(quiet.message.starts_with("nothing shown on this render stream in 1 minute"), "{}", quiet.message);
        // a view that finds nothing to draw does not start the minute again
        assert_eq!(fresh.nothing_to_draw(t0 + Duration::from_secs(59)), fresh);
        // a frame: open until the idle time after it
        let drew = Shown::Frame { at: t0 + Duration::from_secs(10) };
        let quiet = drew.closes(&limits);
        assert_eq!((quiet.at, quiet.reason), (t0 + Duration::from_secs(10 + 15 * 60), "idle"));
        assert_eq!(quiet.message, "no frame drawn in 15 minutes; reopen to go on");
        // then nothing to draw: a minute from then, however many refused views follow
        let refused = drew.nothing_to_draw(t0 + Duration::from_secs(20));
        assert_eq!(refused, Shown::Nothing { since: t0 + Duration::from_secs(20) });
        assert_eq!(refused.nothing_to_draw(t0 + Duration::from_secs(50)), refused);
        assert_eq!(refused.closes(&limits).at, t0 + Duration::from_secs(80));
        // the flag's value is what the message says
        let short = crate::limits::Limits { stream_show_within: Duration::from_millis(300), ..limits };
        assert!(fresh.closes(&short).message.contains("in 300 ms"));
        assert_eq!(spoken(Duration::from_secs(90)), "90 s");
        assert_eq!(spoken(Duration::from_secs(120)), "2 minutes");
    }

    #[test]
    fn under_overload_live_views_are_drawn_smaller_and_snapshots_as_asked() {
        let limits = crate::limits::Limits::default();
        let (backlog, scale) = (limits.overload_backlog, limits.overload_scale);
        assert!(backlog > 0 && scale < 1.0, "on by default");
        let jpeg = ImageFormat::Jpeg;
        assert_eq!(overload_size((960, 540), jpeg, backlog - 1, &limits), (960, 540), "below the backlog: as asked");
        assert_eq!(overload_size((960, 540), jpeg, backlog, &limits), (480, 270), "half a side from it on");
        assert_eq!(overload_size((960, 540), jpeg, 2 * backlog - 1, &limits), (480, 270));
        assert_eq!(overload_size((960, 540), jpeg, 2 * backlog, &limits), (240, 135), "and half again from twice it");
        assert_eq!(
            overload_size((960, 540), jpeg, 50 * backlog, &limits),
            (240, 135),
            "never below the smallest scale"
        );
        let gentle = crate::limits::Limits { overload_min_scale: 0.5, ..limits.clone() };
        assert_eq!(
            overload_size((960, 540), jpeg, 10 * backlog, &gentle),
            (480, 270),
            "the floor is the server's to set"
        );
        assert_eq!(overload_size((960, 540), ImageFormat::Png, 100, &limits), (960, 540), "a snapshot as asked");
        // never below the smallest side the stream draws, and the aspect kept
        let (w, h) = overload_size((400, 225), jpeg, 100, &limits);
        assert!(h >= MIN_SIDE && (f64::from(w) / f64::from(h) - 400.0 / 225.0).abs() < 0.02, "{w} x {h}");
        let off = crate::limits::Limits { overload_backlog: 0, ..limits };
        assert_eq!(overload_size((960, 540), jpeg, 1000, &off), (960, 540), "0: never");
    }
}
