//! The key a completed step is stored under (`likert:stove:1`), as one type: written by
//! [`StepKey::of`] and `Display`, read back by `FromStr`, so the store's text, the routes' `at`
//! and the analysis can never disagree on the format.

use crate::flow::{Step, StepKind};
use crate::protocol::{Protocol, Questionnaire, RoundId};
use std::fmt;
use std::str::FromStr;

/// A completed step's key: which step, and in which round (by the round's id, which the protocol
/// keeps free of `:`).
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum StepKey {
    /// `consent`.
    Consent,
    /// `instructions:PAGE`.
    Instructions {
        /// Page index (0-based).
        page: usize,
    },
    /// `comprehension:TRY`.
    Comprehension {
        /// The try (0-based).
        attempt: usize,
    },
    /// `attention:ROUND:CHECK`.
    AttentionCheck {
        /// The round's id.
        round: RoundId,
        /// Which of the round's checks (0-based).
        check: usize,
    },
    /// `preference:ROUND`.
    Preference {
        /// The round's id.
        round: RoundId,
    },
    /// `questionnaire:ROUND:NAME`.
    Questionnaire {
        /// The round's id.
        round: RoundId,
        /// Which questionnaire.
        questionnaire: Questionnaire,
    },
    /// `likert:ROUND:POSITION`.
    Likert {
        /// The round's id.
        round: RoundId,
        /// Position (0-based) in the participant's model order.
        position: usize,
    },
    /// `ranking:ROUND`.
    Ranking {
        /// The round's id.
        round: RoundId,
    },
    /// `behaviour:ROUND:CONTEXT`: a reward round's comparison in one inspection context.
    Behaviour {
        /// The reward round's id.
        round: RoundId,
        /// Index into the round's inspection contexts.
        context: usize,
    },
}

/// A text that is not a step key.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "`{0}` is not a step key (consent, instructions:PAGE, comprehension:TRY, attention:ROUND:CHECK, preference:ROUND, questionnaire:ROUND:NAME, likert:ROUND:POSITION, ranking:ROUND, behaviour:ROUND:CONTEXT)"
)]
pub struct StepKeyError(pub String);

impl StepKey {
    /// The key `step` is stored under once completed; `None` for steps that are not completed by
    /// a submission (queries, the break, the finish page).
    pub fn of(protocol: &Protocol, step: &Step) -> Option<StepKey> {
        let id = |round: usize| protocol.rounds[round].id.clone();
        Some(match step {
            Step::Consent => StepKey::Consent,
            Step::Instructions { page } => StepKey::Instructions { page: *page },
            Step::Comprehension { attempt } => StepKey::Comprehension { attempt: *attempt },
            Step::AttentionCheck { round, check } => StepKey::AttentionCheck { round: id(*round), check: *check },
            Step::Preference { round } => StepKey::Preference { round: id(*round) },
            Step::Questionnaire { round, questionnaire } => {
                StepKey::Questionnaire { round: id(*round), questionnaire: *questionnaire }
            }
            Step::Likert { round, position, .. } => StepKey::Likert { round: id(*round), position: *position },
            Step::Ranking { round } => StepKey::Ranking { round: id(*round) },
            Step::Behaviour { round, context } => {
                StepKey::Behaviour { round: protocol.reward_rounds[*round].id.clone(), context: *context }
            }
            Step::Query { .. }
            | Step::Break { .. }
            | Step::RewardQuery { .. }
            | Step::RewardBreak { .. }
            | Step::Done
            | Step::Stopped { .. } => return None,
        })
    }

    /// The kind of step it is the key of.
    pub fn kind(&self) -> StepKind {
        match self {
            StepKey::Consent => StepKind::Consent,
            StepKey::Instructions { .. } => StepKind::Instructions,
            StepKey::Comprehension { .. } => StepKind::Comprehension,
            StepKey::AttentionCheck { .. } => StepKind::AttentionCheck,
            StepKey::Preference { .. } => StepKind::Preference,
            StepKey::Questionnaire { .. } => StepKind::Questionnaire,
            StepKey::Likert { .. } => StepKind::Likert,
            StepKey::Ranking { .. } => StepKind::Ranking,
            StepKey::Behaviour { .. } => StepKind::Behaviour,
        }
    }

