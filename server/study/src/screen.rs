//! What the participant's page shows for each step ([`StepScreen`]), computed from the protocol,
//! the participant's condition and progress, and the few facts only the store knows
//! ([`Stored`]): the page's content is the study's rule, testable without a server.

use crate::counterbalance::Condition;
use crate::flow::{Progress, Step, shown_models};
use crate::outcome::{Outcome, RedirectValues};
use crate::protocol::{Questionnaire, RewardRound, RoundId};
use crate::questionnaires::{LIKERT_ITEMS, items};
use attune_sim::{BaseFeature, ContextElement, Environment};
use serde::{Deserialize, Serialize};

/// One context element's value, named: how the screens and the console say which context a
/// query or a behaviour is in.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ContextValue {
    /// The element (`heat`, `sharpness`, ...).
    pub element: ContextElement,
    /// Its value, in [0, 1].
    pub value: f64,
}

/// The named values of a reward round's context `c` (one per element of its environment).
pub fn named(r: &RewardRound, c: [f64; 2]) -> Vec<ContextValue> {
    r.environment.context_elements().iter().zip(c).map(|(&element, value)| ContextValue { element, value }).collect()
}

/// What a round is, as participants and researchers alike see it described: which feature of
/// which environment it teaches, the context that feature adapts to, and where its models are
/// shown. Built in one place ([`RoundDescription::of`]) for the step screens and the console.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RoundDescription {
    /// The round's id.
    pub id: RoundId,
    /// The environment, e.g. `utensil`.
    pub environment: Environment,
    /// The feature taught, e.g. `stove`.
    pub feature: BaseFeature,
    /// The feature in the participant's words, e.g. "stove distance".
    pub feature_name: String,
    /// The context element the feature adapts to.
    pub context: ContextElement,
    /// The values of the context element the round's models can be shown in (the protocol's
    /// inspection contexts; by default four of its discrete values, spread out), in [0, 1].
    pub context_values: Vec<f64>,
    /// The context elements that vary in the round's queries, in state order (each state's
    /// context values are the last two of its 23).
    pub varying: Vec<ContextElement>,
}

impl RoundDescription {
    /// The description of a protocol's round.
    pub fn of(r: &crate::protocol::Round) -> RoundDescription {
        RoundDescription {
            id: r.id.clone(),
            environment: r.environment,
            feature: r.feature,
            feature_name: r.feature_name.clone(),
            context: r.context,
            context_values: r.inspection_contexts.clone(),
            varying: r.pairs.vary.clone(),
        }
    }
}

/// How a round is described to the participant on each of its steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RoundInfo {
    /// What the round is.
    #[serde(flatten)]
    pub round: RoundDescription,
    /// Its position in the participant's order (1-based).
    pub number: usize,
    /// How many rounds the study has.
    pub of: usize,
}

/// How a reward round is described to the participant on each of its steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RewardRoundInfo {
    /// The round's id.
    pub id: RoundId,
    /// The environment.
    pub environment: Environment,
    /// The features the participant taught that the robot's reward reads, in their words.
    pub taught: Vec<String>,
    /// The same features by name, in the same order.
    pub features: Vec<BaseFeature>,
    /// Its position in the participant's order (1-based; reward rounds follow the feature rounds).
    pub number: usize,
    /// How many rounds the study has.
    pub of: usize,
}

impl RewardRoundInfo {
    /// The description of a protocol's reward round `k`.
    pub fn of(protocol: &crate::protocol::Protocol, k: usize) -> RewardRoundInfo {
        let r = &protocol.reward_rounds[k];
        let rounds: Vec<&crate::protocol::Round> =
            r.taught.iter().filter_map(|(_, id)| protocol.rounds.iter().find(|f| &f.id == id)).collect();
        RewardRoundInfo {
            id: r.id.clone(),
            environment: r.environment,
            taught: rounds.iter().map(|f| f.feature_name.clone()).collect(),
            features: rounds.iter().map(|f| f.feature).collect(),
            number: protocol.rounds.len() + k + 1,
            of: protocol.rounds.len() + protocol.reward_rounds.len(),
        }
    }
}

