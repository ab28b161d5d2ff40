//! A study's results: the analysis of what its participants rated (SUS, NASA-TLX, the Likert
//! items and ranks by model, the paper's two-way test), from their completed steps alone.
//!
//! The same function answers `GET .../analysis` from the database and `attune analyze` from an
//! exported bundle, so the two cannot disagree; participants are taken in number order whatever
//! order they come in, so every sum adds the same numbers in the same order, to the last digit.

use crate::analysis::{
    Friedman, PostHoc, RmAnova, TwoWayRmAnova, friedman, likert_composite, rm_anova, sus_score, tlx_raw,
};
use crate::protocol::{ModelVariant, Protocol, Questionnaire, Round};
use crate::questionnaires::{LIKERT_ITEMS, NASA_TLX_ITEMS};
use crate::step_key::StepKey;
use crate::step_payload::StepPayload;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};

/// A sample's size, mean and SD (mean and SD absent when it is empty).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// How many values.
    pub n: usize,
    /// Their mean.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean: Option<f64>,
    /// Their sample SD.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sd: Option<f64>,
}

impl Sample {
    /// The size, mean and sample SD of `v`.
    pub fn of(v: &[f64]) -> Sample {
        let stats = crate::stats::mean_sd(v);
        Sample { n: v.len(), mean: stats.map(|s| s.0), sd: stats.map(|s| s.1) }
    }
}

/// A questionnaire's scores in one round.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    /// Over participants.
    pub summary: Sample,
    /// Each participant's score.
    pub by_participant: Vec<ParticipantScore>,
}

/// One participant's score.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParticipantScore {
    /// The participant's number.
    pub participant: i64,
    /// Their score.
    pub score: f64,
}

/// One Likert item across a round's models.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LikertItem {
    /// `S1` .. `S4`.
    pub item: String,
    /// The statement rated.
    pub text: String,
    /// Ratings by model name.
    pub by_model: BTreeMap<ModelVariant, Sample>,
    /// Across models, over the participants who rated every model; null below two such
    /// participants or two models.
    pub anova: Option<RmAnova>,
}

/// The analysis of one round.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundAnalysis {
    /// The round's id.
    pub round: crate::protocol::RoundId,
    /// The models shown, by name.
    pub models: Vec<ModelVariant>,
    /// System Usability Scale, 0-100.
    pub sus: Scores,
    /// Raw NASA-TLX, 0-100.
    pub nasa_tlx_raw: Scores,
    /// The Likert items.
    pub likert: Vec<LikertItem>,
    /// Ranks by model name (1 = best).
    pub ranking: BTreeMap<ModelVariant, Sample>,
    /// The composite Likert score (the four items' mean, S2 reversed; 1-7) by model name.
    pub composite: BTreeMap<ModelVariant, Sample>,
    /// NASA-TLX per subscale (0-20), by its name (`Mental demand`, ...).
    pub nasa_tlx_subscales: BTreeMap<String, Sample>,
    /// A Friedman test across the round's models on the ranks of the participants who ranked
    /// every one; null below two such participants.
    pub ranking_friedman: Option<Friedman>,
}

/// When one participant answered one round's queries: from the stored answers, so the database
/// and a bundle's answers.csv give the same span.
#[derive(Clone, Debug, PartialEq)]
pub struct RoundSpan {
    /// The participant's number.
    pub participant: i64,
    /// The round's id.
    pub round: String,
    /// Answers given in the round.
    pub answers: usize,
    /// When its first query was served (ms since the epoch): an answer's time less its server
    /// response time, the earliest of the round's.
    pub start_ms: i64,
    /// When its last answer was stored.
    pub end_ms: i64,
}

impl RoundSpan {
    /// The spans of one participant's answers, given as (round, server_ms, answered_ms), by
    /// round in the order first seen.
    pub fn of_answers<'a>(participant: i64, answers: impl IntoIterator<Item = (&'a str, i64, i64)>) -> Vec<RoundSpan> {
        let mut spans: Vec<RoundSpan> = Vec::new();
        for (round, server_ms, answered_ms) in answers {
            let served = answered_ms - server_ms.max(0);
            match spans.iter_mut().find(|s| s.round == round) {
                Some(s) => {
                    s.answers += 1;
                    s.start_ms = s.start_ms.min(served);
                    s.end_ms = s.end_ms.max(answered_ms);
                }
                None => spans.push(RoundSpan {
                    participant,
                    round: round.to_string(),
                    answers: 1,
                    start_ms: served,
                    end_ms: answered_ms,
                }),
            }
        }
        spans
    }
}

