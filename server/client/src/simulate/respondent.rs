//! How a simulated participant answers: their own preference of each feature (the ground truth,
//! or with personal preferences their variant of it), their own reward in a reward round, and a
//! model of what their questionnaires say.

use super::SimulateError;
use attune_http::walk::Respondent;
use attune_sim::{Answer, BaseFeature, Environment, Normalization, SimulatedHuman, State, StateSet};
use attune_study::protocol::Questionnaire;
use attune_study::screen::RoundInfo;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;

/// A standard normal draw (Box-Muller): the rating noise.
pub(crate) fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// The ground-truth feature a simulated participant answers a round's queries with.
pub(crate) struct Preference {
    pub(crate) normalization: Normalization,
    /// States of the environment (a rater compares models on them).
    pub(crate) states: Vec<State>,
}

/// Every environment's reference states, sampled once for a run.
pub(crate) type Preferences = HashMap<Environment, Preference>;

/// An environment's reference states and their normalisation.
pub(crate) fn preference(env: Environment) -> Result<Preference, SimulateError> {
    let set = StateSet::sample(env, 2000, 0, 2, |_| {})?;
    Ok(Preference { normalization: set.normalization, states: set.states.iter().map(|s| s.state).collect() })
}

/// The index of `feature` among `env`'s features, as the ground truth orders them.
pub(crate) fn feature_index(env: Environment, feature: BaseFeature) -> Result<usize, SimulateError> {
    env.features().iter().position(|&f| f == feature).ok_or(SimulateError::NoFeature { env, feature: feature.name() })
}

/// The share of participants holding the general preference of a feature with personal
/// preferences: the paper's study found 6 of 12 (human) and 7 of 12 (stove).
const GENERAL_SHARE: f64 = 0.5;

/// Participant `seed`'s preference for feature `index` of `env`: the ground truth, or (with
/// personal preferences) their own variant of it, drawn from the seed, the environment and the
/// feature, so the same participant answers and rates by the same preference.
pub(crate) fn preference_of(personal: bool, seed: u64, env: Environment, index: usize) -> attune_sim::PersonalTruth {
    let feature = env.ground_truth()[index];
    if !personal {
        return attune_sim::PersonalTruth { feature, variant: attune_sim::Variant::General };
    }
    let env_code = Environment::ALL.iter().position(|&e| e == env).unwrap_or(0) as u64;
    let draw = seed.wrapping_mul(1_000_003).wrapping_add(env_code * 8 + index as u64);
    let variant = attune_sim::population(1, GENERAL_SHARE, 0.0, draw)[0];
    attune_sim::PersonalTruth { feature, variant }
}

/// A state's value under a personal preference of feature `index`.
pub(crate) fn personal_value(truth: &attune_sim::PersonalTruth, norm: &Normalization, index: usize, s: &State) -> f64 {
    let phi = norm.normalized(s)[index];
    let c = norm.env.context_index(truth.feature.context()).map(|k| f64::from(s.context[k])).unwrap_or(0.0);
    truth.value(phi, c)
}

/// A simulated participant's own reward over a reward round's environment, as
/// `attune experiment reward-round` draws it: weights in [-1, 1] from their seed over their own
/// preference of each feature the round's reward is over (their variant, with personal
/// preferences) and the base value of the others.
pub(crate) struct TrueReward {
    weights: [f64; 3],
    truths: Vec<(usize, attune_sim::PersonalTruth)>,
    norm: Normalization,
}

impl TrueReward {
    /// Participant `seed`'s reward over `env`, their own preference of each feature in `taught`.
    pub(crate) fn of(
        prefs: &Preferences,
        personal: bool,
        seed: u64,
        env: Environment,
        taught: &[BaseFeature],
    ) -> Result<TrueReward, SimulateError> {
        let norm = prefs.get(&env).ok_or(SimulateError::NoPreference(env))?.normalization;
        let truths = taught
            .iter()
            .map(|&f| {
                let i = feature_index(env, f)?;
                Ok((i, preference_of(personal, seed, env, i)))
            })
            .collect::<Result<Vec<_>, SimulateError>>()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7e3a_12d5);
        let weights = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
        Ok(TrueReward { weights, truths, norm })
    }

    /// A state's reward.
    pub(crate) fn value(&self, s: &State) -> f64 {
        let base = self.norm.normalized(s);
        (0..3)
            .map(|i| {
                let v = match self.truths.iter().find(|t| t.0 == i) {
                    Some((_, truth)) => personal_value(truth, &self.norm, i, s),
                    None => base[i],
                };
                self.weights[i] * v
            })
            .sum()
    }

    /// The return of a path of states (STATE_LAYOUT arrays): the sum over its waypoints, as the
    /// paper's induced-trajectory metric sums a trajectory's reward.
    pub(crate) fn path_return(&self, path: &[Vec<f32>]) -> Result<f64, SimulateError> {
        path.iter().map(|v| Ok(self.value(&state_of(v)?))).sum()
    }
}