/// The question of a behaviour comparison.
pub const BEHAVIOUR_QUESTION: &str = "Which behaviour moved the way you wanted in this situation?";

/// The Likert item of a behaviour comparison, one per behaviour (`{}`: its label).
pub const BEHAVIOUR_ITEM: &str = "{} moved the way I wanted.";

/// A question of the comprehension quiz as the page shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct QuizItem {
    /// The question.
    pub question: String,
    /// The options, in order; the completion's `values` give the chosen one's index per question.
    pub options: Vec<String>,
}

/// A try at the quiz as the next try's page shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct QuizTry {
    /// The option chosen per question (0-based).
    pub chosen: Vec<usize>,
    /// The questions answered wrongly (0-based).
    pub wrong: Vec<usize>,
}

/// The worked example on the last instruction page.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct WorkedExample {
    /// Its environment.
    pub environment: Environment,
    /// Its feature.
    pub feature: BaseFeature,
    /// What it teaches, in words.
    pub text: String,
}

/// What the participant's browser shows for the current step: one variant per kind of step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StepScreen {
    /// Consent to take part.
    Consent {
        /// The study's title.
        title: String,
        /// The consent text.
        text: String,
    },
    /// A page of the instructions.
    Instructions {
        /// The page (0-based).
        page: usize,
        /// How many pages there are.
        pages: usize,
        /// The page's text.
        text: String,
        /// The worked example, on the last page only.
        example: Option<WorkedExample>,
    },
    /// The comprehension quiz after the instructions: every question on one page.
    Comprehension {
        /// This try (0-based).
        attempt: usize,
        /// Tries the quiz gives in all; after the last one failed the study ends.
        tries: usize,
        /// The questions with their options (which option is right is never sent).
        questions: Vec<QuizItem>,
        /// The last try's choices and which of them were wrong; none on the first try.
        last_try: Option<QuizTry>,
        /// The instruction pages, to read again before another try.
        instructions: Vec<String>,
    },
    /// The written preference before a round's queries.
    Preference {
        /// The round.
        round: RoundInfo,
        /// What to write about.
        prompt: String,
    },
    /// An attention check among a round's queries: the query screen, with a question that says
    /// which answer to give. Completed with `answer`; never counted as a query.
    AttentionCheck {
        /// The round.
        round: RoundInfo,
        /// Which of the round's checks (0-based).
        check: usize,
        /// Queries of the round answered so far.
        answered: usize,
        /// Queries in the round.
        total: usize,
        /// The question: which answer to give.
        prompt: String,
        /// The environment.
        environment: Environment,
        /// The round's feature.
        feature: BaseFeature,
        /// The round's context element.
        context: ContextElement,
        /// The two states shown (the round's last answered query's), each in
        /// `attune_sim::STATE_LAYOUT` order; the stream draws them as for a query.
        states: Vec<Vec<f32>>,
    },
    /// A contextual feature query (its states come from `GET /api/session/query`).
    Query {
        /// The round.
        round: RoundInfo,
        /// The query (0-based).
        index: usize,
        /// Queries in the round.
        total: usize,
        /// The question.
        prompt: String,
    },
    /// A questionnaire after a round's queries.
    Questionnaire {
        /// The round.
        round: RoundInfo,
        /// Which questionnaire.
        questionnaire: Questionnaire,
        /// The items, in order.
        items: Vec<String>,
        /// The lowest value of an item.
        min: i64,
        /// The highest.
        max: i64,
    },
    /// Waiting while the round's models train.
    Break {
        /// The round.
        round: RoundInfo,
        /// Models trained so far.
        models_ready: usize,
        /// Models to train.
        models_total: usize,
    },
    /// Rating one learned model, shown unlabelled.
    Likert {
        /// The round.
        round: RoundInfo,
        /// The model's position in the participant's order (0-based).
        position: usize,
        /// "Relationship N", the only name the participant sees.
        model_label: String,
        /// How many models the round shows.
        models: usize,
        /// The Likert items.
        items: Vec<String>,
        /// The lowest value of an item (1).
        min: i64,
        /// The highest (7).
        max: i64,
    },
    /// Ranking the round's models.
    Ranking {
        /// The round.
        round: RoundInfo,
        /// The models as the participant saw them: "Relationship 1", ...
        models: Vec<String>,
    },
    /// A reward query (its states and context come from `GET /api/session/reward-query`).
    RewardQuery {
        /// The round.
        round: RewardRoundInfo,
        /// The query (0-based).
        index: usize,
        /// Queries in the round.
        total: usize,
        /// The question.
        prompt: String,
    },
    /// Waiting while the reward round's rewards are learned and the robot's behaviours found.
    RewardBreak {
        /// The round.
        round: RewardRoundInfo,
    },
    /// Watching the robot's two behaviours in one context, unlabelled ("Behaviour 1" and
    /// "Behaviour 2", in the participant's counterbalanced order), and saying which moved as
    /// wanted and how well each did. The frames come from the render stream (`show`:
    /// `{"kind":"behaviour","which":1|2,"frame":F}`). Completed with `answer` (`state1`:
    /// Behaviour 1, `state2`: Behaviour 2, `equal`) and `values` (the item for Behaviour 1, then
    /// for Behaviour 2).
    Behaviour {
        /// The round.
        round: RewardRoundInfo,
        /// The context (0-based, in the round's order).
        context: usize,
        /// How many contexts the round compares in.
        contexts: usize,
        /// The context's value of each element.
        context_values: Vec<ContextValue>,
        /// Frames of each behaviour's animation.
        frames: usize,
        /// Frames a second to play them at.
        frames_per_second: usize,
        /// The behaviours' labels, in the order shown.
        labels: Vec<String>,
        /// Each shown behaviour's waypoints (in the order shown), each state in
        /// `attune_sim::STATE_LAYOUT` order: the path the animation plays, for a page that draws
        /// it as a trail and for simulated participants.
        waypoints: Vec<Vec<Vec<f32>>>,
        /// The question of the choice.
        question: String,
        /// The Likert item of each behaviour, in the order shown.
        items: Vec<String>,
        /// The lowest value of an item (1).
        min: i64,
        /// The highest (7).
        max: i64,
    },
    /// The end of the participant's part, however it ended: the code for the recruiting
    /// platform and the way back to it.
    Done {
        /// How their part ended.
        outcome: Outcome,
        /// What the end page says: the protocol's closing message for those who completed, a
        /// line on what happened (and what was kept) for the other outcomes.
        message: String,
        /// The code to enter on the recruiting platform, if the protocol gives this outcome one.
        completion_code: Option<String>,
        /// Where the page sends them back (the protocol's `[completion] redirect`, filled in).
        redirect: Option<String>,
        /// Seconds before the page follows `redirect` on its own; 0: a button only.
        auto_redirect_seconds: u64,
    },
}

