//! One environment's data for an experiment seed: states, split, model inputs and ground truth,
//! and the seeded queries a simulated human answers over them.

use crate::calibrated::{InputSpace, StateScaling};
use crate::preference::Pair;
use attune_sim::{
    Answer, Environment, GroundTruthReward, SamplingError, SimulatedHuman, State, StateSet, TrainTestSplit,
};
use rand::{Rng, RngExt};

/// Model inputs and ground truth for a list of states.
pub struct StateTable {
    /// Calibrated-feature input rows, one matrix per feature (`n x 24`).
    pub calibrated_rows: [Vec<f32>; 3],
    /// Multi-task input rows (`n x 26`).
    pub multitask_rows: Vec<f32>,
    /// Ground-truth calibrated value of each feature for each state.
    pub ground_truth: Vec<[f64; 3]>,
    /// Normalised base features of each state.
    pub base: Vec<[f64; 3]>,
}

impl StateTable {
    /// The table of `states` in `inputs`' space.
    pub fn new(inputs: &InputSpace, states: &[State]) -> StateTable {
        StateTable {
            calibrated_rows: std::array::from_fn(|i| inputs.calibrated_rows(i, states)),
            multitask_rows: inputs.multitask_rows(states),
            ground_truth: states.iter().map(|s| inputs.normalization.ground_truth(s)).collect(),
            base: states.iter().map(|s| inputs.normalization.normalized(s)).collect(),
        }
    }

    /// Number of states.
    pub fn len(&self) -> usize {
        self.base.len()
    }

    /// The rows of the states `indices`, in that order: a model evaluated on them gives, state
    /// for state, the values it gives on the whole table (each row is computed on its own).
    pub fn subset(&self, indices: &[usize]) -> StateTable {
        let w = crate::InputSpace::CALIBRATED_WIDTH;
        let mw = crate::InputSpace::MULTITASK_WIDTH;
        StateTable {
            calibrated_rows: std::array::from_fn(|f| rows_of(&self.calibrated_rows[f], w, indices)),
            multitask_rows: rows_of(&self.multitask_rows, mw, indices),
            ground_truth: indices.iter().map(|&i| self.ground_truth[i]).collect(),
            base: indices.iter().map(|&i| self.base[i]).collect(),
        }
    }

    /// Whether it has no states.
    pub fn is_empty(&self) -> bool {
        self.base.is_empty()
    }

    /// The ground-truth reward of state `i`.
    pub fn reward_value(&self, reward: &GroundTruthReward, i: usize) -> f64 {
        (0..3)
            .map(|k| reward.weights[k] * if reward.calibrated[k] { self.ground_truth[i][k] } else { self.base[i][k] })
            .sum()
    }
}

/// States of one environment with everything models train and are scored on.
pub struct Dataset {
    /// The sampled states.
    pub set: StateSet,
    /// The 80/20 split.
    pub split: TrainTestSplit,
    /// State scaling and feature normalisation over the whole set.
    pub inputs: InputSpace,
    /// Inputs and ground truth of every state of the set.
    pub table: StateTable,
}

impl Dataset {
    /// Samples `n` states with `seed` (on `threads` threads) and splits them with the same seed.
    pub fn new(env: Environment, n: usize, seed: u64, threads: usize) -> Result<Dataset, SamplingError> {
        let set = StateSet::sample(env, n, seed, threads, |_| {})?;
        Ok(Dataset::from_set(set))
    }

    /// Builds the inputs and ground truth of an already sampled set.
    pub fn from_set(set: StateSet) -> Dataset {
        let states = set.states.iter().map(|s| s.state).collect::<Vec<_>>();
        let inputs = InputSpace { scaling: StateScaling::over(&states), normalization: set.normalization };
        let table = StateTable::new(&inputs, &states);
        let split = TrainTestSplit::new(set.len(), set.seed);
        Dataset { set, split, inputs, table }
    }

    /// The environment.
    pub fn env(&self) -> Environment {
        self.set.env
    }

    /// State `i`.
    pub fn state(&self, i: usize) -> &State {
        &self.set.states[i].state
    }

    /// A description for provenance records.
    pub fn describe(&self) -> String {
        format!("{} states, seed {}, n {}", self.env(), self.set.seed, self.set.len())
    }

    /// Two distinct indices drawn uniformly from `pool`.
    pub fn draw_pair(pool: &[usize], rng: &mut impl Rng) -> (usize, usize) {
        let a = rng.random_range(0..pool.len());
        let mut b = rng.random_range(0..pool.len() - 1);
        if b >= a {
            b += 1;
        }
        (pool[a], pool[b])
    }

    /// `m` contextual feature queries on feature `feature`, drawn uniformly from the training
    /// states and answered by `human` from the ground-truth calibrated feature.
    pub fn feature_queries(&self, feature: usize, m: usize, human: &SimulatedHuman, rng: &mut impl Rng) -> Vec<Pair> {
        (0..m)
            .map(|_| {
                let (a, b) = Self::draw_pair(&self.split.train, rng);
                let gt = &self.table.ground_truth;
                let answer = human.compare(gt[a][feature], gt[b][feature], rng);
                Pair { first: a as u32, second: b as u32, label: answer.label() as f32, head: 0 }
            })
            .collect()
    }

    /// Reward preference queries over training states for `reward`, scored by head `head`.
    /// With `skip_equal`, equal answers are dropped and a new pair is asked until `m` informative
    /// answers are collected (at most `20 m` pairs are asked).
    pub fn reward_queries(
        &self,
        reward: &GroundTruthReward,
        m: usize,
        skip_equal: bool,
        head: u16,
        human: &SimulatedHuman,
        rng: &mut impl Rng,
    ) -> Vec<Pair> {
        let mut out = Vec::with_capacity(m);
        let mut asked = 0;
        while out.len() < m && asked < 20 * m.max(1) {
            asked += 1;
            let (a, b) = Self::draw_pair(&self.split.train, rng);
            let answer = human.compare(self.table.reward_value(reward, a), self.table.reward_value(reward, b), rng);
            if skip_equal && answer == Answer::Equal {
                continue;
            }
            out.push(Pair { first: a as u32, second: b as u32, label: answer.label() as f32, head });
        }
        out
    }
}

/// Rows `indices` (in that order) of a row-major matrix `width` wide.
pub(crate) fn rows_of(matrix: &[f32], width: usize, indices: &[usize]) -> Vec<f32> {
    indices.iter().flat_map(|&i| matrix[i * width..(i + 1) * width].iter().copied()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_subset_gives_each_state_the_values_of_the_whole_table() {
        let data = Dataset::new(attune_sim::Environment::Cup, 300, 4, 1).expect("states");
        let picked = [17usize, 3, 250, 3, 99];
        let sub = data.table.subset(&picked);
        assert_eq!(sub.len(), picked.len());
        let net = crate::CalibratedFeature::init_net(2);
        let (all, some) = (net.predict(&data.table.calibrated_rows[1]), net.predict(&sub.calibrated_rows[1]));
        for (k, &i) in picked.iter().enumerate() {
            assert_eq!(some[k].to_bits(), all[i].to_bits(), "state {i}");
            assert_eq!(sub.ground_truth[k], data.table.ground_truth[i]);
            assert_eq!(sub.base[k], data.table.base[i]);
        }
        let mw = crate::InputSpace::MULTITASK_WIDTH;
        assert_eq!(&sub.multitask_rows[2 * mw..3 * mw], &data.table.multitask_rows[250 * mw..251 * mw]);
    }
}
