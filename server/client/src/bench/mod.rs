//! The load benchmarks that drive a server from outside, as participants and researchers do:
//! the render stream, connections, a recruiting launch, a reward round's playback and the
//! researcher's console.

mod console;
mod launch;
mod loopback;
mod playback;
mod stream;

pub use console::{BundleExport, ConsoleBench, ConsoleReport, console};
pub use launch::{LaunchBench, LaunchReport, LaunchRow, launch};
pub use playback::{Loaded, PlaybackReport, playback};
pub use stream::{
    ConnectionsBench, ConnectionsReport, Flood, FloodReport, Latencies, StreamBench, StreamReport, connections, stream,
};