/// How long participants took to answer a round's queries (the paper's "time per feature").
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundTime {
    /// The round's id.
    pub round: crate::protocol::RoundId,
    /// Participants who answered every query of the round.
    pub n: usize,
    /// Their mean minutes from the first query's serving to the last answer.
    pub mean_minutes: Option<f64>,
    /// The sample SD of those minutes.
    pub sd_minutes: Option<f64>,
}

/// NASA-TLX as the paper reports it: each participant's scores averaged over the rounds they
/// filled it in (it is asked once per round, after the queries, not per model), then summarised.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NasaTlxMean {
    /// Raw NASA-TLX (0-100).
    pub raw: Sample,
    /// Per subscale (0-20), by its name.
    pub subscales: BTreeMap<String, Sample>,
}

/// A running sum of SUS scores and their count.
#[derive(Clone, Copy, Default)]
struct SusSum(f64, u32);

impl std::ops::AddAssign<(f64, u32)> for SusSum {
    fn add_assign(&mut self, (score, n): (f64, u32)) {
        self.0 += score;
        self.1 += n;
    }
}

/// A study's analysis over every participant so far.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Analysis {
    /// The study's slug.
    pub study: String,
    /// Participants who joined.
    pub participants: usize,
    /// How to read the numbers.
    pub notes: String,
    /// In protocol order.
    pub rounds: Vec<RoundAnalysis>,
    /// Each participant's SUS averaged over the rounds they scored (0-100).
    pub sus_averaged: Sample,
    /// Each participant's NASA-TLX averaged over the rounds they filled it in.
    pub nasa_tlx_mean: NasaTlxMean,
    /// Per round, the minutes participants took over its queries (`spans` given to [`analyze`]).
    pub time_per_round: Vec<RoundTime>,
    /// The Friedman test on the ranks over the experimental rounds (each participant's mean rank
    /// of each model over those rounds, participants who ranked every model in every one); null
    /// where the two-way test has no experimental rounds or fewer than two such participants.
    pub ranking_friedman: Option<Friedman>,
    /// The paper's test: the composite score over the experimental rounds (those that show the
    /// study's largest set of models, when there are two or more), feature (round) x query count
    /// (model), over the participants who rated every model of every such round; null otherwise.
    pub two_way_anova: Option<crate::analysis::TwoWayRmAnova>,
    /// Paired t-tests between the query counts (each participant's composite averaged over the
    /// experimental rounds), Bonferroni-corrected.
    pub posthoc: Vec<crate::analysis::PostHoc>,
    /// Participants whose answers are flagged (see `GET .../participants`, `quality`), by number.
    pub flagged: Vec<i64>,
    /// Participants left out of these numbers (`?without_flagged=true`: the flagged ones).
    pub left_out: Vec<i64>,
    /// Per reward round (protocol order), which behaviour participants chose.
    pub reward_rounds: Vec<RewardRoundAnalysis>,
}

/// One reward round's comparisons: in each context and over participants, how often the
/// calibrated reward's behaviour was chosen over the comparison's, with exact sign tests.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardRoundAnalysis {
    /// The round's id.
    pub round: crate::protocol::RoundId,
    /// What the calibrated reward was compared with: `base` or `models_after_N`.
    pub comparison: String,
    /// Per inspection context, in the round's order.
    pub contexts: Vec<ContextChoices>,
    /// Over participants: each one's choices over the contexts they compared in.
    pub overall: OverallChoices,
}

/// The choices in one context: one per participant, so they are independent.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContextChoices {
    /// The context's value of each element.
    pub context: [f64; 2],
    /// Participants who compared here.
    pub compared: usize,
    /// Of them, who chose the calibrated reward's behaviour.
    pub calibrated: usize,
    /// Who chose the comparison's.
    pub comparison: usize,
    /// Who said they moved equally well.
    pub equal: usize,
    /// Two-sided exact sign test of `calibrated` against `comparison` (ties left out).
    pub sign_test_p: f64,
    /// Ratings (1-7) of the calibrated reward's behaviour.
    pub calibrated_rating: Sample,
    /// Ratings of the comparison's.
    pub comparison_rating: Sample,
}

