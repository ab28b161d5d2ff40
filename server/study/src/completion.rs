//! The step protocol's core rule: a completion is checked against the participant's current step
//! and becomes what is stored for it. A route parses a body into a [`Completion`], calls
//! [`complete`], stores the payload and answers; the rules themselves are here, where each step
//! kind's are tested without a server.

use crate::counterbalance::Condition;
use crate::flow::{Progress, Step, StepKind, shown_models};
use crate::protocol::{Protocol, RoundId};
use crate::questionnaires::{LIKERT_ITEMS, items, validate, validate_ranking};
use crate::step_payload::{BehaviourChoice, BehaviourEvent, ModelRank, RewardVariant, StepPayload};
use attune_sim::Answer;

/// Longest written preference taken (characters).
pub const MAX_TEXT: usize = 5000;

/// What a participant gives to complete a step, one variant per kind of step that is completed
/// (queries are answered, breaks waited through).
#[derive(Clone, Debug, PartialEq)]
pub enum Completion {
    /// Consent given.
    Consent,
    /// An instruction page read.
    Instructions,
    /// A try at the comprehension quiz: per question, the index of the option chosen.
    Comprehension {
        /// The options chosen, as sent.
        values: Vec<i64>,
    },
    /// An attention check answered.
    AttentionCheck {
        /// The answer.
        answer: Answer,
    },
    /// The written preference.
    Preference {
        /// What they wrote.
        text: String,
    },
    /// A questionnaire's items.
    Questionnaire {
        /// One value per item.
        values: Vec<i64>,
    },
    /// A Likert page's items, for the model it shows.
    Likert {
        /// One value per item, 1-7.
        values: Vec<i64>,
    },
    /// A behaviour comparison: which behaviour, as shown, and the two ratings in shown order.
    Behaviour {
        /// `State1`: the behaviour shown first; `State2`: the other; `Equal`.
        answer: Answer,
        /// The two ratings (1-7), in the order shown.
        values: Vec<i64>,
        /// The time from drawn to submitted, as the browser measured it (ms).
        client_ms: Option<i64>,
        /// What they did while comparing, checked.
        events: Vec<BehaviourEvent>,
    },
    /// The ranking of a round's models: a rank per model, in the order shown.
    Ranking {
        /// The ranks, 1..=n once each.
        values: Vec<i64>,
    },
}

impl Completion {
    /// The kind of step it completes.
    pub fn kind(&self) -> StepKind {
        match self {
            Completion::Consent => StepKind::Consent,
            Completion::Instructions => StepKind::Instructions,
            Completion::Comprehension { .. } => StepKind::Comprehension,
            Completion::AttentionCheck { .. } => StepKind::AttentionCheck,
            Completion::Preference { .. } => StepKind::Preference,
            Completion::Questionnaire { .. } => StepKind::Questionnaire,
            Completion::Likert { .. } => StepKind::Likert,
            Completion::Behaviour { .. } => StepKind::Behaviour,
            Completion::Ranking { .. } => StepKind::Ranking,
        }
    }
}

/// Why a completion is not taken.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CompletionError {
    /// It completes another kind of step than the current one.
    #[error("`{0}` is not the current step; GET /api/session/step says what it is")]
    NotCurrent(StepKind),
    /// Its values are not the step's (a count, a range, a missing field): the message names them.
    #[error("{0}")]
    Invalid(String),
    /// The protocol contradicts its own flow (a quiz step without a quiz): a bug, not the
    /// participant's.
    #[error("{0}")]
    Inconsistent(String),
}