    /// The round the step belongs to (`None` for consent and instructions).
    pub fn round(&self) -> Option<&RoundId> {
        match self {
            StepKey::Consent | StepKey::Instructions { .. } | StepKey::Comprehension { .. } => None,
            StepKey::AttentionCheck { round, .. }
            | StepKey::Preference { round }
            | StepKey::Questionnaire { round, .. }
            | StepKey::Likert { round, .. }
            | StepKey::Ranking { round }
            | StepKey::Behaviour { round, .. } => Some(round),
        }
    }
}

impl fmt::Display for StepKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StepKey::Consent => f.write_str("consent"),
            StepKey::Instructions { page } => write!(f, "instructions:{page}"),
            StepKey::Comprehension { attempt } => write!(f, "comprehension:{attempt}"),
            StepKey::AttentionCheck { round, check } => write!(f, "attention:{round}:{check}"),
            StepKey::Preference { round } => write!(f, "preference:{round}"),
            StepKey::Questionnaire { round, questionnaire } => {
                write!(f, "questionnaire:{round}:{}", questionnaire.name())
            }
            StepKey::Likert { round, position } => write!(f, "likert:{round}:{position}"),
            StepKey::Ranking { round } => write!(f, "ranking:{round}"),
            StepKey::Behaviour { round, context } => write!(f, "behaviour:{round}:{context}"),
        }
    }
}

/// On the wire a key is its text (`likert:stove:1`), as stored.
impl serde::Serialize for StepKey {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for StepKey {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<StepKey, D::Error> {
        let text = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(feature = "openapi")]
impl utoipa::PartialSchema for StepKey {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, Type};
        ObjectBuilder::new()
            .schema_type(Type::String)
            .description(Some(
                "A completed step's key: consent, instructions:PAGE, comprehension:TRY, attention:ROUND:CHECK, preference:ROUND, questionnaire:ROUND:NAME, likert:ROUND:POSITION, ranking:ROUND or behaviour:ROUND:CONTEXT",
            ))
            .pattern(Some(
                r"^(consent|instructions:[0-9]{1,9}|comprehension:[0-9]{1,9}|attention:[a-z0-9_-]{1,40}:[0-9]{1,9}|preference:[a-z0-9_-]{1,40}|questionnaire:[a-z0-9_-]{1,40}:(sus|nasa_tlx)|likert:[a-z0-9_-]{1,40}:[0-9]{1,9}|ranking:[a-z0-9_-]{1,40}|behaviour:[a-z0-9_-]{1,40}:[0-9]{1,9})$",
            ))
            .examples(["likert:stove:1"])
            .into()
    }
}

#[cfg(feature = "openapi")]
impl utoipa::ToSchema for StepKey {}

