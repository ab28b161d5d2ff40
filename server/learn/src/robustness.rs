//! Experiments that test calibrated features where they are not right by construction, and the
//! comparisons the paper leaves out.
//!
//! The paper's simulation is kind to the method: every test reward is linear in the ground-truth
//! calibrated features, each feature is reshaped by one context element that the state holds, and
//! one consistent human answers both the feature and the reward queries. Each [`Scenario`] breaks
//! one of those assumptions and leaves everything else as the paper has it, so that two
//! scenarios' rows differ only in what the scenario names: the same states, split, test-reward
//! weights, query pairs and initialisations (all drawn from the streams of
//! [`crate::experiment`], Exp. 2's feature set), the same arms.
//!
//! Every scenario runs the paper's Exp. 2 setting (all three features contextually affected, a
//! calibrated feature per feature from `M_REP` queries, the baselines pre-trained on `3 M_REP`)
//! and scores reward accuracy on held-out pairs against the scenario's own truth. The
//! [`Scenario::Paper`] scenario adds the comparisons a careful reviewer asks for ([`Arm`]) and the
//! longer reward-query grid.

use crate::baselines::{self, Baseline};
use crate::calibrated::CalibratedFeature;
use crate::dataset::{Dataset, rows_of};
use crate::experiment::{
    ExperimentError, P_FEATURE_INIT, P_FEATURE_QUERIES, P_REWARD_INIT, P_REWARD_QUERIES, P_TEST_REWARD, Pretraining,
    derive,
};
use crate::metrics::reward_accuracy;
use crate::nn::Mlp;
use crate::preference::{Pair, TrainConfig, train};
use crate::reward::{self, CalibratedRepresentation, FineTunedCalibrated};
use crate::sweep::{Sweep, within};
use attune_sim::{Answer, Environment, GroundTruthReward, SimulatedHuman, State};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Seeds of the disagreement draws: which reward answers a disagreeing human gives by another
/// reward. A stream of its own, so the query pairs stay those of every other scenario.
const P_DISAGREE: u64 = 12;
/// The feature set index Exp. 2 draws its streams with (see `FeatureSet::All`).
const ALL: u64 = 3;
/// Where the state keeps its two context values (heat, then the held object's element).
const CONTEXT_COLUMNS: std::ops::Range<usize> = 21..23;
/// The value a threshold reward's feature has to exceed to count.
pub const THRESHOLD: f64 = 0.5;

/// One assumption of the paper's simulation, kept or broken.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Scenario {
    /// The paper's simulation, with the extra comparisons and the longer grid.
    Paper,
    /// The true reward weighs products of calibrated features, `sum_k w_k f_k f_(k+1)`, which no
    /// linear reward over them can represent.
    ProductReward,
    /// The true reward counts the features above [`THRESHOLD`]: `sum_k w_k [f_k > 0.5]`.
    ThresholdReward,
    /// Each feature is reshaped by the other context element than the one the study names (the
    /// stove distance by the object's weight, fullness or sharpness; the others by the heat). The
    /// models see the whole state, so nothing in the method depends on the name: this checks it.
    MisnamedContext,
    /// The context values are missing from every model's inputs (the state's two context columns
    /// are zero for every model), while the human still answers by them.
    MissingContext,
    /// Each feature is reshaped by the product of both context elements (heat x the object's
    /// element), an interaction no single element shows.
    InteractingContexts,
    /// In this share (percent) of reward queries, feature queries included never, the human
    /// answers by the same weights over the base features: their reward answers ignore the
    /// context their feature answers taught.
    Disagreeing {
        /// Share of reward answers given by the uncalibrated reward, in percent.
        percent: u8,
    },
}

impl Scenario {
    /// Every scenario the standard sweep runs, in the order the results list them.
    pub const ALL: [Scenario; 8] = [
        Scenario::Paper,
        Scenario::ProductReward,
        Scenario::ThresholdReward,
        Scenario::MisnamedContext,
        Scenario::MissingContext,
        Scenario::InteractingContexts,
        Scenario::Disagreeing { percent: 25 },
        Scenario::Disagreeing { percent: 50 },
    ];

