//! `attune serve`: the study server.

use anyhow::Context;
use attune_http::{AppState, serve_on};
use attune_service::rendering::Rendering;
use attune_service::trainer;
use attune_store::Store;
use attune_study::protocol::Protocol;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `attune serve`. Every one can also come from the environment (`ATTUNE_...`,
/// `DATABASE_URL`), as a container or a systemd unit's environment file sets them; a flag given
/// on the command line wins.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "ATTUNE_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: std::net::SocketAddr,
    /// Database URL: sqlite://FILE (created if missing) or postgres://...
    #[arg(long, env = "DATABASE_URL", default_value = "sqlite://attune.db")]
    pub db: String,
    /// The server's key file (made if missing): join keys and resume codes are stored as keyed
    /// hashes, so a copy of the database opens no session, and the studies' pseudonyms are
    /// derived from it. Default: FILE.key beside a SQLite database; PostgreSQL needs it (the
    /// same file on every server), or the key's text in ATTUNE_KEY. Keep it out of the
    /// database's backups.
    #[arg(long, env = "ATTUNE_KEY_FILE")]
    pub key_file: Option<PathBuf>,
    /// Folder of study protocols.
    #[arg(long, env = "ATTUNE_STUDIES", default_value = "studies")]
    pub studies: PathBuf,
    /// Graphics backends to render with: vulkan, gl, or none (no render stream); default: the
    /// renderer's own preference.
    #[arg(long, env = "ATTUNE_RENDER_BACKENDS", value_parser = parse_backends)]
    pub render_backends: Option<Backends>,
    /// Training workers (default: every core).
    #[arg(long, env = "ATTUNE_WORKERS", value_parser = clap::value_parser!(u64).range(1..=64))]
    pub workers: Option<u64>,
    /// Tries of a training job before it fails for good and the participant skips that model.
    #[arg(long, env = "ATTUNE_TRAINING_TRIES", default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=10))]
    pub training_tries: u32,
    /// Wait before retrying a failed training job (ms); it doubles with each later try.
    #[arg(long, env = "ATTUNE_TRAINING_BACKOFF_MS", default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=600_000))]
    pub training_backoff_ms: u64,
    /// Joins per client address per minute (0: no limit, for load tests).
    #[arg(long, env = "ATTUNE_JOIN_LIMIT", default_value_t = 10)]
    pub join_limit: u32,
    /// Take the client address from the last X-Forwarded-For entry: set it behind a reverse
    /// proxy (else every participant shares the proxy's address), never without one.
    #[arg(long, env = "ATTUNE_TRUST_FORWARDED_FOR")]
    pub trust_forwarded_for: bool,
    /// Render streams, and event streams, each a session (or researcher token) may keep open.
    #[arg(long, env = "ATTUNE_STREAMS_PER_TOKEN", default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub streams_per_token: u64,
    /// Render streams, and event streams, open in all.
    #[arg(long, env = "ATTUNE_MAX_STREAMS", default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub max_streams: u64,
    /// Seconds a render stream must have drawn nothing before, with every render place taken,
    /// it gives its place to a new stream (it takes one again at its next view).
    #[arg(long, env = "ATTUNE_STREAM_GIVE_WAY_S", default_value_t = 60, value_parser = clap::value_parser!(u64).range(0..=86_400))]
    pub stream_give_way_s: u64,
    /// Open connections in all; more are closed as they arrive.
    #[arg(long, env = "ATTUNE_MAX_CONNECTIONS", default_value_t = 4096, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub max_connections: u64,
    /// Open connections per client address (IPv6: per /64); more are closed as they arrive.
    /// The default lets in a lab of thirty computers behind one NAT (a browser holds up to 8).
    /// 0: no cap (load tests from one machine). Off behind `--trust-forwarded-for`, where every
    /// connection is the proxy's (cap clients there: nginx's `limit_conn`).
    #[arg(long, env = "ATTUNE_MAX_CONNECTIONS_PER_ADDRESS", default_value_t = attune_http::limits::CONNECTIONS_PER_ADDRESS as u64, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
    pub max_connections_per_address: u64,
    /// A network of many people behind one address (a campus, a large lab), as CIDR
    /// (192.0.2.0/24, 2001:db8::/48); its addresses are not held to
    /// --max-connections-per-address, only to --max-connections. Repeat it for several (in the
    /// environment: comma-separated).
    #[arg(long = "trusted-network", value_name = "CIDR", env = "ATTUNE_TRUSTED_NETWORKS", value_delimiter = ',')]
    pub trusted_networks: Vec<attune_http::limits::TrustedNetwork>,
    /// Seconds a client may take to send a request's headers.
    #[arg(long, env = "ATTUNE_HEADER_TIMEOUT_S", default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=600))]
    pub header_timeout_s: u64,
    /// Seconds a request may take to be read and answered (streams excepted).
    #[arg(long, env = "ATTUNE_REQUEST_TIMEOUT_S", default_value_t = 45, value_parser = clap::value_parser!(u64).range(35..=3600))]
    pub request_timeout_s: u64,
    /// Minutes a render stream may go without a drawn frame before it is closed.
    #[arg(long, env = "ATTUNE_STREAM_IDLE_MINUTES", default_value_t = 15, value_parser = clap::value_parser!(u64).range(1..=1440))]
    pub stream_idle_minutes: u64,
    /// Seconds a render stream may show nothing (no frame since it authenticated, or since a view
    /// found nothing to draw) before it is closed; it counts against --streams-per-token all the
    /// while.
    #[arg(long, env = "ATTUNE_STREAM_SHOW_WITHIN_S", default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=3600))]
    pub stream_show_within_s: u64,
    /// Frames waiting for the render thread from which live views are drawn smaller (0: never),
    /// so that under a launch's load every viewer gets a picture on time.
    #[arg(long, env = "ATTUNE_OVERLOAD_BACKLOG", default_value_t = 6, value_parser = clap::value_parser!(u64).range(0..=10_000))]
    pub overload_backlog: u64,
    /// Each side of a live view drawn under overload, as a share of the size asked for (0.25 to
    /// 1; the browser scales the picture up).
    #[arg(long, env = "ATTUNE_OVERLOAD_SCALE", default_value_t = 0.5, value_parser = parse_scale)]
    pub overload_scale: f64,
    /// The smallest share of a side a live view is drawn at under overload (0.25 to 1): each
    /// further `--overload-backlog` frames waiting scale it by `--overload-scale` again, down to
    /// this.
    #[arg(long, env = "ATTUNE_OVERLOAD_MIN_SCALE", default_value_t = 0.25, value_parser = parse_scale)]
    pub overload_min_scale: f64,
    /// Frames drawn ahead of a participant's asking (the other state at the camera in use, the
    /// next query's first views) that may wait for idle render time; 0 draws nothing ahead, not
    /// even a reward round's behaviours in the break (whose frames wait in a lane of their own).
    #[arg(long, env = "ATTUNE_DRAW_AHEAD", default_value_t = 64, value_parser = clap::value_parser!(u64).range(0..=10_000))]
    pub draw_ahead: u64,
    /// Megabytes of drawn frames kept for every viewer (least recently used out first); 0 draws
    /// every view afresh.
    #[arg(long, env = "ATTUNE_FRAME_CACHE_MB", default_value_t = attune_service::FRAME_CACHE_BYTES >> 20, value_parser = clap::value_parser!(u64).range(0..=65_536))]
    pub frame_cache_mb: u64,
    /// Log lines as text or as JSON objects (one a line, for a log collector); which lines is
    /// RUST_LOG's to say (default `info`; `tower_http=debug` adds one line per response).
    #[arg(long, env = "ATTUNE_LOG_FORMAT", value_enum, default_value = "text")]
    pub log_format: LogFormat,
}

