//! The render queue: one render thread that owns the renderer and draws frames in turns by
//! viewer (a participant or a researcher token), never by socket ([`FairQueue`]), with frames
//! drawn ahead of anyone asking in idle render time ([`Rendering::draw_ahead`]).
//!
//! The render stream (`attune-http`'s WebSocket) and the break screens' behaviour frames both
//! queue here; handlers only await. Large frames (snapshots: PNG, or beyond the live pixel
//! budget) are drawn at most one per [`SNAPSHOT_EVERY`] for each viewer, so a flood of full-HD
//! pictures cannot take the render thread from the participants orbiting their views.

use crate::frame_cache::{FrameCache, FrameKey};
use attune_render::{Camera, Frame, RenderError, Renderer};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use tokio::sync::oneshot;

/// How often one viewer's large frames (PNG, or more pixels than the live budget) are drawn at
/// most: a snapshot now and then is what the pages ask for; more is a flood.
pub const SNAPSHOT_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// The frames waiting for the render thread, by viewer, taken in turns. Each socket has at most
/// one frame waiting (it awaits the reply before it asks again) and sockets are counted per
/// viewer and in all (by the render stream's limits), so the queue is bounded by the stream limits.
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
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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

/// How live views are drawn smaller while frames wait: by `scale` a side from `backlog` frames
/// waiting on, and by that again for each further `backlog`, down to `min_scale` a side (a
/// `backlog` of 0: never).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Overload {
    /// Frames waiting from which views are drawn smaller.
    pub backlog: usize,
    /// The share of a side kept at each step.
    pub scale: f64,
    /// The smallest share of a side, however long the queue.
    pub min_scale: f64,
}

impl Overload {
    /// The size to draw a live view of `size` at while `backlog` frames wait, so that under a
    /// launch's load every viewer gets a picture on time rather than a sharp one late; never
    /// below [`MIN_SIDE`] on the shorter side. Snapshots (PNG) are drawn as asked.
    pub fn size(&self, size: (u32, u32), format: ImageFormat, backlog: usize) -> (u32, u32) {
        let over = self.backlog > 0 && backlog >= self.backlog;
        if !over || format != ImageFormat::Jpeg || self.scale >= 1.0 {
            return size;
        }
        let (w, h) = (f64::from(size.0), f64::from(size.1));
        let steps = (backlog / self.backlog).min(16) as i32;
        let scale = self.scale.powi(steps).max(self.min_scale);
        let scale = scale.max(f64::from(MIN_SIDE) / w.min(h)).min(1.0);
        ((w * scale).floor().max(1.0) as u32, (h * scale).floor().max(1.0) as u32)
    }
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
                            cache.insert_ahead(key, bytes::Bytes::from(bytes));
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

/// A frame to build on the render thread (evaluating a model on a few thousand states is CPU
/// work that does not belong on the async executor).
pub type Build = Box<dyn FnOnce() -> Result<Frame, String> + Send>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame_cache::FrameContent;
    use attune_render::CameraPreset;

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
}
