//! The simulated human: answers contextual feature queries and reward queries from ground truth.

use crate::env::Environment;
use crate::sampling::Normalization;
use crate::state::State;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// An answer to a paired comparison: which state respects the feature (or is preferred) more.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Answer {
    /// The first state (label y = 1).
    State1,
    /// The second state (label y = 0).
    State2,
    /// Neither (label y = 0.5).
    Equal,
}

impl Answer {
    /// Every answer, in the order the query screen offers them.
    pub const ALL: [Answer; 3] = [Answer::State1, Answer::Equal, Answer::State2];

    /// The name the API, the store and the exports use: `state1`, `state2`, `equal` (the same as
    /// its serde name).
    pub fn name(self) -> &'static str {
        match self {
            Answer::State1 => "state1",
            Answer::State2 => "state2",
            Answer::Equal => "equal",
        }
    }

    /// The paper's label y: 1 for state 1, 0 for state 2, 0.5 for equal.
    pub fn label(self) -> f64 {
        match self {
            Answer::State1 => 1.0,
            Answer::State2 => 0.0,
            Answer::Equal => 0.5,
        }
    }
}

/// A name that is none of [`Answer::ALL`]'s.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not an answer (state1, state2, equal)")]
pub struct UnknownAnswer(pub String);

impl std::str::FromStr for Answer {
    type Err = UnknownAnswer;
    fn from_str(s: &str) -> Result<Answer, UnknownAnswer> {
        Answer::ALL.into_iter().find(|a| a.name() == s).ok_or_else(|| UnknownAnswer(s.to_string()))
    }
}

/// How reliably the simulated human picks the state with the larger ground-truth value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rationality {
    /// Always the larger value (the Bradley-Terry model's infinite rationality).
    Perfect,
    /// Bradley-Terry with rationality `beta`: P(state 1) = 1 / (1 + exp(-beta (v1 - v2))).
    BradleyTerry {
        /// The rationality parameter (> 0); larger is less noisy.
        beta: f64,
    },
}

/// A simulated participant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimulatedHuman {
    /// How noisy the answers are.
    pub rationality: Rationality,
    /// Values differing by at most this much are answered "equal" (Appendix C.1.1).
    pub epsilon: f64,
}

impl Default for SimulatedHuman {
    fn default() -> Self {
        SimulatedHuman { rationality: Rationality::Perfect, epsilon: Self::EPSILON }
    }
}

impl SimulatedHuman {
    /// The paper's equivalence threshold.
    pub const EPSILON: f64 = 0.01;

    /// Compares two ground-truth values.
    pub fn compare(&self, v1: f64, v2: f64, rng: &mut impl Rng) -> Answer {
        if (v1 - v2).abs() <= self.epsilon {
            return Answer::Equal;
        }
        let first = match self.rationality {
            Rationality::Perfect => v1 > v2,
            Rationality::BradleyTerry { beta } => {
                let p1 = 1.0 / (1.0 + (-beta * (v1 - v2)).exp());
                rng.random::<f64>() < p1
            }
        };
        if first { Answer::State1 } else { Answer::State2 }
    }

    /// A contextual feature query: "in which state is feature `feature` (index into the
    /// environment's features) better respected?", answered by its ground-truth calibrated feature.
    pub fn answer_feature_query(
        &self,
        norm: &Normalization,
        feature: usize,
        s1: &State,
        s2: &State,
        rng: &mut impl Rng,
    ) -> Answer {
        let v1 = norm.ground_truth(s1)[feature];
        let v2 = norm.ground_truth(s2)[feature];
        self.compare(v1, v2, rng)
    }

    /// A reward preference query: "which state do you prefer?", answered by a ground-truth reward.
    pub fn answer_reward_query(
        &self,
        reward: &GroundTruthReward,
        norm: &Normalization,
        s1: &State,
        s2: &State,
        rng: &mut impl Rng,
    ) -> Answer {
        self.compare(reward.value(norm, s1), reward.value(norm, s2), rng)
    }
}

/// A ground-truth reward: linear in the environment's three features, each either its
/// ground-truth calibrated feature (when contextually affected) or its normalised base feature.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroundTruthReward {
    /// The environment whose features it weighs.
    pub env: Environment,
    /// One weight per feature, each in `[-1, 1]`.
    pub weights: [f64; 3],
    /// Which features are contextually affected (use the calibrated ground truth).
    pub calibrated: [bool; 3],
    /// The seed the weights were drawn from.
    pub seed: u64,
}

impl GroundTruthReward {
    /// Draws weights uniformly from `[-1, 1]` with `seed`.
    pub fn sample(env: Environment, calibrated: [bool; 3], seed: u64) -> GroundTruthReward {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let weights = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
        GroundTruthReward { env, weights, calibrated, seed }
    }

