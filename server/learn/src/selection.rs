//! Active selection of contextual feature queries: given the answers so far and a pool of
//! candidate states, which pair to ask next.
//!
//! The paper drew every query uniformly and named active selection as future work. Here an
//! ensemble of small calibrated-feature networks predicts the answer to every candidate pair,
//! read as three-way (state 1, state 2 or equal, with an equal band fitted to the share of equal
//! answers given so far), and a [`Strategy`] scores the candidates by it:
//!
//! - the ensemble is either four members trained on bootstraps of the answers for a capped number
//!   of steps ([`Strategy::Disagreement`], [`Strategy::Information`]), or a deep ensemble
//!   (Lakshminarayanan et al. 2017): eight members trained on all the answers from their own
//!   initialisations, as long as the final model trains;
//! - the score is the members' disagreement, the expected information about the model (BALD,
//!   Houlsby et al. 2011), or the expected information about the answers to target pairs drawn
//!   like the states the feature will be used on (EPIG, Bickford Smith et al. 2023): what the
//!   model is unsure about only where nobody will look does not count;
//! - a batch is the top scores, or spread over the top scores by k-centre (Sener and Savarese
//!   2018; the diversity batch methods of Biyik and Sadigh 2018), optionally half of it uniform
//!   pairs, and optionally drawn half from pairs aimed at contexts: two states that share the
//!   robot's pose and differ in the scene and context, or share the scene and context and differ
//!   in the pose (the paper's "dense data collection in key contexts").
//!
//! A warm-up of uniform queries comes first (an ensemble trained on a handful of answers knows
//! nothing), and no pair is asked that nearly repeats one already asked. A choice is a pure
//! function of the pool, the answers, the configuration and the seed: the same answers give the
//! same next pair on any machine and thread count.

use crate::calibrated::{CalibratedFeature, InputSpace};
use crate::ensemble::{Member, train_ensemble};
use crate::preference::{Pair, TrainConfig};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub mod experiment;

/// How the next query is chosen: a named recipe of ensemble, score and batch (see the module).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// Uniformly from the pool, as the paper did.
    Uniform,
    /// Bootstrap ensemble; the pair whose predicted gap (P(state 1) - P(state 2)) varies most
    /// over the members.
    Disagreement,
    /// Bootstrap ensemble; the pair whose three-way answer carries the most expected information
    /// about the model (BALD).
    Information,
    /// BALD over a deep ensemble.
    DeepBald,
    /// Expected predictive information gain about target pairs, over a deep ensemble.
    Epig,
    /// EPIG, each batch spread over the best-scored candidates by k-centre.
    EpigDiverse,
    /// EPIG with k-centre batches, every other query a uniform pair.
    EpigMixed,
    /// EPIG with k-centre batches, half the candidates aimed at contexts.
    EpigContext,
}

/// What a strategy scores candidates by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Score {
    Disagreement,
    Bald,
    Epig,
}

impl Strategy {
    /// Every strategy, uniform first.
    pub const ALL: [Strategy; 8] = [
        Strategy::Uniform,
        Strategy::Disagreement,
        Strategy::Information,
        Strategy::DeepBald,
        Strategy::Epig,
        Strategy::EpigDiverse,
        Strategy::EpigMixed,
        Strategy::EpigContext,
    ];

    /// The name protocols, the CLI and the exports use.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Uniform => "uniform",
            Strategy::Disagreement => "disagreement",
            Strategy::Information => "information",
            Strategy::DeepBald => "deep_bald",
            Strategy::Epig => "epig",
            Strategy::EpigDiverse => "epig_diverse",
            Strategy::EpigMixed => "epig_mixed",
            Strategy::EpigContext => "epig_context",
        }
    }

    fn score(self) -> Option<Score> {
        match self {
            Strategy::Uniform => None,
            Strategy::Disagreement => Some(Score::Disagreement),
            Strategy::Information | Strategy::DeepBald => Some(Score::Bald),
            Strategy::Epig | Strategy::EpigDiverse | Strategy::EpigMixed | Strategy::EpigContext => Some(Score::Epig),
        }
    }

    /// Whether its ensemble is a deep one (all answers, full training) rather than bootstraps.
    pub fn deep(self) -> bool {
        !matches!(self, Strategy::Uniform | Strategy::Disagreement | Strategy::Information)
    }

    fn diverse(self) -> bool {
        matches!(self, Strategy::EpigDiverse | Strategy::EpigMixed | Strategy::EpigContext)
    }

    fn mixes_uniform(self) -> bool {
        self == Strategy::EpigMixed
    }

    fn aims_at_contexts(self) -> bool {
        self == Strategy::EpigContext
    }
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of [`Strategy::ALL`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "`{0}` is not a selection strategy (uniform, disagreement, information, deep_bald, epig, epig_diverse, epig_mixed, epig_context)"
)]
pub struct UnknownStrategy(pub String);

