//! The documents of the paper's simulated sweeps: each sweep's CSV tables, its `summary.md` with
//! paired statistics, and its SVG figures, from the results `attune-learn` returns.
//!
//! Plain results in, text or files out; `attune experiment` runs a sweep and hands its results
//! here, so the command stays a thin layer of arguments and progress.

pub mod experiment;
pub mod representation;
pub mod robustness;
pub mod selection;
pub mod warm_start;

/// A sweep's figure that could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// Drawing failed.
    #[error(transparent)]
    Plot(#[from] crate::PlotError),
    /// The states a figure shows could not be sampled.
    #[error(transparent)]
    Sampling(#[from] attune_sim::SamplingError),
}
