//! A participant's answer quality from the store: their answers, and the held-out fit under
//! the model trained on their own earlier answers (see [`attune_study::quality`]).

use crate::ServiceError;
use crate::StudyRuntime;
use attune_store::{AnswerRecord, Participant, Store};
use attune_study::protocol::QuerySlot;
use attune_study::quality::{HeldOut, ParticipantQuality, Tally, TimedAnswer, held_out_model, round_quality};
use attune_study::step_key::StepKey;
use attune_study::step_payload::StepPayload;

/// The quality of one participant's `answers` so far (rounds they have not started are left
/// out), with the attention checks among the `steps` they completed.
pub async fn participant_quality(
    store: &Store,
    study: &StudyRuntime,
    p: &Participant,
    answers: &[AnswerRecord],
    steps: &[(StepKey, StepPayload)],
) -> Result<ParticipantQuality, ServiceError> {
    let models = store.models(p.id).await?;
    let choices = store.choices(p.id).await?;
    let mut rounds = Vec::new();
    for (k, r) in study.protocol.rounds.iter().enumerate() {
        let mine: Vec<&AnswerRecord> = answers.iter().filter(|a| a.round == r.id).collect();
        if mine.is_empty() {
            continue;
        }
        let timed: Vec<TimedAnswer> = mine
            .iter()
            .map(|a| TimedAnswer {
                position: a.query_index as usize,
                answer: a.answer,
                ms: a.client_ms.unwrap_or(a.server_ms),
            })
            .collect();
        let model = held_out_model(r).and_then(|n| {
            let (_, _, model) = models.iter().find(|(round, m, _)| round == &r.id && *m == n as i64)?;
            Some((n, model))
        });
        let mut held_out = Vec::new();
        if let Some((n, cf)) = model {
            let later: Vec<(attune_sim::Answer, attune_sim::State, attune_sim::State)> = mine
                .iter()
                .filter_map(|a| match r.slot(a.query_index as usize) {
                    Some(QuerySlot::New(j)) if j >= n => {
                        let (s1, s2) = study.pair_at(k, a.query_index as usize, &choices)?;
                        Some((a.answer, s1.state, s2.state))
                    }
                    _ => None,
                })
                .collect();
            let states: Vec<attune_sim::State> = later.iter().flat_map(|&(_, a, b)| [a, b]).collect();
            let values = cf.evaluate(&states);
            held_out = later
                .iter()
                .zip(values.chunks_exact(2))
                .map(|(&(answer, _, _), v)| HeldOut { answer, gap: v[0] - v[1] })
                .collect();
        }
        rounds.push(round_quality(r, &timed, &held_out, &study.protocol.quality));
    }
    let checks: Vec<&StepPayload> =
        steps.iter().filter(|(k, _)| matches!(k, StepKey::AttentionCheck { .. })).map(|(_, payload)| payload).collect();
    let attention = Tally { hits: checks.iter().filter(|c| !c.failed_check()).count(), of: checks.len() };
    Ok(attune_study::quality::participant_quality(rounds, attention, &study.protocol.quality))
}
