//! What a reward round can show, simulated before it is built into the study: for simulated
//! participants who taught two of the Utensil scene's features (with personal preferences, as
//! the paper's participants held them) and answered M_REW reward queries, the ground-truth
//! reward of the behaviour their reward over the calibrated features induces, against the one
//! over base features, in each inspection context.
//!
//! A participant's ground-truth reward weighs their own calibrated features (their variant of
//! each taught feature) and the base value of the third; weights are drawn per participant. In
//! each context a trajectory set between two test states is generated; each reward's induced
//! trajectory is scored by its ground-truth return, min-max normalised within the set (the
//! paper's induced-trajectory reward). Seeded; results do not depend on the number of threads.

use super::{LearnedReward, RewardBasis, induced_trajectory};
use crate::calibrated::CalibratedFeature;
use crate::dataset::Dataset;
use crate::metrics::induced_trajectory_reward;
use crate::preference::{Pair, TrainConfig};
use crate::sweep::Sweep;
use crate::warm_start::experiment::personal_values;
use attune_sim::{
    Answer, Environment, PersonalTruth, Rationality, SamplingError, SimulatedHuman, State, TrajectoryOptions,
    trajectory_set_between,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// What to run.
#[derive(Clone, Debug, PartialEq)]
pub struct RewardRoundSweep {
    /// Seeds (each its own state set and participants).
    pub seeds: Vec<u64>,
    /// Participants per seed.
    pub participants: usize,
    /// The features taught (indices into the Utensil scene's), the others read as base values.
    pub taught: Vec<usize>,
    /// Answers per taught feature.
    pub feature_answers: usize,
    /// Reward query budgets.
    pub m_rew: Vec<usize>,
    /// The inspection contexts (heat, sharpness).
    pub contexts: Vec<[f32; 2]>,
    /// Trajectories per set.
    pub per_set: usize,
    /// States per seed.
    pub n_states: usize,
    /// The simulated human.
    pub rationality: Rationality,
    /// Share of participants holding the general preference of each taught feature.
    pub general_share: f64,
    /// Worker threads.
    pub threads: usize,
}

impl RewardRoundSweep {
    /// The sweep of a reward round over the learned `stove` and `human` features, as a study of
    /// the paper's size would ask it (12 participants, M_REW 5 to 50, four contexts along the
    /// heat-sharpness diagonal), 30 times over: an effect of a hundredth needs that many people.
    pub fn full(threads: usize) -> RewardRoundSweep {
        RewardRoundSweep {
            seeds: (0..30).collect(),
            participants: 12,
            taught: vec![0, 1],
            feature_answers: 100,
            m_rew: vec![5, 10, 20, 50],
            contexts: vec![[0.0, 1.0], [2.0 / 7.0, 2.0 / 3.0], [5.0 / 7.0, 1.0 / 3.0], [1.0, 0.0]],
            per_set: 100,
            n_states: 4000,
            rationality: Rationality::BradleyTerry { beta: 20.0 },
            general_share: 0.5,
            threads,
        }
    }

    /// A sweep that runs in seconds; its numbers mean nothing.
    pub fn smoke(threads: usize) -> RewardRoundSweep {
        RewardRoundSweep {
            seeds: vec![0],
            participants: 2,
            feature_answers: 20,
            m_rew: vec![5, 10],
            contexts: vec![[0.0, 1.0], [1.0, 0.0]],
            per_set: 10,
            n_states: 400,
            ..RewardRoundSweep::full(threads)
        }
    }
}

/// One participant's behaviour in one context under one reward.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BehaviourPoint {
    /// The seed.
    pub seed: u64,
    /// The participant within the seed.
    pub participant: usize,
    /// Reward answers.
    pub m_rew: usize,
    /// The context (heat, sharpness).
    pub context: [f32; 2],
    /// The reward's basis.
    pub basis: RewardBasis,
    /// The induced trajectory's ground-truth return, min-max normalised within its set.
    pub induced: f64,
}