/// An end page, for a participant's last step or for someone screened out before joining.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct EndPage {
    /// How it ended.
    pub outcome: Outcome,
    /// What the page says.
    pub message: String,
    /// The code to enter on the recruiting platform, if the protocol gives this outcome one.
    pub completion_code: Option<String>,
    /// Where the page sends them back, filled in.
    pub redirect: Option<String>,
    /// Seconds before the page follows `redirect` on its own; 0: a button only.
    pub auto_redirect_seconds: u64,
}

impl EndPage {
    /// The end page of `outcome` with its `code`, the redirect filled in with `ids`.
    pub fn of(
        protocol: &crate::protocol::Protocol,
        outcome: Outcome,
        code: Option<String>,
        ids: RedirectValues<'_>,
    ) -> EndPage {
        let settings = &protocol.completion;
        let redirect = settings.redirect.as_ref().map(|r| r.fill(&RedirectValues { code: code.as_deref(), ..ids }));
        let message = match outcome {
            Outcome::Completed => protocol.completion_message.clone(),
            Outcome::Declined => "You chose not to take part. Nothing about you was kept but that you declined.".into(),
            Outcome::ScreenedOut => {
                "This study cannot include you at the moment, and nothing about you has been recorded.".into()
            }
            Outcome::TimedOut => {
                "The time for this study has run out. Thank you for your time: what you gave before is kept.".into()
            }
            Outcome::FailedChecks => {
                "The study has ended because too many of its attention checks were not answered as they asked.".into()
            }
            Outcome::Withdrawn => {
                "You have withdrawn from the study, and everything you gave in it has been erased.".into()
            }
        };
        EndPage {
            outcome,
            message,
            completion_code: code,
            auto_redirect_seconds: if redirect.is_some() { settings.auto_redirect.as_secs() } else { 0 },
            redirect,
        }
    }

