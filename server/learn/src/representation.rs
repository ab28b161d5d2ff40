//! Representation-learning curves (Appendix C.1.1 and C.2): each representation scored against
//! the queries it learned from, as the number of those queries grows. Calibrated features by
//! their test MSE against the ground-truth calibrated feature; the multi-task baselines by the
//! reward accuracy of their pre-training heads on their own training rewards (all three
//! features contextually affected, as the paper's threshold sweep). Run for several equivalence
//! thresholds `epsilon` of the simulated human, this is the paper's threshold selection; for one,
//! the baselines' counterpart of the calibrated-feature curves.
//!
//! Seeds derive as in [`crate::experiment`]: at the experiment's `epsilon`, a calibrated
//! feature's points are the experiment's `curves.csv` points (tested), and a job's results do not
//! depend on the number of threads.

use crate::baselines::Baseline;
use crate::calibrated::{CalibratedFeature, InputSpace};
use crate::dataset::Dataset;
use crate::experiment::{
    ExperimentConfig, ExperimentError, FeatureSet, P_CURVE, P_EVAL_PAIRS, P_FEATURE_INIT, derive, pretrain,
};
use crate::metrics::{mse, reward_accuracy};
use crate::preference::TrainConfig;
use crate::sweep::Sweep;
use attune_sim::{BaseFeature, Environment, Rationality, SimulatedHuman};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// What to run.
#[derive(Clone, Debug, PartialEq)]
pub struct RepresentationConfig {
    /// Environments.
    pub envs: Vec<Environment>,
    /// Seeds (each its own state set, queries and initialisations).
    pub seeds: Vec<u64>,
    /// The simulated human's equivalence thresholds: one curve each.
    pub epsilons: Vec<f64>,
    /// The simulated human's rationality.
    pub rationality: Rationality,
    /// Query counts: per calibrated feature, and in all for a baseline's pre-training.
    pub m: Vec<usize>,
    /// States per environment.
    pub n_states: usize,
    /// Test pairs for the baselines' training-reward accuracy.
    pub eval_pairs: usize,
    /// The baselines (RandomInit has no pre-training, so no curve).
    pub baselines: Vec<Baseline>,
    /// Scale of the baselines' pre-training epochs (the paper's 3000).
    pub pretrain_epochs: usize,
    /// Worker threads.
    pub threads: usize,
}

impl RepresentationConfig {
    /// Appendix C.1.1's sweep: the Weighted Block, epsilon 0.01, 0.001 and 0.0001, query counts
    /// up to 300 (the calibrated features use 100 downstream, the baselines 100 and 300).
    pub fn paper(rationality: Rationality, threads: usize) -> RepresentationConfig {
        RepresentationConfig {
            envs: vec![Environment::Block],
            seeds: (0..3).collect(),
            epsilons: vec![0.01, 0.001, 0.0001],
            rationality,
            m: vec![10, 25, 50, 100, 200, 300],
            n_states: 10_000,
            eval_pairs: 1000,
            baselines: vec![
                Baseline::JointPref(10),
                Baseline::JointPref(25),
                Baseline::JointPref(50),
                Baseline::SinglePref,
            ],
            pretrain_epochs: TrainConfig::MULTITASK_PRETRAINING.epochs,
            threads,
        }
    }

    /// A sweep that runs in seconds; its numbers mean nothing.
    pub fn smoke(rationality: Rationality, threads: usize) -> RepresentationConfig {
        RepresentationConfig {
            seeds: vec![0],
            epsilons: vec![0.01, 0.0001],
            m: vec![10, 30],
            n_states: 600,
            eval_pairs: 100,
            baselines: vec![Baseline::JointPref(10), Baseline::SinglePref],
            pretrain_epochs: 50,
            ..RepresentationConfig::paper(rationality, threads)
        }
    }

