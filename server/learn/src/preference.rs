//! Learning from paired comparisons: the Bradley-Terry loss and a seeded minibatch trainer.
//!
//! For a pair with logits `z1, z2` and label `y` (1: first preferred, 0: second, 0.5: equal) the
//! loss is the cross-entropy of `P(s1 > s2) = sigmoid(z1 - z2)`, weighted by `equal_weight` for
//! equal pairs, plus `logit_reg * (z1^2 + z2^2)`, averaged over the *minibatch* (see the facts on
//! "averaged over the dataset": dividing a batch's sum by the dataset size makes the weight decay
//! dominate as M grows and collapses the model).

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// One labelled comparison between two rows of a model's input matrix.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pair {
    /// Row of the first state.
    pub first: u32,
    /// Row of the second state.
    pub second: u32,
    /// The label y: 1, 0 or 0.5.
    pub label: f32,
    /// Which output (head) scores this pair; 0 for single-output models.
    pub head: u16,
}

/// The paper's regularised Bradley-Terry loss.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PreferenceLoss {
    /// Weight of equal-labelled pairs (lambda_FE or lambda_RE).
    pub equal_weight: f32,
    /// Weight of the logit regulariser (lambda_reg).
    pub logit_reg: f32,
}

/// The reference definitions the loss's shared-exponential form is tested against.
#[cfg(test)]
fn softplus(x: f32) -> f32 {
    if x > 0.0 { x + (-x).exp().ln_1p() } else { x.exp().ln_1p() }
}

#[cfg(test)]
fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

impl PreferenceLoss {
    /// The mean loss over a batch of `B` pairs whose logits are `z[..B]` (first states) and
    /// `z[B..]` (second states); writes its gradient with respect to `z` into `dz`.
    pub fn evaluate(&self, z: &[f32], labels: &[f32], dz: &mut [f32]) -> f32 {
        let b = labels.len();
        let inv = 1.0 / b as f32;
        let mut total = 0.0;
        for (i, &y) in labels.iter().enumerate() {
            let (z1, z2) = (z[i], z[b + i]);
            let d = z1 - z2;
            let w = if y == 0.5 { self.equal_weight } else { 1.0 };
            // softplus(d), softplus(-d) and sigmoid(d) all need e^-|d|: one exp and one log per
            // pair instead of three calls, with the very values `softplus` and `sigmoid` give.
            let e = (-d.abs()).exp();
            let log = e.ln_1p();
            let (softplus_d, softplus_minus_d) = if d > 0.0 {
                (d + log, log)
            } else if d < 0.0 {
                (log, -d + log)
            } else {
                (log, log)
            };
            let sigmoid_d = if d >= 0.0 { 1.0 / (1.0 + e) } else { e / (1.0 + e) };
            // -y log sigmoid(d) - (1 - y) log sigmoid(-d)
            total += w * (y * softplus_minus_d + (1.0 - y) * softplus_d) + self.logit_reg * (z1 * z1 + z2 * z2);
            let g = w * (sigmoid_d - y);
            dz[i] = inv * (g + 2.0 * self.logit_reg * z1);
            dz[b + i] = inv * (-g + 2.0 * self.logit_reg * z2);
        }
        total * inv
    }
}

/// Optimiser and schedule of one training run (the rows of the paper's Tables 1 and 2).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainConfig {
    /// Adam learning rate.
    pub lr: f32,
    /// Pairs per minibatch.
    pub batch: usize,
    /// Adam's (coupled, L2) weight decay.
    pub weight_decay: f32,
    /// The loss.
    pub loss: PreferenceLoss,
    /// Passes over the data.
    pub epochs: usize,
}

impl TrainConfig {
    /// Table 1, calibrated features.
    pub const CALIBRATED_FEATURE: TrainConfig = TrainConfig {
        lr: 1e-3,
        batch: 32,
        weight_decay: 0.01,
        loss: PreferenceLoss { equal_weight: 10.0, logit_reg: 1e-4 },
        epochs: 500,
    };
    /// Table 1, JointPref / SinglePref representation learning.
    pub const MULTITASK_PRETRAINING: TrainConfig = TrainConfig {
        lr: 1e-3,
        batch: 32,
        weight_decay: 0.01,
        loss: PreferenceLoss { equal_weight: 10.0, logit_reg: 1e-4 },
        epochs: 3000,
    };
    /// Table 2, a linear reward over calibrated features (equal answers are skipped upstream).
    pub const CALIBRATED_REWARD: TrainConfig = TrainConfig {
        lr: 1e-2,
        batch: 32,
        weight_decay: 0.0,
        loss: PreferenceLoss { equal_weight: 1.0, logit_reg: 0.0 },
        epochs: 200,
    };
    /// Table 2, reward heads on JointPref / SinglePref representations.
    pub const MULTITASK_REWARD: TrainConfig = TrainConfig {
        lr: 1e-4,
        batch: 64,
        weight_decay: 1e-3,
        loss: PreferenceLoss { equal_weight: 1.0, logit_reg: 1e-3 },
        epochs: 500,
    };
    /// Table 2, RandomInit.
    pub const RANDOM_INIT_REWARD: TrainConfig = TrainConfig {
        lr: 1e-3,
        batch: 32,
        weight_decay: 1e-2,
        loss: PreferenceLoss { equal_weight: 1.0, logit_reg: 0.0 },
        epochs: 500,
    };
}