/// Why a sweep failed.
#[derive(Debug, thiserror::Error)]
pub enum RewardRoundSweepError {
    /// A state set could not be sampled.
    #[error(transparent)]
    Sampling(#[from] SamplingError),
    /// The worker pool could not start.
    #[error("cannot start the worker threads: {0}")]
    Threads(#[from] crate::sweep::PoolError),
}

/// Runs the sweep; `progress` is called once per (seed, participant).
pub fn run(
    sweep: &RewardRoundSweep,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<BehaviourPoint>, RewardRoundSweepError> {
    let pool = Sweep::new("reward-round", sweep.threads)?;
    let data: Vec<Dataset> =
        pool.try_run(&sweep.seeds, |&seed| Dataset::new(Environment::Utensil, sweep.n_states, seed, 1), &|| {})?;
    let tasks: Vec<(usize, usize)> =
        (0..data.len()).flat_map(|d| (0..sweep.participants).map(move |p| (d, p))).collect();
    let parts = pool.run(&tasks, |&(d, p)| participant(sweep, &data[d], sweep.seeds[d], p), progress);
    Ok(parts.into_iter().flatten().collect())
}

/// The participants the sweep units of progress count.
pub fn progress_units(sweep: &RewardRoundSweep) -> usize {
    sweep.seeds.len() * sweep.participants
}

fn participant(sweep: &RewardRoundSweep, data: &Dataset, seed: u64, p: usize) -> Vec<BehaviourPoint> {
    let env = data.env();
    let stream = seed.wrapping_mul(1_000_003).wrapping_add(p as u64);
    let mut rng = ChaCha8Rng::seed_from_u64(stream);
    let human = SimulatedHuman { rationality: sweep.rationality, epsilon: SimulatedHuman::EPSILON };
    // their own preference for each taught feature, and the weights of their reward
    let truths: Vec<(usize, PersonalTruth)> = sweep
        .taught
        .iter()
        .map(|&i| {
            let variant = attune_sim::population(1, sweep.general_share, 0.0, rng.random())[0];
            (i, PersonalTruth { feature: env.ground_truth()[i], variant })
        })
        .collect();
    let weights: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
    let value_of = |s: &State| -> f64 {
        let base = data.inputs.normalization.normalized(s);
        (0..3)
            .map(|i| {
                weights[i]
                    * match truth_of(&truths, i) {
                        Some(t) => t.value(base[i], context_of(env, t, s)),
                        None => base[i],
                    }
            })
            .sum()
    };
    // the features they taught, from their own answers
    let config = TrainConfig::CALIBRATED_FEATURE;
    let features: [Option<CalibratedFeature>; 3] = std::array::from_fn(|i| {
        let values = personal_values(data, truth_of(&truths, i)?, i);
        let pairs: Vec<Pair> = (0..sweep.feature_answers)
            .map(|_| {
                let (a, b) = Dataset::draw_pair(&data.split.train, &mut rng);
                let answer = human.compare(values[a], values[b], &mut rng);
                Pair { first: a as u32, second: b as u32, label: answer.label() as f32, head: 0 }
            })
            .collect();
        let rows = &data.table.calibrated_rows[i];
        Some(CalibratedFeature::train(data.inputs, i, rows, pairs, data.describe(), config, stream ^ i as u64))
    });
    let states: Vec<State> = (0..data.table.len()).map(|i| *data.state(i)).collect();
    let max_rew = sweep.m_rew.iter().copied().max().unwrap_or(0);
    let reward_answers: Vec<(usize, usize, Answer)> = (0..max_rew)
        .map(|_| {
            let (a, b) = Dataset::draw_pair(&data.split.train, &mut rng);
            (a, b, human.compare(value_of(&states[a]), value_of(&states[b]), &mut rng))
        })
        .collect();
    let opts = TrajectoryOptions { per_set: sweep.per_set, ..TrajectoryOptions::default() };
    let sets: Vec<attune_sim::TrajectorySet> = sweep
        .contexts
        .iter()
        .map(|&context| {
            let (a, b) = Dataset::draw_pair(&data.split.test, &mut rng);
            trajectory_set_between(&data.set, a, b, context, &opts, rng.random())
        })
        .collect();
    let mut out = Vec::new();
    for &m in &sweep.m_rew {
        let answers = &reward_answers[..m.min(reward_answers.len())];
        for basis in [RewardBasis::Calibrated, RewardBasis::Base] {
            let reward = LearnedReward::train(basis, &features, &data.inputs, &states, answers, stream ^ m as u64);
            for set in &sets {
                let truth: Vec<f64> = set.trajectories.iter().map(|t| t.iter().map(value_of).sum()).collect();
                let Some(induced) = induced_trajectory(&reward, &features, &data.inputs, set) else { continue };
                let Some(score) = induced_trajectory_reward(&induced.returns, &truth) else { continue };
                out.push(BehaviourPoint {
                    seed,
                    participant: p,
                    m_rew: m,
                    context: set.context,
                    basis,
                    induced: score,
                });
            }
        }
    }
    out
}

fn truth_of(truths: &[(usize, PersonalTruth)], i: usize) -> Option<&PersonalTruth> {
    truths.iter().find(|t| t.0 == i).map(|t| &t.1)
}

/// The value of a state's context element that a personal truth reads.
fn context_of(env: Environment, t: &PersonalTruth, s: &State) -> f64 {
    env.context_index(t.feature.context()).map(|k| f64::from(s.context[k])).unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sweep_scores_both_rewards_in_every_context_and_does_not_depend_on_threads() {
        let one = run(&RewardRoundSweep::smoke(1), &|| {}).unwrap();
        let two = run(&RewardRoundSweep::smoke(2), &|| {}).unwrap();
        assert_eq!(one, two);
        // 2 participants x 2 budgets x 2 bases x 2 contexts
        assert_eq!(one.len(), 16);
        assert!(one.iter().all(|p| (0.0..=1.0).contains(&p.induced)));
        let calibrated = one.iter().filter(|p| p.basis == RewardBasis::Calibrated).count();
        assert_eq!(calibrated, 8);
    }
}
