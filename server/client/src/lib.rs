//! A participant's walk over the API from outside: simulated participants (`attune simulate`)
//! and the load benchmarks that drive a running server (`attune bench stream`, `connections`,
//! `launch`, `playback`, `console`).
//!
//! Everything here talks to a server the way a browser or a researcher's tools do, over HTTP and
//! the render stream's WebSocket; the benchmarks start that server themselves (in this process,
//! on loopback) where they need one. The walk through a study's steps itself is
//! [`attune_http::walk`], which the server's own tests share.
//!
//! ```
//! // How far each simulated participant got, counted on a progress bar the caller owns.
//! let simulation = attune_client::Simulation {
//!     url: "http://127.0.0.1:8080".into(),
//!     study: "demo".into(),
//!     participants: 10,
//!     seed: 0,
//!     concurrency: None,
//!     rationality: attune_sim::Rationality::Perfect,
//!     ack_log: None,
//!     max_answers: None,
//!     think_ms: 0,
//!     ratings: attune_client::Ratings::Random,
//!     inattentive: 0.0,
//!     personal_preferences: false,
//!     pilot_token: None,
//! };
//! assert_eq!(simulation.participants, 10);
//! ```

#![deny(missing_docs)]

mod bench;
mod error;
mod simulate;

pub use bench::{
    BundleExport, ConnectionsBench, ConnectionsReport, ConsoleBench, ConsoleReport, Flood, FloodReport, Latencies,
    LaunchBench, LaunchReport, LaunchRow, Loaded, PlaybackReport, StreamBench, StreamReport, connections, console,
    launch, playback, stream,
};
pub use error::{BenchError, SimulateError};
pub use simulate::{BehaviourScore, Behaviours, ModelFit, Ratings, Simulation, Walked, simulate};

/// Makes the progress bar of a walk or a load: its length and what it counts. The binary's
/// draws on stderr; a caller that wants none passes one that returns
/// `indicatif::ProgressBar::hidden()`.
pub type NewBar = dyn Fn(u64, &str) -> indicatif::ProgressBar + Sync;
