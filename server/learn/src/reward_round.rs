//! A study's reward round, the learning part: a participant's linear reward over the calibrated
//! features they taught (the paper's reward, frozen features), the same reward over the base
//! features for comparison, and the robot's behaviour under each: the trajectory of a generated
//! set its reward ranks first (the paper's induced-trajectory metric picks it the same way).
//!
//! Everything here is plain data in and out, seeded, and independent of the server: the study
//! gives the states the participant compared and their answers, and gets the weights, the
//! waypoints and each trajectory's learned return back, to store, show and export.
//! [`experiment`] simulates what such a round can show.

pub mod experiment;

use crate::calibrated::{CalibratedFeature, InputSpace};
use crate::preference::{Pair, TrainConfig};
use crate::reward::{CalibratedRepresentation, train_linear_reward};
use attune_sim::{Answer, State, TrajectorySet};
use serde::{Deserialize, Serialize};

/// Which features a reward is linear in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardBasis {
    /// The participant's calibrated features where given, base features elsewhere (the paper's).
    Calibrated,
    /// The normalised base features alone: the comparison with no calibration.
    Base,
}

/// A linear reward learned from one participant's reward answers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnedReward {
    /// What it is linear in.
    pub basis: RewardBasis,
    /// One weight per environment feature.
    pub weights: [f32; 3],
    /// The bias (it orders nothing; kept so the reward is the trained network exactly).
    pub bias: f32,
    /// The answers it learned from (`equal` ones are not: a tie says nothing about the weights'
    /// signs), as pairs over the states given.
    pub pairs: Vec<Pair>,
    /// The seed of its initial weights and minibatch order.
    pub seed: u64,
}

/// The representation a reward of `basis` reads: the calibrated features given, or none.
fn representation(basis: RewardBasis, features: &[Option<CalibratedFeature>; 3]) -> CalibratedRepresentation {
    match basis {
        RewardBasis::Calibrated => CalibratedRepresentation { features: features.clone() },
        RewardBasis::Base => CalibratedRepresentation { features: [None, None, None] },
    }
}

/// The `n x 3` feature rows of `states` for a reward of `basis`.
pub fn feature_rows(
    basis: RewardBasis,
    features: &[Option<CalibratedFeature>; 3],
    inputs: &InputSpace,
    states: &[State],
) -> Vec<f32> {
    let rows: [Vec<f32>; 3] = std::array::from_fn(|i| inputs.calibrated_rows(i, states));
    let base: Vec<[f64; 3]> = states.iter().map(|s| inputs.normalization.normalized(s)).collect();
    representation(basis, features).rows(&rows, &base)
}

impl LearnedReward {
    /// Trains a reward of `basis` on `answers`, each (state 1, state 2, answer) as indices into
    /// `states`, with the paper's reward settings (Table 2).
    pub fn train(
        basis: RewardBasis,
        features: &[Option<CalibratedFeature>; 3],
        inputs: &InputSpace,
        states: &[State],
        answers: &[(usize, usize, Answer)],
        seed: u64,
    ) -> LearnedReward {
        crate::ftz::enable_flush_to_zero();
        let rows = feature_rows(basis, features, inputs, states);
        let pairs: Vec<Pair> = answers
            .iter()
            .filter(|(_, _, a)| *a != Answer::Equal)
            .map(|&(a, b, answer)| Pair { first: a as u32, second: b as u32, label: answer.label() as f32, head: 0 })
            .collect();
        let net = train_linear_reward(&rows, &pairs, &TrainConfig::CALIBRATED_REWARD, seed);
        let (p, layer) = (&net.params, &net.layers[0]);
        let (w, b) = (layer.weight_offset, layer.bias_offset);
        LearnedReward { basis, weights: [p[w], p[w + 1], p[w + 2]], bias: p[b], pairs, seed }
    }

