//! A reward round (`kind = "reward"`): after a participant's feature rounds, reward queries in
//! one environment over the calibrated features they taught there, and the robot's behaviour
//! under the learned reward to compare.
//!
//! This is the round's description and its checks against the protocol's feature rounds. A
//! protocol lists its reward rounds after its feature rounds (`[[rounds]]` with `kind =
//! "reward"`); every participant does them in file order once their feature rounds are done.

use super::parse::Problem;
use super::{Round, RoundId};
use attune_sim::{
    ContextElement, Environment, SampledState, State, StateSet, TrajectoryOptions, TrajectorySet,
    trajectory_set_between,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use std::collections::BTreeMap;

/// Frames of one behaviour's animation: 3 s at 12 frames a second.
pub const BEHAVIOUR_FRAMES: usize = 36;

/// Frames a second the browser plays a behaviour at.
pub const BEHAVIOUR_FPS: usize = 12;

/// Trajectories generated per inspection context, as the paper's metric generates them.
pub const TRAJECTORIES_PER_CONTEXT: usize = 100;

/// The paper's reward query budgets (M_REW): 5 to 50.
pub const REWARD_QUERIES: std::ops::RangeInclusive<usize> = 5..=50;

/// At most this many contexts are compared: each is two animations and a page of questions.
pub const MAX_REWARD_CONTEXTS: usize = 8;

/// A validated reward round.
#[derive(Clone, Debug, PartialEq)]
pub struct RewardRound {
    /// Identifier, unique in the protocol.
    pub id: RoundId,
    /// The environment.
    pub environment: Environment,
    /// Per feature index of the environment, the earlier round whose calibrated feature the
    /// reward reads (the participant's model after that round's last answer count).
    pub taught: Vec<(usize, RoundId)>,
    /// Feature indices read as their normalised base values.
    pub base: Vec<usize>,
    /// Reward queries asked.
    pub queries: usize,
    /// The contexts the behaviours are compared in: a value of each of the environment's two
    /// context elements, each one of its discrete values.
    pub contexts: Vec<[f64; 2]>,
    /// What the calibrated reward's behaviour is compared with.
    pub comparison: RewardComparison,
    /// The question of each reward query.
    pub prompt: String,
}

/// The reward a round's calibrated one is compared with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RewardComparison {
    /// The same answers, a reward over the base features (no calibration): `comparison = "base"`.
    BaseFeatures,
    /// The same answers, a reward over the taught rounds' models after this many answers
    /// (`comparison = { models_after = N }`, a count every taught round trains a model at).
    ModelsAfter(usize),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRewardRound {
    kind: String,
    id: String,
    environment: String,
    features_from: Vec<String>,
    #[serde(default)]
    base_features: Vec<String>,
    queries: usize,
    inspection_contexts: Vec<BTreeMap<String, f64>>,
    comparison: Option<RawComparison>,
    prompt: Option<String>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawComparison {
    Named(String),
    ModelsAfter { models_after: usize },
}

impl RewardRound {
    /// The default question of a reward query.
    pub const DEFAULT_PROMPT: &str = "Which state do you prefer overall?";

    /// Reads the `rounds[at]` table of a protocol as a reward round after its feature rounds
    /// `earlier` and reward rounds `rewards`.
    pub(super) fn from_table(
        at: usize,
        table: toml::Table,
        earlier: &[Round],
        rewards: &[RewardRound],
    ) -> Result<RewardRound, Problem> {
        let fail = |key: &str, problem: String| Problem {
            key: format!("rounds[{at}]{}{key}", if key.is_empty() { "" } else { "." }),
            problem,
        };
        let raw: RawRewardRound =
            toml::Value::Table(table).try_into().map_err(|e: toml::de::Error| fail("", e.message().to_string()))?;
        if raw.kind != "reward" {
            return Err(fail("kind", format!("`{}` is not a round kind here (expected reward)", raw.kind)));
        }
        let id = RoundId::parse(&raw.id).map_err(|e| fail("id", e.to_string()))?;
        if earlier.iter().any(|r| r.id == id) || rewards.iter().any(|r| r.id == id) {
            return Err(fail("id", format!("`{id}` is used by an earlier round")));
        }
        let environment: Environment = raw.environment.parse().map_err(|e| fail("environment", format!("{e}")))?;
        let taught = taught_features(&raw.features_from, environment, earlier).map_err(|p| fail("features_from", p))?;
        let base = base_features(&raw.base_features, environment, &taught).map_err(|p| fail("base_features", p))?;
        if !REWARD_QUERIES.contains(&raw.queries) {
            return Err(fail(
                "queries",
                format!(
                    "{} is outside {}..={} (the paper's M_REW)",
                    raw.queries,
                    REWARD_QUERIES.start(),
                    REWARD_QUERIES.end()
                ),
            ));
        }
        let contexts = contexts(environment, &raw.inspection_contexts).map_err(|p| fail("inspection_contexts", p))?;
        let comparison = comparison(raw.comparison, &taught, earlier).map_err(|p| fail("comparison", p))?;
        let prompt = raw.prompt.unwrap_or_else(|| Self::DEFAULT_PROMPT.to_string());
        if prompt.trim().is_empty() {
            return Err(fail("prompt", "must not be empty".into()));
        }
        Ok(RewardRound { id, environment, taught, base, queries: raw.queries, contexts, comparison, prompt })
    }
}

/// The features a reward round's `features_from` names: per earlier feature round, the feature
/// it teaches and the round; all in `environment`, each feature once, over one reference state
/// set, at least one.
fn taught_features(
    names: &[String],
    environment: Environment,
    earlier: &[Round],
) -> Result<Vec<(usize, RoundId)>, String> {
    let mut taught: Vec<(usize, RoundId)> = Vec::new();
    for name in names {
        let r = earlier
            .iter()
            .find(|r| r.id.as_str() == name)
            .ok_or_else(|| format!("`{name}` is not an earlier feature round"))?;
        if r.environment != environment {
            return Err(format!(
                "round `{name}` teaches in the {} environment, this round is in {environment}",
                r.environment
            ));
        }
        if taught.iter().any(|t| t.0 == r.feature_index) {
            return Err(format!("two rounds teach `{}`", r.feature));
        }
        // One reward reads every feature over one state space: the rounds' models must scale
        // their inputs alike.
        if let Some(first) = taught.first().and_then(|(_, id)| earlier.iter().find(|e| &e.id == id))
            && first.reference_states != r.reference_states
        {
            return Err(format!(
                "rounds `{}` and `{name}` have different reference_states ({} and {}); a reward reads its features over one",
                first.id, first.reference_states, r.reference_states
            ));
        }
        taught.push((r.feature_index, r.id.clone()));
    }
    if taught.is_empty() {
        return Err("needs at least one feature round: the reward is over what was taught".into());
    }
    Ok(taught)
}

/// The features a reward round reads at their base value (`base_features`): the environment's,
/// none taught or named twice. The reward is linear in every feature of the environment (the
/// paper's): each is read either as taught or as its base value, and the protocol says which.
fn base_features(
    names: &[String],
    environment: Environment,
    taught: &[(usize, RoundId)],
) -> Result<Vec<usize>, String> {
    let features = environment.features();
    let mut base = Vec::new();
    for name in names {
        let k = features.iter().position(|f| f.name() == name).ok_or_else(|| {
            let have: Vec<&str> = features.iter().map(|f| f.name()).collect();
            format!("`{name}` is not a feature of the {environment} environment ({})", have.join(", "))
        })?;
        if taught.iter().any(|t| t.0 == k) || base.contains(&k) {
            return Err(format!("`{name}` is named twice (taught or listed already)"));
        }
        base.push(k);
    }
    if let Some(left) = (0..features.len()).find(|k| !base.contains(k) && taught.iter().all(|t| t.0 != *k)) {
        return Err(format!(
            "`{}` is neither taught (features_from) nor listed: the reward reads every feature of the environment",
            features[left].name()
        ));
    }
    Ok(base)
}

/// What a reward round's reward is compared with (`comparison`): base features by default, or
/// the taught rounds' models after a number of answers each of them trains.
fn comparison(
    raw: Option<RawComparison>,
    taught: &[(usize, RoundId)],
    earlier: &[Round],
) -> Result<RewardComparison, String> {
    match raw {
        None => Ok(RewardComparison::BaseFeatures),
        Some(RawComparison::Named(n)) if n == "base" => Ok(RewardComparison::BaseFeatures),
        Some(RawComparison::Named(n)) => Err(format!("`{n}` is not a comparison (`base` or {{ models_after = N }})")),
        Some(RawComparison::ModelsAfter { models_after }) => {
            let missing = taught.iter().find(|(_, id)| {
                earlier.iter().find(|r| &r.id == id).is_none_or(|r| !r.models_after.contains(&models_after))
            });
            match missing {
                Some((_, id)) => Err(format!("round `{id}` trains no model after {models_after} answers")),
                None => Ok(RewardComparison::ModelsAfter(models_after)),
            }
        }
    }
}

impl RewardRound {
    /// The round's seed within a protocol seeded `seed`: from its id, so adding a round before
    /// it never changes what it draws.
    fn seed(&self, seed: u64) -> u64 {
        let id = self
            .id
            .as_bytes()
            .iter()
            .fold(0xcbf2_9ce4_8422_2325_u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
        seed.wrapping_mul(1_000_003) ^ id ^ 0x7e3a_7d5e
    }

    /// The reward queries' pairs, the same for every participant: two different states of `set`
    /// (the round's environment) per query, both in one context whose elements each take a
    /// seeded discrete value, as the paper draws reward queries over its discretised contexts.
    pub fn query_pairs(&self, seed: u64, set: &StateSet) -> Vec<(SampledState, SampledState)> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed(seed));
        let elements = self.environment.context_elements();
        let n = set.states.len();
        (0..self.queries)
            .map(|_| {
                let context: [f32; 2] = std::array::from_fn(|k| {
                    let values = elements[k].discrete_values();
                    values[rng.random_range(0..values.len())] as f32
                });
                let a = rng.random_range(0..n);
                let mut b = rng.random_range(0..n);
                while b == a && n > 1 {
                    b = rng.random_range(0..n);
                }
                let in_context = |s: &SampledState| SampledState { state: State { context, ..s.state }, ..*s };
                (in_context(&set.states[a]), in_context(&set.states[b]))
            })
            .collect()
    }

    /// Per inspection context, the trajectories the robot chooses among there: one start and
    /// goal for the whole round (the same task in every context, so the contexts alone tell the
    /// behaviours apart), seeded, [`TRAJECTORIES_PER_CONTEXT`] trajectories of 10 waypoints.
    pub fn inspection_sets(&self, seed: u64, set: &StateSet) -> Vec<TrajectorySet> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed(seed) ^ 0x1a5e);
        let n = set.states.len();
        let start = rng.random_range(0..n);
        let mut goal = rng.random_range(0..n);
        while goal == start && n > 1 {
            goal = rng.random_range(0..n);
        }
        let opts = TrajectoryOptions { per_set: TRAJECTORIES_PER_CONTEXT, ..TrajectoryOptions::default() };
        self.contexts
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let context = [c[0] as f32, c[1] as f32];
                trajectory_set_between(set, start, goal, context, &opts, self.seed(seed) ^ (k as u64 + 1))
            })
            .collect()
    }
}

