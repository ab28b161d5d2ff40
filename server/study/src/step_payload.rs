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