/// The choices over a round's contexts, per participant: a participant's contexts are not
/// independent of each other, so the overall test counts participants, not comparisons.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OverallChoices {
    /// Participants who compared in at least one context.
    pub participants: usize,
    /// Of them, who chose the calibrated reward's behaviour in more contexts than the
    /// comparison's.
    pub more_calibrated: usize,
    /// Who chose the comparison's in more.
    pub more_comparison: usize,
    /// Who chose each as often.
    pub even: usize,
    /// Two-sided exact sign test of `more_calibrated` against `more_comparison`.
    pub sign_test_p: f64,
    /// Every comparison pooled: the calibrated reward's behaviour chosen.
    pub calibrated: usize,
    /// The comparison's chosen.
    pub comparison: usize,
    /// Neither.
    pub equal: usize,
    /// Each participant's mean rating difference (calibrated minus comparison) over their contexts.
    pub rating_difference: Sample,
}

/// One participant's completed steps: their number and each step's payload by key.
pub type ParticipantSteps = (i64, HashMap<StepKey, StepPayload>);

/// Per participant (by number): each model's composite Likert score in one round.
type Composites = BTreeMap<i64, HashMap<ModelVariant, f64>>;

const NOTES: &str = "SUS 0-100; raw NASA-TLX 0-100 (mean subscale x 5), nasa_tlx_mean: each participant's averaged over their rounds; time_per_round: minutes from the round's first query served to its last answer, participants who answered every query; Likert 1-7 as given (S2 is negatively worded); one-way repeated-measures ANOVA across models per item, participants who rated every model, no sphericity correction; ranks 1 = best; composite = mean of the four items with S2 reversed (8 - v); two_way_anova: feature x query count on the composite over the experimental rounds, with Mauchly's test and Greenhouse-Geisser p (p_gg); effect sizes partial (partial_eta_squared) and generalised (generalized_eta_squared, what the paper's printed values agree with); posthoc: paired t-tests between query counts, Bonferroni-corrected; ranking_friedman: Friedman test on the ranks; reward_rounds: per context the behaviour each participant chose (calibrated, comparison or equal) with a two-sided exact sign test of calibrated against comparison, ties left out; overall: participants who chose calibrated in more of their contexts against those who chose the comparison in more, sign-tested (a participant's contexts are not independent, so comparisons are not pooled for the test)";

/// The analysis of a study from its participants' completed steps and the spans of their
/// answers: what `GET .../analysis` answers and `attune analyze BUNDLE.zip` prints, from the
/// database or from an exported bundle alone. `participants` is the count that joined (some may
/// have completed nothing); spans of participants not in `steps` are left out; the caller fills
/// `flagged` and `left_out`.
pub fn analyze(protocol: &Protocol, participants: usize, steps: &[ParticipantSteps], spans: &[RoundSpan]) -> Analysis {
    let mut sorted: Vec<&ParticipantSteps> = steps.iter().collect();
    sorted.sort_by_key(|(number, _)| *number);
    let steps = &sorted[..];
    let mut rounds = Vec::new();
    let mut composites: Vec<Composites> = Vec::new();
    // per participant: the sum and count of their SUS scores over the rounds
    let mut sus_of: BTreeMap<i64, SusSum> = BTreeMap::new();
    for r in &protocol.rounds {
        let (round, composite_of) = round_analysis(r, steps, &mut sus_of);
        rounds.push(round);
        composites.push(composite_of);
    }
    let (two_way_anova, posthoc, ranking_friedman) = experimental_tests(protocol, steps, &composites);
    let sus_averaged: Vec<f64> = sus_of.values().map(|s| s.0 / f64::from(s.1)).collect();
    let included: std::collections::HashSet<i64> = steps.iter().map(|(n, _)| *n).collect();
    let time_per_round = protocol
        .rounds
        .iter()
        .map(|r| {
            let mut minutes: Vec<(i64, f64)> = spans
                .iter()
                .filter(|s| s.round == r.id.as_str() && s.answers >= r.asked() && included.contains(&s.participant))
                .map(|s| (s.participant, (s.end_ms - s.start_ms) as f64 / 60_000.0))
                .collect();
            minutes.sort_by_key(|m| m.0);
            let only: Vec<f64> = minutes.iter().map(|m| m.1).collect();
            let sample = Sample::of(&only);
            RoundTime { round: r.id.clone(), n: sample.n, mean_minutes: sample.mean, sd_minutes: sample.sd }
        })
        .collect();
    Analysis {
        study: protocol.slug.as_str().to_string(),
        participants,
        sus_averaged: Sample::of(&sus_averaged),
        nasa_tlx_mean: nasa_tlx_mean(protocol, steps),
        time_per_round,
        ranking_friedman,
        notes: NOTES.into(),
        rounds,
        two_way_anova,
        posthoc,
        flagged: Vec::new(),
        left_out: Vec::new(),
        reward_rounds: protocol.reward_rounds.iter().map(|r| reward_round(r, steps)).collect(),
    }
}