    /// The name in results and on the command line.
    pub fn name(self) -> String {
        match self {
            Scenario::Paper => "paper".into(),
            Scenario::ProductReward => "product".into(),
            Scenario::ThresholdReward => "threshold".into(),
            Scenario::MisnamedContext => "misnamed".into(),
            Scenario::MissingContext => "missing".into(),
            Scenario::InteractingContexts => "interacting".into(),
            Scenario::Disagreeing { percent } => format!("disagree-{percent}"),
        }
    }

    /// The arms compared in this scenario: every scenario compares calibrated features with the
    /// baselines, the base features and the ground-truth features; the paper's also with the
    /// fine-tuned variant at the feature learning rate and the budget-matched reward-only learner.
    pub fn arms(self, baselines: &[Baseline]) -> Vec<Arm> {
        let mut arms = vec![Arm::Calibrated, Arm::BaseFeatures, Arm::GroundTruthFeatures];
        arms.extend(baselines.iter().map(|&b| Arm::Baseline(b)));
        if self == Scenario::Paper {
            arms.extend([Arm::CalibratedFineTuned, Arm::RewardOnly]);
        }
        arms
    }

    fn reward_form(self) -> RewardForm {
        match self {
            Scenario::ProductReward => RewardForm::Product,
            Scenario::ThresholdReward => RewardForm::Threshold,
            _ => RewardForm::Linear,
        }
    }

    /// The share of reward answers the human gives by the uncalibrated reward.
    fn disagreement(self) -> f64 {
        match self {
            Scenario::Disagreeing { percent } => f64::from(percent) / 100.0,
            _ => 0.0,
        }
    }

    /// The scenario's ground-truth calibrated features of a state: the paper's, or reshaped by
    /// another context value.
    fn ground_truth(self, data: &Dataset, s: &State) -> [f64; 3] {
        let norm = &data.inputs.normalization;
        let env = data.env();
        let context = |g: attune_sim::GroundTruthFeature| env.context_index(g.context()).unwrap_or(0);
        match self {
            Scenario::MisnamedContext | Scenario::InteractingContexts => {
                let phi = norm.normalized(s);
                let gts = env.ground_truth();
                std::array::from_fn(|i| {
                    let own = context(gts[i]);
                    let c = match self {
                        Scenario::MisnamedContext => s.context[1 - own] as f64,
                        _ => s.context[0] as f64 * s.context[1] as f64,
                    };
                    gts[i].value(phi[i], c)
                })
            }
            _ => norm.ground_truth(s),
        }
    }
}

impl std::fmt::Display for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

impl From<Scenario> for String {
    fn from(s: Scenario) -> String {
        s.name()
    }
}

/// A name that is no [`Scenario::name`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "`{0}` is not a scenario (paper, product, threshold, misnamed, missing, interacting, disagree-P with P in 1..=100)"
)]
pub struct UnknownScenario(pub String);

impl std::str::FromStr for Scenario {
    type Err = UnknownScenario;
    fn from_str(s: &str) -> Result<Scenario, UnknownScenario> {
        let unknown = || UnknownScenario(s.to_string());
        Ok(match s {
            "paper" => Scenario::Paper,
            "product" => Scenario::ProductReward,
            "threshold" => Scenario::ThresholdReward,
            "misnamed" => Scenario::MisnamedContext,
            "missing" => Scenario::MissingContext,
            "interacting" => Scenario::InteractingContexts,
            _ => {
                let percent: u8 = s.strip_prefix("disagree-").ok_or_else(unknown)?.parse().map_err(|_| unknown())?;
                if !(1..=100).contains(&percent) {
                    return Err(unknown());
                }
                Scenario::Disagreeing { percent }
            }
        })
    }
}

impl TryFrom<String> for Scenario {
    type Error = UnknownScenario;
    fn try_from(s: String) -> Result<Scenario, UnknownScenario> {
        s.parse()
    }
}

/// How a true reward combines its weights and the calibrated features.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RewardForm {
    Linear,
    Product,
    Threshold,
}

impl RewardForm {
    fn value(self, w: &[f64; 3], f: &[f64; 3]) -> f64 {
        (0..3)
            .map(|k| {
                w[k] * match self {
                    RewardForm::Linear => f[k],
                    RewardForm::Product => f[k] * f[(k + 1) % 3],
                    RewardForm::Threshold => f64::from(u8::from(f[k] > THRESHOLD)),
                }
            })
            .sum()
    }
}