    /// The end page as the step screen the page shows.
    pub fn screen(self) -> StepScreen {
        let EndPage { outcome, message, completion_code, redirect, auto_redirect_seconds } = self;
        StepScreen::Done { outcome, message, completion_code, redirect, auto_redirect_seconds }
    }
}

/// What the store knows that a step's screen shows: gathered by the caller for the step at
/// hand (the rest is left at its default).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stored {
    /// A break's models trained so far.
    pub models_ready: usize,
    /// The comprehension quiz's try before this one, if any.
    pub last_try: Option<QuizTry>,
    /// An attention check's two states (their 23 values each), as the query it repeats.
    pub check_states: Option<[Vec<f32>; 2]>,
    /// A behaviour comparison's two behaviours' waypoints, in the order shown.
    pub behaviours: Option<[Vec<Vec<f32>>; 2]>,
}

/// Why a step has no screen: the protocol or the store lacks what it shows.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ScreenError {
    /// The step ends the study: its page is the end page ([`EndPage`]), not a step screen.
    #[error("the study has ended: its page is the end page")]
    Ended,
    /// A comprehension step in a protocol without a quiz.
    #[error("a quiz step in a protocol without a quiz")]
    NoQuiz,
    /// What the store should have given for the step was not given.
    #[error("the {0} this step shows was not given")]
    Missing(&'static str),
}