/// The choices of a reward round's comparisons.
fn reward_round(r: &crate::protocol::RewardRound, steps: &[&ParticipantSteps]) -> RewardRoundAnalysis {
    use crate::step_payload::BehaviourChoice;
    // per participant, per context: (choice, calibrated rating, comparison rating)
    let of = |map: &HashMap<StepKey, StepPayload>, c: usize| match map
        .get(&StepKey::Behaviour { round: r.id.clone(), context: c })
    {
        Some(StepPayload::Behaviour { preferred, calibrated_rating, comparison_rating, .. }) => {
            Some((*preferred, *calibrated_rating as f64, *comparison_rating as f64))
        }
        _ => None,
    };
    let contexts = r
        .contexts
        .iter()
        .enumerate()
        .map(|(c, &context)| {
            let given: Vec<(BehaviourChoice, f64, f64)> = steps.iter().filter_map(|(_, map)| of(map, c)).collect();
            let count = |want: BehaviourChoice| given.iter().filter(|g| g.0 == want).count();
            let (calibrated, comparison) = (count(BehaviourChoice::Calibrated), count(BehaviourChoice::Comparison));
            ContextChoices {
                context,
                compared: given.len(),
                calibrated,
                comparison,
                equal: count(BehaviourChoice::Equal),
                sign_test_p: crate::stats::sign_test(calibrated, calibrated + comparison),
                calibrated_rating: Sample::of(&given.iter().map(|g| g.1).collect::<Vec<_>>()),
                comparison_rating: Sample::of(&given.iter().map(|g| g.2).collect::<Vec<_>>()),
            }
        })
        .collect::<Vec<_>>();
    let (mut more_calibrated, mut more_comparison, mut even, mut participants) = (0, 0, 0, 0);
    let mut differences = Vec::new();
    for (_, map) in steps {
        let given: Vec<(BehaviourChoice, f64, f64)> = (0..r.contexts.len()).filter_map(|c| of(map, c)).collect();
        if given.is_empty() {
            continue;
        }
        participants += 1;
        let net: i64 = given
            .iter()
            .map(|g| match g.0 {
                BehaviourChoice::Calibrated => 1,
                BehaviourChoice::Comparison => -1,
                BehaviourChoice::Equal => 0,
            })
            .sum();
        match net.signum() {
            1 => more_calibrated += 1,
            -1 => more_comparison += 1,
            _ => even += 1,
        }
        differences.push(given.iter().map(|g| g.1 - g.2).sum::<f64>() / given.len() as f64);
    }
    let pooled = |f: fn(&ContextChoices) -> usize| contexts.iter().map(f).sum::<usize>();
    RewardRoundAnalysis {
        round: r.id.clone(),
        comparison: match r.comparison {
            crate::protocol::RewardComparison::BaseFeatures => "base".into(),
            crate::protocol::RewardComparison::ModelsAfter(n) => format!("models_after_{n}"),
        },
        overall: OverallChoices {
            participants,
            more_calibrated,
            more_comparison,
            even,
            sign_test_p: crate::stats::sign_test(more_calibrated, more_calibrated + more_comparison),
            calibrated: pooled(|c| c.calibrated),
            comparison: pooled(|c| c.comparison),
            equal: pooled(|c| c.equal),
            rating_difference: Sample::of(&differences),
        },
        contexts,
    }
}