    /// The reward of each state.
    pub fn values(&self, features: &[Option<CalibratedFeature>; 3], inputs: &InputSpace, states: &[State]) -> Vec<f64> {
        crate::ftz::enable_flush_to_zero();
        let rows = feature_rows(self.basis, features, inputs, states);
        rows.chunks_exact(3)
            .map(|r| (0..3).map(|i| f64::from(self.weights[i]) * f64::from(r[i])).sum::<f64>() + f64::from(self.bias))
            .collect()
    }
}

/// The robot's behaviour under a reward in one context: the trajectory of the set the reward
/// ranks first, and every trajectory's return, so the choice can be checked and exported.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InducedTrajectory {
    /// The context every waypoint is in.
    pub context: [f32; 2],
    /// Which trajectory of the set it is.
    pub chosen: usize,
    /// Its waypoints.
    pub waypoints: Vec<State>,
    /// The learned return (sum of rewards over the waypoints) of every trajectory of the set.
    pub returns: Vec<f64>,
}

/// The trajectory of `set` that `reward` ranks first (ties: the first of them).
pub fn induced_trajectory(
    reward: &LearnedReward,
    features: &[Option<CalibratedFeature>; 3],
    inputs: &InputSpace,
    set: &TrajectorySet,
) -> Option<InducedTrajectory> {
    let all: Vec<State> = set.trajectories.iter().flatten().copied().collect();
    let values = reward.values(features, inputs, &all);
    let mut returns = Vec::with_capacity(set.trajectories.len());
    let mut at = 0;
    for t in &set.trajectories {
        returns.push(values[at..at + t.len()].iter().sum());
        at += t.len();
    }
    let chosen = returns.iter().enumerate().fold(None, |best: Option<(usize, f64)>, (i, &r)| match best {
        Some((_, b)) if b >= r => best,
        _ => Some((i, r)),
    })?;
    Some(InducedTrajectory {
        context: set.context,
        chosen: chosen.0,
        waypoints: set.trajectories[chosen.0].clone(),
        returns,
    })
}

/// Which model a reward read for one feature.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FeatureSource {
    /// The environment feature (index).
    pub feature: usize,
    /// The study round that taught it.
    pub round: String,
    /// The answers its model was trained on; `None`: no model of the round was stored (its
    /// training failed), so the reward read the base feature there instead.
    pub n_answers: Option<i64>,
}

/// The two behaviours in one inspection context.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContextBehaviours {
    /// The context.
    pub context: [f32; 2],
    /// Under the calibrated reward.
    pub calibrated: InducedTrajectory,
    /// Under the comparison.
    pub comparison: InducedTrajectory,
}

