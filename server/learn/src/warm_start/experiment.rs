//! The warm-start sweep: does the crowd help or hurt the individual?
//!
//! For each (rationality, environment, seed, feature) a crowd of simulated earlier participants
//! is drawn as the paper's study found people (half holding the general preference, the rest a
//! variant of it: [`attune_sim::population`], with reversed context effects among them), and each
//! answers uniform contextual feature queries by their own preference. The population prior is
//! trained on the crowd alone, so the people it then starts are never in it. Those people are
//! two groups: `shared` (the general preference) and `variant` (one of each of the paper's
//! variants and a reversed effect). For each person and k personal queries the sweep scores,
//! against that person's own ground truth on the test states, a feature warm-started from the
//! prior with each [`PriorKind`], one from scratch on the same k answers, and the population
//! feature alone. Each point is the group's mean over its people. Every feature is normalised
//! over the training states, as in the selection sweep, so that methods differ only in what they
//! learned. Results do not depend on the number of threads.

use super::{Contribution, PopulationPrior, PriorKind};
use crate::calibrated::{CalibratedFeature, InputSpace};
use crate::dataset::Dataset;
use crate::experiment::{P_FEATURE_INIT, derive};
use crate::metrics::{mse, spearman};
use crate::preference::{Pair, TrainConfig};
use crate::selection::experiment::rationality_label;
use crate::sweep::Sweep;
use attune_sim::{
    BaseFeature, Environment, PersonalTruth, Rationality, SamplingError, SimulatedHuman, Variant, population,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Seed purposes of the sweep (beside [`crate::experiment`]'s and the selection sweep's).
const P_CROWD: u64 = 30;
const P_CROWD_ANSWERS: u64 = 31;
const P_PERSON: u64 = 32;
const P_PERSON_ANSWERS: u64 = 33;
const P_PRIOR: u64 = 34;

/// What to run.
#[derive(Clone, Debug, PartialEq)]
pub struct WarmStartSweep {
    /// Environments.
    pub envs: Vec<Environment>,
    /// Seeds (each its own state set, crowd and people).
    pub seeds: Vec<u64>,
    /// The simulated humans' rationalities.
    pub rationalities: Vec<Rationality>,
    /// The kinds of prior compared.
    pub kinds: Vec<PriorKind>,
    /// Personal query counts of the curves.
    pub k: Vec<usize>,
    /// Earlier participants in the crowd.
    pub crowd: usize,
    /// Queries each of them answered.
    pub crowd_answers: usize,
    /// Share of the crowd holding the general preference (the paper: 6 and 7 of 12).
    pub general_share: f64,
    /// Share of the crowd's variants that reverse the context's effect.
    pub reversed_share: f64,
    /// People of the `shared` group per feature (the `variant` group is one of each variant).
    pub shared: usize,
    /// States per environment.
    pub n_states: usize,
    /// How every feature is trained (the prior, the warm starts, from scratch).
    pub config: TrainConfig,
    /// Worker threads.
    pub threads: usize,
}

impl WarmStartSweep {
    /// The sweep docs/warm-start.md reports: every environment and feature, 6 seeds, a crowd of
    /// 20 who answered 50 queries each, k from 0 to 100, every kind of prior.
    pub fn full(rationalities: Vec<Rationality>, threads: usize) -> WarmStartSweep {
        WarmStartSweep {
            envs: Environment::ALL.to_vec(),
            seeds: (0..6).collect(),
            rationalities,
            kinds: PriorKind::ALL.to_vec(),
            k: vec![0, 5, 10, 20, 30, 40, 50, 60, 80, 100],
            crowd: 20,
            crowd_answers: 50,
            general_share: 0.5,
            reversed_share: 0.25,
            shared: 4,
            n_states: 4000,
            config: TrainConfig::CALIBRATED_FEATURE,
            threads,
        }
    }

    /// A sweep that runs in seconds; its numbers mean nothing.
    pub fn smoke(rationalities: Vec<Rationality>, threads: usize) -> WarmStartSweep {
        WarmStartSweep {
            envs: vec![Environment::Block],
            seeds: vec![0],
            k: vec![0, 5, 10],
            crowd: 4,
            crowd_answers: 10,
            shared: 1,
            n_states: 400,
            config: TrainConfig { epochs: 40, ..TrainConfig::CALIBRATED_FEATURE },
            ..WarmStartSweep::full(rationalities, threads)
        }
    }

    /// The curves' tasks in output order: (rationality, environment, seed, feature).
    fn tasks(&self) -> Vec<(usize, usize, u64, usize)> {
        let mut out = Vec::new();
        for r in 0..self.rationalities.len() {
            for e in 0..self.envs.len() {
                for &seed in &self.seeds {
                    for feature in 0..3 {
                        out.push((r, e, seed, feature));
                    }
                }
            }
        }
        out
    }

    /// Units of progress [`run`] reports: one per state set, one per (rationality, environment,
    /// seed, feature).
    pub fn progress_units(&self) -> usize {
        self.envs.len() * self.seeds.len() + self.tasks().len()
    }
}

/// Whose preference a person holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// The general preference the crowd's majority shares.
    Shared,
    /// A variant of it (threshold, on at all, saturation, reversed).
    Variant,
}

