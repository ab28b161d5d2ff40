//! The active-selection sweep: calibrated-feature learning curves for every environment and
//! feature under each selection strategy, and the reward accuracy that features learned from
//! fewer active queries give against features learned from the paper's uniform ones.
//!
//! Each strategy builds one sequence of queries per (rationality, environment, seed, feature),
//! answered by the simulated human as it goes; the curve's point at M is a calibrated feature
//! trained with the paper's settings on the sequence's first M answers. The strategies choose in
//! batches that grow with the answers (a fifth of them, at least 5) so that a sweep runs in
//! minutes; the study chooses one query at a time. Every arm's feature is normalised over the
//! pool (see [`CalibratedFeature::normalize_over`]), so that arms differ only in their pairs: at
//! the warm-up's M, where every arm has asked the same pairs, every arm's numbers are the same.
//! Beside the MSE each point carries Spearman's rank correlation and the MSE after the best
//! monotone map ([`crate::metrics::fitted_mse`]), which a rescaling that comparisons cannot
//! identify does not move. Results do not depend on the number of threads.

use super::{QueryPool, SelectionConfig, SelectionError, Strategy, choose};
use crate::calibrated::{CalibratedFeature, InputSpace};
use crate::dataset::Dataset;
use crate::experiment::{P_EVAL_PAIRS, P_FEATURE_INIT, P_REWARD_INIT, P_REWARD_QUERIES, P_TEST_REWARD, derive};
use crate::metrics::{fitted_mse, mse, reward_accuracy, spearman};
use crate::preference::{Pair, TrainConfig};
use crate::reward::{CalibratedRepresentation, train_linear_reward};
use crate::sweep::Sweep;
use attune_sim::{BaseFeature, Environment, GroundTruthReward, Rationality, SamplingError, SimulatedHuman};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Seed purposes of the sweep (beside [`crate::experiment`]'s).
const P_SELECTION: u64 = 20;
const P_SELECTION_ANSWERS: u64 = 21;

/// What to run.
#[derive(Clone, Debug, PartialEq)]
pub struct SelectionSweep {
    /// Environments.
    pub envs: Vec<Environment>,
    /// Seeds (each its own state set, split and initialisations).
    pub seeds: Vec<u64>,
    /// The simulated humans' rationalities (one curve each).
    pub rationalities: Vec<Rationality>,
    /// The strategies compared (uniform among them for the baseline).
    pub strategies: Vec<Strategy>,
    /// How the active strategies run (the strategy field is set per curve).
    pub selection: SelectionConfig,
    /// Query counts of the curves.
    pub m: Vec<usize>,
    /// States per environment.
    pub n_states: usize,
    /// Reward query budgets of the reward-accuracy comparison.
    pub m_rew: Vec<usize>,
    /// Query counts of the features in that comparison (every strategy at each).
    pub reward_features: Vec<usize>,
    /// Test rewards per feature.
    pub test_rewards: usize,
    /// Test pairs for reward accuracy.
    pub eval_pairs: usize,
    /// Worker threads.
    pub threads: usize,
}

impl SelectionSweep {
    /// The sweep docs/active.md reports: every environment and feature, 6 seeds, perfect and
    /// Bradley-Terry (beta 20) humans, M from 10 to 100, reward accuracy at M_REW 5 and 10 for
    /// features of 50 and 100 queries of every strategy.
    pub fn full(strategies: Vec<Strategy>, rationalities: Vec<Rationality>, threads: usize) -> SelectionSweep {
        SelectionSweep {
            envs: Environment::ALL.to_vec(),
            seeds: (0..6).collect(),
            rationalities,
            strategies,
            selection: SelectionConfig::new(Strategy::Disagreement),
            m: vec![10, 20, 30, 40, 50, 60, 80, 100],
            n_states: 10_000,
            m_rew: vec![5, 10],
            reward_features: vec![50, 100],
            test_rewards: 10,
            eval_pairs: 1000,
            threads,
        }
    }

    /// A sweep that runs in seconds; its numbers mean nothing.
    pub fn smoke(strategies: Vec<Strategy>, rationalities: Vec<Rationality>, threads: usize) -> SelectionSweep {
        SelectionSweep {
            envs: vec![Environment::Block],
            seeds: vec![0],
            selection: SelectionConfig { candidates: 50, steps: 200, ..SelectionConfig::new(Strategy::Disagreement) },
            m: vec![10, 20],
            n_states: 400,
            reward_features: vec![10, 20],
            test_rewards: 2,
            eval_pairs: 100,
            ..SelectionSweep::full(strategies, rationalities, threads)
        }
    }

    /// The curves' tasks in output order: (rationality, environment, seed, feature, strategy).
    fn tasks(&self) -> Vec<(usize, usize, u64, usize, Strategy)> {
        let mut out = Vec::new();
        for r in 0..self.rationalities.len() {
            for e in 0..self.envs.len() {
                for &seed in &self.seeds {
                    for feature in 0..3 {
                        for &s in &self.strategies {
                            out.push((r, e, seed, feature, s));
                        }
                    }
                }
            }
        }
        out
    }

    /// Units of progress [`run`] reports: one per state set, one per curve.
    pub fn progress_units(&self) -> usize {
        self.envs.len() * self.seeds.len() + self.tasks().len()
    }
}

/// How a rationality is written in the CSVs: `perfect` or the Bradley-Terry beta.
pub fn rationality_label(r: Rationality) -> String {
    match r {
        Rationality::Perfect => "perfect".into(),
        Rationality::BradleyTerry { beta } => beta.to_string(),
    }
}

/// One point of a curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectionCurvePoint {
    /// `perfect` or the Bradley-Terry beta.
    pub rationality: String,
    /// The environment.
    pub env: Environment,
    /// The feature.
    pub feature: BaseFeature,
    /// The strategy.
    pub selection: Strategy,
    /// The seed.
    pub seed: u64,
    /// Queries answered.
    pub m: usize,
    /// Test MSE against the ground-truth calibrated feature.
    pub mse: f64,
    /// Spearman's rank correlation with the ground truth over the test states (0 for a constant
    /// feature, which orders nothing).
    pub spearman: f64,
    /// Test MSE after the best monotone map of the feature onto the ground truth.
    pub fitted_mse: f64,
}

