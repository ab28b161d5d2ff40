//! The paper's simulated experiments (Section 4): representation learning with calibrated
//! features or the multi-task baselines, then reward learning on top, scored against ground truth.
//!
//! One job is one (environment, seed): it samples the state set, trains the three calibrated
//! features once (Exp. 2 composes the same three, as the paper does), and for each calibrated
//! feature set (each single feature: Exp. 1; all three: Exp. 2) pre-trains the baselines and
//! learns the ten test rewards at every `M_REW` with every method, frozen and fine-tuned. Jobs run
//! on a thread pool; every random draw derives from (seed, purpose), so results do not depend
//! on the number of threads.

use crate::baselines::{self, Baseline, EMBEDDING};
use crate::calibrated::{CalibratedFeature, InputSpace};
use crate::dataset::{Dataset, StateTable};
use crate::metrics::{induced_trajectory_reward, mse, reward_accuracy};
use crate::nn::Mlp;
use crate::preference::{Pair, TrainConfig, train};
use crate::reward::{self, CalibratedRepresentation, FineTunedCalibrated};
use crate::sweep::{Sweep, within};
use attune_sim::{
    BaseFeature, Environment, GroundTruthReward, SamplingError, SimulatedHuman, TrajectoryOptions, TrajectorySet,
    trajectory_sets,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A representation learning method; written (in results and by serde) as its [`Method::label`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Method {
    /// Calibrated features (ours).
    Calibrated,
    /// A multi-task baseline.
    Baseline(Baseline),
}

impl Method {
    /// The label used in results and plots.
    pub fn label(self) -> String {
        match self {
            Method::Calibrated => "Calibrated Features".into(),
            Method::Baseline(Baseline::JointPref(n)) => format!("JointPref ({n})"),
            Method::Baseline(Baseline::SinglePref) => "SinglePref".into(),
            Method::Baseline(Baseline::RandomInit) => "RandomInit".into(),
        }
    }

    /// The variant the paper reports: calibrated features frozen, the baselines fine-tuned.
    pub fn reported_variant(self) -> Variant {
        match self {
            Method::Calibrated => Variant::Frozen,
            Method::Baseline(_) => Variant::FineTuned,
        }
    }

    /// Every method of the paper.
    pub fn all() -> Vec<Method> {
        vec![
            Method::Calibrated,
            Method::Baseline(Baseline::JointPref(10)),
            Method::Baseline(Baseline::JointPref(25)),
            Method::Baseline(Baseline::JointPref(50)),
            Method::Baseline(Baseline::SinglePref),
            Method::Baseline(Baseline::RandomInit),
        ]
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.label())
    }
}

impl From<Method> for String {
    fn from(m: Method) -> String {
        m.label()
    }
}

/// A label that is no [`Method::label`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a method (Calibrated Features, JointPref (N), SinglePref, RandomInit)")]
pub struct UnknownMethod(pub String);

impl std::str::FromStr for Method {
    type Err = UnknownMethod;
    fn from_str(s: &str) -> Result<Method, UnknownMethod> {
        let unknown = || UnknownMethod(s.to_string());
        match s {
            "Calibrated Features" => Ok(Method::Calibrated),
            "SinglePref" => Ok(Method::Baseline(Baseline::SinglePref)),
            "RandomInit" => Ok(Method::Baseline(Baseline::RandomInit)),
            _ => {
                let n = s.strip_prefix("JointPref (").and_then(|r| r.strip_suffix(')')).ok_or_else(unknown)?;
                Ok(Method::Baseline(Baseline::JointPref(n.parse().map_err(|_| unknown())?)))
            }
        }
    }
}

impl TryFrom<String> for Method {
    type Error = UnknownMethod;
    fn try_from(s: String) -> Result<Method, UnknownMethod> {
        s.parse()
    }
}

/// Whether the representation is frozen or fine-tuned during reward learning.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// Only the reward is trained.
    Frozen,
    /// The representation is trained with the reward.
    FineTuned,
}

impl Variant {
    /// Label for results.
    pub fn label(self) -> &'static str {
        match self {
            Variant::Frozen => "frozen",
            Variant::FineTuned => "fine-tuned",
        }
    }
}

impl std::fmt::Display for Variant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// What a result row measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// The share of test pairs the learned reward orders as the true one (Exp. 1 and 2).
    RewardAccuracy,
    /// The true reward of the trajectory the learned reward ranks best, normalised within the
    /// trajectory set (1 = the best trajectory).
    TrajectoryReward,
}

