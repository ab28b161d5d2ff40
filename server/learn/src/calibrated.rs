//! Calibrated features: a small MLP per contextually affected feature, from the base feature and
//! the whole state to a reshaped feature in `[0, 1]`, learned from contextual feature queries.

use crate::nn::{Activation, Init, Mlp};
use crate::preference::{Pair, TrainConfig};
use attune_sim::{Environment, Normalization, STATE_DIM, State};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Hidden layers of a calibrated feature network (Appendix A: three layers of 32).
pub const HIDDEN: [usize; 3] = [32, 32, 32];

/// Min-max scaling of every state value over a state set (Appendix A: "model inputs were
/// normalized to [0, 1] across the full 10k-state dataset"). Constant values map to 0.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateScaling {
    /// Minimum of each state value.
    pub min: [f32; STATE_DIM],
    /// Maximum of each state value.
    pub max: [f32; STATE_DIM],
}

impl StateScaling {
    /// The ranges over `states` (all-zero ranges for an empty set).
    pub fn over<'a>(states: impl IntoIterator<Item = &'a State>) -> StateScaling {
        let mut min = [f32::INFINITY; STATE_DIM];
        let mut max = [f32::NEG_INFINITY; STATE_DIM];
        for s in states {
            for (i, v) in s.to_array().into_iter().enumerate() {
                min[i] = min[i].min(v);
                max[i] = max[i].max(v);
            }
        }
        if min[0] > max[0] {
            return StateScaling { min: [0.0; STATE_DIM], max: [0.0; STATE_DIM] };
        }
        StateScaling { min, max }
    }

    /// Writes the scaled state into `out` (length 23).
    pub fn scale_into(&self, s: &State, out: &mut [f32]) {
        for (i, v) in s.to_array().into_iter().enumerate() {
            let span = self.max[i] - self.min[i];
            out[i] = if span > 0.0 { (v - self.min[i]) / span } else { 0.0 };
        }
    }
}

/// Everything a model needs to turn raw states into its inputs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputSpace {
    /// Scaling of the 23 state values.
    pub scaling: StateScaling,
    /// Normalisation of the environment's three base features.
    pub normalization: Normalization,
}

impl InputSpace {
    /// Width of a calibrated feature's input: the base feature, then the state.
    pub const CALIBRATED_WIDTH: usize = 1 + STATE_DIM;
    /// Width of a multi-task model's input: the three base features, then the state.
    pub const MULTITASK_WIDTH: usize = 3 + STATE_DIM;

    /// Calibrated-feature input rows for feature `feature` (index into the environment's
    /// features): `n x 24`.
    pub fn calibrated_rows(&self, feature: usize, states: &[State]) -> Vec<f32> {
        let mut rows = vec![0.0; states.len() * Self::CALIBRATED_WIDTH];
        for (s, row) in states.iter().zip(rows.chunks_exact_mut(Self::CALIBRATED_WIDTH)) {
            row[0] = self.normalization.normalized(s)[feature] as f32;
            self.scaling.scale_into(s, &mut row[1..]);
        }
        rows
    }

    /// Multi-task input rows: `n x 26`.
    pub fn multitask_rows(&self, states: &[State]) -> Vec<f32> {
        let mut rows = vec![0.0; states.len() * Self::MULTITASK_WIDTH];
        for (s, row) in states.iter().zip(rows.chunks_exact_mut(Self::MULTITASK_WIDTH)) {
            for (r, v) in row.iter_mut().zip(self.normalization.normalized(s)) {
                *r = v as f32;
            }
            self.scaling.scale_into(s, &mut row[3..]);
        }
        rows
    }
}

/// Where a model came from: enough to retrain it bit for bit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The labelled comparisons, as rows of the dataset named by `dataset`.
    pub pairs: Vec<Pair>,
    /// What the pair rows index (e.g. "block states, seed 3, n 10000").
    pub dataset: String,
    /// Seed of the initial weights and the minibatch order.
    pub seed: u64,
    /// Optimiser and schedule.
    pub config: TrainConfig,
    /// Mean minibatch loss of every epoch.
    pub loss_curve: Vec<f32>,
    /// The version of the population prior whose network it started from
    /// ([`crate::warm_start`]); `None`: from fresh weights.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm_start: Option<String>,
}

