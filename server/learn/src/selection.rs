//! Active selection of contextual feature queries: given the answers so far and a pool of
//! candidate states, which pair to ask next.
//!
//! The paper drew every query uniformly and named active selection as future work. Here an
//! ensemble of small calibrated-feature networks, each trained on a bootstrap of the answers with
//! its own seed, predicts the answer to every candidate pair; a pair is worth asking when the
//! members disagree about it ([`Strategy::Disagreement`]) or when its answer is expected to tell
//! the most about which member is right ([`Strategy::Information`], the mutual information
//! between the answer and the model). Both read the answer as three-way: state 1, state 2 or
//! equal, with an equal band fitted to the share of equal answers given so far. A warm-up of
//! uniform queries comes first (an ensemble trained on a handful of answers knows nothing), and
//! no pair is asked that nearly repeats one already asked.
//!
//! A choice is a pure function of the pool, the answers, the configuration and the seed: the same
//! answers give the same next pair on any machine and thread count.

use crate::calibrated::{CalibratedFeature, InputSpace};
use crate::ensemble::{Member, train_ensemble};
use crate::preference::{Pair, TrainConfig};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub mod experiment;

/// How the next query is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// Uniformly from the pool, as the paper did.
    Uniform,
    /// The pair whose expected answer the ensemble's members disagree on most (the variance over
    /// members of P(state 1) - P(state 2)).
    Disagreement,
    /// The pair whose answer carries the most expected information about the model: the entropy
    /// of the ensemble's mean three-way answer minus the members' mean entropy (BALD).
    Information,
}

impl Strategy {
    /// Every strategy, uniform first.
    pub const ALL: [Strategy; 3] = [Strategy::Uniform, Strategy::Disagreement, Strategy::Information];

    /// The name protocols, the CLI and the exports use.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Uniform => "uniform",
            Strategy::Disagreement => "disagreement",
            Strategy::Information => "information",
        }
    }
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of [`Strategy::ALL`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a selection strategy (uniform, disagreement, information)")]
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
    /// Members of the ensemble.
    pub ensemble: usize,
    /// Candidate pairs drawn from the pool and scored for each choice.
    pub candidates: usize,
    /// A pair whose two states both lie within this root-mean-square distance (over the model's
    /// input row, every value in [0, 1]) of an asked pair's, either way round, is not asked.
    pub min_distance: f32,
    /// Gradient steps per member: a member sees `steps / batches per epoch` epochs, at most the
    /// paper's 500, so the ensemble's cost stops growing with the answers.
    pub steps: usize,
}

impl SelectionConfig {
    /// The defaults for `strategy`: 10 uniform queries first, 4 members of 1,500 steps each, 400
    /// candidates, duplicates within 0.02.
    pub const fn new(strategy: Strategy) -> SelectionConfig {
        SelectionConfig { strategy, warmup: 10, ensemble: 4, candidates: 400, min_distance: 0.02, steps: 1500 }
    }

    /// The members' training: the calibrated-feature settings (Appendix A), with the epochs
    /// that give about [`SelectionConfig::steps`] steps on `answers` answers.
    pub fn member_training(&self, answers: usize) -> TrainConfig {
        let base = TrainConfig::CALIBRATED_FEATURE;
        let batches = answers.div_ceil(base.batch).max(1);
        TrainConfig { epochs: (self.steps / batches).clamp(1, base.epochs), ..base }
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
    /// What chose it: the strategy, or uniform during the warm-up.
    pub strategy: Strategy,
    /// The strategy's score of the pair (higher: more worth asking).
    pub score: Option<f64>,
}

const W: usize = InputSpace::CALIBRATED_WIDTH;

impl QueryPool<'_> {
    fn row(&self, i: u32) -> &[f32] {
        &self.rows[i as usize * W..(i as usize + 1) * W]
    }

    fn near(&self, a: u32, b: u32, min_distance: f32) -> bool {
        if a == b {
            return true;
        }
        let sq: f32 = self.row(a).iter().zip(self.row(b)).map(|(x, y)| (x - y) * (x - y)).sum();
        (sq / W as f32).sqrt() < min_distance
    }

