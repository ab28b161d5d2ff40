//! The study server: one [`AppState`], one router built by [`app`], the background trainer.
//!
//! The server decides each participant's step from what the store holds (see
//! [`attune_study::flow`]), so a reload or a reconnect resumes exactly where they were.
//!
//! ```
//! # tokio::runtime::Runtime::new().unwrap().block_on(async {
//! use attune_http::{AppState, app};
//! use attune_study::protocol::{Protocol, QuerySlot};
//! use tower::ServiceExt;
//!
//! let store = attune_store::Store::open("sqlite::memory:").await.unwrap();
//! let demo = Protocol::load(std::path::Path::new("../../studies/demo.toml")).unwrap();
//! let state = AppState::new(store, vec![demo]).await.unwrap();
//! let request = axum::http::Request::get("/api/studies/demo").body(axum::body::Body::empty()).unwrap();
//! let response = app(state).oneshot(request).await.unwrap();
//! assert_eq!(response.status(), 200);
//! # });
//! ```

#![deny(missing_docs)]

pub mod admission;
pub mod auth;
pub mod error;
pub mod export;
pub mod extract;
mod json_integer;
pub mod limits;
pub mod openapi;
pub mod participant;
pub mod plots;
pub mod researcher;
pub mod stream;
pub mod walk;
pub mod web;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_checks;
#[cfg(test)]
mod tests_outcomes;
#[cfg(test)]
mod tests_reward;
#[cfg(test)]
mod tests_warm_start;

pub use attune_service::{Session, StartError, StudyRuntime, StudyService, new_token};

use attune_store::ParticipantId;
use attune_study::counterbalance::Condition;
use axum::Router;
use axum::http::HeaderMap;
use error::AppError;
use std::collections::HashMap;
use std::sync::Arc;

/// Everything a handler needs: the study's services ([`StudyService`], reached through
/// `Deref`, so that `app.store` and `app.studies` read as they did when they were fields here)
/// and what only the HTTP server keeps: sessions, limits and per-address counters.
#[derive(Clone)]
pub struct AppState {
    /// The store, the loaded studies, the trainer's signals, the render queue.
    pub service: StudyService,
    /// Sessions by token hash, each with when it was read. A participant's study and condition
    /// never change, but a resumed join replaces their token: this process forgets the old one at
    /// once, and another process sharing the database within [`SESSION_TTL`]. `finished_ms` can
    /// be stale too; the one write that reads it is idempotent.
    sessions: Arc<std::sync::Mutex<HashMap<String, (Session, std::time::Instant)>>>,
    /// True once the server has begun to stop: streams end with a reconnect hint, long polls
    /// answer at once.
    stopping: Arc<tokio::sync::watch::Sender<bool>>,
    /// What one client may take (see [`limits`]).
    pub limits: Arc<limits::Limits>,
    /// Joins per client address in the current minute.
    pub joins: Arc<limits::JoinCounter>,
    /// Wrong resume codes per client address this hour.
    pub wrong_codes: Arc<admission::WrongResumeCodes>,
    /// Open streams per token.
    pub streams: Arc<limits::StreamSlots>,
    /// When this process began serving: the console's rates are counts over time since.
    pub started: std::time::Instant,
}

impl std::ops::Deref for AppState {
    type Target = StudyService;

    fn deref(&self) -> &StudyService {
        &self.service
    }
}

/// How long a session read from the store is trusted before it is read again.
pub const SESSION_TTL: std::time::Duration = std::time::Duration::from_secs(10);

/// Sessions kept in memory before the cache starts over (about 1 KB each).
const SESSION_CACHE: usize = 50_000;

impl AppState {
    /// Opens the store, loads every protocol and prepares the state (the trainer is started
    /// separately with [`attune_service::trainer::spawn`]).
    pub async fn new(
        store: attune_store::Store,
        protocols: Vec<attune_study::protocol::Protocol>,
    ) -> Result<AppState, StartError> {
        Ok(AppState::serving(StudyService::new(store, protocols).await?))
    }

