//! What a completed step stores: one payload shape per kind of step, the JSON of the steps table
//! and of its export, read back by the analysis from the database or from a bundle.

use crate::protocol::ModelVariant;
use attune_sim::Answer;
use serde::{Deserialize, Serialize};

/// What a completed step stores, as JSON in the steps table (and its export): one shape per
/// kind of step, told apart by their fields as the data dictionary describes them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum StepPayload {
    /// A reward round's comparison in one context: which behaviour was shown first, which moved
    /// as the participant wanted, and how well each did (1-7).
    Behaviour {
        /// The reward whose behaviour was shown first (as "Behaviour 1").
        shown_first: RewardVariant,
        /// Which moved as the participant wanted.
        preferred: BehaviourChoice,
        /// How well the calibrated reward's behaviour moved as wanted (1-7).
        calibrated_rating: i64,
        /// How well the comparison's did (1-7).
        comparison_rating: i64,
        /// From the comparison drawn to its submission, as the browser measured it (ms).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        client_ms: Option<i64>,
        /// What the participant did while comparing: which behaviour they showed, played,
        /// paused, scrubbed to, orbited (in the page's order).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        events: Vec<BehaviourEvent>,
    },
    /// A Likert page: the model rated (by name) and its item values.
    Rating {
        /// The model, e.g. `trained_25`.
        model: ModelVariant,
        /// The item values.
        values: Vec<i64>,
    },
    /// A questionnaire's item values.
    Values {
        /// The item values.
        values: Vec<i64>,
    },
    /// The written preference.
    Text {
        /// What the participant wrote.
        text: String,
    },
    /// The ranking of the round's models.
    Ranks {
        /// Each model's rank (1 = best), in the participant's model order.
        ranks: Vec<ModelRank>,
    },
    /// An attention check: the answer given and the one its question asked for.
    Check {
        /// The answer given.
        answer: Answer,
        /// The answer the question asked for.
        expected: Answer,
    },
    /// A try at the comprehension quiz: the option chosen for each question (0-based) and the
    /// questions answered wrongly (none: passed).
    Quiz {
        /// The option chosen, per question.
        chosen: Vec<usize>,
        /// The questions answered wrongly (0-based), in order.
        wrong: Vec<usize>,
    },
    /// A page read (consent, an instruction page): nothing but that it was completed.
    Seen {},
}

/// The two rewards a reward round learns, whose behaviours it compares.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum RewardVariant {
    /// The reward over the participant's calibrated features.
    Calibrated,
    /// The round's comparison: over the base features, or over earlier models.
    Comparison,
}

impl RewardVariant {
    /// Both, calibrated first.
    pub const BOTH: [RewardVariant; 2] = [RewardVariant::Calibrated, RewardVariant::Comparison];

    /// Its name in exports (`calibrated`, `comparison`).
    pub fn name(self) -> &'static str {
        match self {
            RewardVariant::Calibrated => "calibrated",
            RewardVariant::Comparison => "comparison",
        }
    }

    /// The other one.
    pub fn other(self) -> RewardVariant {
        match self {
            RewardVariant::Calibrated => RewardVariant::Comparison,
            RewardVariant::Comparison => RewardVariant::Calibrated,
        }
    }
}

/// One thing a participant did on a behaviour comparison, as the page logged it and the server
/// checked it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BehaviourEvent {
    /// What they did.
    pub kind: BehaviourAction,
    /// To which behaviour, as shown: 1 or 2.
    pub which: u8,
    /// At which frame (0-based, below [`crate::protocol::BEHAVIOUR_FRAMES`]).
    pub frame: usize,
    /// When, from the comparison drawn (ms, within a day).
    pub t_ms: i64,
}

/// What a participant can do to a behaviour on a comparison.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum BehaviourAction {
    /// Showed it (the tab or its key).
    Select,
    /// Started it playing.
    Play,
    /// Paused it.
    Pause,
    /// Went to a frame, paused (the scrub bar, a frame on or back).
    Seek,
    /// Turned the camera while paused (a drag, a key, a preset).
    Orbit,
    /// It played to its last frame.
    End,
}

/// Which behaviour moved as the participant wanted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum BehaviourChoice {
    /// The calibrated reward's.
    Calibrated,
    /// The comparison's.
    Comparison,
    /// Neither more than the other.
    Equal,
}

impl From<RewardVariant> for BehaviourChoice {
    fn from(v: RewardVariant) -> BehaviourChoice {
        match v {
            RewardVariant::Calibrated => BehaviourChoice::Calibrated,
            RewardVariant::Comparison => BehaviourChoice::Comparison,
        }
    }
}

/// One model's rank.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelRank {
    /// The model.
    pub model: ModelVariant,
    /// Its rank (1 = best).
    pub rank: i64,
}

impl StepPayload {
    /// The item values of a questionnaire or a Likert page; none for other steps.
    pub fn values(&self) -> &[i64] {
        match self {
            StepPayload::Values { values } | StepPayload::Rating { values, .. } => values,
            _ => &[],
        }
    }

    /// Whether this is a check (attention or comprehension) that was failed.
    pub fn failed_check(&self) -> bool {
        match self {
            StepPayload::Check { answer, expected } => answer != expected,
            StepPayload::Quiz { wrong, .. } => !wrong.is_empty(),
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_reads_back_as_itself_from_the_json_the_steps_table_holds() {
        let cases = [
            (
                r#"{"shown_first":"comparison","preferred":"calibrated","calibrated_rating":6,"comparison_rating":3}"#,
                StepPayload::Behaviour {
                    shown_first: RewardVariant::Comparison,
                    preferred: BehaviourChoice::Calibrated,
                    calibrated_rating: 6,
                    comparison_rating: 3,
                    client_ms: None,
                    events: Vec::new(),
                },
            ),
            (
                r#"{"shown_first":"calibrated","preferred":"equal","calibrated_rating":4,"comparison_rating":4,"client_ms":9000,"events":[{"kind":"play","which":1,"frame":0,"t_ms":1200}]}"#,
                StepPayload::Behaviour {
                    shown_first: RewardVariant::Calibrated,
                    preferred: BehaviourChoice::Equal,
                    calibrated_rating: 4,
                    comparison_rating: 4,
                    client_ms: Some(9000),
                    events: vec![BehaviourEvent { kind: BehaviourAction::Play, which: 1, frame: 0, t_ms: 1200 }],
                },
            ),
            (
                r#"{"model":"trained_25","values":[1,2,3,4]}"#,
                StepPayload::Rating { model: ModelVariant::Trained(25), values: vec![1, 2, 3, 4] },
            ),
            (r#"{"values":[5,5]}"#, StepPayload::Values { values: vec![5, 5] }),
            (r#"{"text":"keep it low"}"#, StepPayload::Text { text: "keep it low".into() }),
            (
                r#"{"ranks":[{"model":"base","rank":2}]}"#,
                StepPayload::Ranks { ranks: vec![ModelRank { model: ModelVariant::BaseFeature, rank: 2 }] },
            ),
            (
                r#"{"answer":"state1","expected":"equal"}"#,
                StepPayload::Check { answer: Answer::State1, expected: Answer::Equal },
            ),
            (r#"{"chosen":[0,2],"wrong":[1]}"#, StepPayload::Quiz { chosen: vec![0, 2], wrong: vec![1] }),
            ("{}", StepPayload::Seen {}),
        ];
        for (json, payload) in cases {
            assert_eq!(serde_json::from_str::<StepPayload>(json).unwrap(), payload, "{json}");
            assert_eq!(serde_json::to_string(&payload).unwrap(), json);
        }
    }
}
