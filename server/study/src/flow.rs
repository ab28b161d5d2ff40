//! The participant's path through a study: the server decides each step from the protocol, the
//! participant's condition and what they have completed, so a reload resumes exactly where they
//! were.

use crate::counterbalance::Condition;
use crate::outcome::Outcome;
use crate::protocol::{ModelVariant, Protocol, Questionnaire};

/// What the participant sees now.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Step {
    /// Consent.
    Consent,
    /// Instruction page `page` (0-based), with the worked example on the last.
    Instructions {
        /// Page index.
        page: usize,
    },
    /// Try `attempt` (0-based) at the comprehension quiz after the instructions.
    Comprehension {
        /// Tries made before this one.
        attempt: usize,
    },
    /// The written-preference prompt of a round.
    Preference {
        /// Protocol index of the round.
        round: usize,
    },
    /// Contextual feature query `index` (0-based) of a round.
    Query {
        /// Protocol index of the round.
        round: usize,
        /// Query index.
        index: usize,
    },
    /// Attention check `check` (0-based, in the round's `attention_checks`) among a round's
    /// queries.
    AttentionCheck {
        /// Protocol index of the round.
        round: usize,
        /// Which of the round's checks.
        check: usize,
    },
    /// A questionnaire after a round's queries.
    Questionnaire {
        /// Protocol index of the round.
        round: usize,
        /// Which questionnaire.
        questionnaire: Questionnaire,
    },
    /// A break while the round's models train.
    Break {
        /// Protocol index of the round.
        round: usize,
    },
    /// Inspect the round's models (in the condition's order) and rate model `position` on the
    /// Likert items.
    Likert {
        /// Protocol index of the round.
        round: usize,
        /// Position (0-based) in the condition's model order.
        position: usize,
        /// The model at that position (never shown to the participant).
        model: ModelVariant,
    },
    /// Rank the round's models.
    Ranking {
        /// Protocol index of the round.
        round: usize,
    },
    /// Reward query `index` (0-based) of a reward round: which of two states is preferred
    /// overall.
    RewardQuery {
        /// Index of the round in the protocol's reward rounds.
        round: usize,
        /// Query index.
        index: usize,
    },
    /// A break while the reward round's rewards are learned and the robot's behaviour under
    /// each is found.
    RewardBreak {
        /// Index of the round in the protocol's reward rounds.
        round: usize,
    },
    /// Watch the robot's two behaviours in one of the reward round's inspection contexts (in
    /// the condition's order, unlabelled) and say which moved as wanted and how well.
    Behaviour {
        /// Index of the round in the protocol's reward rounds.
        round: usize,
        /// Index into the round's inspection contexts.
        context: usize,
    },
    /// The end, with the completion code.
    Done,
    /// The end before the last step, because checks were failed: the comprehension quiz's last
    /// try (`screened_out`) or the protocol's number of attention checks (`failed_checks`).
    Stopped {
        /// How the participant's part ends.
        outcome: Outcome,
    },
}

/// The kinds of step, as the API names them: the tag of every step screen, the `kind` of every
/// completion, the console's summary of where a participant is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum StepKind {
    /// Consent to take part.
    Consent,
    /// A page of the instructions.
    Instructions,
    /// A try at the comprehension quiz.
    Comprehension,
    /// An attention check among the queries.
    AttentionCheck,
    /// The written preference.
    Preference,
    /// A contextual feature query (answered, not completed).
    Query,
    /// A questionnaire.
    Questionnaire,
    /// The break while models train (waited through).
    Break,
    /// A Likert page for one model.
    Likert,
    /// The ranking of a round's models.
    Ranking,
    /// A reward query (answered, not completed).
    RewardQuery,
    /// The break while a reward round's rewards are learned (waited through).
    RewardBreak,
    /// The comparison of two behaviours in one context.
    Behaviour,
    /// The end.
    Done,
}