/// Each participant's raw NASA-TLX and subscales averaged over the rounds they filled it in.
fn nasa_tlx_mean(protocol: &Protocol, steps: &[&ParticipantSteps]) -> NasaTlxMean {
    let mut raw = Vec::new();
    let mut subscales: Vec<Vec<f64>> = vec![Vec::new(); NASA_TLX_ITEMS.len()];
    for (_, map) in steps {
        let filled: Vec<&[i64]> = protocol
            .rounds
            .iter()
            .filter_map(|r| {
                map.get(&StepKey::Questionnaire { round: r.id.clone(), questionnaire: Questionnaire::NasaTlx })
            })
            .map(StepPayload::values)
            .filter(|v| tlx_raw(v).is_some())
            .collect();
        if filled.is_empty() {
            continue;
        }
        let k = filled.len() as f64;
        raw.push(filled.iter().filter_map(|v| tlx_raw(v)).sum::<f64>() / k);
        for (i, sub) in subscales.iter_mut().enumerate() {
            sub.push(filled.iter().map(|v| v[i] as f64).sum::<f64>() / k);
        }
    }
    NasaTlxMean {
        raw: Sample::of(&raw),
        subscales: NASA_TLX_ITEMS
            .iter()
            .zip(&subscales)
            .map(|(item, v)| (item.split(':').next().unwrap_or(item).to_string(), Sample::of(v)))
            .collect(),
    }
}

/// One round: its questionnaires, Likert items, ranks and composites; also each participant's
/// composite by model (for the two-way test) and their SUS added to `sus_of`.
fn round_analysis(
    r: &Round,
    steps: &[&ParticipantSteps],
    sus_of: &mut BTreeMap<i64, SusSum>,
) -> (RoundAnalysis, Composites) {
    let mut sus = Vec::new();
    let mut tlx = Vec::new();
    let mut subscales: Vec<Vec<f64>> = vec![Vec::new(); NASA_TLX_ITEMS.len()];
    for (number, map) in steps {
        let questionnaire = |q| map.get(&StepKey::Questionnaire { round: r.id.clone(), questionnaire: q });
        if let Some(score) = questionnaire(Questionnaire::Sus).and_then(|v| sus_score(v.values())) {
            sus.push((*number, score));
            *sus_of.entry(*number).or_default() += (score, 1);
        }
        if let Some(given) = questionnaire(Questionnaire::NasaTlx).map(StepPayload::values)
            && let Some(score) = tlx_raw(given)
        {
            tlx.push((*number, score));
            for (sub, v) in subscales.iter_mut().zip(given) {
                sub.push(*v as f64);
            }
        }
    }
    let nasa_tlx_subscales = NASA_TLX_ITEMS
        .iter()
        .zip(&subscales)
        .map(|(item, v)| (item.split(':').next().unwrap_or(item).to_string(), Sample::of(v)))
        .collect();
    let models: Vec<ModelVariant> = r.models();
    // participant -> model -> Likert values, from the pages of this round
    let ratings: Vec<(i64, HashMap<ModelVariant, &[i64]>)> = steps
        .iter()
        .map(|(number, map)| {
            let rated = map
                .iter()
                .filter(|(k, _)| matches!(k, StepKey::Likert { round, .. } if *round == r.id))
                .filter_map(|(_, v)| match v {
                    StepPayload::Rating { model, values } => Some((*model, values.as_slice())),
                    _ => None,
                })
                .collect();
            (*number, rated)
        })
        .collect();
    let mut composite_of: Composites = BTreeMap::new();
    for (number, rated) in &ratings {
        for (model, values) in rated {
            if let Some(score) = likert_composite(values) {
                composite_of.entry(*number).or_default().insert(*model, score);
            }
        }
    }
    let composite = models
        .iter()
        .map(|m| {
            let v: Vec<f64> = composite_of.values().filter_map(|p| p.get(m).copied()).collect();
            (*m, Sample::of(&v))
        })
        .collect();
    let likert = likert_items(&models, &ratings);
    let mut ranks: HashMap<ModelVariant, Vec<f64>> = HashMap::new();
    for (_, map) in steps {
        if let Some(StepPayload::Ranks { ranks: given }) = map.get(&StepKey::Ranking { round: r.id.clone() }) {
            for e in given {
                ranks.entry(e.model).or_default().push(e.rank as f64);
            }
        }
    }
    let ranking = models.iter().map(|m| (*m, Sample::of(ranks.get(m).map(Vec::as_slice).unwrap_or(&[])))).collect();
    let complete_rankings: Vec<Vec<f64>> = steps
        .iter()
        .filter_map(|(_, map)| match map.get(&StepKey::Ranking { round: r.id.clone() }) {
            Some(StepPayload::Ranks { ranks: given }) => {
                models.iter().map(|m| given.iter().find(|e| e.model == *m).map(|e| e.rank as f64)).collect()
            }
            _ => None,
        })
        .collect();
    let round = RoundAnalysis {
        round: r.id.clone(),
        models,
        sus: Scores::of(&sus),
        nasa_tlx_raw: Scores::of(&tlx),
        likert,
        ranking,
        composite,
        nasa_tlx_subscales,
        ranking_friedman: friedman(&complete_rankings),
    };
    (round, composite_of)
}