    /// Whether `(a, b)` nearly repeats `(c, d)` in either order.
    fn repeats(&self, (a, b): (u32, u32), (c, d): (u32, u32), min_distance: f32) -> bool {
        (self.near(a, c, min_distance) && self.near(b, d, min_distance))
            || (self.near(a, d, min_distance) && self.near(b, c, min_distance))
    }

    fn draw(&self, rng: &mut ChaCha8Rng) -> (u32, u32) {
        let a = rng.random_range(0..self.eligible.len());
        let mut b = rng.random_range(0..self.eligible.len() - 1);
        if b >= a {
            b += 1;
        }
        (self.eligible[a] as u32, self.eligible[b] as u32)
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
    let uniform = config.strategy == Strategy::Uniform || answered.len() < config.warmup || config.ensemble < 2;
    let mut out: Vec<Choice> = Vec::with_capacity(count);
    if uniform {
        // Bounded retries: a pool of near-identical states must not loop forever.
        let mut tries = 0;
        while out.len() < count && tries < 100 * count.max(1) {
            tries += 1;
            let pair = pool.draw(&mut rng);
            if fresh(pair, &asked, &out) {
                out.push(Choice { first: pair.0, second: pair.1, strategy: Strategy::Uniform, score: None });
            }
        }
        return Ok(out);
    }
    let ensemble = Ensemble::train(pool.rows, answered, config, rng.random());
    let mut candidates: Vec<(u32, u32)> = Vec::with_capacity(config.candidates);
    let mut tries = 0;
    while candidates.len() < config.candidates && tries < 20 * config.candidates.max(1) {
        tries += 1;
        let pair = pool.draw(&mut rng);
        if fresh(pair, &asked, &[]) {
            candidates.push(pair);
        }
    }
    let scores = ensemble.scores(pool.rows, &candidates, config.strategy);
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    // Highest score first; equal scores keep their draw order, so the choice is deterministic.
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    for k in order {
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

/// Members trained on bootstraps of the answers, and the equal band fitted to them.
struct Ensemble {
    members: Vec<crate::nn::Mlp>,
    /// Half-width of the equal band on the logit difference.
    delta: f32,
}

impl Ensemble {
    fn train(rows: &[f32], answered: &[Pair], config: &SelectionConfig, seed: u64) -> Ensemble {
        let training = config.member_training(answered.len());
        let members: Vec<Member> = (0..config.ensemble as u64)
            .map(|k| {
                let member_seed = seed.wrapping_add(k.wrapping_mul(0xA24B_AED4_963E_E407));
                let mut rng = ChaCha8Rng::seed_from_u64(member_seed);
                let bootstrap: Vec<Pair> =
                    (0..answered.len()).map(|_| answered[rng.random_range(0..answered.len())]).collect();
                Member { net: CalibratedFeature::init_net(member_seed), pairs: bootstrap, seed: member_seed }
            })
            .collect();
        let members: Vec<crate::nn::Mlp> =
            train_ensemble(members, rows, &training).into_iter().map(|t| t.net).collect();
        let diffs = differences(&members, rows, &answered.iter().map(|p| (p.first, p.second)).collect::<Vec<_>>());
        let equal_share = answered.iter().filter(|p| p.label == 0.5).count() as f64 / answered.len().max(1) as f64;
        Ensemble { members, delta: fit_equal_band(&diffs, equal_share) }
    }

    fn scores(&self, rows: &[f32], candidates: &[(u32, u32)], strategy: Strategy) -> Vec<f64> {
        let diffs = differences(&self.members, rows, candidates);
        // Each member's logits span a scale of its own: its gaps are read as shares of its span
        // over the candidates' states, the calibrated values the model will show.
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
        let k = self.members.len() as f64;
        (0..candidates.len())
            .map(|c| {
                let answers: Vec<[f64; 3]> = diffs.iter().map(|d| three_way(d[c], self.delta)).collect();
                match strategy {
                    Strategy::Uniform => 0.0,
                    Strategy::Disagreement => {
                        let gaps: Vec<f64> = (0..diffs.len()).map(|m| f64::from(diffs[m][c]) / spans[m]).collect();
                        let mean = gaps.iter().sum::<f64>() / k;
                        gaps.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / k
                    }
                    Strategy::Information => {
                        let mut mean = [0.0; 3];
                        for p in &answers {
                            for i in 0..3 {
                                mean[i] += p[i] / k;
                            }
                        }
                        entropy(&mean) - answers.iter().map(entropy).sum::<f64>() / k
                    }
                }
            })
            .collect()
    }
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
    use crate::metrics::mse;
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

    /// A feature that is a smooth ramp in one of the 24 input values (a sigmoid of slope 5 around
    /// 0.35) over 600 random input rows: the other 23 values are noise the ensemble's members
    /// disagree about, and the pairs they disagree on teach which value matters. (On the paper's
    /// environments the strategies mostly do not help: docs/active.md.)
    fn step_problem(seed: u64) -> (Vec<f32>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let rows: Vec<f32> = (0..600 * W).map(|_| rng.random::<f32>()).collect();
        let truth = rows.chunks_exact(W).map(|r| 1.0 / (1.0 + (-5.0 * (f64::from(r[3]) - 0.35)).exp())).collect();
        (rows, truth)
    }

    #[test]
    fn each_strategy_beats_uniform_on_a_small_fixed_problem() {
        let inputs = Dataset::new(Environment::Block, 20, 0, 1).unwrap().inputs;
        let human = SimulatedHuman::default();
        let mse_of = |strategy: Strategy, seed: u64| {
            let (rows, truth) = step_problem(seed);
            let eligible: Vec<usize> = (0..600).collect();
            let pool = QueryPool { rows: &rows, eligible: &eligible };
            let config = SelectionConfig { candidates: 200, ..SelectionConfig::new(strategy) };
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut answered: Vec<Pair> = Vec::new();
            while answered.len() < 30 {
                let count = if answered.len() < config.warmup { config.warmup } else { 2 };
                for c in choose(&pool, &answered, &config, count, seed).unwrap() {
                    let a = human.compare(truth[c.first as usize], truth[c.second as usize], &mut rng);
                    answered.push(Pair { first: c.first, second: c.second, label: a.label() as f32, head: 0 });
                }
            }
            let mut cf = CalibratedFeature::train(
                inputs,
                0,
                &rows,
                answered,
                "step".into(),
                TrainConfig::CALIBRATED_FEATURE,
                seed,
            );
            if strategy != Strategy::Uniform {
                cf.normalize_over(&rows);
            }
            mse(&cf.evaluate_rows(&rows), &truth)
        };
        let mean = |strategy: Strategy| (0..3u64).map(|s| mse_of(strategy, s)).sum::<f64>() / 3.0;
        let uniform = mean(Strategy::Uniform);
        let results: Vec<(Strategy, f64)> =
            [Strategy::Disagreement, Strategy::Information].into_iter().map(|k| (k, mean(k))).collect();
        eprintln!("uniform MSE {uniform:.4}, active {results:?}");
        for (strategy, active) in results {
            assert!(active < uniform, "{strategy}: MSE {active} is not below uniform's {uniform}");
        }
    }

    #[test]
    fn a_choice_is_a_function_of_the_answers_and_the_seed() {
        let data = Dataset::new(Environment::Cup, 600, 1, 2).unwrap();
        let config = SelectionConfig { candidates: 100, steps: 300, ..SelectionConfig::new(Strategy::Information) };
        let answered = sequence(&data, 0, &SelectionConfig::new(Strategy::Uniform), 12, 3);
        let pool = QueryPool { rows: &data.table.calibrated_rows[0], eligible: &data.split.train };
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
            let config = SelectionConfig { steps: 100, candidates: 50, ..SelectionConfig::new(strategy) };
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