impl StepKind {
    /// Its name on the wire (`consent`, `likert`, ...).
    pub fn name(self) -> &'static str {
        match self {
            StepKind::Consent => "consent",
            StepKind::Instructions => "instructions",
            StepKind::Comprehension => "comprehension",
            StepKind::AttentionCheck => "attention_check",
            StepKind::Preference => "preference",
            StepKind::Query => "query",
            StepKind::Questionnaire => "questionnaire",
            StepKind::Break => "break",
            StepKind::Likert => "likert",
            StepKind::Ranking => "ranking",
            StepKind::RewardQuery => "reward_query",
            StepKind::RewardBreak => "reward_break",
            StepKind::Behaviour => "behaviour",
            StepKind::Done => "done",
        }
    }
}

impl std::fmt::Display for StepKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Step {
    /// The step's kind.
    pub fn kind(&self) -> StepKind {
        match self {
            Step::Consent => StepKind::Consent,
            Step::Instructions { .. } => StepKind::Instructions,
            Step::Comprehension { .. } => StepKind::Comprehension,
            Step::AttentionCheck { .. } => StepKind::AttentionCheck,
            Step::Preference { .. } => StepKind::Preference,
            Step::Query { .. } => StepKind::Query,
            Step::Questionnaire { .. } => StepKind::Questionnaire,
            Step::Break { .. } => StepKind::Break,
            Step::Likert { .. } => StepKind::Likert,
            Step::Ranking { .. } => StepKind::Ranking,
            Step::RewardQuery { .. } => StepKind::RewardQuery,
            Step::RewardBreak { .. } => StepKind::RewardBreak,
            Step::Behaviour { .. } => StepKind::Behaviour,
            Step::Done | Step::Stopped { .. } => StepKind::Done,
        }
    }

    /// The step as plain data for the researcher console: its kind, the round's id and, where the
    /// step has one, which page, query or model position (never the model itself, which stays
    /// hidden behind its position).
    pub fn summary(&self, protocol: &Protocol) -> StepSummary {
        let round = |r: usize| Some(protocol.rounds[r].id.clone());
        let reward = |r: usize| Some(protocol.reward_rounds[r].id.clone());
        let (round, index, questionnaire) = match self {
            Step::Consent | Step::Done | Step::Stopped { .. } => (None, None, None),
            Step::Instructions { page } => (None, Some(*page), None),
            Step::Comprehension { attempt } => (None, Some(*attempt), None),
            Step::AttentionCheck { round: r, check } => (round(*r), Some(*check), None),
            Step::Preference { round: r } | Step::Break { round: r } | Step::Ranking { round: r } => {
                (round(*r), None, None)
            }
            Step::Query { round: r, index } => (round(*r), Some(*index), None),
            Step::Questionnaire { round: r, questionnaire } => (round(*r), None, Some(*questionnaire)),
            Step::Likert { round: r, position, .. } => (round(*r), Some(*position), None),
            Step::RewardQuery { round: r, index } => (reward(*r), Some(*index), None),
            Step::RewardBreak { round: r } => (reward(*r), None, None),
            Step::Behaviour { round: r, context } => (reward(*r), Some(*context), None),
        };
        StepSummary { kind: self.kind(), round, index, questionnaire }
    }
}

/// A step as plain data: what `GET .../participants` sends for each participant's current step.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct StepSummary {
    /// [`Step::kind`].
    pub kind: StepKind,
    /// The round's id, for steps of a round.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub round: Option<crate::protocol::RoundId>,
    /// The instruction page, the query or the model position (0-based), for steps that have one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub index: Option<usize>,
    /// The questionnaire, for a questionnaire.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub questionnaire: Option<Questionnaire>,
}