/// Reward accuracy of a linear reward over one calibrated feature (Exp. 1's single-feature
/// rewards), mean over the test rewards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectionRewardPoint {
    /// `perfect` or the Bradley-Terry beta.
    pub rationality: String,
    /// The environment.
    pub env: Environment,
    /// The feature.
    pub feature: BaseFeature,
    /// The strategy its queries came from.
    pub selection: Strategy,
    /// Contextual feature queries it learned from.
    pub queries: usize,
    /// The seed.
    pub seed: u64,
    /// Reward queries.
    pub m_rew: usize,
    /// Share of test pairs ordered as the ground-truth reward orders them.
    pub accuracy: f64,
}

/// Everything a sweep measured.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SelectionResults {
    /// The curves.
    pub curves: Vec<SelectionCurvePoint>,
    /// The reward-accuracy comparison.
    pub rewards: Vec<SelectionRewardPoint>,
}

/// Why a sweep failed.
#[derive(Debug, thiserror::Error)]
pub enum SelectionSweepError {
    /// A state set could not be sampled.
    #[error(transparent)]
    Sampling(#[from] SamplingError),
    /// A pool had too few states.
    #[error(transparent)]
    Selection(#[from] SelectionError),
    /// The worker pool could not start.
    #[error("cannot start the worker threads: {0}")]
    Threads(#[from] crate::sweep::PoolError),
}

/// Runs the sweep; `progress` is called once per [`SelectionSweep::progress_units`].
pub fn run(sweep: &SelectionSweep, progress: &(dyn Fn() + Sync)) -> Result<SelectionResults, SelectionSweepError> {
    let pool = Sweep::new("selection", sweep.threads)?;
    let sets: Vec<(usize, u64)> =
        (0..sweep.envs.len()).flat_map(|e| sweep.seeds.iter().map(move |&s| (e, s))).collect();
    let data: Vec<Dataset> =
        pool.try_run(&sets, |&(e, seed)| Dataset::new(sweep.envs[e], sweep.n_states, seed, 1), progress)?;
    let dataset = |e: usize, seed: u64| &data[sets.iter().position(|&k| k == (e, seed)).unwrap_or(0)];
    let parts = pool.try_run(
        &sweep.tasks(),
        |&(r, e, seed, feature, strategy)| curve(sweep, dataset(e, seed), r, seed, feature, strategy),
        progress,
    )?;
    let mut all = SelectionResults::default();
    for p in parts {
        all.curves.extend(p.curves);
        all.rewards.extend(p.rewards);
    }
    Ok(all)
}

/// One strategy's sequence for one feature, its curve and its reward accuracies.
fn curve(
    sweep: &SelectionSweep,
    data: &Dataset,
    r: usize,
    seed: u64,
    feature: usize,
    strategy: Strategy,
) -> Result<SelectionResults, SelectionSweepError> {
    let env = data.env();
    let rationality = sweep.rationalities[r];
    let label = rationality_label(rationality);
    let human = SimulatedHuman { rationality, epsilon: SimulatedHuman::EPSILON };
    let rows = &data.table.calibrated_rows[feature];
    let pool = QueryPool { rows, eligible: &data.split.train };
    let config = SelectionConfig { strategy, ..sweep.selection };
    let max_m = sweep.m.iter().chain(&sweep.reward_features).copied().max().unwrap_or(0);
    // The same selection seed for every strategy: their warm-ups ask the same pairs.
    let select_seed = derive(seed, env, P_SELECTION, feature as u64);
    let mut answer_rng =
        ChaCha8Rng::seed_from_u64(derive(seed, env, P_SELECTION_ANSWERS, r as u64 * 10 + feature as u64));
    let gt = &data.table.ground_truth;
    let mut answered: Vec<Pair> = Vec::with_capacity(max_m);
    while answered.len() < max_m {
        let n = answered.len();
        let count = if n < config.warmup { config.warmup - n } else { (n / 5).max(5) }.min(max_m - n);
        let chosen = choose(&pool, &answered, &config, count, select_seed)?;
        if chosen.is_empty() {
            break;
        }
        for c in chosen {
            let a = human.compare(gt[c.first as usize][feature], gt[c.second as usize][feature], &mut answer_rng);
            answered.push(Pair { first: c.first, second: c.second, label: a.label() as f32, head: 0 });
        }
    }
    let width = InputSpace::CALIBRATED_WIDTH;
    let gather = |states: &[usize]| -> Vec<f32> {
        states.iter().flat_map(|&s| rows[s * width..(s + 1) * width].iter().copied()).collect()
    };
    let test_rows = gather(&data.split.test);
    let pool_rows = gather(&data.split.train);
    let truth: Vec<f64> = data.split.test.iter().map(|&s| gt[s][feature]).collect();
    let model = |m: usize| {
        let mut cf = CalibratedFeature::train(
            data.inputs,
            feature,
            rows,
            answered[..m.min(answered.len())].to_vec(),
            data.describe(),
            TrainConfig::CALIBRATED_FEATURE,
            derive(seed, env, P_FEATURE_INIT, feature as u64),
        );
        cf.normalize_over(&pool_rows);
        cf
    };
    let mut out = SelectionResults::default();
    let feature_name = env.features()[feature];
    for &m in &sweep.m {
        let cf = model(m);
        let predicted = cf.evaluate_rows(&test_rows);
        out.curves.push(SelectionCurvePoint {
            rationality: label.clone(),
            env,
            feature: feature_name,
            selection: strategy,
            seed,
            m,
            mse: mse(&predicted, &truth),
            spearman: spearman(&predicted, &truth).unwrap_or(0.0),
            fitted_mse: fitted_mse(&predicted, &truth),
        });
    }
    for &queries in &sweep.reward_features {
        out.rewards.extend(rewards(sweep, data, &label, &human, seed, feature, strategy, queries, model(queries)));
    }
    Ok(out)
}

/// The reward accuracies of Exp. 1's single-feature rewards over one learned feature.
#[allow(clippy::too_many_arguments)]
fn rewards(
    sweep: &SelectionSweep,
    data: &Dataset,
    label: &str,
    human: &SimulatedHuman,
    seed: u64,
    feature: usize,
    strategy: Strategy,
    queries: usize,
    cf: CalibratedFeature,
) -> Vec<SelectionRewardPoint> {
    let env = data.env();
    let feature_name = env.features()[feature];
    let mut out = Vec::new();
    let mut flags = [false; 3];
    flags[feature] = true;
    let mut features: [Option<CalibratedFeature>; 3] = [None, None, None];
    features[feature] = Some(cf);
    let frozen = CalibratedRepresentation { features }.rows(&data.table.calibrated_rows, &data.table.base);
    let mut eval_rng = ChaCha8Rng::seed_from_u64(derive(seed, env, P_EVAL_PAIRS, 0));
    let eval_pairs: Vec<(usize, usize)> =
        (0..sweep.eval_pairs).map(|_| Dataset::draw_pair(&data.split.test, &mut eval_rng)).collect();
    let max_rew = sweep.m_rew.iter().copied().max().unwrap_or(0);
    let mut sums = vec![(0.0, 0usize); sweep.m_rew.len()];
    for k in 0..sweep.test_rewards as u64 {
        let reward = GroundTruthReward::sample(env, flags, derive(seed, env, P_TEST_REWARD, feature as u64 * 1000 + k));
        let truth: Vec<f64> = (0..data.table.len()).map(|i| data.table.reward_value(&reward, i)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(derive(seed, env, P_REWARD_QUERIES, feature as u64 * 1000 + k));
        let reward_pairs = data.reward_queries(&reward, max_rew, true, 0, human, &mut rng);
        for (slot, &m_rew) in sums.iter_mut().zip(&sweep.m_rew) {
            let init = derive(seed, env, P_REWARD_INIT, feature as u64 * 1000 + k);
            let net = train_linear_reward(
                &frozen,
                &reward_pairs[..m_rew.min(reward_pairs.len())],
                &TrainConfig::CALIBRATED_REWARD,
                init,
            );
            if let Some(a) = reward_accuracy(&net.predict(&frozen), &truth, &eval_pairs) {
                slot.0 += a;
                slot.1 += 1;
            }
        }
    }
    for (&(sum, n), &m_rew) in sums.iter().zip(&sweep.m_rew) {
        if n > 0 {
            out.push(SelectionRewardPoint {
                rationality: label.to_string(),
                env,
                feature: feature_name,
                selection: strategy,
                queries,
                seed,
                m_rew,
                accuracy: sum / n as f64,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sweep_covers_every_cell_and_does_not_depend_on_threads() {
        let strategies = vec![Strategy::Uniform, Strategy::Information];
        let humans = vec![Rationality::Perfect, Rationality::BradleyTerry { beta: 20.0 }];
        let one = run(&SelectionSweep::smoke(strategies.clone(), humans.clone(), 1), &|| {}).unwrap();
        let two = run(&SelectionSweep::smoke(strategies, humans, 2), &|| {}).unwrap();
        assert_eq!(one, two);
        // 2 humans x 3 features x 2 strategies x 2 query counts
        assert_eq!(one.curves.len(), 24);
        assert!(one.curves.iter().all(|p| p.mse.is_finite() && p.mse >= 0.0));
        assert_eq!(one.rewards.len(), 48, "2 humans x 3 features x 2 strategies x 2 budgets x 2 M_REW");
        // the field is level: at the warm-up's M (10) both arms asked the same pairs and their
        // features are scaled alike, so every measure is the same
        for p in one.curves.iter().filter(|p| p.m == 10 && p.selection == Strategy::Information) {
            let u = one
                .curves
                .iter()
                .find(|q| {
                    q.m == 10
                        && q.selection == Strategy::Uniform
                        && q.feature == p.feature
                        && q.rationality == p.rationality
                })
                .unwrap();
            assert_eq!((p.mse, p.spearman, p.fitted_mse), (u.mse, u.spearman, u.fitted_mse));
        }
        assert!(one.curves.iter().all(|p| (-1.0..=1.0).contains(&p.spearman) && p.fitted_mse <= p.mse + 1e-12));
        let uniform = one.rewards.iter().find(|p| p.selection == Strategy::Uniform).unwrap();
        let active = one.rewards.iter().find(|p| p.selection == Strategy::Information).unwrap();
        // every strategy at both feature budgets
        for p in [uniform, active] {
            let budgets: Vec<usize> = one
                .rewards
                .iter()
                .filter(|q| {
                    q.selection == p.selection
                        && q.feature == p.feature
                        && q.rationality == p.rationality
                        && q.m_rew == p.m_rew
                })
                .map(|q| q.queries)
                .collect();
            assert_eq!(budgets, [10, 20]);
        }
        assert!(one.rewards.iter().all(|p| (0.0..=1.0).contains(&p.accuracy)));
        // the Bradley-Terry human's points are labelled by its beta
        assert_eq!(one.curves.iter().filter(|p| p.rationality == "20").count(), 12);
    }
}