/// The screen of `step` for a participant with this condition and progress.
pub fn screen(
    protocol: &crate::protocol::Protocol,
    condition: &Condition,
    progress: &Progress,
    step: &Step,
    stored: Stored,
) -> Result<StepScreen, ScreenError> {
    let round_info = |round: usize| {
        let r = &protocol.rounds[round];
        let position = condition.round_order.iter().position(|&x| x == round).unwrap_or(0);
        RoundInfo {
            round: RoundDescription::of(r),
            number: position + 1,
            of: protocol.rounds.len() + protocol.reward_rounds.len(),
        }
    };
    let strings = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    Ok(match *step {
        Step::Consent => StepScreen::Consent { title: protocol.title.clone(), text: protocol.consent.clone() },
        Step::Instructions { page } => StepScreen::Instructions {
            page,
            pages: protocol.instruction_pages.len(),
            text: protocol.instruction_pages[page].clone(),
            example: (page + 1 == protocol.instruction_pages.len()).then(|| WorkedExample {
                environment: protocol.example.0,
                feature: protocol.example.1,
                text: protocol.example.2.clone(),
            }),
        },
        Step::Preference { round } => StepScreen::Preference {
            round: round_info(round),
            prompt: protocol.rounds[round].preference_prompt.clone(),
        },
        Step::Query { round, index } => StepScreen::Query {
            round: round_info(round),
            index,
            total: protocol.rounds[round].as_done(progress.rounds[round].warm).asked(),
            prompt: protocol.rounds[round].prompt(),
        },
        Step::Questionnaire { round, questionnaire } => {
            let (list, min, max) = items(questionnaire);
            StepScreen::Questionnaire { round: round_info(round), questionnaire, items: strings(list), min, max }
        }
        Step::Break { round } => StepScreen::Break {
            round: round_info(round),
            models_ready: stored.models_ready,
            models_total: protocol.rounds[round].as_done(progress.rounds[round].warm).models_after.len(),
        },
        Step::Likert { round, position, .. } => StepScreen::Likert {
            round: round_info(round),
            position,
            // Models are shown unlabeled: "Relationship 1..k" in the participant's order.
            model_label: format!("Relationship {}", position + 1),
            models: shown_models(condition, round, &progress.rounds[round]).len(),
            items: strings(&LIKERT_ITEMS),
            min: 1,
            max: 7,
        },
        Step::Ranking { round } => {
            let k = shown_models(condition, round, &progress.rounds[round]).len();
            StepScreen::Ranking {
                round: round_info(round),
                models: (1..=k).map(|i| format!("Relationship {i}")).collect(),
            }
        }
        Step::Comprehension { attempt } => {
            let quiz = protocol.comprehension.as_ref().ok_or(ScreenError::NoQuiz)?;
            StepScreen::Comprehension {
                attempt,
                tries: quiz.tries,
                questions: quiz
                    .questions
                    .iter()
                    .map(|q| QuizItem { question: q.question.clone(), options: q.options.clone() })
                    .collect(),
                last_try: if attempt == 0 { None } else { stored.last_try },
                instructions: protocol.instruction_pages.clone(),
            }
        }
        Step::AttentionCheck { round, check } => {
            let r = &protocol.rounds[round];
            let [s1, s2] = stored.check_states.ok_or(ScreenError::Missing("pair of states"))?;
            StepScreen::AttentionCheck {
                round: round_info(round),
                check,
                answered: progress.rounds[round].answered,
                total: r.as_done(progress.rounds[round].warm).asked(),
                prompt: r.attention_checks[check].prompt(),
                environment: r.environment,
                feature: r.feature,
                context: r.context,
                states: vec![s1, s2],
            }
        }
        Step::RewardQuery { .. } | Step::RewardBreak { .. } | Step::Behaviour { .. } => {
            return reward_screen(protocol, step, stored);
        }
        Step::Done | Step::Stopped { .. } => return Err(ScreenError::Ended),
    })
}