/// What a participant has completed in one round.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RoundProgress {
    /// The written preference was submitted.
    pub preference: bool,
    /// Queries answered (answers are taken in order).
    pub answered: usize,
    /// Attention checks answered, right or wrong (in the round's order).
    pub checks: usize,
    /// Questionnaires submitted (in protocol order).
    pub questionnaires: usize,
    /// Whether every model of the round has been trained or has failed for good.
    pub models_ready: bool,
    /// Models whose training failed after its last try, and those beyond a warm-started
    /// participant's shorter round: the participant skips their inspection (they are left out
    /// of the Likert pages and the ranking; the jobs export says why a training failed).
    pub skipped: Vec<ModelVariant>,
    /// Likert pages submitted (in the condition's model order).
    pub likert: usize,
    /// The ranking was submitted.
    pub ranking: bool,
    /// Whether they start this round from the crowd ([`crate::protocol::Round::starts_warm`],
    /// fixed when they joined): they do [`crate::protocol::Round::as_done`]'s round.
    pub warm: bool,
}

/// What a participant has completed in one reward round.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RewardProgress {
    /// Reward queries answered (taken in order).
    pub answered: usize,
    /// Whether the round's reward job has ended, trained or failed for good.
    pub ready: bool,
    /// Whether it failed for good: there are no behaviours to compare, and the participant
    /// goes on (the jobs export says why).
    pub failed: bool,
    /// Behaviour comparisons submitted (in the round's context order).
    pub compared: usize,
}

/// What a participant has completed.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Progress {
    /// Consent given.
    pub consent: bool,
    /// Instruction pages read.
    pub instruction_pages: usize,
    /// Tries at the comprehension quiz.
    pub quiz_tries: usize,
    /// Whether a try passed the quiz.
    pub quiz_passed: bool,
    /// Attention checks failed, in every round.
    pub failed_checks: usize,
    /// Per round, by protocol index.
    pub rounds: Vec<RoundProgress>,
    /// Per reward round, by index in the protocol's reward rounds.
    pub rewards: Vec<RewardProgress>,
}

impl Progress {
    /// Nothing done yet, for a protocol.
    pub fn new(protocol: &Protocol) -> Progress {
        Progress {
            rounds: vec![RoundProgress::default(); protocol.rounds.len()],
            rewards: vec![RewardProgress::default(); protocol.reward_rounds.len()],
            ..Progress::default()
        }
    }

    /// Records `step` as done, as a participant completing it would (a break counts as the
    /// round's models becoming ready); `false` for `Done`, after which nothing is left. For
    /// walking a protocol without a server: `attune study check` and the tests.
    pub fn complete(&mut self, step: &Step) -> bool {
        match *step {
            Step::Consent => self.consent = true,
            Step::Instructions { .. } => self.instruction_pages += 1,
            Step::Comprehension { .. } => {
                self.quiz_tries += 1;
                self.quiz_passed = true;
            }
            Step::AttentionCheck { round, .. } => self.rounds[round].checks += 1,
            Step::Preference { round } => self.rounds[round].preference = true,
            Step::Query { round, .. } => self.rounds[round].answered += 1,
            Step::Questionnaire { round, .. } => self.rounds[round].questionnaires += 1,
            Step::Break { round } => self.rounds[round].models_ready = true,
            Step::Likert { round, .. } => self.rounds[round].likert += 1,
            Step::Ranking { round } => self.rounds[round].ranking = true,
            Step::RewardQuery { round, .. } => self.rewards[round].answered += 1,
            Step::RewardBreak { round } => self.rewards[round].ready = true,
            Step::Behaviour { round, .. } => self.rewards[round].compared += 1,
            Step::Done | Step::Stopped { .. } => return false,
        }
        true
    }
}

/// The models a participant inspects in a round, in their condition's order: every model of the
/// round but those skipped because their training failed.
pub fn shown_models(condition: &Condition, round: usize, progress: &RoundProgress) -> Vec<ModelVariant> {
    condition.model_orders[round].iter().copied().filter(|m| !progress.skipped.contains(m)).collect()
}