impl Metric {
    /// The name in results.
    pub fn name(self) -> &'static str {
        match self {
            Metric::RewardAccuracy => "reward_accuracy",
            Metric::TrajectoryReward => "trajectory_reward",
        }
    }
}

impl std::fmt::Display for Metric {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What to run.
#[derive(Clone, Debug, PartialEq)]
pub struct ExperimentConfig {
    /// Environments.
    pub envs: Vec<Environment>,
    /// Seeds (each gives its own state set, split, queries and initialisations).
    pub seeds: Vec<u64>,
    /// The reward query budgets.
    pub m_rew: Vec<usize>,
    /// Representation queries per calibrated feature / per Exp. 1 baseline.
    pub m_rep: usize,
    /// States per environment.
    pub n_states: usize,
    /// Held-out test rewards per calibrated feature set.
    pub test_rewards: usize,
    /// Test pairs for reward accuracy.
    pub eval_pairs: usize,
    /// The simulated human.
    pub human: SimulatedHuman,
    /// Methods to compare.
    pub methods: Vec<Method>,
    /// Budget at which trajectories are scored.
    pub trajectory_m_rew: usize,
    /// Trajectory sets.
    pub trajectories: TrajectoryOptions,
    /// Query counts of the calibrated-feature learning curves (Appendix C.2).
    pub curve_m: Vec<usize>,
    /// Scale of the baselines' pre-training epochs (1.0 = the paper's 3000).
    pub pretrain_epochs: usize,
    /// Worker threads.
    pub threads: usize,
}

impl ExperimentConfig {
    /// The paper's setting: 3 environments, 6 seeds, M_REW 0..50, all methods.
    pub fn paper(human: SimulatedHuman, threads: usize) -> ExperimentConfig {
        ExperimentConfig {
            envs: Environment::ALL.to_vec(),
            seeds: (0..6).collect(),
            m_rew: vec![0, 5, 10, 20, 30, 50],
            m_rep: 100,
            n_states: 10_000,
            test_rewards: 10,
            eval_pairs: 1000,
            human,
            methods: Method::all(),
            trajectory_m_rew: 10,
            trajectories: TrajectoryOptions::default(),
            curve_m: vec![10, 25, 50, 100, 200, 300],
            pretrain_epochs: TrainConfig::MULTITASK_PRETRAINING.epochs,
            threads,
        }
    }
}

impl ExperimentConfig {
    /// A sweep small enough to run in seconds (one environment, tiny budgets and epochs): a
    /// smoke test of the whole pipeline, and what the tests run. Its numbers mean nothing.
    pub fn smoke(human: SimulatedHuman, threads: usize) -> ExperimentConfig {
        ExperimentConfig {
            envs: vec![Environment::Block],
            seeds: vec![0, 1],
            m_rew: vec![0, 10],
            m_rep: 30,
            n_states: 600,
            test_rewards: 2,
            eval_pairs: 100,
            human,
            methods: vec![
                Method::Calibrated,
                Method::Baseline(Baseline::JointPref(10)),
                Method::Baseline(Baseline::RandomInit),
            ],
            trajectory_m_rew: 10,
            trajectories: TrajectoryOptions {
                contexts: 2,
                pairs_per_context: 2,
                per_set: 10,
                waypoints: 5,
                max_detour_rad: 1.0,
            },
            curve_m: vec![10, 30],
            pretrain_epochs: 50,
            threads,
        }
    }
}

/// A calibrated feature set: one contextually affected feature (Exp. 1) or all three (Exp. 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureSet {
    /// Only this feature is contextually affected.
    Single(usize),
    /// All three are.
    All,
}

impl FeatureSet {
    pub(crate) fn flags(self) -> [bool; 3] {
        match self {
            FeatureSet::Single(i) => std::array::from_fn(|k| k == i),
            FeatureSet::All => [true; 3],
        }
    }
    fn experiment(self) -> u8 {
        match self {
            FeatureSet::Single(_) => 1,
            FeatureSet::All => 2,
        }
    }
    /// Every set of an environment: each feature alone (Exp. 1), then all three (Exp. 2).
    pub const EVERY: [FeatureSet; 4] =
        [FeatureSet::Single(0), FeatureSet::Single(1), FeatureSet::Single(2), FeatureSet::All];

    /// The name in results: the feature's, or `all`.
    pub fn name(self, env: Environment) -> String {
        match self {
            FeatureSet::Single(i) => env.features()[i].name().to_string(),
            FeatureSet::All => "all".into(),
        }
    }
    pub(crate) fn index(self) -> u64 {
        match self {
            FeatureSet::Single(i) => i as u64,
            FeatureSet::All => 3,
        }
    }
}

