//! The multi-task baselines of Section 4.2: JointPref-N, SinglePref and RandomInit.
//!
//! A shared trunk (3 x 32, LeakyReLU) maps the base features and the state to a 7-D embedding;
//! during pre-training N linear heads, one per training reward, sit on top and each learns from
//! `M_REP / N` preference queries. RandomInit is the trunk untrained.

use crate::calibrated::InputSpace;
use crate::nn::{Activation, Init, Mlp};
use crate::preference::{Pair, TrainConfig, train};
use crate::scorers::StackedScorer;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Width of the shared embedding.
pub const EMBEDDING: usize = 7;

/// A baseline representation method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Baseline {
    /// N training rewards with shared layers.
    JointPref(u16),
    /// One training reward weighting every feature equally.
    SinglePref,
    /// No pre-training.
    RandomInit,
}

impl Baseline {
    /// Number of training heads (0 for RandomInit).
    pub fn heads(self) -> u16 {
        match self {
            Baseline::JointPref(n) => n,
            Baseline::SinglePref => 1,
            Baseline::RandomInit => 0,
        }
    }
}

/// A fresh trunk, Xavier-initialised for LeakyReLU.
pub fn trunk(seed: u64) -> Mlp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mlp::new(
        &[InputSpace::MULTITASK_WIDTH, 32, 32, 32, EMBEDDING],
        Activation::LeakyRelu,
        Activation::Identity,
        Init::XavierLeakyRelu,
        &mut rng,
    )
}

/// A pre-trained baseline: the trunk that becomes the representation, and the training heads
/// (one output per training reward) that the representation-learning curves score.
#[derive(Clone, Debug)]
pub struct Pretrained {
    /// The shared trunk.
    pub trunk: Mlp,
    /// The linear training heads, `EMBEDDING` in, one output per head.
    pub heads: Mlp,
    /// The epoch loss curve.
    pub curve: Vec<f32>,
}

/// Pre-trains a trunk with `heads` linear training heads on `pairs` (each tagged with its head)
/// over multi-task input `rows`.
pub fn pretrain(rows: &[f32], heads: u16, pairs: &[Pair], config: &TrainConfig, seed: u64) -> Pretrained {
    let lower = trunk(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let upper = Mlp::new(
        &[EMBEDDING, heads.max(1) as usize],
        Activation::Identity,
        Activation::Identity,
        Init::TorchDefault,
        &mut rng,
    );
    let mut scorer = StackedScorer::new(lower, upper, true, rows, config);
    let curve = train(&mut scorer, pairs, config, seed);
    Pretrained { trunk: scorer.lower, heads: scorer.upper, curve }
}
