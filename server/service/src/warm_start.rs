//! Warm start in the study: the crowd a warm-started participant's features start from, and
//! its population prior, trained once per version and kept in the store.
//!
//! The crowd of a round is every participant who completed the study (pilots left out) and is
//! not flagged by the quality rules, but the participant being trained (leave-self-out), each
//! with every new query of the round they answered. Their answers are rows of one matrix, crowd
//! member after crowd member in participant order, with the participant's own after them: a
//! prior's and a warm-started model's pairs index that matrix, and the prior's stored provenance
//! says which answers made it.

use crate::StudyRuntime;
use crate::trainer::JobError;
use attune_learn::warm_start::{Contribution, PopulationPrior, PriorKind};
use attune_learn::{InputSpace, Pair, TrainConfig};
use attune_store::{AnswerRecord, Participant, ParticipantId, PriorRecord, Store};
use attune_study::outcome::Outcome;
use attune_study::protocol::{QuerySlot, Round, WarmStartPrior};

/// The learning crate's kind for a protocol's `warm_start_prior`.
pub fn kind_of(prior: WarmStartPrior) -> PriorKind {
    match prior {
        WarmStartPrior::Pretrained => PriorKind::Pretrained,
        WarmStartPrior::Meta => PriorKind::Meta,
        WarmStartPrior::Outputs => PriorKind::Outputs,
    }
}

/// One earlier participant's answers to a round, with the states they compared.
#[derive(Clone, Debug)]
pub struct CrowdMember {
    /// Their participant number.
    pub number: i64,
    /// State 1 and state 2 of each query they answered, in query order.
    pub states: Vec<attune_sim::State>,
    /// Their answers' labels, one per query.
    pub labels: Vec<f32>,
}

/// A participant's answers to round `round`'s new queries, in query order: each query's two
/// states and the answer's label (a warm-started participant's shorter round included).
pub fn round_answers(
    study: &StudyRuntime,
    round: usize,
    answers: &[AnswerRecord],
    choices: &[attune_store::QueryChoice],
) -> Option<(Vec<attune_sim::State>, Vec<f32>)> {
    let r = &study.protocol.rounds[round];
    let slots = r.slots();
    let mut chosen: Vec<(usize, &AnswerRecord)> = answers
        .iter()
        .filter(|a| a.round == r.id)
        .filter_map(|a| match slots.get(a.query_index as usize) {
            Some(&QuerySlot::New(j)) => Some((j, a)),
            _ => None,
        })
        .collect();
    chosen.sort_by_key(|&(j, _)| j);
    let mut states = Vec::with_capacity(2 * chosen.len());
    let mut labels = Vec::with_capacity(chosen.len());
    for (j, a) in chosen {
        let (s1, s2) = crate::active::new_query_pair(study, round, j, choices)?;
        states.extend([s1.state, s2.state]);
        labels.push(a.answer.label() as f32);
    }
    Some((states, labels))
}

/// The crowd of round `round` for participant `me`: see the module's description.
pub async fn crowd(
    store: &Store,
    study: &StudyRuntime,
    round: usize,
    me: ParticipantId,
) -> Result<Vec<CrowdMember>, JobError> {
    let everyone = store.participants(study.id).await?;
    let mut out = Vec::new();
    for p in everyone.iter().filter(|p| is_earlier(p, me)) {
        let answers = store.answers(p.id).await?;
        let steps = store.completed_steps(p.id).await?;
        let quality = crate::quality::participant_quality(store, study, p, &answers, &steps)
            .await
            .map_err(|e| JobError::Data(format!("participant {}: {e:?}", p.number)))?;
        if quality.flagged {
            continue;
        }
        let choices = store.choices(p.id).await?;
        let Some((states, labels)) = round_answers(study, round, &answers, &choices) else { continue };
        if !labels.is_empty() {
            out.push(CrowdMember { number: p.number, states, labels });
        }
    }
    out.sort_by_key(|m| m.number);
    Ok(out)
}

/// Whether `p` may be in someone's crowd: completed, not a pilot, not `me`.
fn is_earlier(p: &Participant, me: ParticipantId) -> bool {
    p.id != me && !p.pilot && p.ending.as_ref().is_some_and(|e| e.outcome == Outcome::Completed)
}

