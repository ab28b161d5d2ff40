//! A participant's walk through a study, as the browser makes it: for each step the server shows,
//! what to send back. One walk for `attune simulate`, the route tests and the integration tests,
//! so a change to what a step takes changes all of them, and all of them read the server's typed
//! answers rather than picking at JSON.
//!
//! The walk decides; the caller moves: it sends the completion, or fetches the query and answers
//! it (with its own simulated human), over whatever carries its requests.

use crate::participant::{AnswerBody, Completion, QueryView, RewardQueryView, StepView};
use attune_sim::Answer;
use attune_study::protocol::Questionnaire;
use attune_study::screen::{QuizItem, QuizTry, RewardRoundInfo, RoundInfo, StepScreen};

/// How a walking participant fills in what a step asks for. Queries are not here: answering one
/// needs its states, which the caller fetches ([`Move::Answer`]).
pub trait Respondent {
    /// The written preference before a round's queries.
    fn preference(&mut self, round: &RoundInfo) -> String;
    /// A questionnaire's item values, each in `min..=max`.
    fn questionnaire(&mut self, questionnaire: Questionnaire, items: usize, min: i64, max: i64) -> Vec<i64>;
    /// The Likert item values (each in `min..=max`) for the model shown at `position`.
    fn likert(&mut self, round: &RoundInfo, position: usize, items: usize, min: i64, max: i64) -> Vec<i64>;
    /// Ranks (1 = best) of the round's `models`, in the order shown.
    fn ranking(&mut self, round: &RoundInfo, models: usize) -> Vec<i64>;
    /// The behaviour chosen in a reward round's comparison (`State1`: the first shown, `State2`:
    /// the second, `Equal`) and the Likert value (in `min..=max`) of each, in the order shown.
    /// `waypoints` are the shown behaviours' states, as the screen gives them.
    fn behaviour(
        &mut self,
        round: &RewardRoundInfo,
        waypoints: &[Vec<Vec<f32>>],
        min: i64,
        max: i64,
    ) -> (Answer, Vec<i64>);
    /// The option chosen for each question of the comprehension quiz (0-based). By default as
    /// a participant who guesses and learns from the page: the first option of each at first,
    /// then the next option of each question the last try got wrong.
    fn quiz(&mut self, questions: &[QuizItem], last_try: Option<&QuizTry>) -> Vec<i64> {
        questions
            .iter()
            .enumerate()
            .map(|(q, item)| {
                let Some(last) = last_try else { return 0 };
                let chose = last.chosen.get(q).copied().unwrap_or(0);
                let next = if last.wrong.contains(&q) { chose + 1 } else { chose };
                (next % item.options.len().max(1)) as i64
            })
            .collect()
    }
    /// The answer to an attention check. By default as an attentive participant: the one its
    /// question asks for.
    fn attention_check(&mut self, prompt: &str) -> Answer {
        attune_study::checks::asked_in(prompt).unwrap_or(Answer::Equal)
    }
}

/// What to do at a step.
#[derive(Clone, Debug, PartialEq)]
pub enum Move {
    /// Send this completion (`POST /api/session/steps`).
    Complete(Completion),
    /// Answer the current query: `GET /api/session/query`, then `POST /api/session/answer`
    /// (with [`answer_body`]).
    Answer,
    /// Answer the current reward query: `GET /api/session/reward-query`, then
    /// `POST /api/session/answer` (with [`reward_answer_body`]).
    AnswerReward,
    /// The models are training: ask for the step again (`wait_ms` makes the server hold the
    /// request until it changes).
    Wait,
    /// The participant's part is over, as `outcome`; this is the code for the recruiting
    /// platform, if the protocol gives that outcome one.
    Done {
        /// How it ended.
        outcome: attune_study::outcome::Outcome,
        /// The code.
        completion_code: Option<String>,
    },
}