impl std::str::FromStr for Strategy {
    type Err = UnknownStrategy;
    fn from_str(s: &str) -> Result<Strategy, UnknownStrategy> {
        Strategy::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| UnknownStrategy(s.to_string()))
    }
}

/// How a [`Strategy`] runs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectionConfig {
    /// The strategy.
    pub strategy: Strategy,
    /// Queries drawn uniformly before the strategy takes over.
    pub warmup: usize,
    /// Members of a bootstrap ensemble.
    pub ensemble: usize,
    /// Candidate pairs drawn from the pool and scored for each choice.
    pub candidates: usize,
    /// A pair whose two states both lie within this root-mean-square distance (over the model's
    /// input row, every value in [0, 1]) of an asked pair's, either way round, is not asked.
    pub min_distance: f32,
    /// Gradient steps per bootstrap member: a member sees `steps / batches per epoch` epochs, at
    /// most the paper's 500, so the ensemble's cost stops growing with the answers.
    pub steps: usize,
    /// Members of a deep ensemble.
    pub deep_members: usize,
    /// Gradient steps per deep member; `None`: the final model's 500 epochs, however many steps
    /// those are.
    pub deep_steps: Option<usize>,
    /// Target pairs EPIG averages over, drawn uniformly from the pool like the test states.
    pub targets: usize,
}

impl SelectionConfig {
    /// The defaults for `strategy`: 10 uniform queries first, bootstrap ensembles of 4 members
    /// of 1,500 steps, deep ensembles of 8 fully trained members, 400 candidates, 200 EPIG
    /// targets, duplicates within 0.02.
    pub const fn new(strategy: Strategy) -> SelectionConfig {
        SelectionConfig {
            strategy,
            warmup: 10,
            ensemble: 4,
            candidates: 400,
            min_distance: 0.02,
            steps: 1500,
            deep_members: 8,
            deep_steps: None,
            targets: 200,
        }
    }

    /// The members' training: the calibrated-feature settings (Appendix A), with the epochs
    /// that give about the configured steps on `answers` answers (all 500 for a deep ensemble
    /// without `deep_steps`).
    pub fn member_training(&self, answers: usize) -> TrainConfig {
        let base = TrainConfig::CALIBRATED_FEATURE;
        let batches = answers.div_ceil(base.batch).max(1);
        let steps = if self.strategy.deep() { self.deep_steps } else { Some(self.steps) };
        match steps {
            Some(steps) => TrainConfig { epochs: (steps / batches).clamp(1, base.epochs), ..base },
            None => base,
        }
    }

    fn members(&self) -> usize {
        if self.strategy.deep() { self.deep_members } else { self.ensemble }
    }
}

/// The states a query may be drawn from: rows of the model's input matrix.
#[derive(Clone, Copy, Debug)]
pub struct QueryPool<'a> {
    /// Calibrated-feature input rows (`n x 24`, from [`InputSpace::calibrated_rows`]) of every
    /// state the pairs index.
    pub rows: &'a [f32],
    /// The rows a query may use (e.g. the training split).
    pub eligible: &'a [usize],
}

/// One chosen pair, with the score that chose it (`None` for a uniform draw).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    /// Row of state 1.
    pub first: u32,
    /// Row of state 2.
    pub second: u32,
    /// What chose it: the strategy, or uniform during the warm-up and for a mixture's uniform
    /// share.
    pub strategy: Strategy,
    /// The strategy's score of the pair (higher: more worth asking).
    pub score: Option<f64>,
}

const W: usize = InputSpace::CALIBRATED_WIDTH;
/// The robot's pose in an input row (end-effector position and rotation); the rest after it
/// (object positions, then the two context values) is the scene and its context.
const POSE: std::ops::Range<usize> = 1..13;
const SCENE: std::ops::Range<usize> = 13..W;

fn rms(a: &[f32], b: &[f32]) -> f32 {
    let sq: f32 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    (sq / a.len().max(1) as f32).sqrt()
}