impl Group {
    /// The name in the CSVs.
    pub fn name(self) -> &'static str {
        match self {
            Group::Shared => "shared",
            Group::Variant => "variant",
        }
    }
}

/// How a person's feature was learned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Arm {
    /// From the prior of this kind, on the person's k answers.
    Warm(PriorKind),
    /// From fresh weights on the same answers.
    Scratch,
    /// The population feature alone (the person's answers unused).
    Population,
}

impl Arm {
    /// The name in the CSVs: `scratch`, `population`, or the prior's kind.
    pub fn name(self) -> &'static str {
        match self {
            Arm::Warm(kind) => kind.name(),
            Arm::Scratch => "scratch",
            Arm::Population => "population",
        }
    }
}

/// One point of a curve: a group's mean over its people.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WarmStartPoint {
    /// `perfect` or the Bradley-Terry beta.
    pub rationality: String,
    /// The environment.
    pub env: Environment,
    /// The feature.
    pub feature: BaseFeature,
    /// The people.
    pub group: Group,
    /// How their features were learned.
    pub arm: Arm,
    /// The seed.
    pub seed: u64,
    /// Personal queries answered.
    pub k: usize,
    /// Test MSE against each person's own ground truth, mean over the group.
    pub mse: f64,
    /// Spearman's rank correlation with it (0 for a constant feature), mean over the group.
    pub spearman: f64,
}

/// Everything a sweep measured.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WarmStartResults {
    /// The curves.
    pub points: Vec<WarmStartPoint>,
    /// Seconds to train each prior (the population feature and the kind's start), by kind, in
    /// task order.
    pub prior_seconds: Vec<(PriorKind, f64)>,
}