/// What learns the reward in a scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Arm {
    /// Calibrated features, frozen, a linear reward over them (the paper's method).
    Calibrated,
    /// Calibrated features fine-tuned with the linear reward at the features' own learning rate
    /// (1e-3), instead of the reward's (1e-2) that the main sweep uses.
    CalibratedFineTuned,
    /// A linear reward over the normalised base features, no calibration: what calibration adds.
    BaseFeatures,
    /// A linear reward over the scenario's ground-truth calibrated features: the upper bound of a
    /// linear reward over perfect calibrated features.
    GroundTruthFeatures,
    /// A multi-task baseline, fine-tuned (the paper's reported variant).
    Baseline(Baseline),
    /// RandomInit's network given every answer as a reward answer: `3 M_REP + M_REW` reward
    /// queries, the same number of answers the calibrated arm had in all (at the robustness
    /// budgets `m_rew`, not the paper scenario's longer grid).
    RewardOnly,
}

impl Arm {
    /// The label in results and plots; the baselines' are [`crate::experiment::Method`]'s.
    pub fn label(self) -> String {
        match self {
            Arm::Calibrated => "Calibrated Features".into(),
            Arm::CalibratedFineTuned => "Calibrated Features, fine-tuned at 1e-3".into(),
            Arm::BaseFeatures => "Base features".into(),
            Arm::GroundTruthFeatures => "Ground-truth features".into(),
            Arm::Baseline(b) => crate::experiment::Method::Baseline(b).label(),
            Arm::RewardOnly => "Reward only (3 M_REP + M_REW)".into(),
        }
    }

    /// Whether it is one of the paper's baselines (the best baseline is the best of these).
    pub fn is_baseline(self) -> bool {
        matches!(self, Arm::Baseline(_))
    }

    /// Whether its reward is linear over three features: those answers skip equal answers, as
    /// the main sweep's calibrated rewards do.
    fn linear(self) -> bool {
        matches!(self, Arm::Calibrated | Arm::CalibratedFineTuned | Arm::BaseFeatures | Arm::GroundTruthFeatures)
    }
}

impl std::fmt::Display for Arm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.label())
    }
}

impl From<Arm> for String {
    fn from(a: Arm) -> String {
        a.label()
    }
}

/// A label that is no [`Arm::label`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not an arm of the robustness experiments")]
pub struct UnknownArm(pub String);

impl TryFrom<String> for Arm {
    type Error = UnknownArm;
    fn try_from(s: String) -> Result<Arm, UnknownArm> {
        [Arm::Calibrated, Arm::CalibratedFineTuned, Arm::BaseFeatures, Arm::GroundTruthFeatures, Arm::RewardOnly]
            .into_iter()
            .find(|a| a.label() == s)
            .map(Ok)
            .unwrap_or_else(|| match s.parse::<crate::experiment::Method>() {
                Ok(crate::experiment::Method::Baseline(b)) => Ok(Arm::Baseline(b)),
                _ => Err(UnknownArm(s)),
            })
    }
}

/// What to run.
#[derive(Clone, Debug, PartialEq)]
pub struct RobustnessConfig {
    /// Environments.
    pub envs: Vec<Environment>,
    /// Seeds (each its own state set, split, queries and initialisations).
    pub seeds: Vec<u64>,
    /// Scenarios.
    pub scenarios: Vec<Scenario>,
    /// Reward query budgets of every scenario but the paper's.
    pub m_rew: Vec<usize>,
    /// Reward query budgets of [`Scenario::Paper`].
    pub paper_m_rew: Vec<usize>,
    /// Contextual feature queries per calibrated feature.
    pub m_rep: usize,
    /// States per environment.
    pub n_states: usize,
    /// Test rewards per (environment, seed, scenario).
    pub test_rewards: usize,
    /// Test pairs for reward accuracy.
    pub eval_pairs: usize,
    /// The simulated human.
    pub human: SimulatedHuman,
    /// The baselines.
    pub baselines: Vec<Baseline>,
    /// Pre-training epochs of the baselines.
    pub pretrain_epochs: usize,
    /// Worker threads.
    pub threads: usize,
}