impl QueryPool<'_> {
    fn row(&self, i: u32) -> &[f32] {
        &self.rows[i as usize * W..(i as usize + 1) * W]
    }

    fn near(&self, a: u32, b: u32, min_distance: f32) -> bool {
        a == b || rms(self.row(a), self.row(b)) < min_distance
    }

    /// Whether `(a, b)` nearly repeats `(c, d)` in either order.
    fn repeats(&self, (a, b): (u32, u32), (c, d): (u32, u32), min_distance: f32) -> bool {
        (self.near(a, c, min_distance) && self.near(b, d, min_distance))
            || (self.near(a, d, min_distance) && self.near(b, c, min_distance))
    }

    /// How far apart two pairs are (the closer of the two orders), for k-centre batches.
    fn pair_distance(&self, (a, b): (u32, u32), (c, d): (u32, u32)) -> f32 {
        let straight = rms(self.row(a), self.row(c)) + rms(self.row(b), self.row(d));
        let crossed = rms(self.row(a), self.row(d)) + rms(self.row(b), self.row(c));
        straight.min(crossed) / 2.0
    }

    fn draw(&self, rng: &mut ChaCha8Rng) -> (u32, u32) {
        let a = rng.random_range(0..self.eligible.len());
        let mut b = rng.random_range(0..self.eligible.len() - 1);
        if b >= a {
            b += 1;
        }
        (self.eligible[a] as u32, self.eligible[b] as u32)
    }

    /// A pair aimed at a context: from a uniform anchor, the state among `sample` others that
    /// best holds one part of the row (the pose, or the scene and its context) while changing
    /// the other, whichever `hold_pose` says.
    fn draw_aimed(&self, rng: &mut ChaCha8Rng, hold_pose: bool, sample: usize) -> (u32, u32) {
        let (held, changed) = if hold_pose { (POSE, SCENE) } else { (SCENE, POSE) };
        let a = self.eligible[rng.random_range(0..self.eligible.len())] as u32;
        let mut best: Option<(f32, u32)> = None;
        for _ in 0..sample {
            let b = self.eligible[rng.random_range(0..self.eligible.len())] as u32;
            if b == a {
                continue;
            }
            let (ra, rb) = (self.row(a), self.row(b));
            let ratio =
                rms(&ra[held.clone()], &rb[held.clone()]) / (rms(&ra[changed.clone()], &rb[changed.clone()]) + 1e-3);
            if best.is_none_or(|(r, _)| ratio < r) {
                best = Some((ratio, b));
            }
        }
        match best {
            Some((_, b)) => (a, b),
            None => self.draw(rng),
        }
    }
}

/// Why no query could be chosen.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelectionError {
    /// Fewer than two eligible states.
    #[error("the pool has {0} eligible states; a query needs two")]
    PoolTooSmall(usize),
}

/// The next `count` pairs to ask after `answered` (pairs over `pool.rows`), by `config`. Without
/// a pair that is not a near-repeat in the pool's draws, fewer come back.
pub fn choose(
    pool: &QueryPool,
    answered: &[Pair],
    config: &SelectionConfig,
    count: usize,
    seed: u64,
) -> Result<Vec<Choice>, SelectionError> {
    choose_after(pool, answered, &[], config, count, seed)
}

/// Like [`choose`], with `pending` pairs asked but not yet answered (a study chooses the next
/// query while the participant looks at the current one): they are not asked again, and not
/// learned from.
pub fn choose_after(
    pool: &QueryPool,
    answered: &[Pair],
    pending: &[(u32, u32)],
    config: &SelectionConfig,
    count: usize,
    seed: u64,
) -> Result<Vec<Choice>, SelectionError> {
    if pool.eligible.len() < 2 {
        return Err(SelectionError::PoolTooSmall(pool.eligible.len()));
    }
    crate::ftz::enable_flush_to_zero();
    // Each choice has its own stream: the same answers, the same draws.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (answered.len() as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let asked: Vec<(u32, u32)> = answered.iter().map(|p| (p.first, p.second)).chain(pending.iter().copied()).collect();
    let fresh = |pair: (u32, u32), taken: &[(u32, u32)], chosen: &[Choice]| {
        !pool.near(pair.0, pair.1, config.min_distance)
            && !taken.iter().any(|&t| pool.repeats(pair, t, config.min_distance))
            && !chosen.iter().any(|c| pool.repeats(pair, (c.first, c.second), config.min_distance))
    };
    let uniform_draws = |rng: &mut ChaCha8Rng, out: &mut Vec<Choice>, count: usize| {
        // Bounded retries: a pool of near-identical states must not loop forever.
        let goal = out.len() + count;
        let mut tries = 0;
        while out.len() < goal && tries < 100 * count.max(1) {
            tries += 1;
            let pair = pool.draw(rng);
            if fresh(pair, &asked, out) {
                out.push(Choice { first: pair.0, second: pair.1, strategy: Strategy::Uniform, score: None });
            }
        }
    };
    let mut out: Vec<Choice> = Vec::with_capacity(count);
    let Some(score) = config.strategy.score() else {
        uniform_draws(&mut rng, &mut out, count);
        return Ok(out);
    };
    if answered.len() < config.warmup || config.members() < 2 {
        uniform_draws(&mut rng, &mut out, count);
        return Ok(out);
    }
    // A mixture's uniform share: half the batch, the odd one decided by a coin (so that one
    // query at a time, as a study asks, is uniform every other time on average).
    let n_uniform = if config.strategy.mixes_uniform() { (count + rng.random_range(0..2usize)) / 2 } else { 0 };
    uniform_draws(&mut rng, &mut out, n_uniform);
    let ensemble = Ensemble::train(pool.rows, answered, config, rng.random());
    let mut candidates: Vec<(u32, u32)> = Vec::with_capacity(config.candidates);
    let mut tries = 0;
    while candidates.len() < config.candidates && tries < 20 * config.candidates.max(1) {
        tries += 1;
        let pair = if config.strategy.aims_at_contexts() && tries % 2 == 0 {
            pool.draw_aimed(&mut rng, tries % 4 == 0, 64)
        } else {
            pool.draw(&mut rng)
        };
        if fresh(pair, &asked, &out) {
            candidates.push(pair);
        }
    }
    let targets: Vec<(u32, u32)> =
        if score == Score::Epig { (0..config.targets).map(|_| pool.draw(&mut rng)).collect() } else { Vec::new() };
    let scores = ensemble.scores(pool.rows, &candidates, &targets, score);
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    // Highest score first; equal scores keep their draw order, so the choice is deterministic.
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    let wanted = count.saturating_sub(out.len());
    let picked = if config.strategy.diverse() { k_centre(pool, &candidates, &order, wanted) } else { order };
    for k in picked {
        if out.len() == count {
            break;
        }
        if fresh(candidates[k], &[], &out) {
            let (first, second) = candidates[k];
            out.push(Choice { first, second, strategy: config.strategy, score: Some(scores[k]) });
        }
    }
    Ok(out)
}