/// One number of the results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResultRow {
    /// The environment.
    pub env: Environment,
    /// 1 or 2.
    pub experiment: u8,
    /// The contextually affected feature, or all three.
    pub feature_set: FeatureSet,
    /// How the representation was learned.
    pub method: Method,
    /// Frozen or fine-tuned during reward learning.
    pub variant: Variant,
    /// Seed.
    pub seed: u64,
    /// Reward queries.
    pub m_rew: usize,
    /// What `value` measures.
    pub metric: Metric,
    /// Mean over the test rewards.
    pub value: f64,
}

/// One point of a representation-learning curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// The environment.
    pub env: Environment,
    /// The feature learned.
    pub feature: BaseFeature,
    /// Seed.
    pub seed: u64,
    /// Contextual feature queries.
    pub m: usize,
    /// Test-state MSE against the ground truth.
    pub mse: f64,
}

/// Everything a run produced.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ExperimentResults {
    /// Reward accuracy and trajectory rows.
    pub rows: Vec<ResultRow>,
    /// Calibrated-feature learning curves.
    pub curves: Vec<CurvePoint>,
    /// The calibrated features of seed 0 (for pictures), by environment.
    pub features: Vec<CalibratedFeature>,
}

/// A seed for one purpose within a job, so that streams never overlap.
pub(crate) fn derive(seed: u64, env: Environment, purpose: u64, k: u64) -> u64 {
    let e = env as u64;
    // splitmix64 of the packed tuple
    let mut z = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (e << 56) ^ (purpose << 40) ^ k;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

pub(crate) const P_FEATURE_QUERIES: u64 = 1;
pub(crate) const P_FEATURE_INIT: u64 = 2;
pub(crate) const P_TEST_REWARD: u64 = 3;
pub(crate) const P_REWARD_QUERIES: u64 = 4;
pub(crate) const P_EVAL_PAIRS: u64 = 5;
pub(crate) const P_TRAIN_REWARD: u64 = 6;
pub(crate) const P_PRETRAIN_QUERIES: u64 = 7;
pub(crate) const P_PRETRAIN_INIT: u64 = 8;
pub(crate) const P_REWARD_INIT: u64 = 9;
pub(crate) const P_TRAJECTORIES: u64 = 10;
pub(crate) const P_CURVE: u64 = 11;

/// Number of progress units a run reports: one per (job, feature set).
pub fn progress_units(config: &ExperimentConfig) -> usize {
    config.envs.len() * config.seeds.len() * 4
}

/// Why a run could not finish.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// An environment's states could not be sampled.
    #[error(transparent)]
    Sampling(#[from] SamplingError),
    /// The worker threads could not be started.
    #[error(transparent)]
    Threads(#[from] crate::sweep::PoolError),
}

/// The jobs of a run, in the order their results are put together: every environment, and within
/// it every seed. Each is independent and seeded by its own (environment, seed).
pub fn jobs(config: &ExperimentConfig) -> Vec<(Environment, u64)> {
    config.envs.iter().flat_map(|&e| config.seeds.iter().map(move |&s| (e, s))).collect()
}

/// The jobs of shard `index` (0-based) of `count`: every `count`-th job from the `index`-th, so
/// shards of a sweep are about equal in size and their union is the whole run.
pub fn shard(config: &ExperimentConfig, index: usize, count: usize) -> Vec<(Environment, u64)> {
    jobs(config).into_iter().enumerate().filter(|(k, _)| count > 0 && k % count == index).map(|(_, j)| j).collect()
}

/// Runs the experiments on `config.threads` workers; `progress` is called (from the workers)
/// after each unit. Jobs (environment x seed) are independent and seeded, and their results are
/// put together in job order, so the numbers are the same on any number of threads.
pub fn run(config: &ExperimentConfig, progress: &(dyn Fn() + Sync)) -> Result<ExperimentResults, ExperimentError> {
    Ok(ExperimentResults::concat(run_jobs(config, &jobs(config), progress)?))
}

/// Runs the given jobs (all of [`jobs`], or a [`shard`] of them): one result per job, in the
/// order given, each the same on any number of threads and in any shard.
pub fn run_jobs(
    config: &ExperimentConfig,
    jobs: &[(Environment, u64)],
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<ExperimentResults>, ExperimentError> {
    let sweep = Sweep::new("experiment", config.threads.clamp(1, jobs.len().max(1)))?;
    // a job reports its own progress, one unit per feature set (see `progress_units`)
    Ok(sweep.try_run(jobs, |&(env, seed)| run_job(config, env, seed, progress), &|| {})?)
}

impl ExperimentResults {
    /// The results of jobs one after the other, as one run puts them together.
    pub fn concat(parts: impl IntoIterator<Item = ExperimentResults>) -> ExperimentResults {
        let mut all = ExperimentResults::default();
        for r in parts {
            all.rows.extend(r.rows);
            all.curves.extend(r.curves);
            all.features.extend(r.features);
        }
        all
    }
}

/// Learned reward values for a set of states, for every method's model.
enum LearnedReward {
    Linear(Mlp),
    FineTunedCalibrated(Box<[Option<CalibratedFeature>; 3]>, Mlp),
    Head { trunk: Option<Mlp>, head: Mlp },
}

fn evaluate(model: &LearnedReward, table: &StateTable, frozen_rows: &[f32]) -> Vec<f32> {
    match model {
        LearnedReward::Linear(net) => net.predict(frozen_rows),
        LearnedReward::FineTunedCalibrated(features, net) => {
            let rep = CalibratedRepresentation { features: (**features).clone() };
            net.predict(&rep.rows(&table.calibrated_rows, &table.base))
        }
        LearnedReward::Head { trunk: None, head } => head.predict(frozen_rows),
        LearnedReward::Head { trunk: Some(t), head } => head.predict(&t.predict(&table.multitask_rows)),
    }
}

fn run_job(
    config: &ExperimentConfig,
    env: Environment,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<ExperimentResults, SamplingError> {
    use rayon::prelude::*;
    let data = Dataset::new(env, config.n_states, seed, 1)?;
    let eval = Evaluation::new(config, &data, env, seed);
    let job = Job { config, env, seed, data, eval };
    // Every unit below is independent and seeded, and collected in order: the workers of the
    // pool steal them, so no core idles while another finishes a job, and the results are
    // the same on any number of threads.
    let features: Vec<CalibratedFeature> =
        (0..3).into_par_iter().map(|i| job.train_feature(i, config.m_rep, P_FEATURE_QUERIES)).collect();
    let mut out = ExperimentResults { curves: job.learning_curves(), ..ExperimentResults::default() };
    if seed == config.seeds[0] {
        out.features.extend(features.iter().cloned());
    }
    let feature_sets = [FeatureSet::Single(0), FeatureSet::Single(1), FeatureSet::Single(2), FeatureSet::All];
    let per_set: Vec<Vec<ResultRow>> = within(&feature_sets, |&fs| job.feature_set_rows(fs, &features), progress);
    out.rows.extend(per_set.into_iter().flatten());
    Ok(out)
}

/// One job (environment x seed): its data set and the states every method is scored on.
struct Job<'a> {
    config: &'a ExperimentConfig,
    env: Environment,
    seed: u64,
    data: Dataset,
    eval: Evaluation,
}

/// Where a job's learned rewards are scored, shared by every method so that they are compared on
/// the same pairs and trajectories.
struct Evaluation {
    /// The states of the evaluation pairs, sorted: reward accuracy reads a model's values only
    /// there, so the models are evaluated on those (a fifth of the table).
    states: Vec<usize>,
    /// The evaluation pairs, numbered into `states`.
    pairs: Vec<(usize, usize)>,
    /// The data set's table at `states`.
    table: StateTable,
    /// Trajectory sets for the induced-trajectory reward.
    trajectory_sets: Vec<TrajectorySet>,
    /// Every state of every trajectory, in the sets' order.
    trajectory_table: StateTable,
}

impl Evaluation {
    fn new(config: &ExperimentConfig, data: &Dataset, env: Environment, seed: u64) -> Evaluation {
        let test_states = &data.split.test;
        let (states, pairs) = evaluation_pairs(data, config.eval_pairs, seed, env);
        let trajectory_sets =
            trajectory_sets(&data.set, test_states, &config.trajectories, derive(seed, env, P_TRAJECTORIES, 0));
        let traj_states: Vec<attune_sim::State> =
            trajectory_sets.iter().flat_map(|s| s.trajectories.iter().flatten().copied()).collect();
        let trajectory_table = StateTable::new(&data.inputs, &traj_states);
        let table = data.table.subset(&states);
        Evaluation { states, pairs, table, trajectory_sets, trajectory_table }
    }
}

/// The `n` seeded test-state pairs a job's rewards are scored on: the states they use (sorted,
/// each once, so a model is evaluated there only) and the pairs numbered into those states.
pub(crate) fn evaluation_pairs(
    data: &Dataset,
    n: usize,
    seed: u64,
    env: Environment,
) -> (Vec<usize>, Vec<(usize, usize)>) {
    let mut rng = ChaCha8Rng::seed_from_u64(derive(seed, env, P_EVAL_PAIRS, 0));
    let pairs: Vec<(usize, usize)> = (0..n).map(|_| Dataset::draw_pair(&data.split.test, &mut rng)).collect();
    let mut states: Vec<usize> = pairs.iter().flat_map(|&(a, b)| [a, b]).collect();
    states.sort_unstable();
    states.dedup();
    let local = |s: usize| states.binary_search(&s).unwrap_or_default();
    let pairs = pairs.iter().map(|&(a, b)| (local(a), local(b))).collect();
    (states, pairs)
}

/// The test rewards of one feature set and what they are worth at the evaluation states.
struct TestRewards {
    fs: FeatureSet,
    flags: [bool; 3],
    rewards: Vec<GroundTruthReward>,
    /// Per reward, its value at each of [`Evaluation::states`].
    truth_eval: Vec<Vec<f64>>,
    /// Per reward, its value at each trajectory state.
    truth_traj: Vec<Vec<f64>>,
    /// The reward query counts learned from: `m_rew` and the trajectory experiment's.
    m_values: Vec<usize>,
}

/// A method's representation: its features for every state and every trajectory state.
struct Representation {
    all: Vec<f32>,
    trajectories: Vec<f32>,
    width: usize,
    trunk: Option<Mlp>,
    calibrated: Option<CalibratedRepresentation>,
}

impl Job<'_> {
    /// Calibrated feature `i` from `m` queries; `purpose` keeps the draws of the features used
    /// by every feature set apart from those of the learning curves.
    fn train_feature(&self, i: usize, m: usize, purpose: u64) -> CalibratedFeature {
        let (data, env, seed) = (&self.data, self.env, self.seed);
        let mut rng = ChaCha8Rng::seed_from_u64(derive(seed, env, purpose, i as u64));
        let pairs = data.feature_queries(i, m, &self.config.human, &mut rng);
        CalibratedFeature::train(
            data.inputs,
            i,
            &data.table.calibrated_rows[i],
            pairs,
            data.describe(),
            TrainConfig::CALIBRATED_FEATURE,
            derive(seed, env, P_FEATURE_INIT, i as u64),
        )
    }

    /// The learning curves of Appendix C.2: each feature's test error after `curve_m` queries.
    fn learning_curves(&self) -> Vec<CurvePoint> {
        use rayon::prelude::*;
        let test = &self.data.split.test;
        let units: Vec<(usize, usize)> =
            (0..3).flat_map(|i| self.config.curve_m.iter().map(move |&m| (i, m))).collect();
        units
            .par_iter()
            .map(|&(i, m)| {
                let w = InputSpace::CALIBRATED_WIDTH;
                let all = &self.data.table.calibrated_rows[i];
                let rows: Vec<f32> = test.iter().flat_map(|&s| all[s * w..(s + 1) * w].iter().copied()).collect();
                let truth: Vec<f64> = test.iter().map(|&s| self.data.table.ground_truth[s][i]).collect();
                let cf = self.train_feature(i, m, P_CURVE);
                CurvePoint {
                    env: self.env,
                    feature: self.env.features()[i],
                    seed: self.seed,
                    m,
                    mse: mse(&cf.evaluate_rows(&rows), &truth),
                }
            })
            .collect()
    }

    /// Every method's rows for feature set `fs`.
    fn feature_set_rows(&self, fs: FeatureSet, features: &[CalibratedFeature]) -> Vec<ResultRow> {
        use rayon::prelude::*;
        let (config, env, seed) = (self.config, self.env, self.seed);
        let flags = fs.flags();
        let rewards: Vec<GroundTruthReward> = (0..config.test_rewards)
            .map(|k| {
                GroundTruthReward::sample(env, flags, derive(seed, env, P_TEST_REWARD, fs.index() * 1000 + k as u64))
            })
            .collect();
        let truth_eval = rewards
            .iter()
            .map(|r| self.eval.states.iter().map(|&i| self.data.table.reward_value(r, i)).collect())
            .collect();
        let traj = &self.eval.trajectory_table;
        let truth_traj = rewards.iter().map(|r| (0..traj.len()).map(|i| traj.reward_value(r, i)).collect()).collect();
        let mut m_values = config.m_rew.clone();
        if !m_values.contains(&config.trajectory_m_rew) {
            m_values.push(config.trajectory_m_rew);
        }
        let test = TestRewards { fs, flags, rewards, truth_eval, truth_traj, m_values };
        let per_method: Vec<Vec<ResultRow>> =
            config.methods.par_iter().map(|&method| self.method_rows(&test, method, features)).collect();
        per_method.into_iter().flatten().collect()
    }

    /// The reward queries answered for test reward `k`: as many as the largest count learned from.
    fn reward_queries(&self, test: &TestRewards, k: usize, skip_equal: bool) -> Vec<Pair> {
        let config = self.config;
        let max_m = config.m_rew.iter().copied().max().unwrap_or(0).max(config.trajectory_m_rew);
        let unit = test.fs.index() * 1000 + k as u64 + if skip_equal { 500 } else { 0 };
        let mut rng = ChaCha8Rng::seed_from_u64(derive(self.seed, self.env, P_REWARD_QUERIES, unit));
        self.data.reward_queries(&test.rewards[k], max_m, skip_equal, 0, &config.human, &mut rng)
    }

    /// Method `method`'s representation for a feature set: the calibrated features it names, or
    /// a baseline's pre-trained trunk.
    fn representation(&self, test: &TestRewards, method: Method, features: &[CalibratedFeature]) -> Representation {
        let (data, traj) = (&self.data, &self.eval.trajectory_table);
        match method {
            Method::Calibrated => {
                let rep = CalibratedRepresentation {
                    features: std::array::from_fn(|i| test.flags[i].then(|| features[i].clone())),
                };
                Representation {
                    all: rep.rows(&data.table.calibrated_rows, &data.table.base),
                    trajectories: rep.rows(&traj.calibrated_rows, &traj.base),
                    width: 3,
                    trunk: None,
                    calibrated: Some(rep),
                }
            }
            Method::Baseline(b) => {
                let fs = test.fs;
                let m_rep = if fs == FeatureSet::All { 3 * self.config.m_rep } else { self.config.m_rep };
                let t = pretrain(data, b, fs, test.flags, m_rep, self.config, self.seed, self.env).0;
                Representation {
                    all: t.predict(&data.table.multitask_rows),
                    trajectories: t.predict(&traj.multitask_rows),
                    width: EMBEDDING,
                    trunk: Some(t),
                    calibrated: None,
                }
            }
        }
    }

    /// One method's rows for a feature set: reward accuracy at each `m_rew` and the induced
    /// trajectory reward, frozen and fine-tuned, each averaged over the test rewards.
    fn method_rows(&self, test: &TestRewards, method: Method, features: &[CalibratedFeature]) -> Vec<ResultRow> {
        let config = self.config;
        let rep = self.representation(test, method, features);
        let frozen_eval = crate::dataset::rows_of(&rep.all, rep.width, &self.eval.states);
        let mut rows = Vec::new();
        for variant in [Variant::Frozen, Variant::FineTuned] {
            let mut acc_sum = vec![0.0; test.m_values.len()];
            let mut acc_n = vec![0usize; test.m_values.len()];
            let (mut traj_sum, mut traj_n) = (0.0, 0usize);
            for k in 0..config.test_rewards {
                let all_queries = self.reward_queries(test, k, method == Method::Calibrated);
                for (mi, &m) in test.m_values.iter().enumerate() {
                    let pairs = &all_queries[..m.min(all_queries.len())];
                    let init = derive(self.seed, self.env, P_REWARD_INIT, test.fs.index() * 1000 + k as u64);
                    let model = learn_reward(
                        method,
                        variant,
                        pairs,
                        init,
                        &rep.all,
                        rep.width,
                        rep.trunk.as_ref(),
                        rep.calibrated.as_ref(),
                        &self.data,
                    );
                    if config.m_rew.contains(&m) {
                        let pred = evaluate(&model, &self.eval.table, &frozen_eval);
                        if let Some(a) = reward_accuracy(&pred, &test.truth_eval[k], &self.eval.pairs) {
                            acc_sum[mi] += a;
                            acc_n[mi] += 1;
                        }
                    }
                    if m == config.trajectory_m_rew && !self.eval.trajectory_sets.is_empty() {
                        let pred = evaluate(&model, &self.eval.trajectory_table, &rep.trajectories);
                        for v in self.induced_trajectory_rewards(&pred, &test.truth_traj[k]) {
                            traj_sum += v;
                            traj_n += 1;
                        }
                    }
                }
            }
            let row = |m: usize, metric: Metric, value: f64| ResultRow {
                env: self.env,
                experiment: test.fs.experiment(),
                feature_set: test.fs,
                method,
                variant,
                seed: self.seed,
                m_rew: m,
                metric,
                value,
            };
            for (mi, &m) in test.m_values.iter().enumerate() {
                if acc_n[mi] > 0 {
                    rows.push(row(m, Metric::RewardAccuracy, acc_sum[mi] / acc_n[mi] as f64));
                }
            }
            if traj_n > 0 {
                rows.push(row(config.trajectory_m_rew, Metric::TrajectoryReward, traj_sum / traj_n as f64));
            }
        }
        rows
    }

    /// Per trajectory set, the induced trajectory reward of learned values `pred` against the
    /// true `truth` (both per trajectory state); sets where it is undefined are left out.
    fn induced_trajectory_rewards(&self, pred: &[f32], truth: &[f64]) -> Vec<f64> {
        let mut offset = 0;
        let mut out = Vec::new();
        for set in &self.eval.trajectory_sets {
            let mut learned = Vec::new();
            let mut true_sums = Vec::new();
            for t in &set.trajectories {
                let n = t.len();
                learned.push(pred[offset..offset + n].iter().map(|&v| v as f64).sum::<f64>());
                true_sums.push(truth[offset..offset + n].iter().sum::<f64>());
                offset += n;
            }
            out.extend(induced_trajectory_reward(&learned, &true_sums));
        }
        out
    }
}

/// Pre-trains baseline `b` for feature set `fs` on `m_rep` queries: the trunk, and (unless
/// RandomInit, which has none) the training heads with the training rewards they learned from.
#[allow(clippy::too_many_arguments)]
pub(crate) fn pretrain(
    data: &Dataset,
    b: Baseline,
    fs: FeatureSet,
    flags: [bool; 3],
    m_rep: usize,
    config: &ExperimentConfig,
    seed: u64,
    env: Environment,
) -> (Mlp, Option<(Mlp, Vec<GroundTruthReward>)>) {
    let queries = |reward: &GroundTruthReward, m: usize, head: u16, rng: &mut ChaCha8Rng| {
        data.reward_queries(reward, m, false, head, &config.human, rng)
    };
    let pretraining = Pretraining { b, fs_index: fs.index(), flags, m_rep, epochs: config.pretrain_epochs, seed, env };
    pretraining.run(&data.table.multitask_rows, queries)
}

/// What one baseline's pre-training is: which baseline, for which feature set, on how many
/// queries, seeded how. The robustness experiments pre-train on other inputs and answers with
/// the same draws, so that a scenario differs from the paper's only where it says.
pub(crate) struct Pretraining {
    pub(crate) b: Baseline,
    pub(crate) fs_index: u64,
    pub(crate) flags: [bool; 3],
    pub(crate) m_rep: usize,
    pub(crate) epochs: usize,
    pub(crate) seed: u64,
    pub(crate) env: Environment,
}

impl Pretraining {
    /// Pre-trains over multi-task input `rows`; `queries(reward, m, head, rng)` answers `m`
    /// reward queries for a training reward, tagged with its head.
    pub(crate) fn run(
        &self,
        rows: &[f32],
        mut queries: impl FnMut(&GroundTruthReward, usize, u16, &mut ChaCha8Rng) -> Vec<Pair>,
    ) -> (Mlp, Option<(Mlp, Vec<GroundTruthReward>)>) {
        let Pretraining { b, fs_index, flags, m_rep, epochs, seed, env } = *self;
        let init = derive(seed, env, P_PRETRAIN_INIT, fs_index * 100 + b.heads() as u64);
        let heads = b.heads();
        if heads == 0 {
            return (baselines::trunk(init), None);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(derive(seed, env, P_PRETRAIN_QUERIES, fs_index * 100 + heads as u64));
        let per_head = (m_rep / heads as usize).max(1);
        let mut pairs = Vec::new();
        let mut rewards = Vec::new();
        for h in 0..heads {
            let reward = if b == Baseline::SinglePref {
                GroundTruthReward { env, weights: [1.0; 3], calibrated: flags, seed: 0 }
            } else {
                GroundTruthReward::sample(
                    env,
                    flags,
                    derive(seed, env, P_TRAIN_REWARD, fs_index * 100 + h as u64) ^ rng.random::<u64>(),
                )
            };
            pairs.extend(queries(&reward, per_head, h, &mut rng));
            rewards.push(reward);
        }
        let cfg = TrainConfig { epochs, ..TrainConfig::MULTITASK_PRETRAINING };
        let p = baselines::pretrain(rows, heads, &pairs, &cfg, init);
        (p.trunk, Some((p.heads, rewards)))
    }
}

#[allow(clippy::too_many_arguments)]
fn learn_reward(
    method: Method,
    variant: Variant,
    pairs: &[Pair],
    init: u64,
    frozen_all: &[f32],
    width: usize,
    trunk: Option<&Mlp>,
    rep: Option<&CalibratedRepresentation>,
    data: &Dataset,
) -> LearnedReward {
    match (method, variant) {
        (Method::Calibrated, Variant::Frozen) => {
            LearnedReward::Linear(reward::train_linear_reward(frozen_all, pairs, &TrainConfig::CALIBRATED_REWARD, init))
        }
        (Method::Calibrated, Variant::FineTuned) => {
            let cfg = TrainConfig::CALIBRATED_REWARD;
            let rep = rep.cloned().unwrap_or(CalibratedRepresentation { features: [None, None, None] });
            let mut scorer = FineTunedCalibrated::new(&rep, &data.table.calibrated_rows, &data.table.base, &cfg, init);
            train(&mut scorer, pairs, &cfg, init);
            LearnedReward::FineTunedCalibrated(Box::new(scorer.features), scorer.reward)
        }
        (Method::Baseline(b), v) => {
            let cfg =
                if b == Baseline::RandomInit { TrainConfig::RANDOM_INIT_REWARD } else { TrainConfig::MULTITASK_REWARD };
            match (v, trunk) {
                (Variant::Frozen, _) | (_, None) => LearnedReward::Head {
                    trunk: None,
                    head: reward::train_head_frozen(frozen_all, width, pairs, &cfg, init),
                },
                (Variant::FineTuned, Some(t)) => {
                    let (t, head) = reward::train_head_finetuned(t, &data.table.multitask_rows, pairs, &cfg, init);
                    LearnedReward::Head { trunk: Some(t), head }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> ExperimentConfig {
        ExperimentConfig::smoke(SimulatedHuman::default(), 2)
    }

    #[test]
    fn the_runner_is_deterministic_under_a_seed_and_covers_every_cell() {
        let config = tiny();
        let a = run(&config, &|| {}).unwrap();
        let b = run(&ExperimentConfig { threads: 1, ..config.clone() }, &|| {}).unwrap();
        assert_eq!(a.rows, b.rows, "same seeds, same numbers, whatever the threads");
        assert_eq!(a.curves, b.curves);
        // 2 seeds x 4 feature sets x 3 methods x 2 variants x (2 accuracy budgets + 1 trajectory)
        assert_eq!(a.rows.len(), 2 * 4 * 3 * 2 * 3);
        for r in &a.rows {
            assert!((0.0..=1.0).contains(&r.value), "{r:?}");
        }
        assert_eq!(a.curves.len(), 2 * 3 * 2);
        assert_eq!(a.features.len(), 3);
    }

    #[test]
    fn shards_cover_every_job_once_and_put_together_give_the_whole_run() {
        let config = tiny();
        let whole = run(&config, &|| {}).unwrap();
        let count = 2;
        let mut parts: Vec<((Environment, u64), ExperimentResults)> = Vec::new();
        for index in 0..count {
            let jobs = shard(&config, index, count);
            let results = run_jobs(&config, &jobs, &|| {}).unwrap();
            parts.extend(jobs.into_iter().zip(results));
        }
        assert_eq!(parts.len(), jobs(&config).len(), "every job in exactly one shard");
        let order = jobs(&config);
        parts.sort_by_key(|(job, _)| order.iter().position(|j| j == job));
        assert_eq!(ExperimentResults::concat(parts.into_iter().map(|(_, r)| r)), whole);
    }

    #[test]
    fn every_method_reads_back_from_its_label() {
        for m in Method::all() {
            assert_eq!(m.label().parse::<Method>(), Ok(m));
            assert_eq!(serde_json::to_string(&m).unwrap(), format!("\"{}\"", m.label()));
        }
        assert!("JointPref (x)".parse::<Method>().is_err());
        assert!("Calibrated".parse::<Method>().is_err());
        assert_eq!(serde_json::to_string(&Variant::FineTuned).unwrap(), "\"fine-tuned\"");
        assert_eq!(
            serde_json::to_string(&Metric::TrajectoryReward).unwrap(),
            format!("\"{}\"", Metric::TrajectoryReward)
        );
    }
}