/// A state from its STATE_LAYOUT array, as the API sends it.
pub(crate) fn state_of(v: &[f32]) -> Result<State, SimulateError> {
    let a: &[f32; attune_sim::STATE_DIM] = v.try_into().map_err(|_| SimulateError::StateLength)?;
    Ok(State::from_array(a))
}

/// How a simulated participant fills in the study's pages: at random, or rating the models by
/// their fit (looked up before each Likert page and ranking, see [`super::fits::round_fits`]).
pub(crate) struct SimulatedRespondent {
    pub(crate) rng: ChaCha8Rng,
    /// Answers every query and check at random (`--inattentive`).
    pub(crate) inattentive: bool,
    /// The fits of the models of the round being inspected, in the order shown.
    pub(crate) fits: Option<Vec<f64>>,
    /// Their own reward in the reward round being done, and the human who compares by it.
    pub(crate) reward: Option<(TrueReward, SimulatedHuman)>,
    /// Questionnaires from a model of the participant's experience (`--ratings fit`) rather
    /// than at random: see [`Experience`].
    pub(crate) experience: Option<Experience>,
}

/// What a simulated participant's questionnaires say, as a stated model rather than noise: one
/// disposition per person (`usability`, `workload`, standard normal, drawn from the seed) and
/// what the round they just answered was like, the share of its queries that were near ties under
/// their own preference (`hard`, see [`HARD_GAP`]; about 1% in the paper's study simulated).
/// SUS sits around the paper's 71 (SD 18 across people) and moves 5 points the other way for each
/// percent of near ties above or below 1%; each NASA-TLX subscale sits at the paper's mean for it,
/// moves by its SD with the person's workload, and mental demand, effort and frustration move 1
/// point with each percent of near ties above or below 1%. Items get normal noise (SD 0.5 of a
/// point) and are rounded into range.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Experience {
    pub(crate) usability: f64,
    pub(crate) workload: f64,
    /// Hard queries and queries answered in the round under way (or last answered).
    pub(crate) hard: (usize, usize),
}

/// The share of near ties a round of the paper's study has for a simulated participant
/// (`scripts/simulated-study` prints it: 1.1% of 3,000 queries).
const TYPICAL_HARD: f64 = 0.01;

/// The paper's NASA-TLX per subscale, mean and SD over its 12 participants (Section 5).
const PAPER_TLX: [(f64, f64); 6] = [(8.0, 5.1), (1.8, 1.9), (9.6, 4.2), (13.8, 3.3), (8.0, 4.9), (4.1, 3.6)];

impl Experience {
    fn hard_share(&self) -> f64 {
        if self.hard.1 == 0 { 0.0 } else { self.hard.0 as f64 / self.hard.1 as f64 }
    }

    fn sus(&self, rng: &mut ChaCha8Rng) -> Vec<i64> {
        let score = (71.0 + 18.0 * self.usability - 500.0 * (self.hard_share() - TYPICAL_HARD)).clamp(0.0, 100.0);
        (0..10)
            .map(|i| {
                let agree = 1.0 + 4.0 * score / 100.0;
                let v = if i % 2 == 0 { agree } else { 6.0 - agree };
                (v + 0.5 * standard_normal(rng)).round().clamp(1.0, 5.0) as i64
            })
            .collect()
    }

    fn tlx(&self, rng: &mut ChaCha8Rng) -> Vec<i64> {
        let harder = 100.0 * (self.hard_share() - TYPICAL_HARD);
        PAPER_TLX
            .iter()
            .enumerate()
            .map(|(i, &(mean, sd))| {
                // mental demand, effort and frustration follow how hard the round was
                let hard = if matches!(i, 0 | 4 | 5) { harder } else { 0.0 };
                (mean + sd * self.workload + hard + 0.5 * standard_normal(rng)).round().clamp(0.0, 20.0) as i64
            })
            .collect()
    }
}