/// Why a sweep failed.
#[derive(Debug, thiserror::Error)]
pub enum WarmStartSweepError {
    /// A state set could not be sampled.
    #[error(transparent)]
    Sampling(#[from] SamplingError),
    /// The crowd gave no answers (a sweep with no crowd or no crowd answers).
    #[error(transparent)]
    Prior(#[from] super::WarmStartError),
    /// The worker pool could not start.
    #[error("cannot start the worker threads: {0}")]
    Threads(#[from] crate::sweep::PoolError),
}

/// Runs the sweep; `progress` is called once per [`WarmStartSweep::progress_units`].
pub fn run(sweep: &WarmStartSweep, progress: &(dyn Fn() + Sync)) -> Result<WarmStartResults, WarmStartSweepError> {
    let pool = Sweep::new("warm-start", sweep.threads)?;
    let sets: Vec<(usize, u64)> =
        (0..sweep.envs.len()).flat_map(|e| sweep.seeds.iter().map(move |&s| (e, s))).collect();
    let data: Vec<Dataset> =
        pool.try_run(&sets, |&(e, seed)| Dataset::new(sweep.envs[e], sweep.n_states, seed, 1), progress)?;
    let dataset = |e: usize, seed: u64| &data[sets.iter().position(|&k| k == (e, seed)).unwrap_or(0)];
    let parts = pool.try_run(
        &sweep.tasks(),
        |&(r, e, seed, feature)| cell(sweep, dataset(e, seed), r, seed, feature),
        progress,
    )?;
    let mut all = WarmStartResults::default();
    for p in parts {
        all.points.extend(p.points);
        all.prior_seconds.extend(p.prior_seconds);
    }
    Ok(all)
}

/// Each state's value under a person's preference for feature `feature` of the dataset.
pub fn personal_values(data: &Dataset, truth: &PersonalTruth, feature: usize) -> Vec<f64> {
    let context = data.env().context_index(truth.feature.context());
    (0..data.table.len())
        .map(|i| {
            let c = context.map(|k| f64::from(data.state(i).context[k])).unwrap_or(0.0);
            truth.value(data.table.base[i][feature], c)
        })
        .collect()
}

/// `m` uniform queries on the training states, answered by `human` from `values`.
fn answers(data: &Dataset, values: &[f64], m: usize, human: &SimulatedHuman, seed: u64) -> Vec<Pair> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..m)
        .map(|_| {
            let (a, b) = Dataset::draw_pair(&data.split.train, &mut rng);
            let answer = human.compare(values[a], values[b], &mut rng);
            Pair { first: a as u32, second: b as u32, label: answer.label() as f32, head: 0 }
        })
        .collect()
}

/// The people a prior is judged on: `shared` holding the general preference, then one of each
/// variant, with the variants' parameters drawn from `seed`.
pub fn people(shared: usize, seed: u64) -> Vec<(Group, Variant)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out: Vec<(Group, Variant)> = (0..shared).map(|_| (Group::Shared, Variant::General)).collect();
    out.push((Group::Variant, Variant::ContextThreshold { threshold: rng.random_range(0.25..0.75) }));
    out.push((Group::Variant, Variant::OnAtAll));
    out.push((Group::Variant, Variant::SaturatesAt { saturation: rng.random_range(0.4..0.8) }));
    out.push((Group::Variant, Variant::Reversed));
    out
}

/// One (rationality, environment, seed, feature): the crowd, its priors and every person's curves.
fn cell(
    sweep: &WarmStartSweep,
    data: &Dataset,
    r: usize,
    seed: u64,
    feature: usize,
) -> Result<WarmStartResults, WarmStartSweepError> {
    let env = data.env();
    let rationality = sweep.rationalities[r];
    let human = SimulatedHuman { rationality, epsilon: SimulatedHuman::EPSILON };
    // the answer streams depend on the rationality: a Bradley-Terry crowd draws its own noise
    let stream = r as u64 * 1_000_000 + feature as u64 * 10_000;
    let crowd = crowd(sweep, data, &human, seed, feature, stream);
    let mut out = WarmStartResults::default();
    let priors = train_priors(sweep, data, feature, &crowd, derive(seed, env, P_PRIOR, stream), &mut out)?;
    let sums = people_sums(sweep, data, &human, &priors, seed, feature, stream);
    out.points = points(sweep, &rationality_label(rationality), env, feature, seed, &sums);
    Ok(out)
}

/// A person's preference of `feature`: the ground truth's feature held as `variant`.
fn truth_of(data: &Dataset, feature: usize, variant: Variant) -> PersonalTruth {
    PersonalTruth { feature: data.env().ground_truth()[feature], variant }
}