/// Each inspection context: a discrete value of each of the environment's context elements.
fn contexts(env: Environment, given: &[BTreeMap<String, f64>]) -> Result<Vec<[f64; 2]>, String> {
    if given.is_empty() || given.len() > MAX_REWARD_CONTEXTS {
        return Err(format!("{} contexts; give 1 to {MAX_REWARD_CONTEXTS}", given.len()));
    }
    let elements: [ContextElement; 2] = env.context_elements();
    let mut out: Vec<[f64; 2]> = Vec::new();
    for (k, c) in given.iter().enumerate() {
        if let Some(other) = c.keys().find(|name| elements.iter().all(|e| e.name() != name.as_str())) {
            let have: Vec<&str> = elements.iter().map(|e| e.name()).collect();
            return Err(format!("[{k}]: `{other}` is not a context of the {env} environment ({})", have.join(", ")));
        }
        let mut value = [0.0; 2];
        for (slot, e) in elements.iter().enumerate() {
            let v = *c.get(e.name()).ok_or_else(|| format!("[{k}]: needs a value of `{}`", e.name()))?;
            let discrete = e.discrete_values();
            value[slot] = discrete.iter().copied().find(|d| (d - v).abs() < 0.01).ok_or_else(|| {
                let have: Vec<String> = discrete.iter().map(|d| format!("{d:.3}")).collect();
                format!("[{k}]: {v} is not one of {e}'s discrete values ({})", have.join(", "))
            })?;
        }
        if out.contains(&value) {
            return Err(format!("[{k}]: the same context twice"));
        }
        out.push(value);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Protocol;
    use attune_sim::StateSet;

    fn hri26() -> String {
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/hri26.toml"))
            .unwrap()
    }

    /// The paper's protocol with `round` after its three feature rounds.
    fn with(round: &str) -> Result<Protocol, crate::protocol::ProtocolError> {
        Protocol::parse("hri26.toml", &format!("{}\n[[rounds]]\n{round}", hri26()))
    }

    const ROUND: &str = r#"
kind = "reward"
id = "reward"
environment = "utensil"
features_from = ["human", "stove"]
base_features = ["point"]
queries = 20
inspection_contexts = [{ heat = 0.0, sharpness = 1.0 }, { heat = 0.714, sharpness = 0.333 }, { heat = 1.0, sharpness = 0.0 }]
"#;

    #[test]
    fn a_reward_round_over_the_papers_utensil_rounds_is_read() {
        let p = with(ROUND).unwrap();
        assert_eq!((p.rounds.len(), p.reward_rounds.len()), (3, 1), "the feature rounds, then the reward round");
        let r = &p.reward_rounds[0];
        assert_eq!(r.environment, Environment::Utensil);
        let stove = p.rounds.iter().find(|r| r.id.as_str() == "stove").unwrap();
        let human = p.rounds.iter().find(|r| r.id.as_str() == "human").unwrap();
        assert_eq!(r.taught, [(human.feature_index, human.id.clone()), (stove.feature_index, stove.id.clone())]);
        assert_eq!(r.base, [2], "point, as its base value");
        assert_eq!(r.contexts, [[0.0, 1.0], [5.0 / 7.0, 1.0 / 3.0], [1.0, 0.0]], "snapped to discrete values");
        assert_eq!(
            (r.queries, r.comparison, r.prompt.as_str()),
            (20, RewardComparison::BaseFeatures, RewardRound::DEFAULT_PROMPT)
        );
        let other = ROUND.replace("queries = 20", "queries = 20\ncomparison = { models_after = 25 }");
        assert_eq!(with(&other).unwrap().reward_rounds[0].comparison, RewardComparison::ModelsAfter(25));
        // two reward rounds, in file order
        let second = ROUND.replace("id = \"reward\"", "id = \"again\"");
        let p = with(&format!("{ROUND}\n[[rounds]]\n{second}")).unwrap();
        assert_eq!(p.reward_rounds.iter().map(|r| r.id.as_str()).collect::<Vec<_>>(), ["reward", "again"]);
    }

    #[test]
    fn the_rounds_queries_and_inspections_are_seeded_and_the_same_task_in_every_context() {
        let p = with(ROUND).unwrap();
        let r = &p.reward_rounds[0];
        let set = StateSet::sample(Environment::Utensil, 300, 5, 2, |_| {}).unwrap();
        let pairs = r.query_pairs(p.seed, &set);
        assert_eq!(pairs.len(), 20);
        assert_eq!(pairs, r.query_pairs(p.seed, &set), "seeded");
        assert_ne!(pairs, r.query_pairs(p.seed + 1, &set));
        let discrete = |k: usize, v: f32| {
            Environment::Utensil.context_elements()[k].discrete_values().iter().any(|&d| (d as f32 - v).abs() < 1e-6)
        };
        for (a, b) in &pairs {
            assert_eq!(a.state.context, b.state.context, "both states of a query in one context");
            assert!(discrete(0, a.state.context[0]) && discrete(1, a.state.context[1]));
            assert_ne!(a.state.ee_position, b.state.ee_position);
        }
        let contexts: std::collections::HashSet<[u32; 2]> =
            pairs.iter().map(|(a, _)| a.state.context.map(f32::to_bits)).collect();
        assert!(contexts.len() > 3, "queries asked in many contexts: {contexts:?}");
        let sets = r.inspection_sets(p.seed, &set);
        assert_eq!(sets.len(), r.contexts.len());
        for (s, c) in sets.iter().zip(&r.contexts) {
            assert_eq!((s.start, s.goal), (sets[0].start, sets[0].goal), "one task");
            assert_eq!(s.context, [c[0] as f32, c[1] as f32]);
            assert_eq!(s.trajectories.len(), TRAJECTORIES_PER_CONTEXT);
        }
        assert_eq!(sets, r.inspection_sets(p.seed, &set));
    }

    #[test]
    fn reward_rounds_come_after_the_feature_rounds_and_keep_their_ids_apart() {
        let text = hri26();
        // over `human` alone, between it and the `stove` round
        let last = text.rfind("[[rounds]]").unwrap();
        let round =
            ROUND.replace("[\"human\", \"stove\"]", "[\"human\"]").replace("[\"point\"]", "[\"point\", \"stove\"]");
        let before = format!("{}[[rounds]]\n{round}\n{}", &text[..last], &text[last..]);
        let e = Protocol::parse("hri26.toml", &before).unwrap_err();
        assert_eq!(e.key, "rounds[3]", "{e}");
        assert!(e.problem.contains("cannot follow a reward round"), "{e}");
        let twice = with(&format!("{ROUND}\n[[rounds]]\n{ROUND}")).unwrap_err();
        assert_eq!((twice.key.as_str(), twice.problem.contains("used by an earlier round")), ("rounds[4].id", true));
        let kind = with(&ROUND.replace("kind = \"reward\"", "kind = \"features\"")).unwrap_err();
        assert_eq!(kind.key, "rounds[3].kind", "{kind}");
        assert!(kind.problem.contains("`features` is not a round kind (feature, reward)"), "{kind}");
    }

    #[test]
    fn bad_reward_rounds_name_the_key_and_the_problem() {
        let cases = [
            ("id = \"reward\"", "id = \"stove\"", "rounds[3].id", "used by an earlier round"),
            (
                "[\"human\", \"stove\"]",
                "[\"human\", \"cup\"]",
                "rounds[3].features_from",
                "`cup` is not an earlier feature round",
            ),
            ("[\"human\", \"stove\"]", "[\"familiarization\"]", "rounds[3].features_from", "in the cup environment"),
            ("[\"human\", \"stove\"]", "[]", "rounds[3].features_from", "at least one"),
            ("[\"point\"]", "[\"stove\"]", "rounds[3].base_features", "named twice"),
            ("[\"point\"]", "[\"laptop\"]", "rounds[3].base_features", "not a feature of the utensil environment"),
            ("[\"point\"]", "[]", "rounds[3].base_features", "`point` is neither taught"),
            ("queries = 20", "queries = 60", "rounds[3].queries", "60 is outside 5..=50"),
            (
                "{ heat = 0.0, sharpness = 1.0 }",
                "{ heat = 0.5, sharpness = 1.0 }",
                "rounds[3].inspection_contexts",
                "0.5 is not one of heat's",
            ),
            (
                "{ heat = 0.0, sharpness = 1.0 }",
                "{ heat = 0.0 }",
                "rounds[3].inspection_contexts",
                "needs a value of `sharpness`",
            ),
            (
                "{ heat = 0.0, sharpness = 1.0 }",
                "{ heat = 0.0, fullness = 1.0 }",
                "rounds[3].inspection_contexts",
                "`fullness` is not a context",
            ),
            (
                "{ heat = 0.0, sharpness = 1.0 }",
                "{ heat = 1.0, sharpness = 0.0 }",
                "rounds[3].inspection_contexts",
                "the same context twice",
            ),
            (
                "queries = 20",
                "queries = 20\ncomparison = { models_after = 30 }",
                "rounds[3].comparison",
                "trains no model after 30",
            ),
            (
                "queries = 20",
                "queries = 20\ncomparison = \"random\"",
                "rounds[3].comparison",
                "`random` is not a comparison",
            ),
            ("queries = 20", "queries = 20\nprompt = \" \"", "rounds[3].prompt", "must not be empty"),
            ("queries = 20", "queries = 20\nlikert = true", "rounds[3]", "unknown field `likert`"),
        ];
        for (from, to, key, problem) in cases {
            assert!(ROUND.contains(from), "{from}");
            let e = with(&ROUND.replacen(from, to, 1)).unwrap_err();
            assert_eq!(e.key, key, "{to}: {e}");
            assert!(e.problem.contains(problem), "{to}: {e}");
        }
    }
}
