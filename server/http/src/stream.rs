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
//! token), not by socket ([`FairQueue`]): one viewer with many sockets waits its turn like any
//! other, and its large frames (snapshots: PNG, or beyond the live pixel budget) are drawn at
//! most one per [`SNAPSHOT_EVERY`], so a flood of full-HD pictures cannot take the render thread
//! from the participants orbiting their views. Handlers only await.

use crate::AppState;
use crate::error::AppError;
use crate::frame_cache::{FrameCache, FrameContent, FrameKey};
use attune_learn::CalibratedFeature;
use attune_render::{Camera, CameraPreset, Frame, RenderError, Renderer};
use attune_sim::visualisation_set;
use attune_study::flow::{Step, current_step};
use attune_study::protocol::{ModelVariant, RoundId};
use attune_view as view;
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::response::{IntoResponse, Response};
use futures_util::{FutureExt, SinkExt, StreamExt};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use tokio::sync::oneshot;
use utoipa::ToSchema;

/// How often one viewer's large frames (PNG, or more pixels than the live budget) are drawn at
/// most: a snapshot now and then is what the pages ask for; more is a flood.
pub const SNAPSHOT_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// The frames waiting for the render thread, by viewer, taken in turns. Each socket has at most
/// one frame waiting (it awaits the reply before it asks again) and sockets are counted per
/// viewer and in all ([`crate::limits`]), so the queue is bounded by the stream limits.
///
/// Beside the viewers' turns, a lane of frames drawn ahead: views a
/// participant is likely to ask for next, drawn into the frame cache only when no viewer has a
/// frame waiting, so that idle render time is spent and nobody's wait grows by more than the one
/// frame that may be in hand when a view arrives.
pub struct FairQueue {
    state: std::sync::Mutex<Turns>,
    ready: std::sync::Condvar,
    /// Frames above this many pixels count as snapshots.
    pixel_budget: u64,
    /// What the render thread has done, for the researcher's console.
    load: RenderCounters,
}

/// What the render thread has done since the server started: read by the console, which shows
/// rates from the difference between two polls.
#[derive(Default)]
struct RenderCounters {
    drawn: std::sync::atomic::AtomicU64,
    drawn_ahead: std::sync::atomic::AtomicU64,
    busy_us: std::sync::atomic::AtomicU64,
    ahead_dropped: std::sync::atomic::AtomicU64,
}

/// The render thread's load, as the researcher's console shows it (`GET /api/researcher/server`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RenderLoad {
    /// Whether this server draws at all.
    pub rendering: bool,
    /// Views waiting for the render thread now (from `overload_backlog` of them on, live views
    /// are drawn smaller).
    pub backlog: u64,
    /// Frames drawn ahead waiting for idle render time now.
    pub ahead_waiting: u64,
    /// Frames drawn for viewers since the server started.
    pub drawn: u64,
    /// Frames drawn ahead (into the frame cache) since the server started.
    pub drawn_ahead: u64,
    /// Frames to be drawn ahead that were dropped, older than the lane's bound, before any idle
    /// time came.
    pub ahead_dropped: u64,
    /// Milliseconds the render thread spent drawing since the server started: its share of the
    /// time between two polls is how busy it was.
    pub busy_ms: u64,
}

#[derive(Default)]
struct Turns {
    waiting: std::collections::HashMap<String, std::collections::VecDeque<RenderJob>>,
    /// Viewers with frames waiting, in the order their turns come.
    order: std::collections::VecDeque<String>,
    /// When each viewer may next have a snapshot drawn.
    next_snapshot: std::collections::HashMap<String, std::time::Instant>,
    /// The viewer whose frame is being drawn, if it has more waiting: it goes to the back of the
    /// line once that frame is done, behind any viewer that arrived meanwhile (re-queued at
    /// once, it would go again before them).
    in_hand: Option<String>,
    /// Frames to draw ahead, oldest first, each into the frame cache under its key.
    ahead: std::collections::VecDeque<(FrameKey, RenderJob)>,
    /// Reward rounds' behaviour frames to draw ahead, queued in participants' breaks: a lane of
    /// its own, drawn after the views' lane (a participant answering now asks sooner than one in
    /// a break), and bounded on its own, so a launch's breaks neither crowd out the queries'
    /// frames ahead nor are dropped by them.
    behaviours: std::collections::VecDeque<(FrameKey, RenderJob)>,
    stopped: bool,
}

impl FairQueue {
    fn new(pixel_budget: u64) -> FairQueue {
        FairQueue {
            state: Default::default(),
            ready: std::sync::Condvar::new(),
            pixel_budget,
            load: RenderCounters::default(),
        }
    }

    fn is_snapshot(&self, job: &RenderJob) -> bool {
        job.format == ImageFormat::Png || u64::from(job.size.0) * u64::from(job.size.1) > self.pixel_budget
    }

    /// Frames waiting to be drawn.
    fn backlog(&self) -> usize {
        self.state.lock().map(|t| t.waiting.values().map(|q| q.len()).sum()).unwrap_or(0)
    }

    /// Queues a frame behind the viewer's others; `Err` once the render thread has stopped.
    fn push(&self, viewer: &str, job: RenderJob) -> Result<(), RenderJob> {
        let Ok(mut t) = self.state.lock() else { return Err(job) };
        if t.stopped {
            return Err(job);
        }
        let queue = t.waiting.entry(viewer.to_string()).or_default();
        queue.push_back(job);
        if queue.len() == 1 {
            t.order.push_back(viewer.to_string());
        }
        self.ready.notify_one();
        Ok(())
    }

    /// Queues a frame to draw ahead, into the frame cache under `key`, when the render thread
    /// has nothing else to do: at most `bound` wait (the oldest is dropped for a new one, being
    /// the least likely still to be asked for), and a key already waiting is not queued twice.
    /// False when it was not queued.
    fn push_ahead(&self, key: FrameKey, job: RenderJob, bound: usize) -> bool {
        self.push_to(key, job, bound, |t| &mut t.ahead)
    }

    /// As [`FairQueue::push_ahead`], into the lane of behaviour frames.
    fn push_behaviour(&self, key: FrameKey, job: RenderJob, bound: usize) -> bool {
        self.push_to(key, job, bound, |t| &mut t.behaviours)
    }