/// Each Likert item across the round's models, with the one-way test over the participants who
/// rated every model on it.
fn likert_items(models: &[ModelVariant], ratings: &[(i64, HashMap<ModelVariant, &[i64]>)]) -> Vec<LikertItem> {
    LIKERT_ITEMS
        .iter()
        .enumerate()
        .map(|(i, text)| {
            let by_model = models
                .iter()
                .map(|m| {
                    let v: Vec<f64> = ratings.iter().filter_map(|(_, p)| p.get(m)?.get(i).map(|&x| x as f64)).collect();
                    (*m, Sample::of(&v))
                })
                .collect();
            let rows: Vec<Vec<f64>> = ratings
                .iter()
                .filter_map(|(_, p)| models.iter().map(|m| p.get(m)?.get(i).map(|&x| x as f64)).collect())
                .collect();
            LikertItem { item: format!("S{}", i + 1), text: text.to_string(), by_model, anova: rm_anova(&rows) }
        })
        .collect()
}

/// The paper's test over the experimental rounds (those showing the largest set of models, the
/// paper's two test features; its familiarization round shows one model fewer): the two-way
/// ANOVA on the composite, the post-hoc tests between query counts, and the Friedman test on
/// each participant's ranks averaged over those rounds.
fn experimental_tests(
    protocol: &Protocol,
    steps: &[&ParticipantSteps],
    composites: &[Composites],
) -> (Option<TwoWayRmAnova>, Vec<PostHoc>, Option<Friedman>) {
    let most = protocol.rounds.iter().map(|r| r.models().len()).max().unwrap_or(0);
    let experimental: Vec<usize> = (0..protocol.rounds.len())
        .filter(|&k| protocol.rounds[k].likert && protocol.rounds[k].models().len() == most)
        .collect();
    if experimental.len() < 2 || most < 2 {
        return (None, Vec::new(), None);
    }
    let models = protocol.rounds[experimental[0]].models();
    if !experimental.iter().all(|&k| protocol.rounds[k].models() == models) {
        return (None, Vec::new(), None);
    }
    let mut y = Vec::new();
    for (number, _) in steps {
        let cells: Option<Vec<Vec<f64>>> = experimental
            .iter()
            .map(|&k| models.iter().map(|m| composites[k].get(number)?.get(m).copied()).collect())
            .collect();
        if let Some(cells) = cells {
            y.push(cells);
        }
    }
    let two_way = crate::analysis::two_way_rm_anova(&y, ["feature", "query_count", "feature:query_count"]);
    let by_count: Vec<Vec<f64>> = y
        .iter()
        .map(|s| (0..models.len()).map(|c| s.iter().map(|r| r[c]).sum::<f64>() / s.len() as f64).collect())
        .collect();
    let names: Vec<String> = models.iter().map(ModelVariant::name).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let mean_ranks: Vec<Vec<f64>> = steps
        .iter()
        .filter_map(|(_, map)| {
            let per_round: Option<Vec<Vec<f64>>> = experimental
                .iter()
                .map(|&k| match map.get(&StepKey::Ranking { round: protocol.rounds[k].id.clone() }) {
                    Some(StepPayload::Ranks { ranks: given }) => {
                        models.iter().map(|m| given.iter().find(|e| e.model == *m).map(|e| e.rank as f64)).collect()
                    }
                    _ => None,
                })
                .collect();
            let per_round = per_round?;
            Some(
                (0..models.len())
                    .map(|c| per_round.iter().map(|r| r[c]).sum::<f64>() / per_round.len() as f64)
                    .collect(),
            )
        })
        .collect();
    (two_way, crate::analysis::paired_posthoc(&by_count, &names), friedman(&mean_ranks))
}