    /// The HTTP server's state over these services, with the default limits.
    pub fn serving(service: StudyService) -> AppState {
        let limits = limits::Limits::default();
        AppState {
            service: StudyService { draw_ahead: limits.draw_ahead, ..service },
            sessions: Arc::new(std::sync::Mutex::new(HashMap::new())),
            stopping: Arc::new(tokio::sync::watch::Sender::new(false)),
            limits: Arc::new(limits),
            joins: Arc::new(limits::JoinCounter::default()),
            wrong_codes: Arc::new(admission::WrongResumeCodes::default()),
            streams: Arc::new(limits::StreamSlots::default()),
            started: std::time::Instant::now(),
        }
    }

    /// The same state, with a frame cache of at most `bytes`.
    pub fn with_frame_cache(self, bytes: u64) -> AppState {
        AppState { service: self.service.clone().with_frame_cache(bytes), ..self }
    }

    /// The same state, with these limits (the render queue's frames ahead among them).
    pub fn with_limits(self, limits: limits::Limits) -> AppState {
        let service = StudyService { draw_ahead: limits.draw_ahead, ..self.service.clone() };
        AppState { service, limits: Arc::new(limits), ..self }
    }

    /// The same state, drawing with `rendering`.
    pub fn with_rendering(self, rendering: attune_service::rendering::Rendering) -> AppState {
        AppState { service: self.service.clone().with_rendering(rendering), ..self }
    }
}

/// Request ids: a random prefix per process and a counter, so ids from several server processes
/// on one database do not collide in a merged log.
#[derive(Clone)]
struct RequestIds {
    prefix: u32,
    next: Arc<std::sync::atomic::AtomicU64>,
}

impl tower_http::request_id::MakeRequestId for RequestIds {
    fn make_request_id<B>(&mut self, _: &axum::http::Request<B>) -> Option<tower_http::request_id::RequestId> {
        let n = self.next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        axum::http::HeaderValue::from_str(&format!("{:08x}-{n}", self.prefix))
            .ok()
            .map(tower_http::request_id::RequestId::new)
    }
}

/// The header a client's own request id is moved to: the server makes every `x-request-id`
/// itself, so a client can neither pose as another request in the log nor write into it.
const CLIENT_REQUEST_ID: &str = "x-client-request-id";

/// Moves a client's `x-request-id` aside (to [`CLIENT_REQUEST_ID`]) before the server sets its own.
async fn client_request_id(mut req: axum::extract::Request) -> axum::extract::Request {
    if let Some(v) = req.headers_mut().remove("x-request-id") {
        req.headers_mut().insert(CLIENT_REQUEST_ID, v);
    }
    req
}

/// The span every request's log lines are in: the server's id (also sent back as
/// `x-request-id`), the client's own id if it sent one (its first 64 characters that can be part
/// of an id, in a field of its own), method and path (never the query, never another header:
/// tokens stay out of logs).
fn request_span<B>(req: &axum::http::Request<B>) -> tracing::Span {
    let id = req.headers().get("x-request-id").and_then(|v| v.to_str().ok()).unwrap_or("-");
    let client: String = req
        .headers()
        .get(CLIENT_REQUEST_ID)
        .and_then(|v| v.to_str().ok())
        .map(|v| v.chars().filter(|c| c.is_ascii_alphanumeric() || "-_.:".contains(*c)).take(64).collect())
        .unwrap_or_default();
    if client.is_empty() {
        tracing::info_span!("request", id = %id, method = %req.method(), path = %req.uri().path())
    } else {
        tracing::info_span!("request", id = %id, client_id = %client, method = %req.method(), path = %req.uri().path())
    }
}

/// The whole router.
pub fn app(state: AppState) -> Router {
    served(routes().0.merge(web::router()), state)
}

