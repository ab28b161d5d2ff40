//! `attune bench launch`: its arguments; the benchmark is [`attune_client::launch`].

use anyhow::Context;
use attune_client::LaunchBench;
use clap::Args;

/// Arguments of `attune bench launch`.
#[derive(Debug, Args)]
pub struct BenchLaunchArgs {
    /// Participants at once; several (comma-separated) run one after another, each on a fresh
    /// server.
    #[arg(long, value_delimiter = ',', default_value = "50,100")]
    pub participants: Vec<u64>,
    /// Queries each participant answers.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub queries: u64,
    /// Seconds a participant spends on a query (its seven views are spread over them).
    #[arg(long, default_value_t = 6.0)]
    pub query_seconds: f64,
    /// Seconds over which the participants arrive.
    #[arg(long, default_value_t = 5.0)]
    pub arrival_seconds: f64,
    /// The server's frame cache (MB; 0: every view drawn afresh, as before the cache).
    #[arg(long, default_value_t = attune_service::FRAME_CACHE_BYTES >> 20)]
    pub frame_cache_mb: u64,
    /// The server's `--overload-backlog` (0: live views always drawn at the size asked).
    #[arg(long, default_value_t = attune_http::limits::Limits::default().overload_backlog as u64)]
    pub overload_backlog: u64,
    /// The server's `--overload-min-scale` (0.25 to 1).
    #[arg(long, default_value_t = attune_http::limits::Limits::default().overload_min_scale)]
    pub overload_min_scale: f64,
    /// The server's `--draw-ahead` (0: nothing drawn ahead).
    #[arg(long, default_value_t = attune_http::limits::Limits::default().draw_ahead as u64)]
    pub draw_ahead: u64,
    /// Whether a participant's browser shows the frames it was sent when it goes back to a view,
    /// as web/viewer.js does (false: every view is asked for, as before it did).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub browser_keeps: bool,
    /// Folder of study protocols (the demo study is used).
    #[arg(long, default_value = "studies")]
    pub studies: std::path::PathBuf,
    /// Seed of the arrivals and the participants' orbits.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(a: BenchLaunchArgs) -> anyhow::Result<()> {
    let bench = LaunchBench {
        participants: a.participants,
        queries: a.queries,
        query_seconds: a.query_seconds,
        arrival_seconds: a.arrival_seconds,
        frame_cache_mb: a.frame_cache_mb,
        overload_backlog: a.overload_backlog,
        overload_min_scale: a.overload_min_scale,
        draw_ahead: a.draw_ahead,
        browser_keeps: a.browser_keeps,
        studies: a.studies,
        seed: a.seed,
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    print!("{}", runtime.block_on(attune_client::launch(&bench))?);
    Ok(())
}
