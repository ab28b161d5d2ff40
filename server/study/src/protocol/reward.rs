//! A reward round (`kind = "reward"`): after a participant's feature rounds, reward queries in
//! one environment over the calibrated features they taught there, and the robot's behaviour
//! under the learned reward to compare.
//!
//! This is the round's description and its checks against the protocol's feature rounds; the
//! protocol file does not take the round yet (its flow, screens and jobs come with it), so the
//! type is read on its own with [`RewardRound::parse`].

use super::{ProtocolError, Round, RoundId};
use attune_sim::{ContextElement, Environment};
use serde::Deserialize;
use std::collections::BTreeMap;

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

    /// Reads the `rounds[at]` table of `file` (its TOML text alone) as a reward round after the
    /// feature rounds `earlier`.
    pub fn parse(file: &str, at: usize, text: &str, earlier: &[Round]) -> Result<RewardRound, ProtocolError> {
        let fail = |key: &str, problem: String| ProtocolError {
            file: file.to_string(),
            key: format!("rounds[{at}]{}{key}", if key.is_empty() { "" } else { "." }),
            problem,
        };
        let raw: RawRewardRound = toml::from_str(text).map_err(|e| fail("", e.message().to_string()))?;
        if raw.kind != "reward" {
            return Err(fail("kind", format!("`{}` is not a round kind here (expected reward)", raw.kind)));
        }
        let id = RoundId::parse(&raw.id).map_err(|e| fail("id", e.to_string()))?;
        if earlier.iter().any(|r| r.id == id) {
            return Err(fail("id", format!("`{id}` is used by an earlier round")));
        }
        let environment: Environment = raw.environment.parse().map_err(|e| fail("environment", format!("{e}")))?;
        let features = environment.features();
        let mut taught: Vec<(usize, RoundId)> = Vec::new();
        for name in &raw.features_from {
            let r = earlier
                .iter()
                .find(|r| r.id.as_str() == name)
                .ok_or_else(|| fail("features_from", format!("`{name}` is not an earlier feature round")))?;
            if r.environment != environment {
                return Err(fail(
                    "features_from",
                    format!(
                        "round `{name}` teaches in the {} environment, this round is in {environment}",
                        r.environment
                    ),
                ));
            }
            if taught.iter().any(|t| t.0 == r.feature_index) {
                return Err(fail("features_from", format!("two rounds teach `{}`", r.feature)));
            }
            taught.push((r.feature_index, r.id.clone()));
        }
        if taught.is_empty() {
            return Err(fail(
                "features_from",
                "needs at least one feature round: the reward is over what was taught".into(),
            ));
        }
        let mut base = Vec::new();
        for name in &raw.base_features {
            let k = features.iter().position(|f| f.name() == name).ok_or_else(|| {
                let have: Vec<&str> = features.iter().map(|f| f.name()).collect();
                fail(
                    "base_features",
                    format!("`{name}` is not a feature of the {environment} environment ({})", have.join(", ")),
                )
            })?;
            if taught.iter().any(|t| t.0 == k) || base.contains(&k) {
                return Err(fail("base_features", format!("`{name}` is named twice (taught or listed already)")));
            }
            base.push(k);
        }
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
        let comparison = match raw.comparison {
            None => RewardComparison::BaseFeatures,
            Some(RawComparison::Named(n)) if n == "base" => RewardComparison::BaseFeatures,
            Some(RawComparison::Named(n)) => {
                return Err(fail(
                    "comparison",
                    format!("`{n}` is not a comparison (`base` or {{ models_after = N }})"),
                ));
            }
            Some(RawComparison::ModelsAfter { models_after }) => {
                let missing = taught.iter().find(|(_, id)| {
                    earlier.iter().find(|r| &r.id == id).is_none_or(|r| !r.models_after.contains(&models_after))
                });
                if let Some((_, id)) = missing {
                    return Err(fail(
                        "comparison",
                        format!("round `{id}` trains no model after {models_after} answers"),
                    ));
                }
                RewardComparison::ModelsAfter(models_after)
            }
        };
        let prompt = raw.prompt.unwrap_or_else(|| Self::DEFAULT_PROMPT.to_string());
        if prompt.trim().is_empty() {
            return Err(fail("prompt", "must not be empty".into()));
        }
        Ok(RewardRound { id, environment, taught, base, queries: raw.queries, contexts, comparison, prompt })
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

    fn hri26() -> Protocol {
        Protocol::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/hri26.toml")).unwrap()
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
        let p = hri26();
        let r = RewardRound::parse("hri26.toml", 3, ROUND, &p.rounds).unwrap();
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
        assert_eq!(
            RewardRound::parse("hri26.toml", 3, &other, &p.rounds).unwrap().comparison,
            RewardComparison::ModelsAfter(25)
        );
    }

    #[test]
    fn bad_reward_rounds_name_the_key_and_the_problem() {
        let p = hri26();
        let cases = [
            ("kind = \"reward\"", "kind = \"feature\"", "rounds[3].kind", "`feature` is not a round kind"),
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
            let e = RewardRound::parse("hri26.toml", 3, &ROUND.replacen(from, to, 1), &p.rounds).unwrap_err();
            assert_eq!(e.key, key, "{to}: {e}");
            assert!(e.problem.contains(problem), "{to}: {e}");
        }
    }
}
