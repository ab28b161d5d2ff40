//! Rewards learned from preference queries over a representation: a linear reward over
//! calibrated features (frozen or fine-tuned with them), and the baselines' reward heads.

use crate::calibrated::{CalibratedFeature, InputSpace};
use crate::nn::{Activation, Activations, Adam, Init, Mlp};
use crate::preference::{Pair, PairScorer, TrainConfig, train};
use crate::scorers::StackedScorer;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The representation Phi^c of the paper: each feature is its calibrated feature when
/// contextually affected (`Some`), the normalised base feature otherwise.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibratedRepresentation {
    /// One entry per environment feature.
    pub features: [Option<CalibratedFeature>; 3],
}

impl CalibratedRepresentation {
    /// The `n x 3` representation of states given their calibrated-feature input rows
    /// (`rows[i]` is feature `i`'s matrix) and normalised base features.
    pub fn rows(&self, rows: &[Vec<f32>; 3], base: &[[f64; 3]]) -> Vec<f32> {
        let values: [Option<Vec<f32>>; 3] =
            std::array::from_fn(|i| self.features[i].as_ref().map(|cf| cf.evaluate_rows(&rows[i])));
        let mut out = Vec::with_capacity(base.len() * 3);
        for (s, b) in base.iter().enumerate() {
            for i in 0..3 {
                out.push(match &values[i] {
                    Some(v) => v[s],
                    None => b[i] as f32,
                });
            }
        }
        out
    }
}

/// A fresh linear reward over three features (PyTorch's default `nn.Linear(3, 1)` init).
pub fn linear_reward(seed: u64) -> Mlp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mlp::new(&[3, 1], Activation::Identity, Activation::Identity, Init::TorchDefault, &mut rng)
}

/// Learns a linear reward over a frozen representation (`rows`: `n x 3`).
pub fn train_linear_reward(rows: &[f32], pairs: &[Pair], config: &TrainConfig, seed: u64) -> Mlp {
    crate::fused::train_net(linear_reward(seed), rows, pairs, config, seed).0
}

/// The linear reward and the calibrated features trained together (the "fine-tuned" variant).
pub struct FineTunedCalibrated<'a> {
    /// The calibrated features being fine-tuned (`None`: the base feature, fixed).
    pub features: [Option<CalibratedFeature>; 3],
    /// The linear reward.
    pub reward: Mlp,
    rows: &'a [Vec<f32>; 3],
    base: &'a [[f64; 3]],
    adams: Vec<Adam>,
    adam_reward: Adam,
    grads: [Vec<f32>; 3],
    grad_reward: Vec<f32>,
    acts: [Activations; 3],
    acts_reward: Activations,
    x: [Vec<f32>; 3],
    values: Vec<f32>,
    d_values: Vec<f32>,
    d_logit: Vec<f32>,
}

impl<'a> FineTunedCalibrated<'a> {
    /// Starts from `representation` and a fresh linear reward drawn from `seed`.
    pub fn new(
        representation: &CalibratedRepresentation,
        rows: &'a [Vec<f32>; 3],
        base: &'a [[f64; 3]],
        config: &TrainConfig,
        seed: u64,
    ) -> FineTunedCalibrated<'a> {
        let features = representation.features.clone();
        let reward = linear_reward(seed);
        let adams = features
            .iter()
            .map(|f| Adam::new(f.as_ref().map_or(0, |f| f.net.len()), config.lr, config.weight_decay))
            .collect();
        let grads = std::array::from_fn(|i| vec![0.0; features[i].as_ref().map_or(0, |f| f.net.len())]);
        FineTunedCalibrated {
            adam_reward: Adam::new(reward.len(), config.lr, config.weight_decay),
            grad_reward: vec![0.0; reward.len()],
            features,
            reward,
            rows,
            base,
            adams,
            grads,
            acts: Default::default(),
            acts_reward: Activations::default(),
            x: Default::default(),
            values: Vec::new(),
            d_values: Vec::new(),
            d_logit: Vec::new(),
        }
    }

    fn order(batch: &[Pair]) -> impl Iterator<Item = usize> + '_ {
        batch.iter().map(|p| p.first as usize).chain(batch.iter().map(|p| p.second as usize))
    }
}