fn parse_scale(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.25..=1.0).contains(&v) => Ok(v),
        Ok(v) => Err(format!("{v} is outside 0.25..=1")),
        Err(e) => Err(e.to_string()),
    }
}

/// How `serve` writes its log.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object a line.
    Json,
}

/// Logs go to stderr, filtered by RUST_LOG (a bad filter falls back to `info` and says so).
fn init_logs(format: LogFormat) {
    use tracing_subscriber::EnvFilter;
    let (filter, bad) = match EnvFilter::try_from_default_env() {
        Ok(f) => (f, None),
        Err(e) => (EnvFilter::new("info"), std::env::var("RUST_LOG").ok().map(|v| format!("RUST_LOG `{v}`: {e}"))),
    };
    let logs = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => logs.try_init(),
        LogFormat::Json => logs.json().try_init(),
    };
    if let Some(bad) = bad.filter(|_| std::env::var_os("RUST_LOG").is_some_and(|v| !v.is_empty())) {
        eprintln!("warning: {bad}; logging at info");
    }
}

/// wgpu's backends, as named on the command line.
#[derive(Clone, Copy, Debug)]
pub struct Backends(pub attune_render::wgpu::Backends);

fn parse_backends(s: &str) -> Result<Backends, String> {
    use attune_render::wgpu::Backends as B;
    let mut out = B::empty();
    for name in s.split(',').map(str::trim) {
        out |= match name {
            "vulkan" => B::VULKAN,
            "gl" => B::GL,
            "none" => B::empty(),
            other => return Err(format!("`{other}` is not a backend (vulkan, gl, none)")),
        };
    }
    Ok(Backends(out))
}

pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(serve(args))
}

async fn serve(args: ServeArgs) -> anyhow::Result<()> {
    init_logs(args.log_format);
    let protocols = Protocol::load_dir(&args.studies)?;
    // The port first: a process that cannot serve must not touch the database (opening it
    // returns running jobs to the queue, which another live process may be training).
    let listener =
        tokio::net::TcpListener::bind(args.addr).await.with_context(|| format!("cannot listen on {}", args.addr))?;
    let addr = listener.local_addr()?;
    let db = redacted(&args.db);
    let (key, lab_key) = super::key::credential_key(args.key_file.as_deref(), &args.db)?;
    let store = Store::open(&args.db).await.with_context(|| format!("opening {db}"))?;
    let store = store.keyed(key, lab_key).await.with_context(|| format!("sealing the resume codes of {db}"))?;
    let backends = args.render_backends.map(|b| b.0);
    let rendering = tokio::task::spawn_blocking(move || Rendering::start(backends)).await?;
    match &rendering {
        Rendering::Ready { adapter, .. } => eprintln!("rendering with {adapter}"),
        Rendering::Unavailable(hint) => {
            eprintln!("rendering unavailable, the study runs without pictures: {hint}")
        }
    }
    let limits = attune_http::limits::Limits {
        joins_per_minute: args.join_limit,
        trust_forwarded_for: args.trust_forwarded_for,
        streams_per_token: args.streams_per_token as usize,
        max_streams: args.max_streams as usize,
        stream_give_way_after: std::time::Duration::from_secs(args.stream_give_way_s),
        overload_backlog: args.overload_backlog as usize,
        overload_scale: args.overload_scale,
        overload_min_scale: args.overload_min_scale,
        draw_ahead: args.draw_ahead as usize,
        max_connections: args.max_connections as usize,
        max_connections_per_address: args.max_connections_per_address as usize,
        trusted_networks: args.trusted_networks.clone(),
        header_read_timeout: std::time::Duration::from_secs(args.header_timeout_s),
        request_timeout: std::time::Duration::from_secs(args.request_timeout_s),
        stream_idle_timeout: std::time::Duration::from_secs(args.stream_idle_minutes * 60),
        stream_show_within: std::time::Duration::from_secs(args.stream_show_within_s),
    };
    if !limits.trusted_networks.is_empty() {
        let names: Vec<String> = limits.trusted_networks.iter().map(ToString::to_string).collect();
        let proxied =
            if limits.trust_forwarded_for { " (behind the proxy the cap is off for every connection)" } else { "" };
        eprintln!("trusted networks, not held to the per-address connection cap{proxied}: {}", names.join(", "));
    }
    let state = AppState::new(store, protocols)
        .await?
        .with_rendering(rendering)
        .with_limits(limits)
        .with_frame_cache(args.frame_cache_mb << 20);
    let training = trainer::Training {
        tries: args.training_tries,
        backoff: std::time::Duration::from_millis(args.training_backoff_ms),
        injected_failures: injected_training_failures()?,
        ..trainer::Training::with_workers(args.workers.map(|w| w as usize).unwrap_or_else(super::default_threads))
    };
    if training.injected_failures > 0 {
        eprintln!(
            "ATTUNE_INJECT_TRAINING_FAULT={}: the first {} tries of every training job fail on purpose",
            training.injected_failures, training.injected_failures
        );
    }
    let trainer = trainer::spawn(state.service.clone(), training);
    let mut slugs: Vec<&attune_study::protocol::StudySlug> = state.studies.keys().collect();
    slugs.sort();
    let signal = stop_signal()?;
    eprintln!("attune serving on http://{addr} ({db})");
    for slug in slugs {
        eprintln!("  participants of {slug}: http://{addr}/join/{slug}  (add ?external_id=ID for a Prolific id)");
    }
    eprintln!("  researchers: http://{addr}/researcher (token from `attune researcher-token --db {db}`)");
    eprintln!("  every route: GET http://{addr}/api/openapi.json");
    let rendering = state.rendering.clone();
    let frames = state.frames.clone();
    let stopping = state.clone();
    let signalled = async move {
        let which = signal.await;
        eprintln!("{which}: stopping (streams end with a reconnect hint; at most {} s)", DRAIN.as_secs());
        stopping.begin_stopping();
    };
    let deadline = state.clone();
    let served = tokio::select! {
        served = serve_on(listener, state, signalled) => served.context("serving"),
        // Connections that outlive the drain (a client that ignores the hint) are cut.
        _ = async { deadline.stopping().await; tokio::time::sleep(DRAIN).await } => {
            eprintln!("connections still open after {} s; stopping anyway", DRAIN.as_secs());
            Ok(())
        }
    };
    // Jobs in hand finish (they take milliseconds); one that does not is given back, its try not
    // counted. Also when serving failed: a job left claimed would wait out its lease.
    trainer.stop(std::time::Duration::from_secs(1)).await;
    rendering.stop().await;
    frames.log("at exit");
    served?;
    eprintln!("stopped");
    Ok(())
}

