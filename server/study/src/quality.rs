//! Answer quality: which participants' answers to trust.
//!
//! Paid online participants include some who click without looking. Three signs of it are
//! measured per participant and round, from what the study stores anyway:
//!
//! - **repeats**: earlier queries asked again later with the sides swapped (a round's
//!   `repeats`); an attentive participant mostly gives the same answer, a random one agrees a
//!   third of the time;
//! - **held-out fit**: the round's answers after its second-to-last model's answer count, as
//!   that model (trained on the participant's own earlier answers) predicts them: an attentive
//!   participant's later answers follow what their earlier ones taught, a random one's agree
//!   half the time;
//! - **fast answers**: answers given faster than anyone can look at two states.
//!
//! One flag per participant comes from the three pooled over their rounds, and from any failed
//! attention check (the one sign a recruiter lets a researcher reject on, see
//! [`crate::checks`]), with the reasons in words. Nothing is dropped: the analysis is reported with and without flagged participants.

use crate::protocol::{QuerySlot, Round};
use attune_sim::Answer;
use serde::{Deserialize, Serialize};

/// When answers are flagged (a protocol's `[quality]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct QualityRules {
    /// Answers faster than this (ms, the browser's response time, else the server's) count as
    /// fast.
    pub min_answer_ms: i64,
    /// Flag when more than this share of the answers is fast.
    pub max_fast_share: f64,
    /// Flag when repeats agree less often than this (with at least [`MIN_REPEATS`] repeats).
    pub min_repeat_agreement: f64,
    /// Flag when the held-out answers agree with the participant's own model less often than
    /// this (with at least [`MIN_HELD_OUT`] held-out answers that are not `equal`).
    pub min_held_out_fit: f64,
}

/// Repeats needed before their agreement can flag anyone.
pub const MIN_REPEATS: usize = 3;
/// Held-out answers (not `equal`) needed before their fit can flag anyone.
pub const MIN_HELD_OUT: usize = 20;

impl Default for QualityRules {
    /// 800 ms (below any considered look at two 3-D states), at most a quarter fast, repeats
    /// agreeing at least 60% (a random clicker: 33%), held-out fit at least 65% (a random
    /// clicker: 50%).
    fn default() -> QualityRules {
        QualityRules { min_answer_ms: 800, max_fast_share: 0.25, min_repeat_agreement: 0.6, min_held_out_fit: 0.65 }
    }
}

/// One stored answer, as quality needs it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedAnswer {
    /// Its position in the round's query sequence.
    pub position: usize,
    /// The answer.
    pub answer: Answer,
    /// Response time (ms): the browser's if it sent one, else the server's.
    pub ms: i64,
}

/// A held-out answer and what the participant's model says of its pair: the model's value of
/// state 1 minus that of state 2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeldOut {
    /// The answer given.
    pub answer: Answer,
    /// The model's predicted gap.
    pub gap: f32,
}

/// Counts of one sign: how many agreed (or were fast) of how many.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Tally {
    /// Agreeing (for fast answers: fast) ones.
    pub hits: usize,
    /// All counted.
    pub of: usize,
}

impl Tally {
    /// `hits / of`, if anything was counted.
    pub fn share(self) -> Option<f64> {
        (self.of > 0).then(|| self.hits as f64 / self.of as f64)
    }

    fn add(self, other: Tally) -> Tally {
        Tally { hits: self.hits + other.hits, of: self.of + other.of }
    }
}

/// The three signs in one round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RoundQuality {
    /// The round's id.
    pub round: crate::protocol::RoundId,
    /// Repeats answered as their originals were (sides swapped back).
    pub repeats: Tally,
    /// Held-out answers (not `equal`) whose order the participant's own model predicts.
    pub held_out: Tally,
    /// Answers faster than the rule's time.
    pub fast: Tally,
}

/// A participant's quality: the rounds, and the one flag.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ParticipantQuality {
    /// Whether a researcher should look before trusting the answers.
    pub flagged: bool,
    /// Why, in words (empty when not flagged).
    pub reasons: Vec<String>,
    /// Per round.
    pub rounds: Vec<RoundQuality>,
    /// Attention checks answered as their question asked (`hits`) of those answered (`of`).
    pub attention: Tally,
}

/// What `answer` to the swapped repeat matches `original`.
fn swapped(original: Answer) -> Answer {
    match original {
        Answer::State1 => Answer::State2,
        Answer::State2 => Answer::State1,
        Answer::Equal => Answer::Equal,
    }
}