/// A learned calibrated feature phi^c_i(phi_i(s), s) in `[0, 1]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibratedFeature {
    /// The environment.
    pub env: Environment,
    /// Which of the environment's three features it calibrates.
    pub feature: usize,
    /// The network from the input row to a logit.
    pub net: Mlp,
    /// How raw states become input rows.
    pub inputs: InputSpace,
    /// Smallest and largest logit on the training states; the output is the logit min-max
    /// normalised by them (not clamped, so states unlike any training state may leave [0, 1]).
    pub logit_range: (f32, f32),
    /// How it was trained.
    pub provenance: Provenance,
}

impl CalibratedFeature {
    /// A fresh network for feature `feature`, Xavier-initialised from `seed`.
    pub fn init_net(seed: u64) -> Mlp {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut sizes = vec![InputSpace::CALIBRATED_WIDTH];
        sizes.extend(HIDDEN);
        sizes.push(1);
        Mlp::new(&sizes, Activation::LeakyRelu, Activation::Identity, Init::XavierLeakyRelu, &mut rng)
    }

    /// Trains on `pairs` over precomputed `rows` (from [`InputSpace::calibrated_rows`] of the
    /// dataset the pairs index).
    pub fn train(
        inputs: InputSpace,
        feature: usize,
        rows: &[f32],
        pairs: Vec<Pair>,
        dataset: String,
        config: TrainConfig,
        seed: u64,
    ) -> CalibratedFeature {
        Self::train_from(Self::init_net(seed), inputs, feature, rows, pairs, dataset, config, seed)
    }

    /// Trains as [`CalibratedFeature::train`] does, starting from the weights of `init` (a
    /// population prior's network: [`crate::warm_start`]) instead of fresh ones.
    #[allow(clippy::too_many_arguments)]
    pub fn train_from(
        init: Mlp,
        inputs: InputSpace,
        feature: usize,
        rows: &[f32],
        pairs: Vec<Pair>,
        dataset: String,
        config: TrainConfig,
        seed: u64,
    ) -> CalibratedFeature {
        let (net, loss_curve) = crate::fused::train_net(init, rows, &pairs, &config, seed);
        let w = InputSpace::CALIBRATED_WIDTH;
        let mut seen: Vec<u32> = pairs.iter().flat_map(|p| [p.first, p.second]).collect();
        seen.sort_unstable();
        seen.dedup();
        let mut x = Vec::with_capacity(seen.len() * w);
        for &r in &seen {
            x.extend_from_slice(&rows[r as usize * w..(r as usize + 1) * w]);
        }
        let logit_range = logit_range(&net, &x);
        CalibratedFeature {
            env: inputs.normalization.env,
            feature,
            net,
            inputs,
            logit_range,
            provenance: Provenance { pairs, dataset, seed, config, loss_curve, warm_start: None },
        }
    }

    /// Normalises the output over these input rows instead of the training states: for queries
    /// chosen actively, which crowd where the model is unsure, the states asked about span less
    /// of the feature than the states it will be used on.
    pub fn normalize_over(&mut self, rows: &[f32]) {
        crate::ftz::enable_flush_to_zero();
        self.logit_range = logit_range(&self.net, rows);
    }

    /// Maps logits to calibrated values in place.
    pub fn normalize_logits(&self, logits: &mut [f32]) {
        let (lo, hi) = self.logit_range;
        let span = hi - lo;
        for z in logits {
            *z = if span > 0.0 { (*z - lo) / span } else { 0.0 };
        }
    }

    /// The calibrated values for precomputed input rows.
    pub fn evaluate_rows(&self, rows: &[f32]) -> Vec<f32> {
        crate::ftz::enable_flush_to_zero();
        let mut v = self.net.predict(rows);
        self.normalize_logits(&mut v);
        v
    }