impl PairScorer for FineTunedCalibrated<'_> {
    fn logits(&mut self, batch: &[Pair], z: &mut Vec<f32>) {
        let n = 2 * batch.len();
        self.values.clear();
        self.values.resize(n * 3, 0.0);
        for i in 0..3 {
            match &self.features[i] {
                Some(cf) => {
                    let w = InputSpace::CALIBRATED_WIDTH;
                    self.x[i].clear();
                    for s in Self::order(batch) {
                        self.x[i].extend_from_slice(&self.rows[i][s * w..(s + 1) * w]);
                    }
                    let mut out = cf.net.forward(&self.x[i], &mut self.acts[i]).to_vec();
                    cf.normalize_logits(&mut out);
                    for (r, v) in out.into_iter().enumerate() {
                        self.values[r * 3 + i] = v;
                    }
                }
                None => {
                    for (r, s) in Self::order(batch).enumerate() {
                        self.values[r * 3 + i] = self.base[s][i] as f32;
                    }
                }
            }
        }
        z.clear();
        z.extend_from_slice(self.reward.forward(&self.values, &mut self.acts_reward));
    }

    fn backward(&mut self, _batch: &[Pair], dz: &[f32]) {
        let n = dz.len();
        self.reward.backward(&mut self.acts_reward, dz, &mut self.grad_reward, Some(&mut self.d_values));
        for i in 0..3 {
            if let Some(cf) = &self.features[i] {
                let (lo, hi) = cf.logit_range;
                let scale = if hi > lo { 1.0 / (hi - lo) } else { 0.0 };
                self.d_logit.clear();
                self.d_logit.extend((0..n).map(|r| self.d_values[r * 3 + i] * scale));
                cf.net.backward(&mut self.acts[i], &self.d_logit, &mut self.grads[i], None);
            }
        }
    }

    fn step(&mut self) {
        self.adam_reward.step(&mut self.reward.params, &self.grad_reward);
        self.grad_reward.fill(0.0);
        for i in 0..3 {
            if let Some(cf) = &mut self.features[i] {
                self.adams[i].step(&mut cf.net.params, &self.grads[i]);
                self.grads[i].fill(0.0);
            }
        }
    }
}

/// A fresh reward head for a multi-task representation: one 32-unit ReLU layer (PyTorch
/// default init), Appendix A.
pub fn reward_head(embedding: usize, seed: u64) -> Mlp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mlp::new(&[embedding, 32, 1], Activation::Relu, Activation::Identity, Init::TorchDefault, &mut rng)
}

/// Learns a reward head over frozen embeddings (`n x embedding`).
pub fn train_head_frozen(embeddings: &[f32], width: usize, pairs: &[Pair], config: &TrainConfig, seed: u64) -> Mlp {
    crate::fused::train_net(reward_head(width, seed), embeddings, pairs, config, seed).0
}

/// Learns a reward head and fine-tunes the trunk under it; returns `(trunk, head)`.
pub fn train_head_finetuned(trunk: &Mlp, rows: &[f32], pairs: &[Pair], config: &TrainConfig, seed: u64) -> (Mlp, Mlp) {
    let head = reward_head(trunk.outputs(), seed);
    let mut scorer = StackedScorer::new(trunk.clone(), head, true, rows, config);
    train(&mut scorer, pairs, config, seed);
    (scorer.lower, scorer.upper)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn a_linear_reward_recovers_known_weights() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 2000;
        let rows: Vec<f32> = (0..n * 3).map(|_| rng.random_range(0.0..1.0)).collect();
        let w = [0.8f32, -0.5, 0.3];
        let value = |i: usize| (0..3).map(|k| w[k] * rows[i * 3 + k]).sum::<f32>();
        let pairs: Vec<Pair> = (0..300)
            .map(|_| {
                let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
                Pair { first: a as u32, second: b as u32, label: if value(a) > value(b) { 1.0 } else { 0.0 }, head: 0 }
            })
            .collect();
        let net = train_linear_reward(&rows, &pairs, &TrainConfig::CALIBRATED_REWARD, 1);
        let learned = &net.params[..3];
        // Preferences fix the weights up to a positive scale: compare directions.
        let norm = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
        let cos = learned.iter().zip(&w).map(|(a, b)| a * b).sum::<f32>() / (norm(learned) * norm(&w));
        assert!(cos > 0.99, "learned {learned:?} vs {w:?}: cosine {cos}");
    }
}
