//! learn
pub mod calibrated;
pub mod dataset;
pub mod ftz;
pub mod nn;
pub mod preference;
pub mod scorers;