impl Scores {
    fn of(v: &[(i64, f64)]) -> Scores {
        let only: Vec<f64> = v.iter().map(|x| x.1).collect();
        Scores {
            summary: Sample::of(&only),
            by_participant: v.iter().map(|&(participant, score)| ParticipantScore { participant, score }).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::step_payload::{BehaviourChoice, RewardVariant};

    /// The paper's protocol with a reward round compared in two contexts.
    fn with_reward() -> Protocol {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/hri26.toml");
        let round = "\n[[rounds]]\nkind = \"reward\"\nid = \"reward\"\nenvironment = \"utensil\"\nfeatures_from = [\"human\", \"stove\"]\nbase_features = [\"point\"]\nqueries = 5\ninspection_contexts = [{ heat = 0.0, sharpness = 1.0 }, { heat = 1.0, sharpness = 0.0 }]\n";
        Protocol::parse("reward.toml", &format!("{}{round}", std::fs::read_to_string(path).unwrap())).unwrap()
    }

    fn chose(c: usize, preferred: BehaviourChoice, ratings: (i64, i64)) -> (StepKey, StepPayload) {
        let round = crate::protocol::RoundId::parse("reward").unwrap();
        let payload = StepPayload::Behaviour {
            shown_first: RewardVariant::Calibrated,
            preferred,
            calibrated_rating: ratings.0,
            comparison_rating: ratings.1,
            client_ms: None,
            events: Vec::new(),
        };
        (StepKey::Behaviour { round, context: c }, payload)
    }

    #[test]
    fn reward_choices_are_counted_per_context_and_sign_tested_over_participants() {
        use BehaviourChoice::{Calibrated, Comparison, Equal};
        let p = with_reward();
        // five participants: 0-2 prefer calibrated in both contexts, 3 splits, 4 compared once
        let choices = [
            vec![(Calibrated, (6, 3)), (Calibrated, (7, 2))],
            vec![(Calibrated, (5, 4)), (Equal, (4, 4))],
            vec![(Calibrated, (6, 2)), (Calibrated, (6, 3))],
            vec![(Calibrated, (5, 3)), (Comparison, (2, 6))],
            vec![(Comparison, (3, 5))],
        ];
        let steps: Vec<ParticipantSteps> = choices
            .iter()
            .enumerate()
            .map(|(n, cs)| (n as i64, cs.iter().enumerate().map(|(c, &(choice, r))| chose(c, choice, r)).collect()))
            .collect();
        let a = analyze(&p, 5, &steps, &[]);
        let r = &a.reward_rounds[0];
        assert_eq!((r.round.as_str(), r.comparison.as_str()), ("reward", "base"));
        let first = &r.contexts[0];
        assert_eq!((first.compared, first.calibrated, first.comparison, first.equal), (5, 4, 1, 0));
        // 4 of 5: P(X <= 1) = 6 / 32, doubled
        assert!((first.sign_test_p - 12.0 / 32.0).abs() < 1e-12);
        assert_eq!(first.calibrated_rating.mean, Some(5.0), "6, 5, 6, 5, 3");
        let second = &r.contexts[1];
        assert_eq!((second.compared, second.calibrated, second.comparison, second.equal), (4, 2, 1, 1));
        let o = &r.overall;
        assert_eq!((o.participants, o.more_calibrated, o.more_comparison, o.even), (5, 3, 1, 1));
        assert!((o.sign_test_p - 2.0 * 5.0 / 16.0).abs() < 1e-12, "3 of 4 decided");
        assert_eq!((o.calibrated, o.comparison, o.equal), (6, 2, 1));
        // participant 1: (5-4 + 0)/2 = 0.5; 0: 4; 2: 3.5; 3: (2 - 4)/2 = -1; 4: -2
        assert!((o.rating_difference.mean.unwrap() - (4.0 + 0.5 + 3.5 - 1.0 - 2.0) / 5.0).abs() < 1e-12);
        // a protocol without reward rounds analyses none
        let plain =
            Protocol::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/hri26.toml")).unwrap();
        assert!(analyze(&plain, 0, &[], &[]).reward_rounds.is_empty());
    }
}