/// `router` as the server serves it: JSON for unknown API routes and methods, the body limit,
/// panics caught, every request logged with its id.
fn served(router: Router<AppState>, state: AppState) -> Router {
    use rand::RngExt;
    use tower_http::request_id::{PropagateRequestIdLayer, SetRequestIdLayer};
    use tower_http::trace::{DefaultOnResponse, TraceLayer};
    let ids = RequestIds { prefix: rand::rng().random(), next: Arc::new(std::sync::atomic::AtomicU64::new(0)) };
    // Outermost first: the id is set, the request traced in a span carrying it (each response
    // at debug level, server errors at error), and the id sent back.
    let logged = tower::ServiceBuilder::new()
        .layer(axum::middleware::map_request(client_request_id))
        .layer(SetRequestIdLayer::x_request_id(ids))
        .layer(
            TraceLayer::new_for_http()
                .make_span_with(request_span)
                .on_response(DefaultOnResponse::new().level(tracing::Level::DEBUG)),
        )
        .layer(PropagateRequestIdLayer::x_request_id());
    let deadline = axum::middleware::from_fn_with_state(state.clone(), request_deadline);
    router
        .fallback(no_route)
        .method_not_allowed_fallback(no_method)
        // Bodies are small JSON documents; anything larger is refused before it is read.
        .layer(axum::extract::DefaultBodyLimit::max(MAX_BODY))
        // A handler that panics answers 500 in JSON (and is logged); the server keeps serving.
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(panicked))
        .layer(deadline)
        .layer(axum::middleware::from_fn(security_headers))
        // Text above a few dozen bytes goes gzipped where the client takes it; pictures, event
        // streams and the (already deflated) bundle never are.
        .layer(tower_http::compression::CompressionLayer::new().compress_when({
            use tower_http::compression::predicate::{DefaultPredicate, NotForContentType, Predicate};
            DefaultPredicate::new().and(NotForContentType::const_new("application/zip"))
        }))
        .layer(logged)
        .with_state(state)
}

/// What the pages may load: attune's own scripts, styles and images (frames arrive as `blob:`
/// URLs), requests and the render WebSocket to the same origin; nothing may frame them.
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; script-src 'self'; style-src 'self'; \
     img-src 'self' blob: data:; connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; \
     form-action 'self'; frame-ancestors 'none'";

/// Headers on every response: the content security policy, no MIME sniffing, no referrer (a
/// join link carries the participant's recruiting id), no framing; and caching: API answers
/// are personal and never stored, the pages' files are revalidated on every load (they are not
/// fingerprinted, so a new version shows at once).
async fn security_headers(req: axum::extract::Request, next: axum::middleware::Next) -> axum::response::Response {
    use axum::http::{HeaderValue, header};
    let api = req.uri().path().starts_with("/api/");
    let mut res = next.run(req).await;
    let h = res.headers_mut();
    let set = |h: &mut axum::http::HeaderMap, name, value: &'static str| {
        h.entry(name).or_insert(HeaderValue::from_static(value));
    };
    set(h, header::CONTENT_SECURITY_POLICY, CONTENT_SECURITY_POLICY);
    set(h, header::X_CONTENT_TYPE_OPTIONS, "nosniff");
    set(h, header::REFERRER_POLICY, "no-referrer");
    set(h, header::X_FRAME_OPTIONS, "DENY");
    set(h, header::CACHE_CONTROL, if api { "no-store" } else { "no-cache" });
    res
}

/// A request that is not answered within [`limits::Limits::request_timeout`] (its body trickling
/// in, or a handler stuck on the database) gets 408 in JSON; a stream is open, and no longer
/// timed, once its response has begun.
async fn request_deadline(
    axum::extract::State(app): axum::extract::State<AppState>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    let within = app.limits.request_timeout;
    match tokio::time::timeout(within, next.run(req)).await {
        Ok(res) => res,
        Err(_) => AppError::TimedOut(format!("the request was not read and answered within {} s", within.as_secs()))
            .into_response(),
    }
}