/// The three signs of one round from its stored answers (any order) and its held-out answers.
pub fn round_quality(
    round: &Round,
    answers: &[TimedAnswer],
    held_out: &[HeldOut],
    rules: &QualityRules,
) -> RoundQuality {
    let slots = round.slots();
    let by_position = |p: usize| answers.iter().find(|a| a.position == p);
    let mut repeats = Tally::default();
    for (p, slot) in slots.iter().enumerate() {
        if let QuerySlot::Repeat(j) = *slot {
            let original = round.position_of(j).and_then(by_position);
            if let (Some(o), Some(r)) = (original, by_position(p)) {
                repeats.of += 1;
                repeats.hits += usize::from(r.answer == swapped(o.answer));
            }
        }
    }
    let mut fit = Tally::default();
    for h in held_out.iter().filter(|h| h.answer != Answer::Equal) {
        fit.of += 1;
        let predicted = if h.gap > 0.0 { Answer::State1 } else { Answer::State2 };
        fit.hits += usize::from(h.gap != 0.0 && predicted == h.answer);
    }
    let fast = Tally { hits: answers.iter().filter(|a| a.ms < rules.min_answer_ms).count(), of: answers.len() };
    RoundQuality { round: round.id.clone(), repeats, held_out: fit, fast }
}

/// The model whose predictions of the later answers are the held-out fit: the round's
/// second-to-last model (by answer count), and the new queries after its count; `None` for a
/// round with one model.
pub fn held_out_model(round: &Round) -> Option<usize> {
    let n = round.models_after.len();
    (n >= 2).then(|| round.models_after[n - 2])
}