/// A batch of `count` spread over the best-scored candidates: among the top `4 count` (in
/// `order`, best first), the best one, then each time the one farthest from those picked
/// (k-centre greedy). The rest of `order` follows, for when a pick is refused as a near-repeat.
fn k_centre(pool: &QueryPool, candidates: &[(u32, u32)], order: &[usize], count: usize) -> Vec<usize> {
    let top = order.len().min(4 * count.max(1));
    if count <= 1 || top <= count {
        return order.to_vec();
    }
    let mut picked = vec![order[0]];
    let mut nearest: Vec<f32> =
        order[..top].iter().map(|&k| pool.pair_distance(candidates[k], candidates[order[0]])).collect();
    while picked.len() < count {
        // Ties go to the better score (the earlier in `order`).
        let Some((i, _)) = nearest
            .iter()
            .enumerate()
            .filter(|(i, _)| !picked.contains(&order[*i]))
            .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0)))
        else {
            break;
        };
        let k = order[i];
        picked.push(k);
        for (j, d) in nearest.iter_mut().enumerate() {
            *d = d.min(pool.pair_distance(candidates[order[j]], candidates[k]));
        }
    }
    picked.extend(order.iter().filter(|k| !picked.contains(k)).copied().collect::<Vec<_>>());
    picked
}

/// The members, and the equal band fitted to them.
struct Ensemble {
    members: Vec<crate::nn::Mlp>,
    /// Half-width of the equal band on the logit difference.
    delta: f32,
}

impl Ensemble {
    fn train(rows: &[f32], answered: &[Pair], config: &SelectionConfig, seed: u64) -> Ensemble {
        let training = config.member_training(answered.len());
        let deep = config.strategy.deep();
        let members: Vec<Member> = (0..config.members() as u64)
            .map(|k| {
                let member_seed = seed.wrapping_add(k.wrapping_mul(0xA24B_AED4_963E_E407));
                let mut rng = ChaCha8Rng::seed_from_u64(member_seed);
                let pairs: Vec<Pair> = if deep {
                    answered.to_vec()
                } else {
                    (0..answered.len()).map(|_| answered[rng.random_range(0..answered.len())]).collect()
                };
                Member { net: CalibratedFeature::init_net(member_seed), pairs, seed: member_seed }
            })
            .collect();
        let members: Vec<crate::nn::Mlp> =
            train_ensemble(members, rows, &training).into_iter().map(|t| t.net).collect();
        let diffs = differences(&members, rows, &answered.iter().map(|p| (p.first, p.second)).collect::<Vec<_>>());
        let equal_share = answered.iter().filter(|p| p.label == 0.5).count() as f64 / answered.len().max(1) as f64;
        Ensemble { members, delta: fit_equal_band(&diffs, equal_share) }
    }

