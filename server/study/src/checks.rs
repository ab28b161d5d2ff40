//! The checks a recruiter's rules allow a study to judge participants by: instructed-response
//! attention checks inside a round, and a comprehension quiz after the instructions.
//!
//! Prolific, for one, lets a researcher reject a submission only on fair attention checks (the
//! question itself says exactly how to answer) and only after two are failed, and asks that a
//! comprehension check give at least two tries and end in a return, never a rejection. So a
//! protocol places them, attune records every result, and the outcome of failing is the
//! recruiter's: `failed_checks` after the protocol's number of failed attention checks (a code the
//! lab may reject on), `screened_out` after the last failed try of the quiz (a return).
//!
//! Checks are steps, not queries: they are stored with the other completed steps, never with the
//! answers, so no model is trained on them and no query count includes them.

use attune_sim::Answer;

/// An instructed-response check inside a round: after `after` of the round's queries are
/// answered, a query-like screen whose question says which answer to give (`answer`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AttentionCheck {
    /// Answers of the round given before the check is shown (1 to the round's queries less one).
    pub after: usize,
    /// The answer the question asks for.
    pub answer: Answer,
}

impl AttentionCheck {
    /// The check's question: the instruction itself, in the place the round's question stands,
    /// with the answer's words as its button shows them (a fair check tests attention to the
    /// question, not memory of text elsewhere).
    pub fn prompt(&self) -> String {
        format!(
            "This question checks attention: for this one, choose “{}”, whatever the two states show.",
            answer_words(self.answer)
        )
    }
}

/// The answer a check's question asks for, read from its words as a participant reads them
/// (`None` for a question that names no answer).
pub fn asked_in(prompt: &str) -> Option<Answer> {
    Answer::ALL.into_iter().find(|&a| prompt.contains(&format!("“{}”", answer_words(a))))
}

/// An answer as the query screen's button says it.
pub fn answer_words(answer: Answer) -> &'static str {
    match answer {
        Answer::State1 => "State 1",
        Answer::State2 => "State 2",
        Answer::Equal => "States are equal",
    }
}

/// One multiple-choice question of the comprehension quiz.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct QuizQuestion {
    /// The question.
    pub question: String,
    /// The options, in the order shown.
    pub options: Vec<String>,
    /// The right option (0-based index into `options`); never sent to the participant's page.
    pub correct: usize,
}

/// The comprehension quiz after the instructions (`[comprehension]`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ComprehensionQuiz {
    /// The questions, all answered on one page.
    pub questions: Vec<QuizQuestion>,
    /// Tries before the quiz ends the study (at least [`MIN_QUIZ_TRIES`]).
    pub tries: usize,
}

/// The fewest tries a quiz may give: Prolific asks for at least two.
pub const MIN_QUIZ_TRIES: usize = 2;

/// The most tries a quiz may give: beyond this, trying every option passes it.
pub const MAX_QUIZ_TRIES: usize = 5;

impl ComprehensionQuiz {
    /// The questions answered wrongly by `chosen` (one option index per question), by index.
    /// `None` when `chosen` is not one option of each question, in order.
    pub fn wrong(&self, chosen: &[usize]) -> Option<Vec<usize>> {
        if chosen.len() != self.questions.len() {
            return None;
        }
        let mut wrong = Vec::new();
        for (i, (q, &c)) in self.questions.iter().zip(chosen).enumerate() {
            if c >= q.options.len() {
                return None;
            }
            if c != q.correct {
                wrong.push(i);
            }
        }
        Some(wrong)
    }
}

/// What a protocol does with failed attention checks (`[attention]`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AttentionRules {
    /// Failed attention checks after which the study ends with `failed_checks`; `None`: failures
    /// are recorded (and flag the participant) but never end it.
    pub end_after_failures: Option<usize>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiz() -> ComprehensionQuiz {
        let q = |correct| QuizQuestion { question: "?".into(), options: vec!["a".into(), "b".into()], correct };
        ComprehensionQuiz { questions: vec![q(0), q(1)], tries: 2 }
    }

    #[test]
    fn a_quiz_names_the_questions_answered_wrongly() {
        assert_eq!(quiz().wrong(&[0, 1]), Some(vec![]));
        assert_eq!(quiz().wrong(&[1, 1]), Some(vec![0]));
        assert_eq!(quiz().wrong(&[1, 0]), Some(vec![0, 1]));
    }

    #[test]
    fn a_quiz_refuses_answers_that_are_not_one_option_per_question() {
        assert_eq!(quiz().wrong(&[0]), None);
        assert_eq!(quiz().wrong(&[0, 1, 0]), None);
        assert_eq!(quiz().wrong(&[0, 2]), None);
    }

    #[test]
    fn a_check_says_in_its_question_which_button_to_press() {
        let check = AttentionCheck { after: 3, answer: Answer::Equal };
        assert!(check.prompt().contains("“States are equal”"), "{}", check.prompt());
        assert!(AttentionCheck { after: 3, answer: Answer::State2 }.prompt().contains("“State 2”"));
        for answer in Answer::ALL {
            assert_eq!(asked_in(&AttentionCheck { after: 1, answer }.prompt()), Some(answer));
        }
        assert_eq!(asked_in("In which state is the distance to the stove better respected?"), None);
    }
}