/// The crowd of earlier participants: each one's preference drawn from the population, and their
/// answers by it.
fn crowd(
    sweep: &WarmStartSweep,
    data: &Dataset,
    human: &SimulatedHuman,
    seed: u64,
    feature: usize,
    stream: u64,
) -> Vec<Contribution> {
    let env = data.env();
    let f = feature as u64;
    population(sweep.crowd, sweep.general_share, sweep.reversed_share, derive(seed, env, P_CROWD, f))
        .into_iter()
        .enumerate()
        .map(|(j, variant)| {
            let values = personal_values(data, &truth_of(data, feature, variant), feature);
            let seed = derive(seed, env, P_CROWD_ANSWERS, stream + j as u64);
            Contribution {
                participant: format!("crowd-{j:03}"),
                pairs: answers(data, &values, sweep.crowd_answers, human, seed),
            }
        })
        .collect()
}

/// One prior of each kind from the crowd, each one's training time noted in `out`.
fn train_priors(
    sweep: &WarmStartSweep,
    data: &Dataset,
    feature: usize,
    crowd: &[Contribution],
    prior_seed: u64,
    out: &mut WarmStartResults,
) -> Result<Vec<PopulationPrior>, WarmStartSweepError> {
    let rows = &data.table.calibrated_rows[feature];
    let mut priors = Vec::new();
    for &kind in &sweep.kinds {
        let start = std::time::Instant::now();
        let prior = PopulationPrior::train(
            kind,
            data.inputs,
            feature,
            rows,
            crowd,
            None,
            data.describe(),
            sweep.config,
            prior_seed,
        )?;
        out.prior_seconds.push((kind, start.elapsed().as_secs_f64()));
        priors.push(prior);
    }
    Ok(priors)
}

/// (group, arm, k) -> sums of mse and spearman over the group's people, and how many.
type Sums = Vec<((Group, Arm, usize), (f64, f64, usize))>;

/// Every new person's curves (warm from each prior, from scratch, the population feature alone)
/// at each k, summed per group.
fn people_sums(
    sweep: &WarmStartSweep,
    data: &Dataset,
    human: &SimulatedHuman,
    priors: &[PopulationPrior],
    seed: u64,
    feature: usize,
    stream: u64,
) -> Sums {
    let env = data.env();
    let rows = &data.table.calibrated_rows[feature];
    let width = InputSpace::CALIBRATED_WIDTH;
    let gather = |states: &[usize]| -> Vec<f32> {
        states.iter().flat_map(|&s| rows[s * width..(s + 1) * width].iter().copied()).collect()
    };
    let test_rows = gather(&data.split.test);
    let pool_rows = gather(&data.split.train);
    let score = |mut cf: CalibratedFeature, truth: &[f64]| {
        cf.normalize_over(&pool_rows);
        let predicted = cf.evaluate_rows(&test_rows);
        (mse(&predicted, truth), spearman(&predicted, truth).unwrap_or(0.0))
    };
    let max_k = sweep.k.iter().copied().max().unwrap_or(0);
    let mut sums: Sums = Vec::new();
    let mut add = |key: (Group, Arm, usize), (m, s): (f64, f64)| match sums.iter_mut().find(|x| x.0 == key) {
        Some(x) => {
            x.1.0 += m;
            x.1.1 += s;
            x.1.2 += 1;
        }
        None => sums.push((key, (m, s, 1))),
    };
    let population_score = |truth: &[f64]| score(priors[0].feature.clone(), truth);
    for (i, (group, variant)) in people(sweep.shared, derive(seed, env, P_PERSON, stream)).into_iter().enumerate() {
        let values = personal_values(data, &truth_of(data, feature, variant), feature);
        let truth: Vec<f64> = data.split.test.iter().map(|&s| values[s]).collect();
        let own = answers(data, &values, max_k, human, derive(seed, env, P_PERSON_ANSWERS, stream + i as u64));
        let init = derive(seed, env, P_FEATURE_INIT, stream + i as u64);
        let alone = population_score(&truth);
        for &k in &sweep.k {
            let pairs = own[..k.min(own.len())].to_vec();
            for (prior, &kind) in priors.iter().zip(&sweep.kinds) {
                let cf = prior.warm_start(rows, pairs.clone(), sweep.config, init);
                add((group, Arm::Warm(kind), k), score(cf, &truth));
            }
            let scratch =
                CalibratedFeature::train(data.inputs, feature, rows, pairs, data.describe(), sweep.config, init);
            add((group, Arm::Scratch, k), score(scratch, &truth));
            add((group, Arm::Population, k), alone);
        }
    }
    sums
}