impl RobustnessConfig {
    /// The sweep docs/robustness.md reports: the paper's sizes, every scenario, `M_REW` 5, 10, 50
    /// and, in the paper's scenario, up to 200.
    pub fn standard(human: SimulatedHuman, threads: usize) -> RobustnessConfig {
        RobustnessConfig {
            envs: Environment::ALL.to_vec(),
            seeds: (0..6).collect(),
            scenarios: Scenario::ALL.to_vec(),
            m_rew: vec![5, 10, 50],
            paper_m_rew: vec![5, 10, 20, 50, 100, 200],
            m_rep: 100,
            n_states: 10_000,
            test_rewards: 10,
            eval_pairs: 1000,
            human,
            baselines: vec![
                Baseline::JointPref(10),
                Baseline::JointPref(25),
                Baseline::JointPref(50),
                Baseline::SinglePref,
                Baseline::RandomInit,
            ],
            pretrain_epochs: TrainConfig::MULTITASK_PRETRAINING.epochs,
            threads,
        }
    }

    /// Seconds instead of minutes: one environment, tiny sizes. Its numbers mean nothing.
    pub fn smoke(human: SimulatedHuman, threads: usize) -> RobustnessConfig {
        RobustnessConfig {
            envs: vec![Environment::Block],
            seeds: vec![0, 1],
            m_rew: vec![5, 10],
            paper_m_rew: vec![5, 20],
            m_rep: 20,
            n_states: 400,
            test_rewards: 2,
            eval_pairs: 100,
            baselines: vec![Baseline::JointPref(10), Baseline::RandomInit],
            pretrain_epochs: 30,
            ..RobustnessConfig::standard(human, threads)
        }
    }

    fn grid(&self, scenario: Scenario) -> &[usize] {
        if scenario == Scenario::Paper { &self.paper_m_rew } else { &self.m_rew }
    }
}

/// One number of the results: an arm's reward accuracy, averaged over the test rewards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobustnessRow {
    /// The assumption kept or broken.
    pub scenario: Scenario,
    /// The environment.
    pub env: Environment,
    /// What learned the reward.
    pub arm: Arm,
    /// Seed.
    pub seed: u64,
    /// Reward queries.
    pub m_rew: usize,
    /// The share of test pairs ordered as the scenario's true reward orders them.
    pub reward_accuracy: f64,
}

/// Progress units of a run: one per (environment, seed, scenario).
pub fn progress_units(config: &RobustnessConfig) -> usize {
    config.envs.len() * config.seeds.len() * config.scenarios.len()
}

/// Runs every scenario for every (environment, seed) on `config.threads` workers; the rows come
/// in (environment, seed, scenario) order and are the same on any number of threads.
pub fn run(config: &RobustnessConfig, progress: &(dyn Fn() + Sync)) -> Result<Vec<RobustnessRow>, ExperimentError> {
    let jobs: Vec<(Environment, u64)> =
        config.envs.iter().flat_map(|&e| config.seeds.iter().map(move |&s| (e, s))).collect();
    let sweep = Sweep::new("robustness", config.threads)?;
    // A job's state set is sampled in the job (and dropped with it); its scenarios, the units
    // of progress, are stolen by the pool's workers like the jobs.
    let done = sweep.try_run(
        &jobs,
        |&(env, seed)| {
            let data = Dataset::new(env, config.n_states, seed, 1)?;
            let scenarios = within(&config.scenarios, |&s| World::new(config, &data, seed, s).rows(), progress);
            Ok::<_, attune_sim::SamplingError>(scenarios.into_iter().flatten().collect::<Vec<_>>())
        },
        &|| {},
    )?;
    Ok(done.into_iter().flatten().collect())
}

/// One scenario on one (environment, seed): what the models see, what the human answers by.
struct World<'a> {
    config: &'a RobustnessConfig,
    data: &'a Dataset,
    env: Environment,
    seed: u64,
    scenario: Scenario,
    /// Calibrated-feature inputs of every state, as the scenario lets the models see them.
    calibrated_rows: [Vec<f32>; 3],
    /// Multi-task inputs of every state, likewise.
    multitask_rows: Vec<f32>,
    /// The scenario's ground-truth calibrated features of every state.
    truth: Vec<[f64; 3]>,
    /// The evaluation states (sorted) and pairs numbered into them.
    eval_states: Vec<usize>,
    eval_pairs: Vec<(usize, usize)>,
}