    fn scores(&self, rows: &[f32], candidates: &[(u32, u32)], targets: &[(u32, u32)], score: Score) -> Vec<f64> {
        let diffs = differences(&self.members, rows, candidates);
        let k = self.members.len() as f64;
        let answers = |diffs: &[Vec<f32>], c: usize| -> Vec<[f64; 3]> {
            diffs.iter().map(|d| three_way(d[c], self.delta)).collect()
        };
        match score {
            Score::Disagreement => {
                // Each member's logits span a scale of its own: its gaps are read as shares of
                // its span over the candidates' states, the calibrated values the model will show.
                let mut x = Vec::with_capacity(candidates.len() * 2 * W);
                for &(a, b) in candidates {
                    x.extend_from_slice(&rows[a as usize * W..(a as usize + 1) * W]);
                    x.extend_from_slice(&rows[b as usize * W..(b as usize + 1) * W]);
                }
                let spans: Vec<f64> = self
                    .members
                    .iter()
                    .map(|net| {
                        let (lo, hi) = crate::calibrated::logit_range(net, &x);
                        f64::from(hi - lo).max(1e-6)
                    })
                    .collect();
                (0..candidates.len())
                    .map(|c| {
                        let gaps: Vec<f64> = (0..diffs.len()).map(|m| f64::from(diffs[m][c]) / spans[m]).collect();
                        let mean = gaps.iter().sum::<f64>() / k;
                        gaps.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / k
                    })
                    .collect()
            }
            Score::Bald => (0..candidates.len()).map(|c| bald(&answers(&diffs, c))).collect(),
            Score::Epig => {
                let target_diffs = differences(&self.members, rows, targets);
                let target_answers: Vec<Vec<[f64; 3]>> =
                    (0..targets.len()).map(|t| answers(&target_diffs, t)).collect();
                (0..candidates.len())
                    .map(|c| {
                        let mine = answers(&diffs, c);
                        let total: f64 = target_answers.iter().map(|theirs| mutual_information(&mine, theirs)).sum();
                        total / targets.len().max(1) as f64
                    })
                    .collect()
            }
        }
    }
}

/// BALD: the entropy of the members' mean answer less their mean entropy.
fn bald(answers: &[[f64; 3]]) -> f64 {
    let k = answers.len().max(1) as f64;
    let mut mean = [0.0; 3];
    for p in answers {
        for i in 0..3 {
            mean[i] += p[i] / k;
        }
    }
    entropy(&mean) - answers.iter().map(entropy).sum::<f64>() / k
}

/// The mutual information between two answers under the ensemble, each member predicting both
/// independently: I(y; y*) of the joint (1/K) sum_k p_k(y) p_k(y*). EPIG averages it over the
/// target pairs.
fn mutual_information(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let k = a.len().max(1) as f64;
    let mut joint = [[0.0; 3]; 3];
    let (mut pa, mut pb) = ([0.0; 3], [0.0; 3]);
    for (x, y) in a.iter().zip(b) {
        for i in 0..3 {
            pa[i] += x[i] / k;
            pb[i] += y[i] / k;
            for j in 0..3 {
                joint[i][j] += x[i] * y[j] / k;
            }
        }
    }
    let mut mi = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let p = joint[i][j];
            if p > 0.0 && pa[i] > 0.0 && pb[j] > 0.0 {
                mi += p * (p / (pa[i] * pb[j])).ln();
            }
        }
    }
    mi.max(0.0)
}