/// The cell's curves: the mean over each group's people per arm and k.
fn points(
    sweep: &WarmStartSweep,
    label: &str,
    env: Environment,
    feature: usize,
    seed: u64,
    sums: &Sums,
) -> Vec<WarmStartPoint> {
    let mut arms: Vec<Arm> = sweep.kinds.iter().map(|&k| Arm::Warm(k)).collect();
    arms.extend([Arm::Scratch, Arm::Population]);
    let feature_name = env.features()[feature];
    let mut out = Vec::new();
    for group in [Group::Shared, Group::Variant] {
        for &arm in &arms {
            for &k in &sweep.k {
                if let Some((_, (m, s, n))) = sums.iter().find(|x| x.0 == (group, arm, k)) {
                    out.push(WarmStartPoint {
                        rationality: label.to_string(),
                        env,
                        feature: feature_name,
                        group,
                        arm,
                        seed,
                        k,
                        mse: m / *n as f64,
                        spearman: s / *n as f64,
                    });
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_general_person_values_states_as_the_ground_truth_does() {
        let data = Dataset::new(Environment::Block, 300, 0, 1).unwrap();
        for feature in 0..3 {
            let truth = PersonalTruth { feature: data.env().ground_truth()[feature], variant: Variant::General };
            let v = personal_values(&data, &truth, feature);
            for (i, x) in v.iter().enumerate() {
                assert!((x - data.table.ground_truth[i][feature]).abs() < 1e-12, "state {i}, feature {feature}");
            }
        }
        let reversed = PersonalTruth { feature: data.env().ground_truth()[2], variant: Variant::Reversed };
        assert_ne!(
            personal_values(&data, &reversed, 2),
            data.table.ground_truth.iter().map(|g| g[2]).collect::<Vec<_>>()
        );
    }

    #[test]
    fn the_sweep_covers_every_cell_and_does_not_depend_on_threads() {
        let humans = vec![Rationality::Perfect, Rationality::BradleyTerry { beta: 20.0 }];
        let one = run(&WarmStartSweep::smoke(humans.clone(), 1), &|| {}).unwrap();
        let two = run(&WarmStartSweep::smoke(humans, 2), &|| {}).unwrap();
        assert_eq!(one.points, two.points);
        // 2 humans x 3 features x 2 groups x (3 kinds + scratch + population) x 3 k
        assert_eq!(one.points.len(), 180);
        assert!(one.points.iter().all(|p| p.mse.is_finite() && (-1.0..=1.0).contains(&p.spearman)));
        // with no personal answers a warm start of a pre-trained prior is the population feature
        for p in one.points.iter().filter(|p| p.k == 0 && p.arm == Arm::Warm(PriorKind::Pretrained)) {
            let alone = one
                .points
                .iter()
                .find(|q| {
                    (q.rationality.as_str(), q.feature, q.group, q.k, q.arm)
                        == (p.rationality.as_str(), p.feature, p.group, 0, Arm::Population)
                })
                .unwrap();
            assert_eq!((p.mse, p.spearman), (alone.mse, alone.spearman));
        }
        assert_eq!(one.prior_seconds.len(), 2 * 3 * 3, "one prior per kind and cell");
    }

    #[test]
    fn the_people_are_one_group_sharing_and_one_of_each_variant() {
        let p = people(3, 5);
        assert_eq!(p, people(3, 5));
        assert_eq!(p.iter().filter(|x| x.0 == Group::Shared && x.1 == Variant::General).count(), 3);
        let variants: Vec<&Variant> = p.iter().filter(|x| x.0 == Group::Variant).map(|x| &x.1).collect();
        assert_eq!(variants.len(), 4);
        assert!(variants.contains(&&Variant::Reversed) && variants.contains(&&Variant::OnAtAll));
    }
}
