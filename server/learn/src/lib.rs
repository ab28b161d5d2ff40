//! Learning for attune, pure: a dense-network core, the Bradley-Terry preference loss,
//! [`CalibratedFeature`]s, rewards over them, the multi-task baselines, the paper's metrics and the
//! experiment runner of Section 4.
//!
//! Sized for the paper's models (3 x 32 MLPs on batches of 64): a hand-written network with
//! kernels dispatched at run time beats general frameworks by an order of magnitude here. Every
//! random draw takes a seed; training threads set flush-to-zero.
//!
//! ```
//! use attune_learn::{CalibratedFeature, Dataset, TrainConfig};
//! use attune_sim::{Environment, SimulatedHuman};
//! use rand::SeedableRng;
//!
//! // 400 Weighted Block states; 60 contextual feature queries on `table`, answered noiselessly.
//! let data = Dataset::new(Environment::Block, 400, 0, 1).unwrap();
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let pairs = data.feature_queries(2, 60, &SimulatedHuman::default(), &mut rng);
//! let config = TrainConfig { epochs: 50, ..TrainConfig::CALIBRATED_FEATURE };
//! let cf = CalibratedFeature::train(data.inputs, 2, &data.table.calibrated_rows[2], pairs, data.describe(), config, 7);
//! let values = cf.evaluate(&[*data.state(0), *data.state(1)]);
//! assert_eq!(values.len(), 2);
//! assert_eq!(cf.provenance.loss_curve.len(), 50);
//! ```
#![deny(missing_docs)]

mod baselines;
mod calibrated;
mod dataset;
pub mod ensemble;
pub mod experiment;
mod ftz;
pub mod fused;
mod metrics;
pub mod nn;
mod preference;
pub mod representation;
mod reward;
pub mod reward_round;
pub mod robustness;
mod scorers;
pub mod selection;
pub mod sweep;
pub mod warm_start;

pub use baselines::{Baseline, EMBEDDING, pretrain, trunk};
pub use calibrated::{CalibratedFeature, HIDDEN, InputSpace, Provenance, StateScaling};
pub use dataset::{Dataset, StateTable};
pub use ftz::{FTZ_DAZ, enable_flush_to_zero, flush_to_zero_enabled};
pub use metrics::{fitted_mse, induced_trajectory_reward, mse, queries_to_reach, reward_accuracy, spearman};
pub use preference::{Pair, PairScorer, PreferenceLoss, TrainConfig, train};
pub use reward::{
    CalibratedRepresentation, FineTunedCalibrated, linear_reward, reward_head, train_head_finetuned, train_head_frozen,
    train_linear_reward,
};
pub use scorers::{NetScorer, StackedScorer};