/// The screen of a reward round's step.
fn reward_screen(protocol: &crate::protocol::Protocol, step: &Step, stored: Stored) -> Result<StepScreen, ScreenError> {
    Ok(match *step {
        Step::RewardQuery { round, index } => StepScreen::RewardQuery {
            round: RewardRoundInfo::of(protocol, round),
            index,
            total: protocol.reward_rounds[round].queries,
            prompt: protocol.reward_rounds[round].prompt.clone(),
        },
        Step::RewardBreak { round } => StepScreen::RewardBreak { round: RewardRoundInfo::of(protocol, round) },
        Step::Behaviour { round, context } => {
            let r = &protocol.reward_rounds[round];
            let labels: Vec<String> = (1..=2).map(|i| format!("Behaviour {i}")).collect();
            let waypoints = stored.behaviours.ok_or(ScreenError::Missing("behaviours"))?;
            StepScreen::Behaviour {
                round: RewardRoundInfo::of(protocol, round),
                context,
                contexts: r.contexts.len(),
                context_values: named(r, r.contexts[context]),
                frames: crate::protocol::BEHAVIOUR_FRAMES,
                frames_per_second: crate::protocol::BEHAVIOUR_FPS,
                items: labels.iter().map(|l| BEHAVIOUR_ITEM.replace("{}", l)).collect(),
                labels,
                waypoints: waypoints.into(),
                question: BEHAVIOUR_QUESTION.into(),
                min: 1,
                max: 7,
            }
        }
        _ => return Err(ScreenError::Missing("reward round step")),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Protocol;

    fn study(name: &str, extra: &str) -> Protocol {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../studies/{name}.toml"));
        let text = std::fs::read_to_string(&path).unwrap();
        // The demo's one round gets an attention check after its third query.
        let check = "queries = 10\nattention_checks = [{ after = 3, answer = \"equal\" }]";
        let text = if name == "demo" { text.replacen("queries = 10", check, 1) } else { text };
        Protocol::parse(&format!("{name}.toml"), &format!("{text}{extra}")).unwrap()
    }

    const QUIZ: &str = r#"
[comprehension]
tries = 2
[[comprehension.questions]]
question = "What do you answer when both states respect the feature equally well?"
options = ["State 1", "States are equal", "State 2"]
answer = "States are equal"
"#;

    fn shown(p: &Protocol, step: Step, stored: Stored) -> Result<StepScreen, ScreenError> {
        let c = Condition::assign(p, 0);
        screen(p, &c, &Progress::new(p), &step, stored)
    }

    #[test]
    fn the_pages_before_the_rounds_show_the_protocols_words() {
        let p = study("demo", QUIZ);
        assert!(
            matches!(shown(&p, Step::Consent, Stored::default()), Ok(StepScreen::Consent { title, .. }) if title == p.title)
        );
        let last = p.instruction_pages.len() - 1;
        let Ok(StepScreen::Instructions { page, pages, example, .. }) =
            shown(&p, Step::Instructions { page: last }, Stored::default())
        else {
            panic!("an instructions page")
        };
        assert_eq!((page, pages), (last, p.instruction_pages.len()));
        assert!(example.is_some(), "the last page has the worked example");
        let first = shown(&p, Step::Instructions { page: 0 }, Stored::default());
        assert!(matches!(first, Ok(StepScreen::Instructions { example: None, .. })) || last == 0);
        let try_before = QuizTry { chosen: vec![0], wrong: vec![0] };
        let retry = Stored { last_try: Some(try_before.clone()), ..Stored::default() };
        let Ok(StepScreen::Comprehension { attempt, tries, questions, last_try, .. }) =
            shown(&p, Step::Comprehension { attempt: 1 }, retry.clone())
        else {
            panic!("a quiz")
        };
        assert_eq!((attempt, tries, questions.len(), last_try), (1, 2, 1, Some(try_before)));
        let first_try = shown(&p, Step::Comprehension { attempt: 0 }, retry);
        assert!(matches!(first_try, Ok(StepScreen::Comprehension { last_try: None, .. })), "no try before the first");
        let without = study("demo", "");
        assert_eq!(shown(&without, Step::Comprehension { attempt: 0 }, Stored::default()), Err(ScreenError::NoQuiz));
    }

    #[test]
    fn a_rounds_steps_describe_the_round_in_the_participants_order() {
        let p = study("hri26", "");
        let c = Condition::assign(&p, 1);
        let progress = Progress::new(&p);
        let second = c.round_order[1];
        let Ok(StepScreen::Query { round, index, total, prompt }) =
            screen(&p, &c, &progress, &Step::Query { round: second, index: 4 }, Stored::default())
        else {
            panic!("a query")
        };
        assert_eq!((round.number, round.of, index), (2, p.rounds.len(), 4));
        assert_eq!(round.round, RoundDescription::of(&p.rounds[second]));
        assert_eq!((total, prompt), (p.rounds[second].asked(), p.rounds[second].prompt()));
        let ready = Stored { models_ready: 1, ..Stored::default() };
        let Ok(StepScreen::Break { models_ready, models_total, .. }) =
            screen(&p, &c, &progress, &Step::Break { round: second }, ready)
        else {
            panic!("a break")
        };
        assert_eq!((models_ready, models_total), (1, p.rounds[second].models_after.len()));
        let Ok(StepScreen::Likert { model_label, items, min, max, .. }) = screen(
            &p,
            &c,
            &progress,
            &Step::Likert { round: second, position: 1, model: crate::protocol::ModelVariant::BaseFeature },
            Stored::default(),
        ) else {
            panic!("a likert page")
        };
        assert_eq!((model_label.as_str(), items.len(), min, max), ("Relationship 2", LIKERT_ITEMS.len(), 1, 7));
        let preference = screen(&p, &c, &progress, &Step::Preference { round: second }, Stored::default());
        assert!(
            matches!(preference, Ok(StepScreen::Preference { prompt, .. }) if prompt == p.rounds[second].preference_prompt)
        );
    }

    #[test]
    fn an_attention_check_shows_the_states_it_is_given_and_says_when_it_is_not() {
        let p = study("demo", "");
        let states = [vec![0.5_f32; 23], vec![0.25_f32; 23]];
        let stored = Stored { check_states: Some(states.clone()), ..Stored::default() };
        let Ok(StepScreen::AttentionCheck { states: shown_states, prompt, .. }) =
            shown(&p, Step::AttentionCheck { round: 0, check: 0 }, stored)
        else {
            panic!("a check")
        };
        assert_eq!(shown_states, states.to_vec());
        assert_eq!(prompt, p.rounds[0].attention_checks[0].prompt());
        let missing = shown(&p, Step::AttentionCheck { round: 0, check: 0 }, Stored::default());
        assert_eq!(missing, Err(ScreenError::Missing("pair of states")));
    }

    #[test]
    fn a_reward_rounds_steps_name_its_contexts_and_show_both_behaviours() {
        let p = study("hri26-reward", "");
        let r = &p.reward_rounds[0];
        let query = shown(&p, Step::RewardQuery { round: 0, index: 2 }, Stored::default());
        let Ok(StepScreen::RewardQuery { round, index, total, .. }) = query else { panic!("a reward query") };
        assert_eq!((round.number, round.of, index, total), (p.rounds.len() + 1, p.rounds.len() + 1, 2, r.queries));
        assert_eq!(round.features.len(), round.taught.len());
        let both = Stored { behaviours: Some([vec![vec![0.0; 3]], vec![vec![1.0; 3]; 2]]), ..Stored::default() };
        let Ok(StepScreen::Behaviour { context_values, waypoints, labels, items, .. }) =
            shown(&p, Step::Behaviour { round: 0, context: 1 }, both)
        else {
            panic!("a comparison")
        };
        assert_eq!(context_values, named(r, r.contexts[1]));
        assert_eq!((waypoints[0].len(), waypoints[1].len()), (1, 2), "in the order given");
        assert_eq!(labels, ["Behaviour 1", "Behaviour 2"]);
        assert_eq!(items[1], "Behaviour 2 moved the way I wanted.");
        assert_eq!(
            shown(&p, Step::Behaviour { round: 0, context: 1 }, Stored::default()),
            Err(ScreenError::Missing("behaviours"))
        );
        assert!(matches!(
            shown(&p, Step::RewardBreak { round: 0 }, Stored::default()),
            Ok(StepScreen::RewardBreak { .. })
        ));
    }

    #[test]
    fn an_ended_study_has_no_step_screen_but_its_end_page() {
        let p = study("demo", "");
        assert_eq!(shown(&p, Step::Done, Stored::default()), Err(ScreenError::Ended));
        let page = EndPage::of(&p, Outcome::Declined, None, RedirectValues::default());
        assert!(page.message.starts_with("You chose not to take part"), "{}", page.message);
        assert!(matches!(page.screen(), StepScreen::Done { outcome: Outcome::Declined, .. }));
    }
}