/// Each member's logit difference z(first) - z(second) for each pair: `[member][pair]`.
fn differences(members: &[crate::nn::Mlp], rows: &[f32], pairs: &[(u32, u32)]) -> Vec<Vec<f32>> {
    let mut x = Vec::with_capacity(pairs.len() * 2 * W);
    for &(a, _) in pairs {
        x.extend_from_slice(&rows[a as usize * W..(a as usize + 1) * W]);
    }
    for &(_, b) in pairs {
        x.extend_from_slice(&rows[b as usize * W..(b as usize + 1) * W]);
    }
    members
        .iter()
        .map(|net| {
            let z = net.predict(&x);
            (0..pairs.len()).map(|i| z[i] - z[pairs.len() + i]).collect()
        })
        .collect()
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// The three-way answer (state 1, equal, state 2) for a logit difference `d` with an equal band
/// of half-width `delta`: P(1) = sigmoid(d - delta), P(2) = sigmoid(-d - delta), equal the rest
/// (an ordered-logit model; with `delta` 0 it is Bradley-Terry and never equal).
pub fn three_way(d: f32, delta: f32) -> [f64; 3] {
    let (d, delta) = (f64::from(d), f64::from(delta));
    let first = sigmoid(d - delta);
    let second = sigmoid(-d - delta);
    [first, (1.0 - first - second).max(0.0), second]
}

fn entropy(p: &[f64; 3]) -> f64 {
    -p.iter().filter(|&&x| x > 0.0).map(|&x| x * x.ln()).sum::<f64>()
}

/// The band half-width whose mean predicted equal probability over the answered pairs is closest
/// to the share of equal answers (0 when nobody answered equal).
fn fit_equal_band(diffs: &[Vec<f32>], equal_share: f64) -> f32 {
    if equal_share == 0.0 || diffs.is_empty() || diffs[0].is_empty() {
        return 0.0;
    }
    let predicted = |delta: f32| {
        let n = (diffs.len() * diffs[0].len()) as f64;
        diffs.iter().flatten().map(|&d| three_way(d, delta)[1]).sum::<f64>() / n
    };
    // The predicted share grows with delta: bisect.
    let (mut lo, mut hi) = (0.0f32, 20.0f32);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if predicted(mid) < equal_share {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use attune_sim::{Environment, SimulatedHuman};

    /// A sequence of `m` answered queries chosen by `config` in batches, answered noiselessly.
    fn sequence(data: &Dataset, feature: usize, config: &SelectionConfig, m: usize, seed: u64) -> Vec<Pair> {
        let pool = QueryPool { rows: &data.table.calibrated_rows[feature], eligible: &data.split.train };
        let human = SimulatedHuman::default();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut answered: Vec<Pair> = Vec::new();
        while answered.len() < m {
            let count = if answered.len() < config.warmup { config.warmup - answered.len() } else { 5 };
            let count = count.min(m - answered.len());
            for c in choose(&pool, &answered, config, count, seed).unwrap() {
                let gt = &data.table.ground_truth;
                let a = human.compare(gt[c.first as usize][feature], gt[c.second as usize][feature], &mut rng);
                answered.push(Pair { first: c.first, second: c.second, label: a.label() as f32, head: 0 });
            }
        }
        answered
    }

    #[test]
    fn a_choice_is_a_function_of_the_answers_and_the_seed() {
        let data = Dataset::new(Environment::Cup, 600, 1, 2).unwrap();
        let answered = sequence(&data, 0, &SelectionConfig::new(Strategy::Uniform), 12, 3);
        let pool = QueryPool { rows: &data.table.calibrated_rows[0], eligible: &data.split.train };
        for strategy in [Strategy::EpigContext, Strategy::DeepBald] {
            let config = SelectionConfig {
                candidates: 60,
                deep_steps: Some(200),
                targets: 50,
                ..SelectionConfig::new(strategy)
            };
            let a = choose(&pool, &answered, &config, 3, 9).unwrap();
            assert_eq!(a, choose(&pool, &answered, &config, 3, 9).unwrap(), "{strategy}");
            assert!(a.iter().all(|c| c.strategy == strategy && c.score.is_some()), "{strategy}");
            assert_ne!(a, choose(&pool, &answered, &config, 3, 10).unwrap(), "{strategy}");
        }
        let config = SelectionConfig { candidates: 100, steps: 300, ..SelectionConfig::new(Strategy::Information) };
        let a = choose(&pool, &answered, &config, 3, 9).unwrap();
        assert_eq!(a, choose(&pool, &answered, &config, 3, 9).unwrap());
        assert!(a.iter().all(|c| c.strategy == Strategy::Information && c.score.is_some()));
        // the scores come sorted, best first
        assert!(a.windows(2).all(|w| w[0].score >= w[1].score), "{a:?}");
        // another answer (one label flipped) or another seed chooses otherwise
        let flipped: Vec<Pair> = answered.iter().map(|p| Pair { label: 1.0 - p.label, ..*p }).collect();
        assert_ne!(a, choose(&pool, &flipped, &config, 3, 9).unwrap());
        assert_ne!(a, choose(&pool, &answered, &config, 3, 10).unwrap());
        // during the warm-up the draw is uniform
        let warm = choose(&pool, &answered[..5], &config, 2, 9).unwrap();
        assert!(warm.iter().all(|c| c.strategy == Strategy::Uniform && c.score.is_none()));
    }

    #[test]
    fn no_near_repeat_of_an_asked_pair_is_chosen() {
        // A pool of eight states, each present twice (rows 2k and 2k+1 equal): 28 distinct
        // unordered pairs. After asking 20 of them, every choice is one of the other 8.
        let data = Dataset::new(Environment::Block, 200, 2, 2).unwrap();
        let source = &data.table.calibrated_rows[1];
        let rows: Vec<f32> = (0..16).flat_map(|i| source[(i / 2) * W..(i / 2 + 1) * W].to_vec()).collect();
        let eligible: Vec<usize> = (0..16).collect();
        let pool = QueryPool { rows: &rows, eligible: &eligible };
        let distinct: Vec<(u32, u32)> = (0..8u32).flat_map(|a| (a + 1..8).map(move |b| (2 * a, 2 * b))).collect();
        let answered: Vec<Pair> = distinct[..20]
            .iter()
            .enumerate()
            .map(|(k, &(a, b))| Pair { first: b + 1, second: a, label: (k % 3) as f32 / 2.0, head: 0 })
            .collect();
        for strategy in Strategy::ALL {
            let config =
                SelectionConfig { steps: 100, deep_steps: Some(100), candidates: 50, ..SelectionConfig::new(strategy) };
            let chosen = choose(&pool, &answered, &config, 8, 5).unwrap();
            assert!(!chosen.is_empty(), "{strategy}");
            let mut seen: Vec<(u32, u32)> = Vec::new();
            for c in &chosen {
                let key = (c.first.min(c.second) / 2, c.first.max(c.second) / 2);
                assert_ne!(key.0, key.1, "{strategy}: a state against its own copy");
                assert!(distinct[20..].contains(&(2 * key.0, 2 * key.1)), "{strategy}: {key:?} was asked");
                assert!(!seen.contains(&key), "{strategy}: {key:?} twice in one batch");
                seen.push(key);
            }
        }
        let lonely = QueryPool { rows: &rows, eligible: &eligible[..1] };
        assert_eq!(
            choose(&lonely, &[], &SelectionConfig::new(Strategy::Uniform), 1, 0),
            Err(SelectionError::PoolTooSmall(1))
        );
    }

    #[test]
    fn epig_counts_only_what_an_answer_tells_about_the_targets() {
        let sure_one = [1.0, 0.0, 0.0];
        let sure_two = [0.0, 0.0, 1.0];
        // two members that disagree on the candidate and, the same way, on the target: one nat
        let split = [sure_one, sure_two];
        assert!((mutual_information(&split, &split) - std::f64::consts::LN_2).abs() < 1e-12);
        // members that agree about the target: the candidate's answer tells nothing about it,
        // however much they disagree about the candidate (BALD would still score it)
        let agree = [sure_one, sure_one];
        assert!(mutual_information(&split, &agree).abs() < 1e-12);
        assert!(bald(&split) > 0.6);
        // disagreement on the target that the candidate's answer does not track: nothing
        let split4 = [sure_one, sure_one, sure_two, sure_two];
        let cross = [sure_one, sure_two, sure_one, sure_two];
        assert!(mutual_information(&split4, &cross).abs() < 1e-12);
        assert!((mutual_information(&split4, &split4) - std::f64::consts::LN_2).abs() < 1e-12);
    }

    #[test]
    fn a_deep_ensemble_trains_every_member_on_all_answers_as_long_as_the_final_model() {
        let deep = SelectionConfig::new(Strategy::Epig);
        assert_eq!(deep.member_training(90), TrainConfig::CALIBRATED_FEATURE);
        assert_eq!(deep.members(), 8);
        let capped = SelectionConfig { deep_steps: Some(600), ..deep };
        assert_eq!(capped.member_training(90).epochs, 200, "600 steps over 3 batches an epoch");
        let bootstrap = SelectionConfig::new(Strategy::Information);
        assert_eq!((bootstrap.members(), bootstrap.member_training(90).epochs), (4, 500));
        assert_eq!(bootstrap.member_training(300).epochs, 150);
        assert!(Strategy::ALL[3..].iter().all(|s| s.deep()) && !Strategy::Information.deep());
        // every name parses back
        for s in Strategy::ALL {
            assert_eq!(s.name().parse::<Strategy>(), Ok(s));
        }
        assert!("bald".parse::<Strategy>().is_err());
    }

    /// Rows of `n` random states; row values in [0, 1].
    fn random_rows(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n * W).map(|_| rng.random::<f32>()).collect()
    }

    #[test]
    fn a_k_centre_batch_spreads_over_the_best_scored_pairs() {
        // 40 candidate pairs over 8 base states, each row a base state plus noise of 0.01: the
        // 10 best-scored candidates are near-copies of one pair, the next 10 of another, the
        // rest of six others. Plain top scores would ask four near-copies.
        let base = random_rows(8, 1);
        let mut rows = Vec::new();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for i in 0..80 {
            let cluster = if i < 20 {
                i % 2
            } else if i < 40 {
                2 + i % 2
            } else {
                4 + (i / 2) % 4
            };
            rows.extend(base[cluster * W..(cluster + 1) * W].iter().map(|v| v + 0.01 * rng.random::<f32>()));
        }
        let eligible: Vec<usize> = (0..80).collect();
        let pool = QueryPool { rows: &rows, eligible: &eligible };
        let candidates: Vec<(u32, u32)> = (0..40u32).map(|k| (2 * k, 2 * k + 1)).collect();
        // best first: 8 of the first kind, 4 of the second, 4 of the others
        let order: Vec<usize> = (0..8).chain(10..14).chain(20..24).chain(8..10).chain(14..20).chain(24..40).collect();
        let copies = |a: usize, b: usize| pool.pair_distance(candidates[a], candidates[b]) < 0.05;
        assert!(copies(0, 1) && copies(0, 7) && !copies(0, 10) && !copies(10, 20));
        let picked = k_centre(&pool, &candidates, &order, 4);
        let batch = &picked[..4];
        assert_eq!(batch[0], 0, "the best first");
        for (i, &a) in batch.iter().enumerate() {
            assert!(order[..16].contains(&a), "{batch:?}: from the top 16 (4 x 4) only");
            for &b in &batch[i + 1..] {
                assert!(!copies(a, b), "{batch:?}: {a} and {b} are near-copies");
            }
        }
        // the rest follows, every candidate once
        let mut sorted = picked.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..40).collect::<Vec<_>>());
        assert_eq!(k_centre(&pool, &candidates, &order, 1), order, "one query: the best");
    }

    #[test]
    fn pairs_aimed_at_contexts_hold_the_pose_or_the_scene() {
        let rows = random_rows(400, 3);
        let eligible: Vec<usize> = (0..400).collect();
        let pool = QueryPool { rows: &rows, eligible: &eligible };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let part = |(a, b): (u32, u32), r: std::ops::Range<usize>| rms(&pool.row(a)[r.clone()], &pool.row(b)[r]);
        let mean = |pairs: &[(u32, u32)], r: std::ops::Range<usize>| {
            pairs.iter().map(|&p| part(p, r.clone())).sum::<f32>() / pairs.len() as f32
        };
        let uniform: Vec<(u32, u32)> = (0..100).map(|_| pool.draw(&mut rng)).collect();
        let pose_held: Vec<(u32, u32)> = (0..100).map(|_| pool.draw_aimed(&mut rng, true, 64)).collect();
        let scene_held: Vec<(u32, u32)> = (0..100).map(|_| pool.draw_aimed(&mut rng, false, 64)).collect();
        // In 12 random dimensions the closest of 64 states is not close: "held" is about two
        // thirds of a random pair's distance, as far as a pool of random states allows.
        assert!(mean(&pose_held, POSE) < 0.75 * mean(&uniform, POSE), "the pose is held");
        assert!(mean(&pose_held, SCENE) > mean(&uniform, SCENE), "the scene changes");
        assert!(mean(&scene_held, SCENE) < 0.75 * mean(&uniform, SCENE), "the scene and context are held");
        assert!(mean(&scene_held, POSE) > mean(&uniform, POSE), "the pose moves");
        assert!(pose_held.iter().chain(&scene_held).all(|(a, b)| a != b));
    }

    #[test]
    fn a_mixture_asks_half_of_a_batch_uniformly() {
        let data = Dataset::new(Environment::Cup, 600, 1, 2).unwrap();
        let answered = sequence(&data, 0, &SelectionConfig::new(Strategy::Uniform), 12, 3);
        let pool = QueryPool { rows: &data.table.calibrated_rows[0], eligible: &data.split.train };
        let config =
            SelectionConfig { candidates: 60, deep_steps: Some(200), ..SelectionConfig::new(Strategy::EpigMixed) };
        let batch = choose(&pool, &answered, &config, 10, 1).unwrap();
        let uniform = batch.iter().filter(|c| c.strategy == Strategy::Uniform && c.score.is_none()).count();
        assert_eq!((batch.len(), uniform), (10, 5));
        // one at a time, about every other query is uniform
        let singles: usize = (0..40u64)
            .map(|seed| choose(&pool, &answered, &config, 1, seed).unwrap()[0].score.is_none() as usize)
            .sum();
        assert!((10..=30).contains(&singles), "{singles} of 40 uniform");
    }

    #[test]
    fn the_three_way_answer_and_its_equal_band() {
        let p = three_way(0.0, 0.0);
        assert!((p[0] - 0.5).abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - 0.5).abs() < 1e-12);
        let p = three_way(0.0, 1.0);
        // P(1) = P(2) = sigmoid(-1); equal the rest
        let s = 1.0 / (1.0 + 1f64.exp());
        assert!((p[0] - s).abs() < 1e-9 && (p[1] - (1.0 - 2.0 * s)).abs() < 1e-9);
        // information: members that agree carry none, members that disagree carry some
        let agree = [[0.9f64, 0.05, 0.05], [0.9, 0.05, 0.05]];
        let split = [[0.9f64, 0.05, 0.05], [0.05, 0.05, 0.9]];
        let bald = |ps: &[[f64; 3]; 2]| {
            let mean: [f64; 3] = std::array::from_fn(|i| (ps[0][i] + ps[1][i]) / 2.0);
            entropy(&mean) - (entropy(&ps[0]) + entropy(&ps[1])) / 2.0
        };
        assert!(bald(&agree).abs() < 1e-12 && bald(&split) > 0.3);
        // the fitted band reproduces the equal share
        let diffs = vec![vec![-2.0f32, -0.5, 0.0, 0.3, 1.0, 3.0]];
        let delta = fit_equal_band(&diffs, 0.25);
        let share = diffs[0].iter().map(|&d| three_way(d, delta)[1]).sum::<f64>() / 6.0;
        assert!((share - 0.25).abs() < 1e-4, "{share}");
        assert_eq!(fit_equal_band(&diffs, 0.0), 0.0);
    }
}