    /// The feature values the reward weighs, for a state.
    pub fn features(&self, norm: &Normalization, s: &State) -> [f64; 3] {
        let base = norm.normalized(s);
        let gt = norm.ground_truth(s);
        std::array::from_fn(|i| if self.calibrated[i] { gt[i] } else { base[i] })
    }

    /// The reward of a state.
    pub fn value(&self, norm: &Normalization, s: &State) -> f64 {
        self.features(norm, s).iter().zip(&self.weights).map(|(f, w)| f * w).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::FeatureRange;

    fn rng() -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(0)
    }

    #[test]
    fn equal_within_epsilon_then_the_larger_when_perfect() {
        let h = SimulatedHuman::default();
        let mut r = rng();
        assert_eq!(h.compare(0.5, 0.505, &mut r), Answer::Equal);
        // the threshold itself counts as equal ("differ by at most epsilon")
        let coarse = SimulatedHuman { epsilon: 0.125, ..h };
        assert_eq!(coarse.compare(0.5, 0.625, &mut r), Answer::Equal);
        assert_eq!(coarse.compare(0.5, 0.625 + 1e-12, &mut r), Answer::State2);
        assert_eq!(h.compare(0.5, 0.52, &mut r), Answer::State2);
        assert_eq!(h.compare(0.9, 0.2, &mut r), Answer::State1);
        assert_eq!([Answer::State1, Answer::State2, Answer::Equal].map(Answer::label), [1.0, 0.0, 0.5]);
    }

    #[test]
    fn bradley_terry_answers_at_its_probability() {
        let h = SimulatedHuman { rationality: Rationality::BradleyTerry { beta: 5.0 }, epsilon: 0.01 };
        let mut r = rng();
        let n = 20_000;
        let firsts = (0..n).filter(|_| h.compare(0.6, 0.4, &mut r) == Answer::State1).count();
        let p = 1.0 / (1.0 + (-5.0f64 * 0.2).exp());
        let got = firsts as f64 / n as f64;
        // 4 standard errors
        assert!((got - p).abs() < 4.0 * (p * (1.0 - p) / n as f64).sqrt(), "{got} vs {p}");
    }

    #[test]
    fn feature_queries_follow_the_ground_truth() {
        let env = Environment::Block;
        // stove feature: normalised over [0, 0.8]
        let norm = Normalization {
            env,
            ranges: [
                FeatureRange { min: 0.0, max: 0.8 },
                FeatureRange { min: 0.0, max: 0.8 },
                FeatureRange { min: 0.0, max: 0.7 },
            ],
        };
        let mut near = State { stove: [0.5, -0.4, -0.1], laptop: [-0.5, -0.3, -0.1], ..State::default() };
        near.ee_position = [0.45, -0.4, 0.2];
        near.context = [1.0, 0.5];
        let mut far = near;
        far.ee_position = [-0.3, -0.4, 0.2];
        let h = SimulatedHuman::default();
        // hot stove: far from it is better respected
        assert_eq!(h.answer_feature_query(&norm, 0, &near, &far, &mut rng()), Answer::State2);
        // cold stove: every distance is equally fine (value 1)
        near.context[0] = 0.0;
        far.context[0] = 0.0;
        assert_eq!(h.answer_feature_query(&norm, 0, &near, &far, &mut rng()), Answer::Equal);
    }

    #[test]
    fn rewards_are_seeded_bounded_and_linear() {
        let a = GroundTruthReward::sample(Environment::Cup, [true, false, true], 3);
        assert_eq!(a, GroundTruthReward::sample(Environment::Cup, [true, false, true], 3));
        assert_ne!(a.weights, GroundTruthReward::sample(Environment::Cup, [true, false, true], 4).weights);
        for seed in 0..200 {
            let r = GroundTruthReward::sample(Environment::Cup, [true; 3], seed);
            assert!(r.weights.iter().all(|w| (-1.0..=1.0).contains(w)));
        }
        let norm = Normalization { env: Environment::Cup, ranges: [FeatureRange { min: 0.0, max: 1.0 }; 3] };
        let s = State { ee_position: [0.2, -0.2, 0.3], context: [0.3, 0.6], ..State::default() };
        let f = a.features(&norm, &s);
        assert_eq!(f[1], norm.normalized(&s)[1]);
        assert_eq!(f[0], norm.ground_truth(&s)[0]);
        let want: f64 = (0..3).map(|i| a.weights[i] * f[i]).sum();
        assert_eq!(a.value(&norm, &s), want);
    }
}