    /// The experiment settings a job shares with [`crate::experiment`] (the human, the epochs).
    fn experiment(&self, epsilon: f64) -> ExperimentConfig {
        let human = SimulatedHuman { rationality: self.rationality, epsilon };
        ExperimentConfig {
            envs: self.envs.clone(),
            seeds: self.seeds.clone(),
            n_states: self.n_states,
            eval_pairs: self.eval_pairs,
            pretrain_epochs: self.pretrain_epochs,
            threads: self.threads,
            ..ExperimentConfig::paper(human, self.threads)
        }
    }
}

/// What a point scores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Representation {
    /// One calibrated feature, scored by test MSE.
    CalibratedFeature(BaseFeature),
    /// A baseline's trunk and training heads, scored by training-reward accuracy.
    Baseline(Baseline),
}

impl Representation {
    /// As CSV and plots write it: `calibrated stove`, `JointPref (10)`.
    pub fn label(self) -> String {
        match self {
            Representation::CalibratedFeature(f) => format!("calibrated {}", f.name()),
            Representation::Baseline(b) => crate::experiment::Method::Baseline(b).label(),
        }
    }
    /// What the value is.
    pub fn metric(self) -> &'static str {
        match self {
            Representation::CalibratedFeature(_) => "test_mse",
            Representation::Baseline(_) => "training_reward_accuracy",
        }
    }
}

/// One point of a curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RepresentationPoint {
    /// The environment.
    pub env: Environment,
    /// The simulated human's equivalence threshold.
    pub epsilon: f64,
    /// What was learned.
    pub representation: Representation,
    /// Seed.
    pub seed: u64,
    /// Queries learned from (per calibrated feature; in all for a baseline).
    pub m: usize,
    /// Test MSE (calibrated features) or the mean over training heads of their reward accuracy
    /// on test pairs (baselines).
    pub value: f64,
}

/// The jobs of a sweep: (environment, seed, epsilon), in output order.
pub fn jobs(config: &RepresentationConfig) -> Vec<(Environment, u64, f64)> {
    let mut out = Vec::new();
    for &env in &config.envs {
        for &seed in &config.seeds {
            out.extend(config.epsilons.iter().map(|&e| (env, seed, e)));
        }
    }
    out
}