impl<'a> World<'a> {
    fn new(config: &'a RobustnessConfig, data: &'a Dataset, seed: u64, scenario: Scenario) -> World<'a> {
        let env = data.env();
        let mut calibrated_rows = data.table.calibrated_rows.clone();
        let mut multitask_rows = data.table.multitask_rows.clone();
        if scenario == Scenario::MissingContext {
            let (w, mw) = (crate::InputSpace::CALIBRATED_WIDTH, crate::InputSpace::MULTITASK_WIDTH);
            for rows in &mut calibrated_rows {
                for row in rows.chunks_exact_mut(w) {
                    row[1 + CONTEXT_COLUMNS.start..1 + CONTEXT_COLUMNS.end].fill(0.0);
                }
            }
            for row in multitask_rows.chunks_exact_mut(mw) {
                row[3 + CONTEXT_COLUMNS.start..3 + CONTEXT_COLUMNS.end].fill(0.0);
            }
        }
        let truth = data.set.states.iter().map(|s| scenario.ground_truth(data, &s.state)).collect();
        let (eval_states, eval_pairs) = crate::experiment::evaluation_pairs(data, config.eval_pairs, seed, env);
        World { config, data, env, seed, scenario, calibrated_rows, multitask_rows, truth, eval_states, eval_pairs }
    }

    /// The value a reward with weights `w` gives state `i`, by the scenario's truth or (for a
    /// disagreeing answer) by the base features.
    fn reward_value(&self, w: &[f64; 3], i: usize, by_base: bool) -> f64 {
        let features = if by_base { &self.data.table.base[i] } else { &self.truth[i] };
        self.scenario.reward_form().value(w, features)
    }

    /// `m` reward queries over training states for `reward`; with `skip_equal`, equal answers
    /// are dropped and another pair asked (at most `20 m`). `disagree` draws which answers the
    /// human gives by the base features.
    fn reward_queries(
        &self,
        reward: &GroundTruthReward,
        m: usize,
        skip_equal: bool,
        head: u16,
        rng: &mut impl Rng,
        disagree: &mut impl Rng,
    ) -> Vec<Pair> {
        let share = self.scenario.disagreement();
        let mut out = Vec::with_capacity(m);
        let mut asked = 0;
        while out.len() < m && asked < 20 * m.max(1) {
            asked += 1;
            let (a, b) = Dataset::draw_pair(&self.data.split.train, rng);
            let by_base = share > 0.0 && disagree.random::<f64>() < share;
            let w = &reward.weights;
            let answer =
                self.config.human.compare(self.reward_value(w, a, by_base), self.reward_value(w, b, by_base), rng);
            if skip_equal && answer == Answer::Equal {
                continue;
            }
            out.push(Pair { first: a as u32, second: b as u32, label: answer.label() as f32, head });
        }
        out
    }

    /// Calibrated feature `i` from `M_REP` queries answered by the scenario's truth.
    fn calibrated_feature(&self, i: usize) -> CalibratedFeature {
        let (env, seed) = (self.env, self.seed);
        let mut rng = ChaCha8Rng::seed_from_u64(derive(seed, env, P_FEATURE_QUERIES, i as u64));
        let pairs = (0..self.config.m_rep)
            .map(|_| {
                let (a, b) = Dataset::draw_pair(&self.data.split.train, &mut rng);
                let answer = self.config.human.compare(self.truth[a][i], self.truth[b][i], &mut rng);
                Pair { first: a as u32, second: b as u32, label: answer.label() as f32, head: 0 }
            })
            .collect();
        CalibratedFeature::train(
            self.data.inputs,
            i,
            &self.calibrated_rows[i],
            pairs,
            self.data.describe(),
            TrainConfig::CALIBRATED_FEATURE,
            derive(seed, env, P_FEATURE_INIT, i as u64),
        )
    }

    fn pretrained_trunk(&self, b: Baseline) -> Mlp {
        let pretraining = Pretraining {
            b,
            fs_index: ALL,
            flags: [true; 3],
            m_rep: 3 * self.config.m_rep,
            epochs: self.config.pretrain_epochs,
            seed: self.seed,
            env: self.env,
        };
        let mut disagree =
            ChaCha8Rng::seed_from_u64(derive(self.seed, self.env, P_DISAGREE, 1 << 20 | b.heads() as u64));
        pretraining
            .run(&self.multitask_rows, |reward, m, head, rng| {
                self.reward_queries(reward, m, false, head, rng, &mut disagree)
            })
            .0
    }

    /// What every arm's reward is trained on (every state) and evaluated at (the eval states).
    fn inputs(&self) -> Inputs {
        let features: [CalibratedFeature; 3] = std::array::from_fn(|i| self.calibrated_feature(i));
        let representation = CalibratedRepresentation { features: features.map(Some) };
        let base = &self.data.table.base;
        let calibrated_all = representation.rows(&self.calibrated_rows, base);
        let eval = &self.eval_states;
        Inputs {
            calibrated_all,
            base_all: base.iter().flatten().map(|&v| v as f32).collect(),
            truth_all: self.truth.iter().flatten().map(|&v| v as f32).collect(),
            eval_calibrated: std::array::from_fn(|i| {
                rows_of(&self.calibrated_rows[i], crate::InputSpace::CALIBRATED_WIDTH, eval)
            }),
            eval_base: eval.iter().map(|&i| base[i]).collect(),
            eval_multitask: rows_of(&self.multitask_rows, crate::InputSpace::MULTITASK_WIDTH, eval),
            representation,
        }
    }

    /// Every arm's rows.
    fn rows(&self) -> Vec<RobustnessRow> {
        let config = self.config;
        let inputs = self.inputs();
        let eval = &self.eval_states;
        let rewards: Vec<GroundTruthReward> = (0..config.test_rewards)
            .map(|k| {
                GroundTruthReward::sample(
                    self.env,
                    [true; 3],
                    derive(self.seed, self.env, P_TEST_REWARD, ALL * 1000 + k as u64),
                )
            })
            .collect();
        let truth_eval: Vec<Vec<f64>> =
            rewards.iter().map(|r| eval.iter().map(|&i| self.reward_value(&r.weights, i, false)).collect()).collect();
        let budget = 3 * config.m_rep;
        let mut out = Vec::new();
        for arm in self.scenario.arms(&config.baselines) {
            // The reward-only learner trains on hundreds of answers at every budget, so it runs
            // at the robustness budgets only, which keeps the sweep within its 15 minutes.
            let grid = if arm == Arm::RewardOnly { &config.m_rew[..] } else { config.grid(self.scenario) };
            let max_m = grid.iter().copied().max().unwrap_or(0);
            let trunk = match arm {
                Arm::Baseline(b) if b != Baseline::RandomInit => Some(self.pretrained_trunk(b)),
                _ => None,
            };
            let mut sums = vec![(0.0, 0usize); grid.len()];
            for (k, reward) in rewards.iter().enumerate() {
                let skip = arm.linear();
                let unit = ALL * 1000 + k as u64 + if skip { 500 } else { 0 };
                let mut rng = ChaCha8Rng::seed_from_u64(derive(self.seed, self.env, P_REWARD_QUERIES, unit));
                let mut disagree = ChaCha8Rng::seed_from_u64(derive(self.seed, self.env, P_DISAGREE, unit));
                let extra = if arm == Arm::RewardOnly { budget } else { 0 };
                let queries = self.reward_queries(reward, max_m + extra, skip, 0, &mut rng, &mut disagree);
                let init = derive(self.seed, self.env, P_REWARD_INIT, ALL * 1000 + k as u64);
                for (mi, &m) in grid.iter().enumerate() {
                    let pairs = &queries[..(m + extra).min(queries.len())];
                    let predicted = self.predict(arm, &inputs, trunk.as_ref(), pairs, init);
                    if let Some(a) = reward_accuracy(&predicted, &truth_eval[k], &self.eval_pairs) {
                        sums[mi].0 += a;
                        sums[mi].1 += 1;
                    }
                }
            }
            for (&m, &(sum, n)) in grid.iter().zip(&sums) {
                if n > 0 {
                    out.push(RobustnessRow {
                        scenario: self.scenario,
                        env: self.env,
                        arm,
                        seed: self.seed,
                        m_rew: m,
                        reward_accuracy: sum / n as f64,
                    });
                }
            }
        }
        out
    }

    /// One arm's reward learned from `pairs`, its values at the eval states.
    fn predict(&self, arm: Arm, inputs: &Inputs, trunk: Option<&Mlp>, pairs: &[Pair], init: u64) -> Vec<f32> {
        match arm {
            Arm::Calibrated | Arm::BaseFeatures | Arm::GroundTruthFeatures => {
                let all = match arm {
                    Arm::Calibrated => &inputs.calibrated_all,
                    Arm::BaseFeatures => &inputs.base_all,
                    _ => &inputs.truth_all,
                };
                let net = reward::train_linear_reward(all, pairs, &TrainConfig::CALIBRATED_REWARD, init);
                net.predict(&rows_of(all, 3, &self.eval_states))
            }
            Arm::CalibratedFineTuned => {
                let cfg = TrainConfig { lr: TrainConfig::CALIBRATED_FEATURE.lr, ..TrainConfig::CALIBRATED_REWARD };
                let base = &self.data.table.base;
                let mut scorer =
                    FineTunedCalibrated::new(&inputs.representation, &self.calibrated_rows, base, &cfg, init);
                train(&mut scorer, pairs, &cfg, init);
                let tuned = CalibratedRepresentation { features: scorer.features.clone() };
                scorer.reward.predict(&tuned.rows(&inputs.eval_calibrated, &inputs.eval_base))
            }
            Arm::Baseline(_) | Arm::RewardOnly => {
                let cfg = if trunk.is_none() { TrainConfig::RANDOM_INIT_REWARD } else { TrainConfig::MULTITASK_REWARD };
                let start = match trunk {
                    Some(t) => t.clone(),
                    None => {
                        baselines::trunk(derive(self.seed, self.env, crate::experiment::P_PRETRAIN_INIT, ALL * 100))
                    }
                };
                let (t, head) = reward::train_head_finetuned(&start, &self.multitask_rows, pairs, &cfg, init);
                head.predict(&t.predict(&inputs.eval_multitask))
            }
        }
    }
}