/// What one participant's reward round learned: both rewards, the models they read, and the
/// behaviour of each in every inspection context. Stored as JSON per reward job and exported.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundRewards {
    /// The reward over the participant's calibrated features.
    pub calibrated: LearnedReward,
    /// The features it read (taught ones; the others are base features).
    pub calibrated_features: Vec<FeatureSource>,
    /// The round's comparison.
    pub comparison: LearnedReward,
    /// The features the comparison read (empty: base features only).
    pub comparison_features: Vec<FeatureSource>,
    /// Per inspection context, in the round's order.
    pub behaviours: Vec<ContextBehaviours>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Dataset;
    use attune_sim::{Environment, GroundTruthReward, SimulatedHuman, TrajectoryOptions, trajectory_set_between};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The Utensil scene with ground-truth-quality calibrated features for its three features.
    fn taught(data: &Dataset) -> [Option<CalibratedFeature>; 3] {
        let config = TrainConfig { epochs: 150, ..TrainConfig::CALIBRATED_FEATURE };
        std::array::from_fn(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(10 + i as u64);
            let pairs = data.feature_queries(i, 150, &SimulatedHuman::default(), &mut rng);
            let rows = &data.table.calibrated_rows[i];
            Some(CalibratedFeature::train(data.inputs, i, rows, pairs, data.describe(), config, i as u64))
        })
    }

    #[test]
    fn a_reward_over_taught_features_orders_states_as_the_participant_and_is_seeded() {
        let data = Dataset::new(Environment::Utensil, 1500, 2, 2).unwrap();
        let features = taught(&data);
        let truth = GroundTruthReward::sample(Environment::Utensil, [true, true, true], 5);
        let value = |i: usize| data.table.reward_value(&truth, i);
        let states: Vec<State> = (0..data.table.len()).map(|i| *data.state(i)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let human = SimulatedHuman::default();
        let answers: Vec<(usize, usize, Answer)> = (0..40)
            .map(|_| {
                let (a, b) = Dataset::draw_pair(&data.split.train, &mut rng);
                (a, b, human.compare(value(a), value(b), &mut rng))
            })
            .collect();
        let reward = LearnedReward::train(RewardBasis::Calibrated, &features, &data.inputs, &states, &answers, 9);
        assert_eq!(
            reward,
            LearnedReward::train(RewardBasis::Calibrated, &features, &data.inputs, &states, &answers, 9)
        );
        assert_eq!(reward.pairs.len(), answers.iter().filter(|a| a.2 != Answer::Equal).count(), "ties left out");
        // it orders test pairs as the participant's reward does, far above chance
        let learned = reward.values(&features, &data.inputs, &states);
        let test = &data.split.test;
        let pairs: Vec<(usize, usize)> = test.iter().zip(test.iter().skip(1)).map(|(&a, &b)| (a, b)).collect();
        let truth_values: Vec<f64> = (0..states.len()).map(value).collect();
        let learned32: Vec<f32> = learned.iter().map(|&v| v as f32).collect();
        let accuracy = crate::reward_accuracy(&learned32, &truth_values, &pairs).unwrap();
        assert!(accuracy > 0.8, "calibrated reward accuracy {accuracy}");
        // the comparison reads base features only: another reward, the same answers
        let base = LearnedReward::train(RewardBasis::Base, &features, &data.inputs, &states, &answers, 9);
        assert_eq!(base.pairs, reward.pairs);
        assert_ne!(base.weights, reward.weights);
        // round trip as the store keeps it
        let back: LearnedReward = serde_json::from_str(&serde_json::to_string(&reward).unwrap()).unwrap();
        assert_eq!(back, reward);
    }

    #[test]
    fn the_induced_trajectory_is_the_set_member_with_the_highest_learned_return() {
        let data = Dataset::new(Environment::Utensil, 400, 4, 2).unwrap();
        let features = taught(&data);
        let states: Vec<State> = (0..data.table.len()).map(|i| *data.state(i)).collect();
        let answers: Vec<(usize, usize, Answer)> =
            (0..20).map(|k| (2 * k, 2 * k + 1, if k % 3 == 0 { Answer::State2 } else { Answer::State1 })).collect();
        let reward = LearnedReward::train(RewardBasis::Calibrated, &features, &data.inputs, &states, &answers, 1);
        let opts = TrajectoryOptions { per_set: 15, waypoints: 6, ..TrajectoryOptions::default() };
        let set = trajectory_set_between(&data.set, 0, 7, [1.0, 0.0], &opts, 2);
        let induced = induced_trajectory(&reward, &features, &data.inputs, &set).unwrap();
        assert_eq!(induced.returns.len(), set.trajectories.len());
        let best = induced.returns.iter().copied().fold(f64::MIN, f64::max);
        assert_eq!(induced.returns[induced.chosen], best);
        assert_eq!(induced.waypoints, set.trajectories[induced.chosen]);
        assert_eq!(induced.context, [1.0, 0.0]);
        // a return is the sum of the waypoints' rewards
        let own = reward.values(&features, &data.inputs, &set.trajectories[3]).iter().sum::<f64>();
        assert!((own - induced.returns[3]).abs() < 1e-9);
        let empty = TrajectorySet { trajectories: Vec::new(), ..set };
        assert_eq!(induced_trajectory(&reward, &features, &data.inputs, &empty), None);
    }
}