/// The participant's flag from their rounds, pooled: each sign flags when pooled over the
/// rounds it is below (fast: above) its rule, with enough answers to say.
pub fn participant_quality(rounds: Vec<RoundQuality>, attention: Tally, rules: &QualityRules) -> ParticipantQuality {
    let total = |f: fn(&RoundQuality) -> Tally| rounds.iter().map(f).fold(Tally::default(), Tally::add);
    let (repeats, held_out, fast) = (total(|r| r.repeats), total(|r| r.held_out), total(|r| r.fast));
    let pct = |x: f64| format!("{:.0}%", 100.0 * x);
    let mut reasons = Vec::new();
    if let Some(a) = repeats.share().filter(|&a| repeats.of >= MIN_REPEATS && a < rules.min_repeat_agreement) {
        reasons.push(format!(
            "repeats answered the same way {} of {} times ({}, below {})",
            repeats.hits,
            repeats.of,
            pct(a),
            pct(rules.min_repeat_agreement)
        ));
    }
    if let Some(f) = held_out.share().filter(|&f| held_out.of >= MIN_HELD_OUT && f < rules.min_held_out_fit) {
        reasons.push(format!(
            "later answers follow their own model {} of {} times ({}, below {})",
            held_out.hits,
            held_out.of,
            pct(f),
            pct(rules.min_held_out_fit)
        ));
    }
    if let Some(s) = fast.share().filter(|&s| s > rules.max_fast_share) {
        reasons.push(format!(
            "{} of {} answers faster than {} ms ({}, above {})",
            fast.hits,
            fast.of,
            rules.min_answer_ms,
            pct(s),
            pct(rules.max_fast_share)
        ));
    }
    if attention.hits < attention.of {
        reasons.push(format!("failed {} of {} attention checks", attention.of - attention.hits, attention.of));
    }
    ParticipantQuality { flagged: !reasons.is_empty(), reasons, rounds, attention }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Protocol;
    use Answer::{Equal, State1, State2};

    fn round(queries: usize, repeats: usize) -> Round {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml");
        let demo = Protocol::load(&path).unwrap();
        Round { queries, repeats, models_after: vec![queries / 2, queries], ..demo.rounds[0].clone() }
    }

    #[test]
    fn repeats_come_later_from_the_first_half_and_never_twice() {
        let r = round(10, 2);
        use QuerySlot::{New, Repeat};
        // half = 5; repeat 0 of query 0 after new query 5 + 5/3 = 6, repeat 1 of query 2 after 5 + 10/3 = 8
        assert_eq!(
            r.slots(),
            vec![New(0), New(1), New(2), New(3), New(4), New(5), Repeat(0), New(6), New(7), Repeat(2), New(8), New(9)]
        );
        assert_eq!(r.asked(), 12);
        assert_eq!(r.position_of(8), Some(10));
        assert_eq!(r.slot(12), None);
        let none = round(10, 0);
        assert_eq!(none.slots(), (0..10).map(New).collect::<Vec<_>>());
        for (q, k) in [(100, 10), (50, 25), (7, 3), (2, 1)] {
            let slots = round(q, k).slots();
            assert_eq!(slots.len(), q + k, "{q} {k}");
            for (p, s) in slots.iter().enumerate() {
                if let Repeat(j) = s {
                    let original = slots.iter().position(|x| *x == New(*j)).unwrap();
                    assert!(p > original + 1, "{q} {k}: a repeat right after its original");
                    assert!(2 * j < q.max(2));
                }
            }
        }
    }

    #[test]
    fn the_signs_by_hand() {
        // 10 queries and 2 repeats: slots as above; repeat of query 0 at position 6, of query 2 at 9.
        let r = round(10, 2);
        let rules = QualityRules::default();
        let answers: Vec<TimedAnswer> = [
            (0, State1, 2000),
            (1, State2, 2000),
            (2, Equal, 500),
            (3, State1, 2000),
            (4, State1, 700),
            (5, State2, 2000),
            (6, State2, 2000), // repeat of 0 (State1), swapped: agrees
            (7, State1, 2000),
            (8, State1, 2000),
            (9, State1, 100), // repeat of 2 (Equal): disagrees
            (10, State2, 2000),
            (11, State1, 2000),
        ]
        .into_iter()
        .map(|(position, answer, ms)| TimedAnswer { position, answer, ms })
        .collect();
        let held_out = [
            HeldOut { answer: State1, gap: 0.3 },  // agrees
            HeldOut { answer: State2, gap: 0.2 },  // disagrees
            HeldOut { answer: Equal, gap: 0.5 },   // not counted
            HeldOut { answer: State2, gap: -0.1 }, // agrees
            HeldOut { answer: State1, gap: 0.0 },  // no prediction: disagrees
        ];
        let q = round_quality(&r, &answers, &held_out, &rules);
        assert_eq!(q.repeats, Tally { hits: 1, of: 2 });
        assert_eq!(q.held_out, Tally { hits: 2, of: 4 });
        assert_eq!(q.fast, Tally { hits: 3, of: 12 });
        // too few repeats and held-out answers to flag; 3 of 12 fast is 25%, not above 25%
        let p = participant_quality(vec![q.clone()], Tally::default(), &rules);
        assert!(!p.flagged, "{:?}", p.reasons);
        // two such rounds: 2 of 4 repeats agree (50% < 60%) and 6 of 24 answers are fast
        let strict = QualityRules { max_fast_share: 0.2, ..rules };
        let p = participant_quality(vec![q.clone(), q.clone(), q], Tally::default(), &strict);
        assert!(p.flagged);
        assert_eq!(
            p.reasons,
            vec![
                "repeats answered the same way 3 of 6 times (50%, below 60%)".to_string(),
                "9 of 36 answers faster than 800 ms (25%, above 20%)".to_string(),
            ]
        );
        assert_eq!(held_out_model(&r), Some(5));
        assert_eq!(held_out_model(&Round { models_after: vec![10], ..r }), None);
    }

    #[test]
    fn a_poor_fit_flags_with_enough_held_out_answers() {
        let r = round(10, 0);
        let rules = QualityRules::default();
        let held: Vec<HeldOut> =
            (0..30).map(|i| HeldOut { answer: if i % 2 == 0 { State1 } else { State2 }, gap: 1.0 }).collect();
        let p = participant_quality(vec![round_quality(&r, &[], &held, &rules)], Tally::default(), &rules);
        assert_eq!(p.reasons, vec!["later answers follow their own model 15 of 30 times (50%, below 65%)".to_string()]);
        let p = participant_quality(vec![round_quality(&r, &[], &held[..19], &rules)], Tally::default(), &rules);
        assert!(!p.flagged, "19 held-out answers are too few to say");
    }

    #[test]
    fn one_failed_attention_check_flags_with_its_reason_and_passed_ones_do_not() {
        let rules = QualityRules::default();
        let passed = participant_quality(vec![], Tally { hits: 2, of: 2 }, &rules);
        assert!(!passed.flagged, "{:?}", passed.reasons);
        let failed = participant_quality(vec![], Tally { hits: 1, of: 2 }, &rules);
        assert!(failed.flagged);
        assert_eq!(failed.reasons, vec!["failed 1 of 2 attention checks".to_string()]);
    }
}