/// What a participant does at `step`.
pub fn next_move(step: &StepView, respondent: &mut impl Respondent) -> Move {
    use crate::participant::{Checked, Compared, Seen, Values, Written};
    let at = step.at.clone();
    let values = |values: Vec<i64>| Values { values, at: at.clone() };
    match &step.screen {
        StepScreen::Comprehension { questions, last_try, .. } => {
            Move::Complete(Completion::Comprehension(values(respondent.quiz(questions, last_try.as_ref()))))
        }
        StepScreen::AttentionCheck { prompt, .. } => {
            Move::Complete(Completion::AttentionCheck(Checked { answer: respondent.attention_check(prompt), at }))
        }
        StepScreen::Consent { .. } => Move::Complete(Completion::Consent(Seen { at })),
        StepScreen::Instructions { .. } => Move::Complete(Completion::Instructions(Seen { at })),
        StepScreen::Preference { round, .. } => {
            Move::Complete(Completion::Preference(Written { text: respondent.preference(round), at }))
        }
        StepScreen::Query { .. } => Move::Answer,
        StepScreen::Questionnaire { questionnaire, items, min, max, .. } => {
            let v = respondent.questionnaire(*questionnaire, items.len(), *min, *max);
            Move::Complete(Completion::Questionnaire(values(v)))
        }
        StepScreen::Break { .. } => Move::Wait,
        StepScreen::Likert { round, position, items, min, max, .. } => {
            let v = respondent.likert(round, *position, items.len(), *min, *max);
            Move::Complete(Completion::Likert(values(v)))
        }
        StepScreen::Ranking { round, models } => {
            Move::Complete(Completion::Ranking(values(respondent.ranking(round, models.len()))))
        }
        StepScreen::RewardQuery { .. } => Move::AnswerReward,
        StepScreen::RewardBreak { .. } => Move::Wait,
        StepScreen::Behaviour { round, waypoints, min, max, .. } => {
            let (answer, values) = respondent.behaviour(round, waypoints, *min, *max);
            Move::Complete(Completion::Behaviour(Compared { answer, values, client_ms: None, events: None, at }))
        }
        StepScreen::Done { outcome, completion_code, .. } => {
            Move::Done { outcome: *outcome, completion_code: completion_code.clone() }
        }
    }
}

/// The answer to `query`, as the browser sends it.
pub fn answer_body(query: &QueryView, answer: Answer, client_ms: i64) -> AnswerBody {
    AnswerBody {
        round: query.round.clone(),
        index: query.index,
        answer,
        client_ms: Some(client_ms),
        events: Vec::new(),
    }
}

/// The answer to a reward query, as the browser sends it.
pub fn reward_answer_body(query: &RewardQueryView, answer: Answer, client_ms: i64) -> AnswerBody {
    AnswerBody {
        round: query.round.clone(),
        index: query.index,
        answer,
        client_ms: Some(client_ms),
        events: Vec::new(),
    }
}

/// A respondent whose answers are always the same: the lowest value of every questionnaire item,
/// Likert ratings 5, 2, 6, 5, the models ranked last shown first, the first behaviour shown
/// chosen and rated 6 (the second 3). For tests, where a walk must
/// be repeatable and its numbers known.
#[derive(Clone, Copy, Debug, Default)]
pub struct Steady;

impl Respondent for Steady {
    fn preference(&mut self, _: &RoundInfo) -> String {
        "Far from a hot stove.".into()
    }
    fn questionnaire(&mut self, _: Questionnaire, items: usize, min: i64, _: i64) -> Vec<i64> {
        vec![min; items]
    }
    fn likert(&mut self, _: &RoundInfo, _: usize, items: usize, min: i64, max: i64) -> Vec<i64> {
        [5, 2, 6, 5].into_iter().cycle().take(items).map(|v| v.clamp(min, max)).collect()
    }
    fn ranking(&mut self, _: &RoundInfo, models: usize) -> Vec<i64> {
        (1..=models as i64).rev().collect()
    }
    fn behaviour(&mut self, _: &RewardRoundInfo, _: &[Vec<Vec<f32>>], min: i64, max: i64) -> (Answer, Vec<i64>) {
        (Answer::State1, vec![6.clamp(min, max), 3.clamp(min, max)])
    }
}