/// `ATTUNE_INJECT_TRAINING_FAULT`: how many tries of each training job fail on purpose (a drill,
/// and the tests of what participants see when training fails).
fn injected_training_failures() -> anyhow::Result<u32> {
    match std::env::var("ATTUNE_INJECT_TRAINING_FAULT") {
        Err(_) => Ok(0),
        Ok(v) if v.is_empty() => Ok(0),
        Ok(v) => v.parse().map_err(|_| anyhow::anyhow!("ATTUNE_INJECT_TRAINING_FAULT: `{v}` is not a number of tries")),
    }
}

/// Longest a stop waits for open connections.
const DRAIN: std::time::Duration = std::time::Duration::from_secs(8);

/// SIGTERM (what process managers send) or SIGINT (Ctrl-C), whichever comes first. The
/// handlers are installed when this is called, not when the future is first polled: a signal
/// that arrives right after the server says it is serving must already be caught.
fn stop_signal() -> anyhow::Result<impl std::future::Future<Output = &'static str>> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let mut term = signal(SignalKind::terminate()).context("listening for SIGTERM")?;
        let mut int = signal(SignalKind::interrupt()).context("listening for SIGINT")?;
        Ok(async move {
            tokio::select! {
                _ = term.recv() => "SIGTERM",
                _ = int.recv() => "SIGINT",
            }
        })
    }
    #[cfg(not(unix))]
    {
        Ok(async {
            let _ = tokio::signal::ctrl_c().await;
            "Ctrl-C"
        })
    }
}

/// A database URL fit to print (the store's redaction: credentials and password parameters).
pub use attune_store::redacted;

#[cfg(test)]
mod tests {
    use super::redacted;

    #[test]
    fn passwords_never_print() {
        assert_eq!(
            redacted("postgres://lab:s3cret@db.example:5432/attune"),
            "postgres://lab:***@db.example:5432/attune"
        );
        assert_eq!(redacted("postgres://lab:p@ss@db/attune"), "postgres://lab:***@db/attune");
        assert_eq!(redacted("postgres://lab@db/attune"), "postgres://lab@db/attune");
        assert_eq!(redacted("sqlite://attune.db"), "sqlite://attune.db");
        assert_eq!(redacted("sqlite:///tmp/x@y/attune.db"), "sqlite:///tmp/x@y/attune.db");
        assert_eq!(
            redacted("postgres://db.example/attune?user=lab&password=s3cret&sslmode=require"),
            "postgres://db.example/attune?user=lab&password=***&sslmode=require"
        );
        assert_eq!(
            redacted("postgress://lab:s3cret@db/attune"),
            "postgress://lab:***@db/attune",
            "a mistyped scheme too"
        );
    }
}