impl FromStr for StepKey {
    type Err = StepKeyError;
    fn from_str(s: &str) -> Result<StepKey, StepKeyError> {
        let bad = || StepKeyError(s.to_string());
        let round = |r: &str| RoundId::parse(r).map_err(|_| bad());
        let parts: Vec<&str> = s.split(':').collect();
        match parts.as_slice() {
            ["consent"] => Ok(StepKey::Consent),
            ["instructions", page] => Ok(StepKey::Instructions { page: page.parse().map_err(|_| bad())? }),
            ["comprehension", attempt] => Ok(StepKey::Comprehension { attempt: attempt.parse().map_err(|_| bad())? }),
            ["attention", r, check] => {
                Ok(StepKey::AttentionCheck { round: round(r)?, check: check.parse().map_err(|_| bad())? })
            }
            ["preference", r] => Ok(StepKey::Preference { round: round(r)? }),
            ["questionnaire", r, name] => {
                Ok(StepKey::Questionnaire { round: round(r)?, questionnaire: name.parse().map_err(|_| bad())? })
            }
            ["likert", r, position] => {
                Ok(StepKey::Likert { round: round(r)?, position: position.parse().map_err(|_| bad())? })
            }
            ["ranking", r] => Ok(StepKey::Ranking { round: round(r)? }),
            ["behaviour", r, context] => {
                Ok(StepKey::Behaviour { round: round(r)?, context: context.parse().map_err(|_| bad())? })
            }
            _ => Err(bad()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::counterbalance::Condition;
    use crate::flow::{Progress, current_step};

    fn id(s: &str) -> RoundId {
        RoundId::parse(s).unwrap()
    }

    #[test]
    fn every_key_reads_back_as_itself_and_other_text_is_refused() {
        let keys = [
            StepKey::Consent,
            StepKey::Instructions { page: 2 },
            StepKey::Preference { round: id("stove") },
            StepKey::Questionnaire { round: id("human"), questionnaire: Questionnaire::NasaTlx },
            StepKey::Likert { round: id("stove"), position: 3 },
            StepKey::Ranking { round: id("stove-hot") },
            StepKey::Comprehension { attempt: 1 },
            StepKey::AttentionCheck { round: id("stove"), check: 0 },
            StepKey::Behaviour { round: id("reward"), context: 2 },
        ];
        let texts: Vec<String> = keys.iter().map(ToString::to_string).collect();
        assert_eq!(
            texts,
            [
                "consent",
                "instructions:2",
                "preference:stove",
                "questionnaire:human:nasa_tlx",
                "likert:stove:3",
                "ranking:stove-hot",
                "comprehension:1",
                "attention:stove:0",
                "behaviour:reward:2"
            ]
        );
        for (k, t) in keys.iter().zip(&texts) {
            assert_eq!(&t.parse::<StepKey>().unwrap(), k);
        }
        for bad in [
            "",
            "consent:1",
            "instructions:x",
            "likert:stove",
            "likert::1",
            "ranking:",
            "questionnaire:stove:tlx",
            "break:stove",
            "likert:stove:1:2",
            "preference:Stove",
            "comprehension:",
            "attention:stove",
            "behaviour:reward",
            "behaviour:reward:x",
        ] {
            assert!(bad.parse::<StepKey>().unwrap_err().to_string().contains("is not a step key"), "{bad}");
        }
        // a round whose id starts like another's is its own round (a prefix match would mix them)
        assert_ne!("ranking:stove-hot".parse::<StepKey>().unwrap().round(), Some(&id("stove")));
    }

    #[test]
    fn each_submitted_step_of_a_walk_has_a_key_and_the_others_none() {
        let demo =
            Protocol::load(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml").as_path())
                .unwrap();
        let condition = Condition::assign(&demo, 0);
        assert_eq!(StepKey::of(&demo, &current_step(&demo, &condition, &Progress::default())), Some(StepKey::Consent));
        assert_eq!(StepKey::of(&demo, &Step::Query { round: 0, index: 3 }), None);
        assert_eq!(StepKey::of(&demo, &Step::Done), None);
        assert_eq!(
            StepKey::of(&demo, &Step::Ranking { round: 0 }).map(|k| k.to_string()),
            Some("ranking:stove".into())
        );
    }

    #[test]
    fn a_steps_summary_names_its_round_and_position_but_never_the_model() {
        let demo =
            Protocol::load(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml").as_path())
                .unwrap();
        let likert = Step::Likert { round: 0, position: 2, model: crate::protocol::ModelVariant::Trained(10) };
        let s = likert.summary(&demo);
        assert_eq!(
            (s.kind, s.round.as_deref(), s.index, s.questionnaire),
            (crate::flow::StepKind::Likert, Some("stove"), Some(2), None)
        );
        let q = Step::Query { round: 0, index: 4 }.summary(&demo);
        assert_eq!((q.kind, q.round.as_deref(), q.index), (crate::flow::StepKind::Query, Some("stove"), Some(4)));
        assert_eq!(
            Step::Done.summary(&demo),
            crate::flow::StepSummary {
                kind: crate::flow::StepKind::Done,
                round: None,
                index: None,
                questionnaire: None
            }
        );
    }
}
