//! learn
pub mod baselines;
pub mod calibrated;
pub mod dataset;
pub mod experiment;
pub mod ftz;
pub mod metrics;
pub mod nn;
pub mod preference;
pub mod reward;
pub mod scorers;