    fn push_to(
        &self,
        key: FrameKey,
        job: RenderJob,
        bound: usize,
        lane: impl Fn(&mut Turns) -> &mut std::collections::VecDeque<(FrameKey, RenderJob)>,
    ) -> bool {
        let Ok(mut t) = self.state.lock() else { return false };
        if t.stopped || bound == 0 {
            return false;
        }
        let lane = lane(&mut t);
        if lane.iter().any(|(k, _)| *k == key) {
            return false;
        }
        while lane.len() >= bound {
            lane.pop_front();
            self.load.ahead_dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        lane.push_back((key, job));
        self.ready.notify_one();
        true
    }

    /// The render thread's load now.
    fn load(&self) -> RenderLoad {
        use std::sync::atomic::Ordering::Relaxed;
        let (backlog, ahead_waiting) = self
            .state
            .lock()
            .map(|t| (t.waiting.values().map(|q| q.len() as u64).sum(), (t.ahead.len() + t.behaviours.len()) as u64))
            .unwrap_or_default();
        RenderLoad {
            rendering: true,
            backlog,
            ahead_waiting,
            drawn: self.load.drawn.load(Relaxed),
            drawn_ahead: self.load.drawn_ahead.load(Relaxed),
            ahead_dropped: self.load.ahead_dropped.load(Relaxed),
            busy_ms: self.load.busy_us.load(Relaxed) / 1000,
        }
    }

    /// The next frame to draw (blocking the render thread), `None` once stopped: the first
    /// viewer in turn whose frame may be drawn now goes, then to the back of the line; a frame
    /// ahead only when no viewer has one waiting (not even a snapshot held back by its pace).
    fn pop(&self) -> Option<RenderJob> {
        let mut t = self.state.lock().ok()?;
        loop {
            if t.stopped {
                return None;
            }
            if t.waiting.is_empty()
                && let Some((_, job)) = t.ahead.pop_front().or_else(|| t.behaviours.pop_front())
            {
                return Some(job);
            }
            if let Some(viewer) = t.in_hand.take()
                && t.waiting.contains_key(&viewer)
            {
                t.order.push_back(viewer);
            }
            let now = std::time::Instant::now();
            let mut soonest: Option<std::time::Instant> = None;
            for _ in 0..t.order.len() {
                let Some(viewer) = t.order.pop_front() else { break };
                let Some(front) = t.waiting.get(&viewer).and_then(|q| q.front()) else { continue };
                let snapshot = self.is_snapshot(front);
                let allowed = t.next_snapshot.get(&viewer).copied().filter(|_| snapshot);
                if let Some(at) = allowed.filter(|&at| at > now) {
                    soonest = Some(soonest.map_or(at, |s| s.min(at)));
                    t.order.push_back(viewer);
                    continue;
                }
                let queue = t.waiting.get_mut(&viewer)?;
                let job = queue.pop_front()?;
                if queue.is_empty() {
                    t.waiting.remove(&viewer);
                } else {
                    t.in_hand = Some(viewer.clone());
                }
                if snapshot {
                    if t.next_snapshot.len() > 10_000 {
                        t.next_snapshot.retain(|_, at| *at > now);
                    }
                    t.next_snapshot.insert(viewer, now + SNAPSHOT_EVERY);
                }
                return Some(job);
            }
            t = match soonest {
                Some(at) => self.ready.wait_timeout(t, at.saturating_duration_since(now)).ok()?.0,
                None => self.ready.wait(t).ok()?,
            };
        }
    }

    fn stop(&self) {
        if let Ok(mut t) = self.state.lock() {
            t.stopped = true;
            // Their senders hear that the thread has stopped.
            t.waiting.clear();
            t.order.clear();
            t.ahead.clear();
            t.behaviours.clear();
        }
        self.ready.notify_all();
    }
}
/// What the render stream draws: the largest frame, and the pixel budget of a live view, which
/// keeps a frame within [`FRAME_BUDGET_MS`] on the adapter in use. Sent to every client when it
/// authenticates; a view beyond the largest frame is scaled down to it, keeping its aspect.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct FrameLimits {
    /// Widest frame drawn (px).
    pub max_width: u32,
    /// Tallest frame drawn (px).
    pub max_height: u32,
    /// Most pixels in one frame drawn (a snapshot may ask for this much).
    pub max_pixels: u64,
    /// Most pixels of a live view (what a browser should ask for at most while the participant
    /// orbits): smaller on a CPU rasteriser than on a GPU.
    pub pixel_budget: u64,
}

/// The frame time a live view's pixel budget is chosen for (ms): 30 frames a second. Sent with
/// the limits, so a client can tell what the budget means.
pub const FRAME_BUDGET_MS: f64 = 33.0;
/// Smallest side drawn (px); smaller requests are scaled up to it.
pub const MIN_SIDE: u32 = 16;
/// Most elongated frame drawn (width / height or height / width): anything beyond is a bug in
/// the client, not a screen.
pub const MAX_ASPECT: f64 = 8.0;

impl FrameLimits {
    /// The limits on a CPU rasteriser (llvmpipe, lavapipe) on 2 cores: the budget is the largest
    /// view that draws, reads back and encodes to JPEG in under [`FRAME_BUDGET_MS`]
    /// (BENCHMARKS.md, "Frames for every screen"); full HD is drawn at most, as before.
    pub const SOFTWARE: FrameLimits =
        FrameLimits { max_width: 3840, max_height: 3840, max_pixels: 1920 * 1080, pixel_budget: 1_300_000 };
    /// The limits on a GPU: a 4K frame is cheap there.
    pub const GPU: FrameLimits =
        FrameLimits { max_width: 3840, max_height: 3840, max_pixels: 3840 * 2160, pixel_budget: 3840 * 2160 };

    /// The limits for an adapter that is a CPU rasteriser or not, within its largest texture side.
    pub fn for_adapter(software: bool, max_side: u32) -> FrameLimits {
        let l = if software { FrameLimits::SOFTWARE } else { FrameLimits::GPU };
        FrameLimits { max_width: l.max_width.min(max_side), max_height: l.max_height.min(max_side), ..l }
    }

    /// The size drawn for a request of `width` x `height`: the request itself when it is within
    /// the limits, else the largest size of the same aspect within them (and at least
    /// [`MIN_SIDE`]). Refuses only what no screen asks for: a zero side or an aspect beyond
    /// [`MAX_ASPECT`].
    pub fn fit(&self, width: i64, height: i64) -> Result<(u32, u32), String> {
        if width <= 0 || height <= 0 {
            return Err(format!("width and height: must be positive, got {width} x {height}"));
        }
        let (w, h) = (width as f64, height as f64);
        if w / h > MAX_ASPECT || h / w > MAX_ASPECT {
            return Err(format!(
                "width and height: {width} x {height} is more elongated than {MAX_ASPECT}:1; ask for the view's size"
            ));
        }
        let scale = 1f64
            .min(f64::from(self.max_width) / w)
            .min(f64::from(self.max_height) / h)
            .min((self.max_pixels as f64 / (w * h)).sqrt());
        let small = f64::from(MIN_SIDE) / w.min(h);
        let scale = if small > 1.0 { small } else { scale };
        Ok(((w * scale).floor().max(1.0) as u32, (h * scale).floor().max(1.0) as u32))
    }
}

/// The size to draw a live view of `size` at while `backlog` frames wait: smaller by
/// `limits.overload_scale` a side from `limits.overload_backlog` on, and by that again for each
/// further `overload_backlog` waiting, down to `limits.overload_min_scale` a side, so that under
/// a launch's load every viewer gets a picture on time rather than a sharp one late; never below
/// [`MIN_SIDE`] on the shorter side. Snapshots (PNG) are drawn as asked.
pub fn overload_size(
    size: (u32, u32),
    format: ImageFormat,
    backlog: usize,
    limits: &crate::limits::Limits,
) -> (u32, u32) {
    let over = limits.overload_backlog > 0 && backlog >= limits.overload_backlog;
    if !over || format != ImageFormat::Jpeg || limits.overload_scale >= 1.0 {
        return size;
    }
    let (w, h) = (f64::from(size.0), f64::from(size.1));
    let steps = (backlog / limits.overload_backlog).min(16) as i32;
    let scale = limits.overload_scale.powi(steps).max(limits.overload_min_scale);
    let scale = scale.max(f64::from(MIN_SIDE) / w.min(h)).min(1.0);
    ((w * scale).floor().max(1.0) as u32, (h * scale).floor().max(1.0) as u32)
}

/// Whether this server can draw.
#[derive(Clone)]
pub enum Rendering {
    /// A render thread is running.
    Ready {
        /// Where frames are queued.
        queue: Arc<FairQueue>,
        /// What it renders with, for the start-up message.
        adapter: String,
        /// What it draws, told to every client.
        limits: FrameLimits,
        /// The render thread, joined by [`Rendering::stop`].
        thread: Arc<std::sync::Mutex<Option<std::thread::JoinHandle<()>>>>,
    },
    /// No adapter: what to install.
    Unavailable(String),
}