/// What every arm's reward is trained on and evaluated at, built once for a world.
struct Inputs {
    /// The calibrated features of every state, as a reward's inputs.
    representation: CalibratedRepresentation,
    calibrated_all: Vec<f32>,
    base_all: Vec<f32>,
    truth_all: Vec<f32>,
    /// At the eval states: each calibrated feature's rows, the base features, the multitask rows.
    eval_calibrated: [Vec<f32>; 3],
    eval_base: Vec<[f64; 3]>,
    eval_multitask: Vec<f32>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scenario_and_arm_reads_back_from_its_name() {
        for s in Scenario::ALL {
            assert_eq!(s.name().parse::<Scenario>(), Ok(s));
            assert_eq!(serde_json::to_string(&s).unwrap(), format!("\"{s}\""));
        }
        assert!("disagree-0".parse::<Scenario>().is_err());
        assert!("disagree-101".parse::<Scenario>().is_err());
        assert!("linear".parse::<Scenario>().is_err());
        let config = RobustnessConfig::standard(SimulatedHuman::default(), 1);
        for a in Scenario::Paper.arms(&config.baselines) {
            assert_eq!(Arm::try_from(a.label()), Ok(a));
        }
        assert!(Arm::try_from("Calibrated".to_string()).is_err());
    }