/// A path no route serves: under `/api/` the JSON error every API failure has.
async fn no_route(uri: axum::http::Uri) -> axum::response::Response {
    use axum::response::IntoResponse;
    if uri.path().starts_with("/api/") {
        AppError::NotFound(format!("no API route `{}` (GET /api/openapi.json lists them)", uri.path())).into_response()
    } else {
        (axum::http::StatusCode::NOT_FOUND, "no such page").into_response()
    }
}

/// A route called with a method it does not take.
async fn no_method(method: axum::http::Method, uri: axum::http::Uri) -> AppError {
    AppError::MethodNotAllowed(format!(
        "`{}` does not take {method} (GET /api/openapi.json says what it takes)",
        uri.path()
    ))
}

/// The response to a handler's panic: logged with its message, answered as an internal error.
fn panicked(payload: Box<dyn std::any::Any + Send + 'static>) -> axum::response::Response {
    use axum::response::IntoResponse;
    let what = payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
        .unwrap_or("a panic without a message");
    AppError::Internal(format!("a handler panicked: {what}")).into_response()
}

/// Every API route with its OpenAPI document: both come from the same `routes!` registrations,
/// so what is served is what is documented (the render stream's WebSocket apart, which OpenAPI
/// cannot describe as an operation; the document names it in its introduction).
pub fn routes() -> (Router<AppState>, utoipa::openapi::OpenApi) {
    use utoipa_axum::routes;
    let (router, api) = utoipa_axum::router::OpenApiRouter::with_openapi(openapi::base())
        .merge(participant::router())
        .merge(researcher::router())
        .routes(routes!(openapi::serve))
        .split_for_parts();
    // The WebSocket is served beside the documented routes: see `stream::stream`.
    let router = router.route("/api/stream", axum::routing::get(stream::stream));
    (router, openapi::with_errors(api))
}