/// Everything one warm start trains on: the crowd's rows then the participant's, the crowd's
/// contributions over them, and the participant's own pairs (offset past the crowd's rows).
pub struct WarmStartData {
    /// Input rows: each crowd member's states in turn, then the participant's.
    pub rows: Vec<f32>,
    /// The crowd's answers as pairs over `rows`.
    pub contributions: Vec<Contribution>,
    /// The participant's answers as pairs over `rows`.
    pub own: Vec<Pair>,
    /// What `rows` are, for the provenance (and so the prior's version).
    pub dataset: String,
}

/// Lays out a warm start's rows and pairs.
pub fn layout(
    study: &StudyRuntime,
    round: usize,
    crowd: &[CrowdMember],
    own_states: &[attune_sim::State],
    own_labels: &[f32],
) -> WarmStartData {
    let r: &Round = &study.protocol.rounds[round];
    let inputs: InputSpace = study.inputs[round];
    let mut rows = Vec::new();
    let mut contributions = Vec::with_capacity(crowd.len());
    let mut offset = 0u32;
    let pairs_at = |offset: u32, labels: &[f32]| -> Vec<Pair> {
        labels
            .iter()
            .enumerate()
            .map(|(k, &label)| {
                let k = offset + 2 * k as u32;
                Pair { first: k, second: k + 1, label, head: 0 }
            })
            .collect()
    };
    for m in crowd {
        rows.extend(inputs.calibrated_rows(r.feature_index, &m.states));
        contributions.push(Contribution { participant: m.number.to_string(), pairs: pairs_at(offset, &m.labels) });
        offset += m.states.len() as u32;
    }
    rows.extend(inputs.calibrated_rows(r.feature_index, own_states));
    let own = pairs_at(offset, own_labels);
    let dataset = format!(
        "study {} round {}: the queries of participants {}",
        study.protocol.slug,
        r.id,
        crowd.iter().map(|m| m.number.to_string()).collect::<Vec<_>>().join(", ")
    );
    WarmStartData { rows, contributions, own, dataset }
}

/// The seed of a round's priors: the protocol's, mixed with the round's position.
pub fn prior_seed(study: &StudyRuntime, round: usize) -> u64 {
    study.protocol.seed ^ 0x7a12_5eed_0000_0000 ^ round as u64
}

/// The prior of `data`'s crowd for round `round`: the stored one of its version, or trained
/// now (on the calling thread: call from a blocking task) and stored.
pub async fn prior(
    store: &Store,
    study: &StudyRuntime,
    round: usize,
    kind: PriorKind,
    data: std::sync::Arc<WarmStartData>,
) -> Result<PopulationPrior, JobError> {
    let config = TrainConfig::CALIBRATED_FEATURE;
    let seed = prior_seed(study, round);
    let version = PopulationPrior::version_of(kind, &data.contributions, None, &data.dataset, config, seed)?;
    if let Some(kept) = store.prior(&version).await? {
        return Ok(kept);
    }
    let inputs = study.inputs[round];
    let feature = study.protocol.rounds[round].feature_index;
    let trained = {
        let data = data.clone();
        tokio::task::spawn_blocking(move || {
            PopulationPrior::train(
                kind,
                inputs,
                feature,
                &data.rows,
                &data.contributions,
                None,
                data.dataset.clone(),
                config,
                seed,
            )
        })
        .await
        .map_err(JobError::panicked("training the prior"))??
    };
    let record = PriorRecord {
        version: trained.provenance.version.clone(),
        round: study.protocol.rounds[round].id.clone(),
        kind,
        participants: trained.provenance.participants.clone(),
        answers: trained.provenance.answers as i64,
        created_ms: store.now_ms(),
    };
    // A prior whose crowd lost a member while it trained names them: it is neither kept nor
    // used, and the job's retry pools the crowd as it is then.
    if !store.save_prior(study.id, &record, &trained).await? {
        return Err(JobError::Data(format!(
            "a participant the prior {} pools was erased while it trained",
            record.version
        )));
    }
    Ok(trained)
}

/// How far a participant's feature moved from the prior it started from: the mean absolute
/// difference of their calibrated values over the round's reference states (0: it is the
/// prior; 1: as far apart as two features in [0, 1] can be).
pub fn moved(
    person: &attune_learn::CalibratedFeature,
    prior: &attune_learn::CalibratedFeature,
    states: &[attune_sim::State],
) -> f64 {
    let (a, b) = (person.evaluate(states), prior.evaluate(states));
    if a.is_empty() {
        return 0.0;
    }
    a.iter().zip(&b).map(|(x, y)| f64::from((x - y).abs())).sum::<f64>() / a.len() as f64
}
