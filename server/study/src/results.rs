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
}

/// One participant's completed steps: their number and each step's payload by key.
pub type ParticipantSteps = (i64, HashMap<StepKey, StepPayload>);

/// Per participant (by number): each model's composite Likert score in one round.
type Composites = BTreeMap<i64, HashMap<ModelVariant, f64>>;

const NOTES: &str = "SUS 0-100; raw NASA-TLX 0-100 (mean subscale x 5), nasa_tlx_mean: each participant's averaged over their rounds; time_per_round: minutes from the round's first query served to its last answer, participants who answered every query; Likert 1-7 as given (S2 is negatively worded); one-way repeated-measures ANOVA across models per item, participants who rated every model, no sphericity correction; ranks 1 = best; composite = mean of the four items with S2 reversed (8 - v); two_way_anova: feature x query count on the composite over the experimental rounds, with Mauchly's test and Greenhouse-Geisser p (p_gg); effect sizes partial (partial_eta_squared) and generalised (generalized_eta_squared, what the paper's printed values agree with); posthoc: paired t-tests between query counts, Bonferroni-corrected; ranking_friedman: Friedman test on the ranks";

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