    /// The calibrated values of a batch of states.
    pub fn evaluate(&self, states: &[State]) -> Vec<f32> {
        self.evaluate_rows(&self.inputs.calibrated_rows(self.feature, states))
    }

    /// The model as JSON (weights, input space, logit range, provenance).
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string(self)
    }

    /// A model from [`CalibratedFeature::to_json`].
    pub fn from_json(text: &str) -> Result<CalibratedFeature, serde_json::Error> {
        serde_json::from_str(text)
    }
}

/// The smallest and largest logit over `rows` ((0, 1) for none).
pub(crate) fn logit_range(net: &Mlp, rows: &[f32]) -> (f32, f32) {
    let logits = net.predict(rows);
    let lo = logits.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if lo <= hi { (lo, hi) } else { (0.0, 1.0) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use attune_sim::SimulatedHuman;

    fn mse(cf: &CalibratedFeature, data: &Dataset) -> f64 {
        let rows: Vec<f32> = data
            .split
            .test
            .iter()
            .flat_map(|&i| data.table.calibrated_rows[cf.feature][i * 24..(i + 1) * 24].to_vec())
            .collect();
        let v = cf.evaluate_rows(&rows);
        data.split
            .test
            .iter()
            .zip(&v)
            .map(|(&i, &p)| (p as f64 - data.table.ground_truth[i][cf.feature]).powi(2))
            .sum::<f64>()
            / v.len() as f64
    }

    #[test]
    fn learns_a_known_function_from_noiseless_answers() {
        let data = Dataset::new(attune_sim::Environment::Block, 2000, 1, 2).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let human = SimulatedHuman::default();
        // the table feature, reshaped by block weight
        let pairs = data.feature_queries(2, 100, &human, &mut rng);
        let cf = CalibratedFeature::train(
            data.inputs,
            2,
            &data.table.calibrated_rows[2],
            pairs,
            data.describe(),
            TrainConfig::CALIBRATED_FEATURE,
            7,
        );
        let learned = mse(&cf, &data);
        // the untrained network, normalised the same way, is the baseline to beat
        let untrained = CalibratedFeature { net: CalibratedFeature::init_net(7), ..cf.clone() };
        let before = mse(&untrained, &data);
        assert!(learned < 0.05, "MSE {learned}");
        assert!(learned < before / 3.0, "MSE {learned} vs untrained {before}");
        let curve = &cf.provenance.loss_curve;
        assert_eq!(curve.len(), 500);
        assert!(curve[499] < 0.75 * curve[0], "loss fell: {} -> {}", curve[0], curve[499]);
        eprintln!(
            "table calibrated feature: MSE {learned:.4} (untrained {before:.4}), loss {} -> {}",
            curve[0], curve[499]
        );
        // save / load gives the same model and the same values
        let json = cf.to_json().unwrap();
        let back = CalibratedFeature::from_json(&json).unwrap();
        assert!(back == cf, "the model survives a JSON round trip unchanged");
        let states: Vec<_> = (0..10).map(|i| *data.state(i)).collect();
        assert_eq!(back.evaluate(&states), cf.evaluate(&states));
    }

    #[test]
    fn three_hundred_pairs_do_not_collapse_to_a_constant() {
        let data = Dataset::new(attune_sim::Environment::Cup, 2000, 2, 2).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let pairs = data.feature_queries(0, 300, &SimulatedHuman::default(), &mut rng);
        let cf = CalibratedFeature::train(
            data.inputs,
            0,
            &data.table.calibrated_rows[0],
            pairs,
            data.describe(),
            TrainConfig::CALIBRATED_FEATURE,
            3,
        );
        let v = cf.evaluate_rows(&data.table.calibrated_rows[0]);
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / v.len() as f32;
        assert!(var > 0.01, "variance {var}: collapsed");
        assert!(cf.logit_range.1 - cf.logit_range.0 > 0.5, "{:?}", cf.logit_range);
        assert!(mse(&cf, &data) < 0.05);
    }
}
