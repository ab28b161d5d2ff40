//! `attune bench stream` and `attune bench connections`: the render stream's camera-to-frame
//! latency and `/api/health` under half-open connections, each on a server of its own on
//! loopback ([`attune_client::stream`], [`attune_client::connections`]).

use crate::cli::bench::{BenchConnectionsArgs, BenchStreamArgs};
use anyhow::Context;
use attune_client::{ConnectionsBench, Flood, StreamBench};

pub fn run(a: BenchStreamArgs) -> anyhow::Result<()> {
    let bench = StreamBench {
        frames: a.frames,
        studies: a.studies,
        flood: (a.flood_sockets > 0).then(|| Flood {
            sockets: a.flood_sockets,
            width: a.flood_width,
            format: a.flood_format.image_format(),
        }),
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    print!("{}", runtime.block_on(attune_client::stream(&bench, &super::progress_bar))?);
    Ok(())
}

pub fn connections(a: BenchConnectionsArgs) -> anyhow::Result<()> {
    let bench = ConnectionsBench { half_open: a.half_open, requests: a.requests, studies: a.studies };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    print!("{}", runtime.block_on(attune_client::connections(&bench, &super::progress_bar))?);
    Ok(())
}
