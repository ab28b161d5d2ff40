//! `attune bench playback`: its arguments; the benchmark is [`attune_client::playback`].

use anyhow::Context;
use clap::Args;

/// Arguments of `attune bench playback`.
#[derive(Debug, Args)]
pub struct BenchPlaybackArgs {
    /// Participants loading their behaviours at once.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=200))]
    pub participants: u64,
}

pub fn run(a: BenchPlaybackArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    print!("{}", runtime.block_on(attune_client::playback(a.participants, &super::progress_bar))?);
    Ok(())
}