/// Runs the sweep: every job's points, in [`jobs`] order, the same on any number of threads.
/// `progress` is called once per job.
pub fn run(
    config: &RepresentationConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<RepresentationPoint>, ExperimentError> {
    let jobs = jobs(config);
    let sweep = Sweep::new("representation", config.threads.clamp(1, jobs.len().max(1)))?;
    let keys: Vec<(Environment, u64)> =
        config.envs.iter().flat_map(|&e| config.seeds.iter().map(move |&s| (e, s))).collect();
    // One state set per (environment, seed), shared by its epsilons.
    let data: Vec<Dataset> =
        sweep.try_run(&keys, |&(env, seed)| Dataset::new(env, config.n_states, seed, 1), &|| {})?;
    let points = sweep.run(
        &jobs,
        |&(env, seed, epsilon)| {
            let k = keys.iter().position(|&key| key == (env, seed)).unwrap_or(0);
            run_job(config, &data[k], env, seed, epsilon)
        },
        progress,
    );
    Ok(points.into_iter().flatten().collect())
}

fn run_job(
    config: &RepresentationConfig,
    data: &Dataset,
    env: Environment,
    seed: u64,
    epsilon: f64,
) -> Vec<RepresentationPoint> {
    let experiment = config.experiment(epsilon);
    let human = &experiment.human;
    let test: &[usize] = &data.split.test;
    let mut out = Vec::new();
    let point = |representation, m, value| RepresentationPoint { env, epsilon, representation, seed, m, value };
    for i in 0..3 {
        let rows: Vec<f32> = test
            .iter()
            .flat_map(|&s| {
                let w = InputSpace::CALIBRATED_WIDTH;
                data.table.calibrated_rows[i][s * w..(s + 1) * w].iter().copied()
            })
            .collect();
        let truth: Vec<f64> = test.iter().map(|&s| data.table.ground_truth[s][i]).collect();
        for &m in &config.m {
            // The experiment's curve seeds: the same queries and initialisation as curves.csv.
            let mut rng = ChaCha8Rng::seed_from_u64(derive(seed, env, P_CURVE, i as u64));
            let pairs = data.feature_queries(i, m, human, &mut rng);
            let cf = CalibratedFeature::train(
                data.inputs,
                i,
                &data.table.calibrated_rows[i],
                pairs,
                data.describe(),
                TrainConfig::CALIBRATED_FEATURE,
                derive(seed, env, P_FEATURE_INIT, i as u64),
            );
            let feature = Representation::CalibratedFeature(env.features()[i]);
            out.push(point(feature, m, mse(&cf.evaluate_rows(&rows), &truth)));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(derive(seed, env, P_EVAL_PAIRS, 0));
    let eval_pairs: Vec<(usize, usize)> = (0..config.eval_pairs).map(|_| Dataset::draw_pair(test, &mut rng)).collect();
    let fs = FeatureSet::All;
    for &b in &config.baselines {
        for &m in &config.m {
            let (trunk, Some((heads, rewards))) = pretrain(data, b, fs, fs.flags(), m, &experiment, seed, env) else {
                continue;
            };
            let scores = heads.predict(&trunk.predict(&data.table.multitask_rows));
            let width = rewards.len();
            let accuracies: Vec<f64> = rewards
                .iter()
                .enumerate()
                .filter_map(|(h, reward)| {
                    let learned: Vec<f32> = scores.iter().skip(h).step_by(width).copied().collect();
                    let truth: Vec<f64> = (0..data.table.len()).map(|s| data.table.reward_value(reward, s)).collect();
                    reward_accuracy(&learned, &truth, &eval_pairs)
                })
                .collect();
            if !accuracies.is_empty() {
                let mean = accuracies.iter().sum::<f64>() / accuracies.len() as f64;
                out.push(point(Representation::Baseline(b), m, mean));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sweep_is_seeded_and_its_calibrated_curves_are_the_experiments() {
        let config = RepresentationConfig::smoke(Rationality::Perfect, 2);
        let points = run(&config, &|| {}).unwrap();
        let one_thread = run(&RepresentationConfig { threads: 1, ..config.clone() }, &|| {}).unwrap();
        assert_eq!(points, one_thread, "the same on any number of threads");
        // 2 epsilons x (3 features + 2 baselines) x 2 query counts
        assert_eq!(points.len(), 2 * 5 * 2);
        for p in &points {
            match p.representation {
                Representation::CalibratedFeature(_) => assert!(p.value >= 0.0 && p.value < 1.0, "{p:?}"),
                Representation::Baseline(_) => assert!((0.0..=1.0).contains(&p.value), "{p:?}"),
            }
        }
        // at the experiment's epsilon, a calibrated feature's points are the experiment's curve
        let human = SimulatedHuman { rationality: Rationality::Perfect, epsilon: SimulatedHuman::EPSILON };
        let experiment =
            ExperimentConfig { seeds: vec![0], curve_m: config.m.clone(), ..ExperimentConfig::smoke(human, 2) };
        let curves = crate::experiment::run(&experiment, &|| {}).unwrap().curves;
        for c in curves {
            let p = points
                .iter()
                .find(|p| {
                    p.epsilon == SimulatedHuman::EPSILON
                        && p.m == c.m
                        && p.representation == Representation::CalibratedFeature(c.feature)
                })
                .unwrap();
            assert_eq!(p.value, c.mse, "{} at M = {}", c.feature.name(), c.m);
        }
        // a finer threshold answers fewer pairs "equal", so the features learn from other answers
        let calibrated = |epsilon: f64| -> Vec<f64> {
            let of = |p: &&RepresentationPoint| matches!(p.representation, Representation::CalibratedFeature(_));
            points.iter().filter(of).filter(|p| p.epsilon == epsilon).map(|p| p.value).collect()
        };
        assert_eq!(calibrated(0.01).len(), 6);
        assert_ne!(calibrated(0.01), calibrated(0.0001));
    }
}