/// What completing `current` with `given` stores, for a participant in `condition` with
/// `progress` under `protocol`; or why it is not taken.
pub fn complete(
    protocol: &Protocol,
    condition: &Condition,
    progress: &Progress,
    current: &Step,
    given: Completion,
) -> Result<StepPayload, CompletionError> {
    let invalid = CompletionError::Invalid;
    Ok(match (current, given) {
        (Step::Consent, Completion::Consent) | (Step::Instructions { .. }, Completion::Instructions) => {
            StepPayload::Seen {}
        }
        (Step::Comprehension { .. }, Completion::Comprehension { values }) => {
            let quiz = protocol
                .comprehension
                .as_ref()
                .ok_or_else(|| CompletionError::Inconsistent("a quiz step in a protocol without a quiz".into()))?;
            let shape = || {
                invalid(format!(
                    "values: one option per question ({} questions), each an index into its options",
                    quiz.questions.len()
                ))
            };
            let chosen = values.into_iter().map(usize::try_from).collect::<Result<Vec<_>, _>>().map_err(|_| shape())?;
            let wrong = quiz.wrong(&chosen).ok_or_else(shape)?;
            StepPayload::Quiz { chosen, wrong }
        }
        (Step::AttentionCheck { round, check }, Completion::AttentionCheck { answer }) => {
            StepPayload::Check { answer, expected: protocol.rounds[*round].attention_checks[*check].answer }
        }
        (Step::Preference { .. }, Completion::Preference { text }) => {
            if text.trim().is_empty() || text.chars().count() > MAX_TEXT {
                return Err(invalid(format!("text: the written preference must have 1-{MAX_TEXT} characters")));
            }
            StepPayload::Text { text }
        }
        (Step::Questionnaire { questionnaire, .. }, Completion::Questionnaire { values }) => {
            let (list, lo, hi) = items(*questionnaire);
            validate(&values, list.len(), lo, hi, questionnaire.name()).map_err(invalid)?;
            StepPayload::Values { values }
        }
        (Step::Likert { model, .. }, Completion::Likert { values }) => {
            validate(&values, LIKERT_ITEMS.len(), 1, 7, "likert").map_err(invalid)?;
            StepPayload::Rating { model: *model, values }
        }
        (Step::Behaviour { round, context }, Completion::Behaviour { answer, values, client_ms, events }) => {
            validate(&values, 2, 1, 7, "behaviour").map_err(invalid)?;
            let first = condition.shown_first(*round, *context);
            let shown = [first, first.other()];
            let rating = |which: RewardVariant| if shown[0] == which { values[0] } else { values[1] };
            let preferred = match answer {
                Answer::State1 => BehaviourChoice::from(shown[0]),
                Answer::State2 => BehaviourChoice::from(shown[1]),
                Answer::Equal => BehaviourChoice::Equal,
            };
            StepPayload::Behaviour {
                shown_first: first,
                preferred,
                calibrated_rating: rating(RewardVariant::Calibrated),
                comparison_rating: rating(RewardVariant::Comparison),
                client_ms,
                events,
            }
        }
        (Step::Ranking { round }, Completion::Ranking { values }) => {
            let order = shown_models(condition, *round, &progress.rounds[*round]);
            validate_ranking(&values, order.len()).map_err(invalid)?;
            let ranks = order.iter().zip(&values).map(|(m, &rank)| ModelRank { model: *m, rank }).collect();
            StepPayload::Ranks { ranks }
        }
        (_, given) => return Err(CompletionError::NotCurrent(given.kind())),
    })
}

/// Why an answer to a feature query is not taken.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AnswerError {
    /// The protocol has no such round.
    #[error("round: no round `{0}`")]
    NoRound(String),
    /// The round has no query at that index.
    #[error("index: round `{round}` has {queries} queries")]
    NoQuery {
        /// The round's id.
        round: String,
        /// How many it asks.
        queries: usize,
    },
    /// The query is neither the current one nor one answered before.
    #[error("query {index} of round `{round}` is not the current query")]
    NotCurrent {
        /// The round's id.
        round: String,
        /// The query's index.
        index: usize,
    },
}

/// The feature round an answer names, and that the index is one of its queries: checked before
/// anything is read for the participant.
pub fn answered_round(protocol: &Protocol, round: &RoundId, index: usize) -> Result<usize, AnswerError> {
    let k =
        protocol.rounds.iter().position(|r| r.id == *round).ok_or_else(|| AnswerError::NoRound(round.to_string()))?;
    let r = &protocol.rounds[k];
    if index >= r.asked() {
        return Err(AnswerError::NoQuery { round: r.id.to_string(), queries: r.asked() });
    }
    Ok(k)
}

/// What an answer to query `index` of feature round `round` does, for a participant with
/// `progress` whose current step is `current`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AnswerTurn {
    /// It repeats an answer given before (a retry): the stored record answers it.
    pub repeat: bool,
    /// The answer counts at which models are to be trained, queued with it: the round's last
    /// answer queues them all (a warm-started participant's shorter round, fewer).
    pub jobs: Vec<i64>,
}