/// Which lane of frames drawn ahead a frame waits in.
#[derive(Clone, Copy)]
enum Lane {
    /// Views a participant is likely to ask for next (the other state, the next query).
    Views,
    /// A reward round's behaviour frames, queued in the break.
    Behaviours,
}

/// One frame to draw: the frame is built on the render thread too (evaluating a model on a few
/// thousand states is CPU work that does not belong on the async executor).
pub struct RenderJob {
    build: Box<dyn FnOnce() -> Result<Frame, String> + Send>,
    camera: Camera,
    size: (u32, u32),
    format: ImageFormat,
    reply: Reply,
}

/// Where a drawn frame goes.
enum Reply {
    /// To the stream waiting for it.
    Viewer(oneshot::Sender<Result<RenderedFrame, String>>),
    /// Into the frame cache, drawn ahead of anyone asking.
    Ahead(Arc<FrameCache>, FrameKey),
}

/// A drawn and encoded frame.
pub struct RenderedFrame {
    /// JPEG or PNG bytes.
    pub bytes: Vec<u8>,
    /// Time on the render thread: building the frame (evaluating a model), drawing, reading back
    /// and encoding (ms).
    pub render_ms: f64,
}

/// The encodings a client may ask for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum ImageFormat {
    /// Lossy, small: the default for the live view.
    Jpeg,
    /// Lossless: for snapshots.
    Png,
}

/// JPEG quality of streamed frames.
pub const JPEG_QUALITY: u8 = 80;

impl Rendering {
    /// Starts the render thread with the renderer found for `backends` (`None`: the renderer's
    /// own preference), or says what is missing.
    pub fn start(backends: Option<attune_render::wgpu::Backends>) -> Rendering {
        // The environment's options (ATTUNE_RENDER_MSAA, WGPU_BACKEND) hold either way; the
        // command line's backends, when given, win over WGPU_BACKEND.
        let env = attune_render::RendererOptions::from_env();
        let renderer =
            Renderer::with_options(attune_render::RendererOptions { backends: backends.or(env.backends), ..env });
        let renderer = match renderer {
            Ok(r) => r,
            Err(RenderError::NoAdapter { hint }) => return Rendering::Unavailable(hint),
            Err(e) => return Rendering::Unavailable(e.to_string()),
        };
        let adapter = renderer.adapter_info();
        let limits = FrameLimits::for_adapter(renderer.is_software(), renderer.max_side());
        let queue = Arc::new(FairQueue::new(limits.pixel_budget));
        let jobs = queue.clone();
        let spawned = std::thread::Builder::new().name("render".into()).spawn(move || {
            while let Some(job) = jobs.pop() {
                match &job.reply {
                    Reply::Viewer(r) if r.is_closed() => continue, // the client left while the job waited
                    // Asked for (and drawn) meanwhile by a viewer.
                    Reply::Ahead(cache, key) if cache.contains(key) => continue,
                    _ => {}
                }
                let start = std::time::Instant::now();
                // A panic in one frame (say, a stored model whose weights do not fit its layers)
                // must not take rendering away from every other session.
                let drawn = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    (job.build)().and_then(|frame| {
                        let image =
                            renderer.render(&frame, &job.camera, job.size.0, job.size.1).map_err(|e| e.to_string())?;
                        let bytes = match job.format {
                            ImageFormat::Jpeg => image.to_jpeg(JPEG_QUALITY),
                            ImageFormat::Png => image.to_png(),
                        };
                        bytes.map_err(|e| e.to_string())
                    })
                }));
                let result = drawn.unwrap_or_else(|_| {
                    tracing::error!("a frame panicked while being built or drawn");
                    Err("this view could not be drawn; the problem was logged".into())
                });
                let took = start.elapsed();
                jobs.load.busy_us.fetch_add(took.as_micros() as u64, std::sync::atomic::Ordering::Relaxed);
                match job.reply {
                    Reply::Viewer(reply) => {
                        jobs.load.drawn.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let rendered = result.map(|bytes| RenderedFrame { bytes, render_ms: took.as_secs_f64() * 1e3 });
                        let _ = reply.send(rendered);
                    }
                    Reply::Ahead(cache, key) => {
                        jobs.load.drawn_ahead.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        // A frame that could not be drawn is the viewer's to hear about, if it
                        // is ever asked for.
                        if let Ok(bytes) = result {
                            cache.insert_ahead(key, axum::body::Bytes::from(bytes));
                        }
                    }
                }
            }
            // Tearing the device down at exit races Mesa's own EGL clean-up (registered with
            // atexit) and can crash the exiting process; the OS reclaims everything anyway.
            std::mem::forget(renderer);
        });
        match spawned {
            Ok(handle) => {
                Rendering::Ready { queue, adapter, limits, thread: Arc::new(std::sync::Mutex::new(Some(handle))) }
            }
            Err(e) => Rendering::Unavailable(format!("could not start the render thread: {e}")),
        }
    }

    /// Frames waiting for the render thread (0 without one); frames drawn ahead do not count.
    pub fn backlog(&self) -> usize {
        match self {
            Rendering::Ready { queue, .. } => queue.backlog(),
            Rendering::Unavailable(_) => 0,
        }
    }

    /// The render thread's load ([`RenderLoad::rendering`] false without one).
    pub fn load(&self) -> RenderLoad {
        match self {
            Rendering::Ready { queue, .. } => queue.load(),
            Rendering::Unavailable(_) => RenderLoad::default(),
        }
    }

    /// Draws `build` from `camera` at `size` in `format` into `cache` in idle render time,
    /// unless the cache holds it already. At most `bound` frames ahead wait (the oldest is
    /// dropped for a new one), and they are drawn only when no viewer has a frame waiting.
    pub fn draw_ahead(
        &self,
        cache: &Arc<FrameCache>,
        build: Build,
        (camera, size, format): (Camera, (u32, u32), ImageFormat),
        key: FrameKey,
        bound: usize,
    ) {
        self.queue_ahead(Lane::Views, cache, build, (camera, size, format), key, bound);
    }

    /// As [`Rendering::draw_ahead`], in the lane of reward rounds' behaviour frames (at most
    /// `bound` of them wait).
    pub fn draw_behaviour_ahead(
        &self,
        cache: &Arc<FrameCache>,
        build: Build,
        (camera, size, format): (Camera, (u32, u32), ImageFormat),
        key: FrameKey,
        bound: usize,
    ) {
        self.queue_ahead(Lane::Behaviours, cache, build, (camera, size, format), key, bound);
    }

    fn queue_ahead(
        &self,
        lane: Lane,
        cache: &Arc<FrameCache>,
        build: Build,
        (camera, size, format): (Camera, (u32, u32), ImageFormat),
        key: FrameKey,
        bound: usize,
    ) {
        let Rendering::Ready { queue, .. } = self else { return };
        if bound == 0 || cache.contains(&key) {
            return;
        }
        let job = RenderJob { build, camera, size, format, reply: Reply::Ahead(cache.clone(), key) };
        match lane {
            Lane::Views => queue.push_ahead(key, job, bound),
            Lane::Behaviours => queue.push_behaviour(key, job, bound),
        };
    }

    /// Stops the render thread and waits for it (call before the process exits): frames asked
    /// for afterwards get an error.
    pub async fn stop(&self) {
        let Rendering::Ready { queue, thread, .. } = self else { return };
        queue.stop();
        let handle = thread.lock().ok().and_then(|mut t| t.take());
        if let Some(h) = handle {
            let _ = tokio::task::spawn_blocking(move || h.join()).await;
        }
    }

    /// Draws one frame for `viewer` (waits for its turn on the render thread without blocking
    /// the executor).
    pub async fn render(
        &self,
        viewer: &str,
        build: Box<dyn FnOnce() -> Result<Frame, String> + Send>,
        camera: Camera,
        size: (u32, u32),
        format: ImageFormat,
    ) -> Result<RenderedFrame, String> {
        let Rendering::Ready { queue, .. } = self else {
            return Err("rendering is unavailable on this server".into());
        };
        let (reply, answer) = oneshot::channel();
        queue
            .push(viewer, RenderJob { build, camera, size, format, reply: Reply::Viewer(reply) })
            .map_err(|_| "the render thread has stopped".to_string())?;
        answer.await.map_err(|_| "the render thread has stopped".to_string())?
    }
}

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

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
enum ClientMessage {
    Auth { token: String },
    View(ViewRequest),
}