/// Serves the router on a listener until `shutdown` resolves, then lets the open connections
/// finish (each is told to close after its current response; streams end through
/// [`AppState::stopping`]) and returns once all have.
///
/// The connection loop is written out rather than `axum::serve`'s because it needs what that
/// does not expose: a header-read timeout (a client that trickles its headers is cut, not kept
/// for ever), a cap on open connections (those beyond it are closed on arrival), and each
/// connection's peer for per-address limits. TCP_NODELAY on every connection: responses and
/// stream frames are small writes that must not wait for the peer's delayed ACK.
pub async fn serve_on(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let limits = state.limits.clone();
    let router = app(state);
    let connections = Arc::new(tokio::sync::Semaphore::new(limits.max_connections));
    let per_address = Arc::new(limits::ConnectionsPerAddress::default());
    // Behind a trusted proxy every connection is the proxy's: the proxy caps its clients.
    let per_address_max = if limits.trust_forwarded_for { 0 } else { limits.max_connections_per_address };
    let (closing, _) = tokio::sync::watch::channel(false);
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder.timer(TokioTimer::new()).header_read_timeout(limits.header_read_timeout).keep_alive(true);
    tokio::pin!(shutdown);
    loop {
        let (tcp, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                // Out of file descriptors and the like: wait a moment rather than spin.
                Err(e) => {
                    tracing::warn!(error = %e, "accepting a connection failed");
                    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = &mut shutdown => break,
        };
        let Ok(permit) = connections.clone().try_acquire_owned() else {
            tracing::warn!(%peer, max = limits.max_connections, "too many open connections; closing a new one");
            continue;
        };
        let Some(address_slot) = per_address.admit(peer.ip(), &limits) else {
            tracing::warn!(%peer, max = per_address_max, "too many open connections from this address; closing a new one");
            continue;
        };
        // Kept by the connection, and by a WebSocket it is upgraded to until that closes.
        let places = limits::ConnectionPlaces::new(address_slot, permit);
        let _ = tcp.set_nodelay(true);
        let router = router.clone();
        let service = hyper::service::service_fn(move |mut req: hyper::Request<hyper::body::Incoming>| {
            req.extensions_mut().insert(axum::extract::ConnectInfo(peer));
            req.extensions_mut().insert(places.clone());
            tower::ServiceExt::oneshot(router.clone(), req.map(axum::body::Body::new))
        });
        let connection = builder.serve_connection(TokioIo::new(tcp), service).with_upgrades();
        let mut closing = closing.subscribe();
        tokio::spawn(async move {
            tokio::pin!(connection);
            tokio::select! {
                _ = connection.as_mut() => {}
                _ = async { let _ = closing.wait_for(|&c| c).await; } => {
                    connection.as_mut().graceful_shutdown();
                    let _ = connection.await;
                }
            }
        });
    }
    drop(listener);
    closing.send_replace(true);
    // Every connection has ended once all permits are back.
    let _ = connections.acquire_many(limits.max_connections as u32).await;
    Ok(())
}

/// Largest request body accepted (bytes).
pub const MAX_BODY: usize = 256 * 1024;

pub use attune_service::enrolment::token_hash as hash_token;

/// The bearer token of a request.
pub fn bearer(headers: &HeaderMap) -> Result<String, AppError> {
    let value = headers
        .get(axum::http::header::AUTHORIZATION)
        .ok_or_else(|| AppError::Unauthorized("missing Authorization: Bearer <session token>".into()))?;
    let text = value.to_str().map_err(|_| AppError::Unauthorized("the Authorization header is not text".into()))?;
    text.strip_prefix("Bearer ")
        .map(|t| t.trim().to_string())
        .filter(|t| !t.is_empty())
        .ok_or_else(|| AppError::Unauthorized("the Authorization header must be `Bearer <session token>`".into()))
}

impl AppState {
    /// The session of a request's bearer token.
    pub async fn session(&self, headers: &HeaderMap) -> Result<Session, AppError> {
        self.session_of_token(&bearer(headers)?).await
    }

    /// The session of a token (the render stream gets it in a message, not a header).
    pub async fn session_of_token(&self, token: &str) -> Result<Session, AppError> {
        let hash = hash_token(token);
        let cached = self.sessions.lock().ok().and_then(|c| c.get(&hash).cloned());
        if let Some((s, read)) = cached
            && read.elapsed() < SESSION_TTL
        {
            return Ok(s);
        }
        let participant = self
            .store
            .participant_by_token(&hash)
            .await?
            .ok_or_else(|| AppError::Unauthorized("unknown session token".into()))?;
        let study = self
            .study_of(participant.study)
            .cloned()
            .ok_or_else(|| AppError::NotFound("the participant's study is not loaded on this server".into()))?;
        let condition = Condition::assign(&study.protocol, participant.condition_number as u32);
        // Consent gives a participant their condition: a session read before it must not outlive
        // it in a cache (of this process or another), so only the sessions of those who started
        // or ended are kept.
        let settled = participant.started_ms.is_some() || participant.ending.is_some();
        let session = Session { participant, study, condition };
        if settled && let Ok(mut cache) = self.sessions.lock() {
            if cache.len() >= SESSION_CACHE {
                cache.clear();
            }
            cache.insert(hash, (session.clone(), std::time::Instant::now()));
        }
        Ok(session)
    }

    /// Begins to stop: every open stream ends (with a hint to reconnect), waiting requests
    /// answer now.
    pub fn begin_stopping(&self) {
        self.stopping.send_replace(true);
    }

    /// Resolves once [`AppState::begin_stopping`] was called (at once if it was already).
    pub async fn stopping(&self) {
        let mut rx = self.stopping.subscribe();
        let _ = rx.wait_for(|&s| s).await;
    }

    /// Drops every cached session of a participant (their token was replaced).
    pub fn forget_sessions_of(&self, participant: ParticipantId) {
        if let Ok(mut cache) = self.sessions.lock() {
            cache.retain(|_, (s, _)| s.participant.id != participant);
        }
    }
}