    #[test]
    fn reward_forms_by_hand() {
        let w = [1.0, -0.5, 0.25];
        let f = [0.8, 0.4, 0.6];
        assert!((RewardForm::Linear.value(&w, &f) - (0.8 - 0.2 + 0.15)).abs() < 1e-12);
        // w0 f0 f1 + w1 f1 f2 + w2 f2 f0
        assert!((RewardForm::Product.value(&w, &f) - (0.32 - 0.12 + 0.12)).abs() < 1e-12);
        // 0.8 and 0.6 count, 0.4 does not
        assert!((RewardForm::Threshold.value(&w, &f) - 1.25).abs() < 1e-12);
    }

    #[test]
    fn scenarios_change_only_what_they_name() {
        let data = Dataset::new(Environment::Cup, 300, 2, 1).expect("states");
        let config = RobustnessConfig::smoke(SimulatedHuman::default(), 1);
        let paper = World::new(&config, &data, 2, Scenario::Paper);
        let missing = World::new(&config, &data, 2, Scenario::MissingContext);
        let misnamed = World::new(&config, &data, 2, Scenario::MisnamedContext);
        let interacting = World::new(&config, &data, 2, Scenario::InteractingContexts);
        assert_eq!(paper.truth, missing.truth, "the human still answers by the context");
        assert_eq!(paper.calibrated_rows, data.table.calibrated_rows);
        assert_ne!(paper.truth, misnamed.truth);
        assert_ne!(paper.truth, interacting.truth);
        assert_eq!(paper.eval_pairs, missing.eval_pairs);
        let (w, mw) = (crate::InputSpace::CALIBRATED_WIDTH, crate::InputSpace::MULTITASK_WIDTH);
        let heat = data.set.states.iter().position(|s| s.state.context[0] > 0.0).expect("a hot stove");
        assert!(paper.calibrated_rows[0][heat * w + 1 + 21] > 0.0);
        for f in 0..3 {
            assert_eq!(&missing.calibrated_rows[f][heat * w + 22..heat * w + 24], &[0.0, 0.0]);
            // the rest of the row is the paper's
            assert_eq!(
                missing.calibrated_rows[f][heat * w..heat * w + 22],
                paper.calibrated_rows[f][heat * w..heat * w + 22]
            );
        }
        assert_eq!(&missing.multitask_rows[heat * mw + 24..heat * mw + 26], &[0.0, 0.0]);
        // the stove (heat-reshaped) is read at the object's context when misnamed
        let s = &data.set.states[heat].state;
        let phi = data.inputs.normalization.normalized(s);
        let g = Environment::Cup.ground_truth()[0];
        assert_eq!(misnamed.truth[heat][0], g.value(phi[0], s.context[1] as f64));
        assert_eq!(interacting.truth[heat][0], g.value(phi[0], s.context[0] as f64 * s.context[1] as f64));
    }