/// What the client wants to see.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewRequest {
    /// Echoed in the frame, so the client can tell which view a frame answers.
    #[serde(default)]
    pub seq: u64,
    /// Orbit angles and distance.
    pub camera: Option<CameraRequest>,
    /// A named camera (overrides `camera`).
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
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Show {
    /// State 1 or 2 of the participant's current query.
    State {
        /// 1 or 2.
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

async fn session(app: AppState, socket: WebSocket) {
    let (mut tx, mut rx) = socket.split();
    if let Rendering::Unavailable(hint) = &app.rendering {
        let _ = send(&mut tx, &ServerMessage::Unavailable { message: hint.clone() }).await;
        let _ = tx.close().await;
        return;
    }
    // The first message must authenticate, and soon: a socket that never does would hold its
    // task forever.
    let (viewer, token) = match tokio::time::timeout(AUTH_WITHIN, first_auth(&app, &mut rx)).await {
        Ok(Ok(v)) => v,
        Ok(Err(Some(m))) => {
            let _ = send(&mut tx, &ServerMessage::error(m)).await;
            return;
        }
        Ok(Err(None)) => return,
        Err(_) => {
            let m = format!("no auth message within {} s", AUTH_WITHIN.as_secs());
            let _ = send(&mut tx, &ServerMessage::error(m)).await;
            return;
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
    let place = match app.streams.admit(crate::limits::StreamKind::Render, &who, &app.limits) {
        Ok(place) => place,
        Err(e) => {
            let _ = send(&mut tx, &ServerMessage::error(e.public_message())).await;
            let close = axum::extract::ws::CloseFrame { code: 1013, reason: "too many render streams".into() };
            let _ = tx.send(Message::Close(Some(close))).await;
            return;
        }
    };
    let Rendering::Ready { limits, .. } = &app.rendering else { return };
    let limits = *limits;
    if !send(&mut tx, &ServerMessage::Ready { limits, frame_budget_ms: FRAME_BUDGET_MS }).await {
        return;
    }
    let mut camera = CameraPreset::Front.camera();
    // Only a drawn frame keeps the stream open for long: views that are refused (nothing to show
    // at this step, a model that is not theirs) do not hold a socket for ever.
    let mut shown = Shown::Nothing { since: tokio::time::Instant::now() };
    // The views to draw ahead once the viewer settles (no new view for AHEAD_AFTER), with the
    // size and format of the last frame: during a drag every frame has a camera of its own, and
    // drawing the other state at each would spend the render thread on pictures nobody sees.
    let mut ahead: Vec<Ahead> = Vec::new();
    let mut ahead_of: (Camera, (u32, u32), ImageFormat) = (camera, (0, 0), ImageFormat::Jpeg);
    let mut ahead_at = tokio::time::Instant::now();
    let mut looking = Looking::default();
    let mut recheck = tokio::time::interval(crate::participant::CREDENTIAL_RECHECK);
    recheck.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    recheck.tick().await;
    loop {
        // Wait for a view; then take whatever else already arrived, keeping only the latest.
        // A stopping server says so and closes: the viewer reconnects after a moment.
        let quiet = shown.closes(&app.limits);
        let next = tokio::select! {
            v = tokio::time::timeout_at(quiet.at, next_view(&mut rx, &mut tx)) => match v {
                Ok(v) => v,
                Err(_) => {
                    let _ = send(&mut tx, &ServerMessage::Closing { message: quiet.message, retry_ms: None }).await;
                    let close = axum::extract::ws::CloseFrame { code: 1000, reason: quiet.reason.into() };
                    let _ = tx.send(Message::Close(Some(close))).await;
                    return;
                }
            },
            // A revoked or expired researcher token, or a participant's token replaced by a
            // resumed join, loses its stream within one recheck.
            _ = recheck.tick() => {
                if let Err(why) = still_holds(&app, &token, &viewer).await {
                    let _ = send(&mut tx, &ServerMessage::Closing { message: why, retry_ms: None }).await;
                    let close = axum::extract::ws::CloseFrame { code: 1008, reason: "credentials ended".into() };
                    let _ = tx.send(Message::Close(Some(close))).await;
                    return;
                }
                continue;
            },
            _ = tokio::time::sleep_until(ahead_at), if !ahead.is_empty() => {
                let (at, size, format) = ahead_of;
                for a in ahead.drain(..) {
                    let camera = match a.camera {
                        AheadCamera::InUse if looking.other_state_ahead(&at) => at,
                        AheadCamera::InUse => continue,
                        AheadCamera::Front => CameraPreset::Front.camera(),
                    };
                    let key = a.content.view(&camera, size, format);
                    app.rendering.draw_ahead(&app.frames, a.build, (camera, size, format), key, app.limits.draw_ahead);
                }
                continue;
            },
            _ = app.stopping() => {
                let message = "the server is restarting; reconnect";
                let retry_ms = crate::participant::RECONNECT_AFTER.as_millis() as u64;
                let _ = send(&mut tx, &ServerMessage::Closing { message: message.into(), retry_ms: Some(retry_ms) }).await;
                let close = axum::extract::ws::CloseFrame { code: 1012, reason: message.into() };
                let _ = tx.send(Message::Close(Some(close))).await;
                return;
            }
        };
        let Some(mut latest) = next else { return };
        // A new view: what was to be drawn ahead of the last one is for the viewer's next pause.
        ahead.clear();
        while let Some(Some(message)) = rx.next().now_or_never() {
            match read(message, &mut tx).await {
                Read::View(v) => latest = v,
                Read::Nothing => {}
                Read::Closed => return,
            }
        }
        // Checked before any work, and the camera is kept only once a frame was drawn with it.
        let reply = async {
            let fitted = limits.fit(latest.width, latest.height).map_err(Refusal::View)?;
            // A behaviour's frames are loaded before they play, at one size, much of it drawn in
            // the break: drawn smaller under load they would miss those and cost more.
            let size = match latest.show {
                Show::Behaviour { .. } => fitted,
                _ => overload_size(fitted, latest.format, app.rendering.backlog(), &app.limits),
            };
            let next = view_camera(&latest, camera).map_err(Refusal::View)?;
            let Framed { build, content, ahead: around } = match frame_of(&app, &viewer, &latest).await {
                Ok(found) => found,
                Err(m) => {
                    place.release();
                    shown = shown.nothing_to_draw(tokio::time::Instant::now());
                    return Err(Refusal::View(m));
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
                    let drawn =
                        app.rendering.render(&who, build, next, size, latest.format).await.map_err(Refusal::View)?;
                    let bytes = axum::body::Bytes::from(drawn.bytes);
                    app.frames.insert(key, bytes.clone());
                    (bytes, drawn.render_ms)
                }
            };
            place.used();
            if let Show::State { which } = latest.show {
                looking.saw(which, next);
            }
            camera = next;
            ahead = around;
            ahead_of = (next, size, latest.format);
            Ok::<_, Refusal>((frame, size, size != fitted))
        }
        .await;
        let ok = match reply {
            Ok(((bytes, render_ms), (width, height), reduced)) => {
                shown = Shown::Frame { at: tokio::time::Instant::now() };
                ahead_at = tokio::time::Instant::now() + AHEAD_AFTER;
                let clamped = (i64::from(width), i64::from(height)) != (latest.width, latest.height);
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
                // Both messages in one write: a small write followed by another would wait on
                // the client's delayed ACK (Nagle), adding ~40 ms to every frame.
                match serde_json::to_string(&meta) {
                    Ok(text) => {
                        tx.feed(Message::Text(text.into())).await.is_ok()
                            && tx.send(Message::Binary(bytes)).await.is_ok()
                    }
                    Err(_) => false,
                }
            }
            Err(Refusal::View(m)) => send(&mut tx, &ServerMessage::Error { seq: Some(latest.seq), message: m }).await,
            Err(Refusal::Full(m)) => {
                let _ = send(&mut tx, &ServerMessage::Error { seq: Some(latest.seq), message: m }).await;
                let close = axum::extract::ws::CloseFrame { code: 1013, reason: "too many render streams".into() };
                let _ = tx.send(Message::Close(Some(close))).await;
                return;
            }
        };
        if !ok {
            return;
        }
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
fn view_camera(v: &ViewRequest, current: Camera) -> Result<Camera, String> {
    match (&v.preset, v.camera) {
        (Some(p), _) => p.parse::<CameraPreset>().map(Camera::from).map_err(|e| format!("preset: {e}")),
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
async fn still_holds(app: &AppState, token: &str, viewer: &Viewer) -> Result<(), String> {
    match (authenticate(app, token).await, viewer) {
        (Ok(Viewer::Participant(now)), Viewer::Participant(then)) if now.participant.id == then.participant.id => {
            Ok(())
        }
        (Ok(Viewer::Researcher(now)), Viewer::Researcher(then)) if now.token_id == then.token_id => Ok(()),
        (_, Viewer::Participant(_)) => Err("this session goes on elsewhere; it ended here".into()),
        (_, Viewer::Researcher(_)) => Err("this researcher token was revoked or has expired".into()),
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
                        authenticate(app, &token).await.map(|v| (v, token)).map_err(Some)
                    }
                    _ => Err(Some("the first message must be {\"type\":\"auth\",\"token\":...}".into())),
                };
            }
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
            _ => return Err(None),
        }
    }
}

async fn authenticate(app: &AppState, token: &str) -> Result<Viewer, String> {
    if let Ok(s) = app.session_of_token(token).await {
        return Ok(Viewer::Participant(Box::new(s)));
    }
    match crate::auth::researcher_of(app, token).await {
        Ok(r) => Ok(Viewer::Researcher(r)),
        Err(AppError::Unauthorized(why)) if why.starts_with("not a researcher token") => {
            Err("unknown token: neither a participant's session nor a researcher token".into())
        }
        Err(e) => Err(e.public_message()),
    }
}

type Build = Box<dyn FnOnce() -> Result<Frame, String> + Send>;

/// How long a viewer must ask for nothing new before the views it is likely to ask for next are
/// drawn ahead: longer than the gap between two frames of a drag, shorter than the time it takes
/// to read the question and press a key.
pub const AHEAD_AFTER: std::time::Duration = std::time::Duration::from_millis(150);

/// How a participant looks at a query's states, for what to draw ahead of them: the other state
/// is drawn ahead at a preset camera (shared by everyone who looks from there), and at a camera
/// of the participant's own only once they were seen switching states at one. One who orbits and
/// never switches there would leave every such frame unseen.
#[derive(Debug, Default)]
struct Looking {
    last: Option<(u8, Camera)>,
    compares_after_orbit: bool,
}

impl Looking {
    /// A frame of state `which` was shown from `camera`.
    fn saw(&mut self, which: u8, camera: Camera) {
        let own = !CameraPreset::ALL.iter().any(|p| p.camera() == camera);
        self.compares_after_orbit |= own && self.last.is_some_and(|(w, c)| w != which && c == camera);
        self.last = Some((which, camera));
    }

    /// Whether the other state is worth drawing ahead at `camera`.
    fn other_state_ahead(&self, camera: &Camera) -> bool {
        self.compares_after_orbit || CameraPreset::ALL.iter().any(|p| p.camera() == *camera)
    }
}

/// What a view draws, and what its viewer is likely to ask for next.
struct Framed {
    build: Build,
    /// What the frame shows, for the frame cache.
    content: FrameContent,
    /// Views to draw ahead, in idle render time, once the viewer settles.
    ahead: Vec<Ahead>,
}

/// A view to draw ahead at the size and format of the last frame.
struct Ahead {
    build: Build,
    content: FrameContent,
    camera: AheadCamera,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum AheadCamera {
    /// The camera of the frame just drawn: for the other state, toggled to next.
    InUse,
    /// The front camera, where every query starts (web/screens/query.js): in a uniform round
    /// every participant's front views of query k are one picture.
    Front,
}

impl Framed {
    fn alone((build, content): (Build, FrameContent)) -> Framed {
        Framed { build, content, ahead: Vec::new() }
    }
}

/// A query state's frame: what it draws and shows.
fn state_view(
    env: attune_sim::Environment,
    state: attune_sim::SampledState,
    hidden: &[attune_sim::SceneObject],
) -> (Build, FrameContent) {
    let content = FrameContent::state(env, &state, hidden);
    let hidden = hidden.to_vec();
    (Box::new(move || Ok(view::state_frame(env, &state, &hidden))), content)
}

/// What to draw for a view, checked against who asks: a participant sees only their own current
/// query and their own models, in their order. With it, what the frame shows, for the frame
/// cache, and what to draw ahead.
async fn frame_of(app: &AppState, viewer: &Viewer, v: &ViewRequest) -> Result<Framed, String> {
    match (viewer, &v.show) {
        (Viewer::Participant(s), Show::State { which }) => {
            let progress = app.progress(s).await.map_err(|e| e.public_message())?;
            // An attention check shows the pair of the query answered just before it.
            let (round, index, query) = match current_step(&s.study.protocol, &s.condition, &progress) {
                Step::Query { round, index } => (round, index, true),
                Step::RewardQuery { round, index } => return reward_state_view(s, round, index, *which),
                Step::AttentionCheck { round, check } => {
                    (round, s.study.protocol.rounds[round].attention_checks[check].after.saturating_sub(1), false)
                }
                _ => return Err("the current step is not a query".into()),
            };
            let choices = match s.study.protocol.rounds[round].selection {
                Some(_) => app.store.choices(s.participant.id).await.map_err(|e| AppError::from(e).public_message())?,
                None => Vec::new(),
            };
            let pair = s.study.pair_at(round, index, &choices).ok_or("the query is not served yet")?;
            let (state, other) = match which {
                1 => (pair.0, pair.1),
                2 => (pair.1, pair.0),
                _ => return Err("which: must be 1 or 2".into()),
            };
            let r = &s.study.protocol.rounds[round];
            let (build, content) = state_view(r.environment, state, &r.hidden);
            // Next: the other state at this camera; while this query is answered, the next one's
            // (known already in a uniform round, or once an active round has chosen it).
            let (b, c) = state_view(r.environment, other, &r.hidden);
            let mut ahead = vec![Ahead { build: b, content: c, camera: AheadCamera::InUse }];
            if let Some(next) = s.study.pair_at(round, index + 1, &choices).filter(|_| query) {
                for (state, camera) in [(next.0, AheadCamera::Front), (next.1, AheadCamera::Front)] {
                    let (build, content) = state_view(r.environment, state, &r.hidden);
                    ahead.push(Ahead { build, content, camera });
                }
            }
            Ok(Framed { build, content, ahead })
        }
        (Viewer::Participant(s), Show::Model { position: Some(k), context, .. }) => {
            let progress = app.progress(s).await.map_err(|e| e.public_message())?;
            let round = match current_step(&s.study.protocol, &s.condition, &progress) {
                Step::Likert { round, .. } | Step::Ranking { round } => round,
                _ => return Err("models are shown once a round's models are ready".into()),
            };
            let order = attune_study::flow::shown_models(&s.condition, round, &progress.rounds[round]);
            let variant = order.get(*k).ok_or_else(|| format!("position: this round has {} models", order.len()))?;
            let model = match variant {
                ModelVariant::BaseFeature => None,
                ModelVariant::Trained(n) => {
                    let r = &s.study.protocol.rounds[round].id;
                    Some(app.store.model(s.participant.id, r, *n as i64).await.map_err(|e| AppError::from(e).public_message())?.ok_or("the model is not trained yet")?)
                }
            };
            feature_build(&s.study, round, model, *context).map(Framed::alone)
        }
        (Viewer::Researcher(r), Show::Model { study: Some(slug), participant: Some(number), round: Some(round), n_answers: Some(n), context, .. }) => {
            r.may_open(slug).map_err(|e| e.public_message())?;
            // A participant's model is what their answers taught: an analyst's or owner's to see.
            r.may::<crate::auth::Read>().map_err(|e| e.public_message())?;
            let study = app.studies.get(slug.as_str()).cloned().ok_or_else(|| format!("study: no study `{slug}`"))?;
            let k = study.protocol.rounds.iter().position(|r| &r.id == round).ok_or_else(|| format!("round: no round `{round}`"))?;
            let p = app
                .store
                .participant_by_number(study.id, *number)
                .await
                .map_err(|e| AppError::from(e).public_message())?
                .ok_or_else(|| format!("participant: no participant {number}"))?;
            let model = app.store.model(p.id, round, *n).await.map_err(|e| AppError::from(e).public_message())?;
            let model = model.ok_or_else(|| format!("no model of participant {number}, round `{round}`, {n} answers"))?;
            feature_build(&study, k, Some(model), *context).map(Framed::alone)
        }
        (Viewer::Participant(s), Show::Behaviour { which: Some(which), frame, study: None, participant: None, round: None, context: None, reward: None }) => {
            let progress = app.progress(s).await.map_err(|e| e.public_message())?;
            let Step::Behaviour { round, context } = current_step(&s.study.protocol, &s.condition, &progress) else {
                return Err("behaviours are shown on a behaviour comparison".into());
            };
            let first = s.condition.shown_first(round, context);
            let variant = match which {
                1 => first,
                2 => first.other(),
                _ => return Err("which: must be 1 or 2".into()),
            };
            let rewards = crate::reward_round::rewards_of(app, s.participant.id, round, &s.study).await.map_err(|e| e.public_message())?;
            behaviour_view(&s.study, round, &rewards, context, variant, *frame)
        }
        (Viewer::Researcher(r), Show::Behaviour { which: None, study: Some(slug), participant: Some(number), round: Some(round), context: Some(context), reward: Some(variant), frame }) => {
            r.may_open(slug).map_err(|e| e.public_message())?;
            // What a participant's answers taught the robot: an analyst's or owner's to see.
            r.may::<crate::auth::Read>().map_err(|e| e.public_message())?;
            let study = app.studies.get(slug.as_str()).cloned().ok_or_else(|| format!("study: no study `{slug}`"))?;
            let k = crate::reward_round::reward_round(&study.protocol, round).ok_or_else(|| format!("round: no reward round `{round}`"))?;
            let p = app
                .store
                .participant_by_number(study.id, *number)
                .await
                .map_err(|e| AppError::from(e).public_message())?
                .ok_or_else(|| format!("participant: no participant {number}"))?;
            let rewards = crate::reward_round::rewards_of(app, p.id, k, &study).await.map_err(|e| e.public_message())?;
            behaviour_view(&study, k, &rewards, *context, *variant, *frame)
        }
        (Viewer::Researcher(r), Show::Base { study: slug, round, context }) => {
            r.may_open(slug).map_err(|e| e.public_message())?;
            let study = app.studies.get(slug.as_str()).cloned().ok_or_else(|| format!("study: no study `{slug}`"))?;
            let k = study.protocol.rounds.iter().position(|r| &r.id == round).ok_or_else(|| format!("round: no round `{round}`"))?;
            feature_build(&study, k, None, *context).map(Framed::alone)
        }
        (Viewer::Participant(_), _) => Err("show: a participant may view `state`, `model` with a position or `behaviour` with which and frame".into()),
        (Viewer::Researcher(_), _) => Err("show: a researcher views `model` (study, participant, round, n_answers, context), `base` (study, round, context) or `behaviour` (study, participant, round, context, reward, frame)".into()),
    }
}

/// State `which` of reward query `index` of reward round `round`, and the other ahead.
fn reward_state_view(s: &crate::Session, round: usize, index: usize, which: u8) -> Result<Framed, String> {
    let pair = s.study.rewards[round].pairs.get(index).ok_or("the query is not served yet")?;
    let (state, other) = match which {
        1 => (pair.0, pair.1),
        2 => (pair.1, pair.0),
        _ => return Err("which: must be 1 or 2".into()),
    };
    let env = s.study.protocol.reward_rounds[round].environment;
    let hidden = crate::reward_round::hidden(&s.study, round);
    let (build, content) = state_view(env, state, hidden);
    let (b, c) = state_view(env, other, hidden);
    Ok(Framed { build, content, ahead: vec![Ahead { build: b, content: c, camera: AheadCamera::InUse }] })
}

/// Frame `frame` of a behaviour, with the next few frames drawn ahead at the same camera, so a
/// playing animation finds its frames drawn.
fn behaviour_view(
    study: &Arc<crate::StudyRuntime>,
    round: usize,
    rewards: &attune_learn::reward_round::RoundRewards,
    context: usize,
    variant: attune_study::step_payload::RewardVariant,
    frame: usize,
) -> Result<Framed, String> {
    let frames = crate::reward_round::behaviour_frames(study, round, rewards, context, variant)?;
    let env = study.protocol.reward_rounds[round].environment;
    let hidden = crate::reward_round::hidden(study, round);
    let at = *frames.get(frame).ok_or_else(|| format!("frame: a behaviour has {} frames", frames.len()))?;
    let (build, content) = state_view(env, at, hidden);
    let ahead = frames
        .iter()
        .skip(frame + 1)
        .take(BEHAVIOUR_AHEAD)
        .map(|&f| {
            let (build, content) = state_view(env, f, hidden);
            Ahead { build, content, camera: AheadCamera::InUse }
        })
        .collect();
    Ok(Framed { build, content, ahead })
}

/// Frames of a behaviour drawn ahead of the one asked for.
pub const BEHAVIOUR_AHEAD: usize = 4;

/// The size a comparison page loads a behaviour's frames at (the browser scales them to its
/// view): one size for every screen, so the frames drawn in the break are the ones asked for.
pub const BEHAVIOUR_SIZE: (u32, u32) = (960, 540);

/// Behaviour frames waiting to be drawn ahead at most: 20 participants' breaks of a round of
/// 8 contexts (8 x 2 x 36 frames each); each waiting frame holds one state (a few hundred bytes).
pub const BEHAVIOUR_LANE: usize = 20 * 8 * 2 * 36;

/// Queues `frames` (states of one environment, in order) to be drawn ahead from the front camera
/// at [`BEHAVIOUR_SIZE`] in JPEG, in the lane of behaviour frames.
pub(crate) fn draw_behaviour_ahead(
    app: &AppState,
    env: attune_sim::Environment,
    hidden: &[attune_sim::SceneObject],
    frames: &[attune_sim::SampledState],
) {
    let camera = CameraPreset::Front.camera();
    for &f in frames {
        let (build, content) = state_view(env, f, hidden);
        let key = content.view(&camera, BEHAVIOUR_SIZE, ImageFormat::Jpeg);
        let at = (camera, BEHAVIOUR_SIZE, ImageFormat::Jpeg);
        app.rendering.draw_behaviour_ahead(&app.frames, build, at, key, BEHAVIOUR_LANE);
    }
}

/// A point cloud of a round's model (`None`: the base feature) over the round's reference poses,
/// and what it shows.
fn feature_build(
    study: &Arc<crate::StudyRuntime>,
    round: usize,
    model: Option<String>,
    context: usize,
) -> Result<(Build, FrameContent), String> {
    let r = &study.protocol.rounds[round];
    // The protocol's inspection contexts (the paper's slider snapped to four of them).
    let values = &r.inspection_contexts;
    let value =
        *values.get(context).ok_or_else(|| format!("context: round `{}` has {} contexts", r.id, values.len()))?;
    let content = FrameContent::feature(study.protocol.slug.as_str(), r.id.as_str(), model.as_deref(), value);
    let study = study.clone();
    // Short: the legend panel is as wide as its title, and the page names the model beside it.
    let title = r.feature.name().to_string();
    let build: Build = Box::new(move || {
        let r = &study.protocol.rounds[round];
        let reference = &study.references[round];
        let states = visualisation_set(r.environment, &reference.states, r.context, value)
            .ok_or_else(|| format!("`{}` is not a context of the {} environment", r.context, r.environment))?;
        let shown = match model {
            Some(json) => CalibratedFeature::from_json(&json)
                .map_err(|e| format!("stored model unreadable: {e}"))?
                .evaluate(&states),
            None => states.iter().map(|s| reference.normalization.normalized(s)[r.feature_index] as f32).collect(),
        };
        Ok(view::feature_frame(r.environment, &states, &shown, (r.context, value as f32), &title, &r.hidden))
    });
    Ok((build, content))
}

#[cfg(test)]
mod tests {
    use super::*;
    use attune_study::protocol::Protocol;

    async fn demo() -> Arc<crate::StudyRuntime> {
        // The runtime keeps what it needs in memory; the store is not used after loading.
        let dir = tempfile::tempdir().expect("a scratch folder");
        let store =
            attune_store::Store::open(&format!("sqlite://{}", dir.path().join("s.db").display())).await.unwrap();
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let protocol = Protocol::load(&root.join("studies/demo.toml")).unwrap();
        Arc::new(crate::StudyRuntime::load(&store, protocol).await.unwrap())
    }

    fn job(width: u32, format: ImageFormat) -> (RenderJob, oneshot::Receiver<Result<RenderedFrame, String>>) {
        let (reply, rx) = oneshot::channel();
        let build: Build = Box::new(|| Err("not drawn in this test".into()));
        let reply = Reply::Viewer(reply);
        (RenderJob { build, camera: CameraPreset::Front.camera(), size: (width, width / 2), format, reply }, rx)
    }

    /// A frame to draw ahead, into `cache`, told apart by its width; and its key.
    fn ahead(width: u32, cache: &Arc<FrameCache>) -> (FrameKey, RenderJob) {
        let camera = CameraPreset::Front.camera();
        let key = FrameContent::feature("s", "r", None, f64::from(width)).view(&camera, (width, 8), ImageFormat::Jpeg);
        let build: Build = Box::new(|| Err("not drawn in this test".into()));
        let reply = Reply::Ahead(cache.clone(), key);
        (key, RenderJob { build, camera, size: (width, 8), format: ImageFormat::Jpeg, reply })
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
    fn the_other_state_is_drawn_ahead_at_a_participants_own_camera_only_once_they_switch_at_one() {
        let front = CameraPreset::Front.camera();
        let orbit = |yaw: f32| Camera { yaw: front.yaw + yaw, ..front };
        let mut l = Looking::default();
        l.saw(1, front);
        assert!(l.other_state_ahead(&front), "a preset: shared by everyone who looks from there");
        l.saw(2, front);
        l.saw(2, orbit(5.0));
        l.saw(2, orbit(10.0));
        assert!(!l.other_state_ahead(&orbit(10.0)), "orbiting alone says nothing of switching there");
        assert!(l.other_state_ahead(&CameraPreset::Top.camera()));
        // switching states at a preset is not it either
        l.saw(1, front);
        l.saw(2, front);
        assert!(!l.other_state_ahead(&orbit(10.0)));
        // switching at a camera of their own: from now on, wherever they orbit
        l.saw(2, orbit(20.0));
        l.saw(1, orbit(20.0));
        assert!(l.other_state_ahead(&orbit(33.0)));
    }

    #[test]
    fn behaviour_frames_wait_in_a_lane_of_their_own_after_the_views_frames_ahead() {
        let q = FairQueue::new(FrameLimits::SOFTWARE.pixel_budget);
        let cache = Arc::new(FrameCache::new(1 << 20));
        for w in 400..410 {
            let (key, j) = ahead(w, &cache);
            assert!(q.push_behaviour(key, j, 100));
        }
        // a launch's query frames ahead, in a lane bounded at 4, drop none of the behaviours'
        for w in 500..510 {
            let (key, j) = ahead(w, &cache);
            q.push_ahead(key, j, 4);
        }
        let load = q.load();
        assert_eq!((load.ahead_waiting, load.ahead_dropped), (14, 6));
        // a viewer first, then the views' frames ahead, then the behaviours', oldest first
        let (v, _rv) = job(640, ImageFormat::Jpeg);
        q.push("alice", v).map_err(|_| ()).unwrap();
        let order: Vec<u32> = (0..15).map(|_| q.pop().unwrap().size.0).collect();
        let want: Vec<u32> = [640].into_iter().chain(506..510).chain(400..410).collect();
        assert_eq!(order, want);
        q.stop();
    }

    #[test]
    fn frames_drawn_ahead_wait_for_idle_render_time_and_never_go_before_a_waiting_viewer() {
        let q = FairQueue::new(FrameLimits::SOFTWARE.pixel_budget);
        let cache = Arc::new(FrameCache::new(1 << 20));
        for w in [101, 102, 103] {
            let (key, j) = ahead(w, &cache);
            assert!(q.push_ahead(key, j, 8));
        }
        let (key, j) = ahead(101, &cache);
        assert!(!q.push_ahead(key, j, 8), "a key already waiting is not queued twice");
        assert_eq!(q.backlog(), 0, "frames ahead are not a backlog: they never make a view smaller");
        // viewers arriving after the frames ahead were queued still go first, in their turns
        let (a, _ra) = job(640, ImageFormat::Jpeg);
        let (b, _rb) = job(320, ImageFormat::Jpeg);
        q.push("alice", a).map_err(|_| ()).unwrap();
        q.push("bob", b).map_err(|_| ()).unwrap();
        assert_eq!(q.pop().unwrap().size.0, 640);
        // one arrives while the first is drawn: it too goes before any frame ahead
        let (c, _rc) = job(480, ImageFormat::Jpeg);
        q.push("carol", c).map_err(|_| ()).unwrap();
        assert_eq!(q.pop().unwrap().size.0, 320);
        assert_eq!(q.pop().unwrap().size.0, 480);
        // the render thread is idle: the frames ahead, oldest first
        assert_eq!(q.pop().unwrap().size.0, 101);
        // a snapshot held back by its viewer's pace is still a viewer waiting: nothing ahead
        // goes before it, though it has to wait
        let (p1, _) = job(1920, ImageFormat::Png);
        let (p2, _) = job(1920, ImageFormat::Png);
        q.push("dave", p1).map_err(|_| ()).unwrap();
        q.push("dave", p2).map_err(|_| ()).unwrap();
        assert_eq!(q.pop().unwrap().format, ImageFormat::Png);
        let paced = q.pop().unwrap();
        assert_eq!((paced.size.0, paced.format), (1920, ImageFormat::Png), "the paced snapshot, not a frame ahead");
        assert_eq!(q.pop().unwrap().size.0, 102);
        assert_eq!(q.pop().unwrap().size.0, 103);
        // the lane is bounded: the oldest is dropped for a new one, and counted
        for w in 200..210 {
            let (key, j) = ahead(w, &cache);
            q.push_ahead(key, j, 4);
        }
        let load = q.load();
        assert_eq!((load.ahead_waiting, load.ahead_dropped), (4, 6));
        assert_eq!(q.pop().unwrap().size.0, 206, "the newest four are kept");
        // none when drawing ahead is off
        let (key, j) = ahead(300, &cache);
        assert!(!q.push_ahead(key, j, 0));
        q.stop();
        assert_eq!(q.load().ahead_waiting, 0, "stopping drops them");
    }

    #[test]
    fn the_render_thread_takes_viewers_in_turns_and_paces_one_viewers_snapshots() {
        let q = FairQueue::new(FrameLimits::SOFTWARE.pixel_budget);
        let mut replies = Vec::new();
        // a flood: twenty live views from one viewer, then one from another
        for _ in 0..20 {
            let (j, rx) = job(960, ImageFormat::Jpeg);
            q.push("flood", j).map_err(|_| ()).unwrap();
            replies.push(rx);
        }
        let (j, _rx) = job(640, ImageFormat::Jpeg);
        q.push("other", j).map_err(|_| ()).unwrap();
        assert_eq!(q.pop().unwrap().size.0, 960, "the flood's first");
        assert_eq!(q.pop().unwrap().size.0, 640, "then the other viewer, not the flood's nineteen others");
        for _ in 0..19 {
            assert_eq!(q.pop().unwrap().size.0, 960);
        }
        // snapshots (PNG, or beyond the live budget) of one viewer: one a second; others go meanwhile
        let (a, _) = job(1920, ImageFormat::Png);
        let (b, _) = job(1920, ImageFormat::Jpeg);
        q.push("flood", a).map_err(|_| ()).unwrap();
        q.push("flood", b).map_err(|_| ()).unwrap();
        let (c, _) = job(640, ImageFormat::Jpeg);
        q.push("other", c).map_err(|_| ()).unwrap();
        let start = std::time::Instant::now();
        assert_eq!(q.pop().unwrap().format, ImageFormat::Png);
        assert_eq!(q.pop().unwrap().size.0, 640, "the other viewer does not wait for the flood's second snapshot");
        let second = q.pop().unwrap();
        assert_eq!((second.size.0, second.format), (1920, ImageFormat::Jpeg));
        assert!(start.elapsed() >= SNAPSHOT_EVERY - std::time::Duration::from_millis(5), "{:?}", start.elapsed());
        // stopping wakes the thread and tells every waiting sender
        let (d, mut rx) = job(640, ImageFormat::Jpeg);
        q.push("late", d).map_err(|_| ()).unwrap();
        q.stop();
        assert!(q.pop().is_none());
        assert!(rx.try_recv().is_err(), "the waiting frame's sender hears the thread has stopped");
        assert!(q.push("later", job(640, ImageFormat::Jpeg).0).is_err());
    }

    fn values(build: Build) -> Vec<f32> {
        build().unwrap().points.unwrap().values
    }

    #[test]
    fn views_beyond_the_limits_are_scaled_down_keeping_their_aspect_and_only_nonsense_is_refused() {
        let cpu = FrameLimits::SOFTWARE;
        assert_eq!(cpu.fit(960, 540), Ok((960, 540)), "within the limits: as asked");
        assert_eq!(cpu.fit(1920, 1080), Ok((1920, 1080)), "full HD is drawn on a CPU too");
        // a MacBook's view at 2x: 2.3 Mpx, scaled to full HD's pixel count
        let (w, h) = cpu.fit(2048, 1136).unwrap();
        assert!(u64::from(w * h) <= cpu.max_pixels && u64::from(w * h) > cpu.max_pixels * 99 / 100, "{w}x{h}");
        assert!((f64::from(w) / f64::from(h) - 2048.0 / 1136.0).abs() < 0.005, "{w}x{h}");
        // a side beyond the largest: scaled to it
        let gpu = FrameLimits::for_adapter(false, 2048);
        assert_eq!((gpu.max_width, gpu.max_height), (2048, 2048), "within the adapter's textures");
        assert_eq!(gpu.fit(4096, 1024), Ok((2048, 512)));
        assert_eq!(FrameLimits::GPU.fit(3840, 2160), Ok((3840, 2160)));
        // tiny: scaled up to the smallest side
        assert_eq!(cpu.fit(8, 4), Ok((32, 16)));
        assert!(cpu.fit(0, 100).unwrap_err().contains("positive"));
        assert!(cpu.fit(-640, 360).unwrap_err().contains("positive"));
        let (w, h) = cpu.fit(i64::from(u32::MAX), i64::from(u32::MAX)).unwrap();
        assert!(u64::from(w) * u64::from(h) <= cpu.max_pixels && w == h, "absurdly large but square: {w}x{h}");
        assert!(cpu.fit(100, 0).unwrap_err().contains("positive"));
        assert!(cpu.fit(900, 100).unwrap_err().contains("elongated"));
        assert!(cpu.fit(100, 900).unwrap_err().contains("elongated"));
        assert!(cpu.fit(800, 100).is_ok(), "8:1 is still a picture");
        const { assert!(FrameLimits::SOFTWARE.pixel_budget < FrameLimits::GPU.pixel_budget) };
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

    #[tokio::test]
    async fn a_learned_models_points_follow_the_context_and_the_base_features_do_not() {
        let study = demo().await;
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let model = std::fs::read_to_string(root.join("docs/results/perfect/models/utensil_stove.json")).unwrap();
        let (cold, cold_content) = feature_build(&study, 0, Some(model.clone()), 0).unwrap();
        let (hot, hot_content) = feature_build(&study, 0, Some(model), 3).unwrap();
        assert_ne!(cold_content, hot_content, "two contexts are two frames");
        let (cold, hot) = (values(cold), values(hot));
        assert_eq!(cold.len(), attune_study::protocol::DEFAULT_REFERENCE_STATES);
        let changed = cold.iter().zip(&hot).filter(|(a, b)| (*a - *b).abs() > 0.05).count();
        assert!(changed > cold.len() / 10, "the stove feature depends on the heat: {changed} points changed");
        // the base feature is the plain stove distance: the same in every context
        let (base_cold, base_content) = feature_build(&study, 0, None, 0).unwrap();
        assert_ne!(base_content, cold_content, "the base feature is not the model");
        let base_cold = values(base_cold);
        let base_hot = values(feature_build(&study, 0, None, 3).unwrap().0);
        assert_eq!(base_cold, base_hot);
        assert!(feature_build(&study, 0, None, 4).is_err(), "models are shown in four of heat's 8 values");
    }
}
