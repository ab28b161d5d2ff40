//! `attune bench console`: its arguments; the benchmark is [`attune_client::console`].

use anyhow::Context;
use attune_client::ConsoleBench;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `attune bench console`.
#[derive(Debug, Args)]
pub struct BenchConsoleArgs {
    /// The study to fill: a protocol of `--studies` by slug.
    #[arg(long, default_value = "hri26")]
    pub study: String,
    /// Folder of study protocols.
    #[arg(long, default_value = "studies")]
    pub studies: PathBuf,
    /// Participants in the study.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(2..=100_000))]
    pub participants: u64,
    /// Of them, still answering while the console polls: each gives one answer between polls.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(0..=1000))]
    pub active: u64,
    /// Polls of every view timed.
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub polls: u64,
    /// Seed of the simulated participant whose rows are copied.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Leave the scratch folder (the database, the bundle) in place, to look into.
    #[arg(long)]
    pub keep: bool,
}

pub fn run(a: BenchConsoleArgs) -> anyhow::Result<()> {
    let bench = ConsoleBench {
        attune: std::env::current_exe().context("finding the attune binary")?,
        study: a.study,
        studies: a.studies,
        participants: a.participants,
        active: a.active,
        polls: a.polls,
        seed: a.seed,
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    let dir = std::env::temp_dir().join(format!("attune-bench-console-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let report = runtime.block_on(attune_client::console(&bench, &dir, &super::progress_bar));
    if a.keep {
        eprintln!("the database and the bundle are in {}", dir.display());
    } else {
        let _ = std::fs::remove_dir_all(&dir);
    }
    print!("{}", report?);
    Ok(())
}