    #[test]
    fn a_disagreeing_human_answers_by_the_base_features_in_about_its_share_and_asks_the_same_pairs() {
        let data = Dataset::new(Environment::Block, 400, 5, 1).expect("states");
        let config = RobustnessConfig::smoke(SimulatedHuman::default(), 1);
        let paper = World::new(&config, &data, 5, Scenario::Paper);
        let half = World::new(&config, &data, 5, Scenario::Disagreeing { percent: 50 });
        let reward = GroundTruthReward::sample(Environment::Block, [true; 3], 9);
        let ask = |w: &World, seed: u64| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut disagree = ChaCha8Rng::seed_from_u64(seed + 1);
            w.reward_queries(&reward, 400, false, 0, &mut rng, &mut disagree)
        };
        let (a, b) = (ask(&paper, 1), ask(&half, 1));
        assert_eq!(a.len(), 400);
        assert!(a.iter().zip(&b).all(|(x, y)| (x.first, x.second) == (y.first, y.second)), "the same pairs");
        let differ = a.iter().zip(&b).filter(|(x, y)| x.label != y.label).count();
        // Half the answers come from the base features, and those differ from the calibrated ones'
        // only where the two rewards order the pair differently: some, not all.
        assert!(differ > 20 && differ < 200, "{differ} of 400 answers differ");
    }

    #[test]
    fn the_runner_is_deterministic_and_covers_every_arm_and_budget() {
        let config = RobustnessConfig {
            scenarios: vec![Scenario::Paper, Scenario::MissingContext],
            ..RobustnessConfig::smoke(SimulatedHuman::default(), 2)
        };
        let a = run(&config, &|| {}).unwrap();
        let b = run(&RobustnessConfig { threads: 1, ..config.clone() }, &|| {}).unwrap();
        assert_eq!(a, b, "the same numbers on any number of threads");
        // 2 seeds x (paper: 7 arms x 2 budgets + missing: 5 arms x 2 budgets); the reward-only
        // learner at the robustness budgets (5, 10), of which 5 is on the paper's grid (5, 20)
        assert_eq!(a.len(), 2 * (7 * 2 + 5 * 2));
        for r in &a {
            assert!((0.0..=1.0).contains(&r.reward_accuracy), "{r:?}");
        }
        let at = |arm: Arm| a.iter().filter(|r| r.arm == arm && r.scenario == Scenario::Paper).count();
        assert_eq!(at(Arm::RewardOnly), 4);
        assert_eq!(at(Arm::CalibratedFineTuned), 4);
    }
}