/// Whether the answer is the participant's to give now (the current query, or one answered
/// before: answers are taken in order), and what it queues.
pub fn answer_turn(
    protocol: &Protocol,
    progress: &Progress,
    current: &Step,
    round: usize,
    index: usize,
) -> Result<AnswerTurn, AnswerError> {
    let r = &protocol.rounds[round];
    let repeat = index < progress.rounds[round].answered;
    if !repeat && *current != (Step::Query { round, index }) {
        return Err(AnswerError::NotCurrent { round: r.id.to_string(), index });
    }
    let done = r.as_done(progress.rounds[round].warm);
    let jobs =
        if index + 1 == done.asked() { done.models_after.iter().map(|&n| n as i64).collect() } else { Vec::new() };
    Ok(AnswerTurn { repeat, jobs })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::current_step;
    use crate::protocol::Questionnaire;
    use crate::step_payload::StepPayload;

    fn hri() -> Protocol {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/hri26.toml");
        Protocol::load(&dir).unwrap()
    }

    #[test]
    fn consent_and_pages_are_seen_and_nothing_completes_another_step() {
        let p = hri();
        let c = Condition::assign(&p, 0);
        let progress = Progress::new(&p);
        let current = current_step(&p, &c, &progress);
        assert_eq!(current, Step::Consent);
        assert_eq!(complete(&p, &c, &progress, &current, Completion::Consent), Ok(StepPayload::Seen {}));
        let wrong = complete(&p, &c, &progress, &current, Completion::Likert { values: vec![4; 7] });
        assert_eq!(wrong, Err(CompletionError::NotCurrent(StepKind::Likert)));
        let page = Step::Instructions { page: 0 };
        assert_eq!(complete(&p, &c, &progress, &page, Completion::Instructions), Ok(StepPayload::Seen {}));
    }

    #[test]
    fn a_preference_takes_1_to_5000_characters() {
        let p = hri();
        let c = Condition::assign(&p, 0);
        let progress = Progress::new(&p);
        let step = Step::Preference { round: 0 };
        let text = |t: &str| Completion::Preference { text: t.to_string() };
        assert_eq!(
            complete(&p, &c, &progress, &step, text("far from the stove")),
            Ok(StepPayload::Text { text: "far from the stove".into() })
        );
        for bad in ["", "   ", &"x".repeat(MAX_TEXT + 1)] {
            let e = complete(&p, &c, &progress, &step, text(bad)).unwrap_err();
            assert!(matches!(&e, CompletionError::Invalid(m) if m.starts_with("text:")), "{e}");
        }
    }

    #[test]
    fn questionnaires_and_likert_pages_take_their_items_in_range() {
        let p = hri();
        let c = Condition::assign(&p, 0);
        let progress = Progress::new(&p);
        let sus = Step::Questionnaire { round: 0, questionnaire: Questionnaire::Sus };
        let values = |v: Vec<i64>| Completion::Questionnaire { values: v };
        assert_eq!(
            complete(&p, &c, &progress, &sus, values(vec![3; 10])),
            Ok(StepPayload::Values { values: vec![3; 10] })
        );
        for bad in [vec![3; 9], vec![6; 10]] {
            assert!(matches!(complete(&p, &c, &progress, &sus, values(bad)), Err(CompletionError::Invalid(_))));
        }
        let model = p.rounds[0].models()[0];
        let likert = Step::Likert { round: 0, position: 0, model };
        let rated = complete(&p, &c, &progress, &likert, Completion::Likert { values: vec![7; LIKERT_ITEMS.len()] });
        assert_eq!(rated, Ok(StepPayload::Rating { model, values: vec![7; LIKERT_ITEMS.len()] }));
        let out = complete(&p, &c, &progress, &likert, Completion::Likert { values: vec![0; LIKERT_ITEMS.len()] });
        assert!(matches!(out, Err(CompletionError::Invalid(m)) if m.contains("likert")));
    }

    #[test]
    fn an_attention_check_is_stored_with_what_it_expected() {
        let p = hri();
        let c = Condition::assign(&p, 0);
        let progress = Progress::new(&p);
        let Some((round, check)) =
            p.rounds.iter().enumerate().find_map(|(r, round)| (!round.attention_checks.is_empty()).then_some((r, 0)))
        else {
            return assert!(p.rounds.iter().all(|r| r.attention_checks.is_empty()));
        };
        let expected = p.rounds[round].attention_checks[check].answer;
        let step = Step::AttentionCheck { round, check };
        let stored = complete(&p, &c, &progress, &step, Completion::AttentionCheck { answer: Answer::Equal });
        assert_eq!(stored, Ok(StepPayload::Check { answer: Answer::Equal, expected }));
    }

    #[test]
    fn a_behaviour_comparison_is_stored_by_variant_not_by_side() {
        let p = hri();
        let step = Step::Behaviour { round: 0, context: 0 };
        let progress = Progress::new(&p);
        // Two conditions that show the two behaviours in opposite orders.
        let (a, b) = (Condition::assign(&p, 0), Condition::assign(&p, 1));
        assert_ne!(a.shown_first(0, 0), b.shown_first(0, 0));
        for c in [a, b] {
            let given = Completion::Behaviour {
                answer: Answer::State1,
                values: vec![6, 2],
                client_ms: Some(900),
                events: vec![],
            };
            let Ok(StepPayload::Behaviour { shown_first, preferred, calibrated_rating, comparison_rating, .. }) =
                complete(&p, &c, &progress, &step, given)
            else {
                panic!("a comparison is stored");
            };
            assert_eq!(preferred, BehaviourChoice::from(shown_first), "the first shown was chosen");
            let first_rating =
                if shown_first == RewardVariant::Calibrated { calibrated_rating } else { comparison_rating };
            assert_eq!(first_rating, 6, "the first rating goes with the first shown");
        }
        let one = Completion::Behaviour { answer: Answer::Equal, values: vec![4], client_ms: None, events: vec![] };
        assert!(matches!(complete(&p, &c0(&p), &progress, &step, one), Err(CompletionError::Invalid(_))));
    }

    #[test]
    fn answers_are_taken_in_order_and_the_last_queues_the_rounds_models() {
        let p = hri();
        let r = &p.rounds[0];
        assert_eq!(answered_round(&p, &r.id, 0), Ok(0));
        let nope = RoundId::parse("nope").unwrap();
        assert_eq!(answered_round(&p, &nope, 0), Err(AnswerError::NoRound("nope".into())));
        let past = answered_round(&p, &r.id, r.asked());
        assert_eq!(past, Err(AnswerError::NoQuery { round: r.id.to_string(), queries: r.asked() }));
        let mut progress = Progress::new(&p);
        progress.rounds[0].answered = 3;
        let at = Step::Query { round: 0, index: 3 };
        assert_eq!(answer_turn(&p, &progress, &at, 0, 3), Ok(AnswerTurn { repeat: false, jobs: vec![] }));
        assert_eq!(answer_turn(&p, &progress, &at, 0, 1), Ok(AnswerTurn { repeat: true, jobs: vec![] }), "a retry");
        let ahead = answer_turn(&p, &progress, &at, 0, 4);
        assert_eq!(ahead, Err(AnswerError::NotCurrent { round: r.id.to_string(), index: 4 }));
        let last = r.asked() - 1;
        progress.rounds[0].answered = last;
        let at_last = Step::Query { round: 0, index: last };
        let jobs: Vec<i64> = r.models_after.iter().map(|&n| n as i64).collect();
        assert!(!jobs.is_empty());
        assert_eq!(answer_turn(&p, &progress, &at_last, 0, last), Ok(AnswerTurn { repeat: false, jobs }));
    }

    fn c0(p: &Protocol) -> Condition {
        Condition::assign(p, 0)
    }

    #[test]
    fn a_ranking_ranks_each_shown_model_once() {
        let p = hri();
        let c = Condition::assign(&p, 0);
        let progress = Progress::new(&p);
        let step = Step::Ranking { round: 0 };
        let n = shown_models(&c, 0, &progress.rounds[0]).len();
        let ranks: Vec<i64> = (1..=n as i64).rev().collect();
        let Ok(StepPayload::Ranks { ranks: stored }) =
            complete(&p, &c, &progress, &step, Completion::Ranking { values: ranks.clone() })
        else {
            panic!("a ranking is stored");
        };
        assert_eq!(stored.iter().map(|r| r.rank).collect::<Vec<_>>(), ranks);
        let twice = Completion::Ranking { values: vec![1; n] };
        assert!(
            matches!(complete(&p, &c, &progress, &step, twice), Err(CompletionError::Invalid(m)) if m.starts_with("ranking"))
        );
    }
}