/// The current step.
pub fn current_step(protocol: &Protocol, condition: &Condition, progress: &Progress) -> Step {
    if !progress.consent {
        return Step::Consent;
    }
    if progress.instruction_pages < protocol.instruction_pages.len() {
        return Step::Instructions { page: progress.instruction_pages };
    }
    if let Some(quiz) = &protocol.comprehension
        && !progress.quiz_passed
    {
        if progress.quiz_tries >= quiz.tries {
            return Step::Stopped { outcome: Outcome::ScreenedOut };
        }
        return Step::Comprehension { attempt: progress.quiz_tries };
    }
    if protocol.attention.end_after_failures.is_some_and(|n| progress.failed_checks >= n) {
        return Step::Stopped { outcome: Outcome::FailedChecks };
    }
    for &round in &condition.round_order {
        let p = progress.rounds.get(round).cloned().unwrap_or_default();
        let r = protocol.rounds[round].as_done(p.warm);
        if !p.preference {
            return Step::Preference { round };
        }
        if let Some(check) = r.attention_checks.get(p.checks)
            && check.after <= p.answered
        {
            return Step::AttentionCheck { round, check: p.checks };
        }
        if p.answered < r.asked() {
            return Step::Query { round, index: p.answered };
        }
        if let Some(&questionnaire) = r.questionnaires.get(p.questionnaires) {
            return Step::Questionnaire { round, questionnaire };
        }
        if !p.models_ready {
            return Step::Break { round };
        }
        let order = shown_models(condition, round, &p);
        if r.likert && p.likert < order.len() {
            return Step::Likert { round, position: p.likert, model: order[p.likert] };
        }
        // A ranking needs two models to rank.
        if r.ranking && !p.ranking && order.len() > 1 {
            return Step::Ranking { round };
        }
    }
    for (round, r) in protocol.reward_rounds.iter().enumerate() {
        let p = progress.rewards.get(round).cloned().unwrap_or_default();
        if p.answered < r.queries {
            return Step::RewardQuery { round, index: p.answered };
        }
        if !p.ready {
            return Step::RewardBreak { round };
        }
        if !p.failed && p.compared < r.contexts.len() {
            return Step::Behaviour { round, context: p.compared };
        }
    }
    Step::Done
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hri26() -> Protocol {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/hri26.toml");
        Protocol::load(&path).unwrap()
    }

    /// Walks a participant through the study, completing whatever the step asks.
    fn walk(protocol: &Protocol, participant: u32) -> Vec<Step> {
        let condition = Condition::assign(protocol, participant);
        let mut progress = Progress::new(protocol);
        let mut steps = Vec::new();
        loop {
            let step = current_step(protocol, &condition, &progress);
            steps.push(step.clone());
            if !progress.complete(&step) {
                return steps;
            }
            assert!(steps.len() < 10_000);
        }
    }

    #[test]
    fn a_participant_walks_the_paper_procedure() {
        let p = hri26();
        let steps = walk(&p, 1); // the second participant: stove before human
        assert_eq!(steps[0], Step::Consent);
        assert_eq!(steps[1], Step::Instructions { page: 0 });
        let queries = steps.iter().filter(|s| matches!(s, Step::Query { .. })).count();
        assert_eq!(queries, 250);
        // familiarization, then stove (round 2), then human (round 1)
        let prefs: Vec<usize> =
            steps.iter().filter_map(|s| if let Step::Preference { round } = s { Some(*round) } else { None }).collect();
        assert_eq!(prefs, vec![0, 2, 1]);
        // after the stove queries: SUS, NASA-TLX, a break, 4 Likert pages, the ranking, then human
        let at = steps.iter().position(|s| *s == Step::Query { round: 2, index: 99 }).unwrap();
        assert_eq!(steps[at + 1], Step::Questionnaire { round: 2, questionnaire: Questionnaire::Sus });
        assert_eq!(steps[at + 2], Step::Questionnaire { round: 2, questionnaire: Questionnaire::NasaTlx });
        assert_eq!(steps[at + 3], Step::Break { round: 2 });
        assert!(matches!(steps[at + 4], Step::Likert { round: 2, position: 0, .. }));
        assert_eq!(steps[at + 8], Step::Ranking { round: 2 });
        assert_eq!(steps[at + 9], Step::Preference { round: 1 });
        // familiarization has no questionnaires: its break follows its last query
        let fam_end = steps.iter().position(|s| *s == Step::Query { round: 0, index: 49 }).unwrap();
        assert_eq!(steps[fam_end + 1], Step::Break { round: 0 });
        assert_eq!(steps.last(), Some(&Step::Done));
    }

    #[test]
    fn the_step_is_decided_by_progress_alone_so_a_reload_resumes() {
        let p = hri26();
        let c = Condition::assign(&p, 0);
        let mut progress = Progress::new(&p);
        progress.consent = true;
        progress.instruction_pages = p.instruction_pages.len();
        progress.rounds[0] = RoundProgress { preference: true, answered: 17, ..RoundProgress::default() };
        assert_eq!(current_step(&p, &c, &progress), Step::Query { round: 0, index: 17 });
        assert_eq!(current_step(&p, &c, &progress.clone()), Step::Query { round: 0, index: 17 });
        // the Likert pages follow the condition's model order
        progress.rounds[0] =
            RoundProgress { preference: true, answered: 50, models_ready: true, likert: 1, ..RoundProgress::default() };
        assert_eq!(
            current_step(&p, &c, &progress),
            Step::Likert { round: 0, position: 1, model: c.model_orders[0][1] }
        );
    }

    #[test]
    fn a_model_whose_training_failed_is_skipped_and_the_rest_keep_their_order() {
        let p = hri26();
        let c = Condition::assign(&p, 0);
        let mut progress = Progress::new(&p);
        progress.consent = true;
        progress.instruction_pages = p.instruction_pages.len();
        let failed = c.model_orders[0][0];
        progress.rounds[0] = RoundProgress {
            preference: true,
            answered: 50,
            models_ready: true,
            skipped: vec![failed],
            ..RoundProgress::default()
        };
        let shown = shown_models(&c, 0, &progress.rounds[0]);
        assert_eq!(shown, c.model_orders[0][1..].to_vec(), "the others, in the condition's order");
        assert_eq!(current_step(&p, &c, &progress), Step::Likert { round: 0, position: 0, model: shown[0] });
        progress.rounds[0].likert = shown.len();
        assert_eq!(current_step(&p, &c, &progress), Step::Ranking { round: 0 }, "then the ranking of those shown");
        // every model failed: nothing to inspect, on to the next round
        progress.rounds[0].skipped = c.model_orders[0].clone();
        progress.rounds[0].likert = 0;
        progress.rounds[0].ranking = false;
        assert_eq!(current_step(&p, &c, &progress), Step::Preference { round: c.round_order[1] });
    }

    /// The paper's protocol followed by a reward round over its `human` and `stove` rounds.
    fn with_reward() -> Protocol {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/hri26.toml");
        let round = "\n[[rounds]]\nkind = \"reward\"\nid = \"reward\"\nenvironment = \"utensil\"\nfeatures_from = [\"human\", \"stove\"]\nbase_features = [\"point\"]\nqueries = 5\ninspection_contexts = [{ heat = 0.0, sharpness = 1.0 }, { heat = 1.0, sharpness = 0.0 }]\n";
        Protocol::parse("reward.toml", &format!("{}{round}", std::fs::read_to_string(path).unwrap())).unwrap()
    }

    #[test]
    fn a_reward_round_follows_every_feature_round_queries_then_break_then_a_comparison_per_context() {
        let p = with_reward();
        let steps = walk(&p, 3);
        let ranking = steps.iter().rposition(|s| matches!(s, Step::Ranking { .. })).unwrap();
        let rest: Vec<Step> = steps[ranking + 1..].to_vec();
        let mut want: Vec<Step> = (0..5).map(|index| Step::RewardQuery { round: 0, index }).collect();
        want.push(Step::RewardBreak { round: 0 });
        want.extend([Step::Behaviour { round: 0, context: 0 }, Step::Behaviour { round: 0, context: 1 }, Step::Done]);
        assert_eq!(rest, want);
        assert_eq!(
            Step::Behaviour { round: 0, context: 1 }.summary(&p),
            StepSummary {
                kind: StepKind::Behaviour,
                round: Some(p.reward_rounds[0].id.clone()),
                index: Some(1),
                questionnaire: None
            }
        );
        // a reward job that failed for good leaves nothing to compare: on to the end
        let c = Condition::assign(&p, 3);
        let mut progress = Progress::new(&p);
        for s in &steps[..ranking + 1] {
            progress.complete(s);
        }
        progress.rewards[0] = RewardProgress { answered: 5, ready: true, failed: true, compared: 0 };
        assert_eq!(current_step(&p, &c, &progress), Step::Done);
        progress.rewards[0].ready = false;
        assert_eq!(current_step(&p, &c, &progress), Step::RewardBreak { round: 0 }, "waits for the job to end");
    }

    /// The demo protocol with a quiz of `tries` tries, checks after its 3rd and 7th answers and,
    /// with `end_after`, an end after that many failed checks.
    fn with_checks(end_after: Option<usize>) -> Protocol {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml");
        let text = std::fs::read_to_string(path).unwrap().replacen(
            "queries = 10",
            "queries = 10\nattention_checks = [{ after = 3, answer = \"equal\" }, { after = 7, answer = \"state1\" }]",
            1,
        );
        let quiz = "\n[comprehension]\n[[comprehension.questions]]\nquestion = \"q\"\noptions = [\"a\", \"b\"]\nanswer = \"b\"\n";
        let end = end_after.map(|n| format!("[attention]\nend_after_failures = {n}\n")).unwrap_or_default();
        Protocol::parse("checks.toml", &format!("{text}{quiz}{end}")).unwrap()
    }

    #[test]
    fn the_quiz_follows_the_instructions_and_checks_sit_between_the_queries() {
        let p = with_checks(None);
        let steps = walk(&p, 0);
        let after_instructions = steps.iter().position(|s| matches!(s, Step::Instructions { .. })).unwrap() + 1;
        assert_eq!(steps[after_instructions], Step::Comprehension { attempt: 0 });
        assert_eq!(steps[after_instructions + 1], Step::Preference { round: 0 });
        let at = |s: &Step| steps.iter().position(|x| x == s).unwrap();
        assert_eq!(at(&Step::AttentionCheck { round: 0, check: 0 }), at(&Step::Query { round: 0, index: 2 }) + 1);
        assert_eq!(at(&Step::Query { round: 0, index: 3 }), at(&Step::AttentionCheck { round: 0, check: 0 }) + 1);
        assert_eq!(at(&Step::AttentionCheck { round: 0, check: 1 }), at(&Step::Query { round: 0, index: 6 }) + 1);
        // checks are not queries: the round still asks its ten
        assert_eq!(steps.iter().filter(|s| matches!(s, Step::Query { .. })).count(), 10);
        assert_eq!(steps.last(), Some(&Step::Done));
    }

    #[test]
    fn failing_the_quiz_every_try_screens_out_and_failed_checks_end_only_when_the_protocol_says() {
        let p = with_checks(Some(2));
        let c = Condition::assign(&p, 0);
        let mut progress = Progress::new(&p);
        progress.consent = true;
        progress.instruction_pages = p.instruction_pages.len();
        progress.quiz_tries = 1;
        assert_eq!(current_step(&p, &c, &progress), Step::Comprehension { attempt: 1 }, "a second try");
        progress.quiz_tries = 2;
        assert_eq!(current_step(&p, &c, &progress), Step::Stopped { outcome: Outcome::ScreenedOut });
        progress.quiz_passed = true;
        progress.rounds[0] = RoundProgress { preference: true, answered: 7, checks: 1, ..RoundProgress::default() };
        progress.failed_checks = 1;
        assert_eq!(current_step(&p, &c, &progress), Step::AttentionCheck { round: 0, check: 1 }, "one failure goes on");
        progress.failed_checks = 2;
        assert_eq!(current_step(&p, &c, &progress), Step::Stopped { outcome: Outcome::FailedChecks });
        // without `end_after_failures`, failures are recorded and the study goes on
        let lenient = with_checks(None);
        assert_eq!(current_step(&lenient, &c, &progress), Step::AttentionCheck { round: 0, check: 1 });
    }
}