impl Respondent for SimulatedRespondent {
    fn attention_check(&mut self, prompt: &str) -> Answer {
        match self.inattentive {
            true => Answer::ALL[self.rng.random_range(0..3)],
            false => attune_study::checks::asked_in(prompt).unwrap_or(Answer::Equal),
        }
    }
    fn preference(&mut self, _: &RoundInfo) -> String {
        "Keep your distance when it matters more; otherwise I do not mind.".into()
    }
    fn questionnaire(&mut self, questionnaire: Questionnaire, items: usize, min: i64, max: i64) -> Vec<i64> {
        let modelled = match (self.experience, questionnaire) {
            (Some(e), Questionnaire::Sus) => e.sus(&mut self.rng),
            (Some(e), Questionnaire::NasaTlx) => e.tlx(&mut self.rng),
            (None, _) => Vec::new(),
        };
        if modelled.len() == items && modelled.iter().all(|v| (min..=max).contains(v)) {
            return modelled;
        }
        (0..items).map(|_| self.rng.random_range(min..=max)).collect()
    }
    fn likert(&mut self, _: &RoundInfo, position: usize, items: usize, min: i64, max: i64) -> Vec<i64> {
        match self.fits.as_ref().and_then(|f| f.get(position)).copied() {
            None => (0..items).map(|_| self.rng.random_range(min..=max)).collect(),
            Some(a) => (0..items)
                .map(|item| {
                    let noise = standard_normal(&mut self.rng) * 0.75;
                    let v = (1.0 + 6.0 * (2.0 * a - 1.0).clamp(0.0, 1.0) + noise).round().clamp(1.0, 7.0) as i64;
                    if item == 1 { 8 - v } else { v }
                })
                .collect(),
        }
    }
    fn behaviour(
        &mut self,
        _: &attune_study::screen::RewardRoundInfo,
        waypoints: &[Vec<Vec<f32>>],
        min: i64,
        max: i64,
    ) -> (Answer, Vec<i64>) {
        let returns: Option<Vec<f64>> = match (&self.reward, self.inattentive) {
            (Some((truth, _)), false) => waypoints.iter().map(|p| truth.path_return(p).ok()).collect(),
            _ => None,
        };
        let (Some(r), Some((_, human))) = (returns.filter(|r| r.len() == 2), &self.reward) else {
            let answer = Answer::ALL[self.rng.random_range(0..3)];
            return (answer, (0..waypoints.len()).map(|_| self.rng.random_range(min..=max)).collect());
        };
        // Which moved as they wanted: their comparison of the two returns, as of two states; how
        // well: 4 for a tie, up to 3 points either way by the gap relative to the returns' size.
        let answer = human.compare(r[0], r[1], &mut self.rng);
        let gap = (r[0] - r[1]) / (r[0].abs() + r[1].abs()).max(1e-9);
        let mid = f64::from((min + max) as i32) / 2.0;
        let half = f64::from((max - min) as i32) / 2.0;
        let rate = |d: f64| (mid + half * d).round().clamp(min as f64, max as f64) as i64;
        (answer, vec![rate(gap), rate(-gap)])
    }
    fn ranking(&mut self, _: &RoundInfo, models: usize) -> Vec<i64> {
        match self.fits.as_ref().filter(|f| f.len() == models) {
            None => {
                let mut ranks: Vec<i64> = (1..=models as i64).collect();
                rand::seq::SliceRandom::shuffle(ranks.as_mut_slice(), &mut self.rng);
                ranks
            }
            Some(f) => {
                // rank 1 = the best fit; ties broken by position
                let mut order: Vec<usize> = (0..models).collect();
                order.sort_by(|&a, &b| f[b].total_cmp(&f[a]).then(a.cmp(&b)));
                let mut ranks = vec![0i64; models];
                for (r, &i) in order.iter().enumerate() {
                    ranks[i] = r as i64 + 1;
                }
                ranks
            }
        }
    }
}

/// Two states closer than this under a participant's preference (but not equal) make a query
/// hard for them: a near tie they must look closely to decide.
pub(crate) const HARD_GAP: f64 = 0.05;

#[cfg(test)]
mod experience_tests {
    use super::*;

    #[test]
    fn personal_preferences_are_seeded_and_about_half_general() {
        let general = preference_of(false, 5, Environment::Utensil, 0);
        assert_eq!(general.variant, attune_sim::Variant::General);
        let people: Vec<attune_sim::Variant> =
            (0..200).map(|seed| preference_of(true, seed, Environment::Utensil, 0).variant).collect();
        let again: Vec<attune_sim::Variant> =
            (0..200).map(|seed| preference_of(true, seed, Environment::Utensil, 0).variant).collect();
        assert_eq!(people, again, "the same participant holds the same preference");
        let shared = people.iter().filter(|v| **v == attune_sim::Variant::General).count();
        assert!((70..=130).contains(&shared), "{shared} of 200 hold the general preference");
    }

    #[test]
    fn a_harder_round_reads_as_less_usable_and_more_demanding() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let easy = Experience { usability: 0.0, workload: 0.0, hard: (0, 100) };
        let hard = Experience { hard: (5, 100), ..easy };
        let mean = |v: Vec<i64>| v.iter().sum::<i64>() as f64 / v.len() as f64;
        let sus = |e: &Experience, rng: &mut ChaCha8Rng| {
            (0..50).map(|_| attune_study::analysis::sus_score(&e.sus(rng)).unwrap()).sum::<f64>() / 50.0
        };
        assert!(sus(&easy, &mut rng) > sus(&hard, &mut rng) + 20.0);
        let mental = |e: &Experience, rng: &mut ChaCha8Rng| mean((0..50).map(|_| e.tlx(rng)[0]).collect());
        assert!(mental(&hard, &mut rng) > mental(&easy, &mut rng) + 4.0);
        // at the paper's disposition and a typical round, SUS is about the paper's 71
        let typical = Experience { hard: (1, 100), ..easy };
        assert!((sus(&typical, &mut rng) - 71.0).abs() < 4.0);
    }
}