/// A model that scores the two states of each pair in a batch and learns from the loss gradient.
pub trait PairScorer {
    /// Logits of a batch: `z[..B]` for the first states, `z[B..]` for the second.
    fn logits(&mut self, batch: &[Pair], z: &mut Vec<f32>);
    /// Adds the gradient for `dz` (same layout as [`PairScorer::logits`]) for the last batch.
    fn backward(&mut self, batch: &[Pair], dz: &[f32]);
    /// Applies the accumulated gradient and clears it.
    fn step(&mut self);
}

/// Trains `model` on `pairs` with minibatches shuffled by `seed` each epoch (as a shuffling
/// data loader does); returns the mean minibatch loss of every epoch.
pub fn train(model: &mut impl PairScorer, pairs: &[Pair], config: &TrainConfig, seed: u64) -> Vec<f32> {
    crate::ftz::enable_flush_to_zero();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut order: Vec<usize> = (0..pairs.len()).collect();
    let mut batch = Vec::with_capacity(config.batch);
    let mut labels = Vec::with_capacity(config.batch);
    let mut z = Vec::new();
    let mut dz = Vec::new();
    let mut curve = Vec::with_capacity(config.epochs);
    if pairs.is_empty() {
        return curve;
    }
    for _ in 0..config.epochs {
        order.shuffle(&mut rng);
        let mut sum = 0.0;
        let mut batches = 0;
        for chunk in order.chunks(config.batch) {
            batch.clear();
            batch.extend(chunk.iter().map(|&i| pairs[i]));
            labels.clear();
            labels.extend(batch.iter().map(|p| p.label));
            model.logits(&batch, &mut z);
            dz.resize(z.len(), 0.0);
            sum += config.loss.evaluate(&z, &labels, &mut dz);
            batches += 1;
            model.backward(&batch, &dz);
            model.step();
        }
        curve.push(sum / batches as f32);
    }
    curve
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_by_hand() {
        let loss = PreferenceLoss { equal_weight: 10.0, logit_reg: 0.0 };
        // one preferred pair, d = 1: -log sigmoid(1) = ln(1 + e^-1)
        let mut dz = vec![0.0; 2];
        let l = loss.evaluate(&[1.0, 0.0], &[1.0], &mut dz);
        assert!((l - (1.0 + (-1.0f32).exp()).ln()).abs() < 1e-6);
        // gradient: sigmoid(1) - 1 on z1, the opposite on z2
        let s = 1.0 / (1.0 + (-1.0f32).exp());
        assert!((dz[0] - (s - 1.0)).abs() < 1e-6 && (dz[1] + (s - 1.0)).abs() < 1e-6);
        // an equal pair at d = 0 costs ln 2 times the equal weight, with zero gradient
        let l = loss.evaluate(&[0.3, 0.3], &[0.5], &mut dz);
        assert!((l - 10.0 * 2f32.ln()).abs() < 1e-5);
        assert!(dz.iter().all(|g| g.abs() < 1e-7));
        // second preferred, d = -2: -log sigmoid(2)
        let l = loss.evaluate(&[-1.0, 1.0], &[0.0], &mut dz);
        assert!((l - (1.0 + (-2.0f32).exp()).ln()).abs() < 1e-6);
    }

    #[test]
    fn loss_averages_over_the_batch_and_regularises_logits() {
        let loss = PreferenceLoss { equal_weight: 1.0, logit_reg: 0.5 };
        let z = [1.0, 2.0, 0.0, -1.0]; // pairs (1, 0) and (2, -1)
        let mut dz = vec![0.0; 4];
        let l = loss.evaluate(&z, &[1.0, 0.0], &mut dz);
        let ce1 = (1.0 + (-1.0f32).exp()).ln();
        let ce2 = softplus(3.0);
        let reg = 0.5 * (1.0 + 0.0) + 0.5 * (4.0 + 1.0);
        assert!((l - (ce1 + ce2 + reg) / 2.0).abs() < 1e-5);
        // finite differences of the whole batch loss
        for i in 0..4 {
            let h = 1e-3;
            let mut zp = z;
            zp[i] += h;
            let mut zm = z;
            zm[i] -= h;
            let mut scratch = vec![0.0; 4];
            let fd = (loss.evaluate(&zp, &[1.0, 0.0], &mut scratch) - loss.evaluate(&zm, &[1.0, 0.0], &mut scratch))
                / (2.0 * h);
            assert!((fd - dz[i]).abs() < 1e-3, "{i}: {fd} vs {}", dz[i]);
        }
    }

    #[test]
    fn the_loss_gives_the_values_of_softplus_and_sigmoid_bit_for_bit() {
        // The loss computes e^-|d| once; its terms must be exactly the reference functions'.
        let loss = PreferenceLoss { equal_weight: 1.0, logit_reg: 0.0 };
        let mut dz = [0.0f32; 2];
        for i in -4000..=4000 {
            let d = i as f32 * 0.0137;
            for y in [0.0f32, 1.0] {
                let l = loss.evaluate(&[d, 0.0], &[y], &mut dz);
                let want = y * softplus(-d) + (1.0 - y) * softplus(d);
                assert_eq!(l.to_bits(), want.to_bits(), "loss at d = {d}, y = {y}");
                assert_eq!(dz[0].to_bits(), (sigmoid(d) - y).to_bits(), "gradient at d = {d}, y = {y}");
            }
        }
    }

    #[test]
    fn softplus_is_stable_at_the_extremes() {
        assert_eq!(softplus(-200.0), 0.0);
        assert!((softplus(200.0) - 200.0).abs() < 1e-3);
        assert!((sigmoid(-200.0)).abs() < 1e-30 && (sigmoid(200.0) - 1.0).abs() < 1e-7);
    }
}
