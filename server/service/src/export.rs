//! A study's exported tables as typed rows ([`attune_report::rows`]): what each row of each
//! table holds, read from the store and the loaded study. Where the rows go (a bundle, one
//! table's document, a stream to a client) is the caller's: a [`RowSink`].

use crate::console::Seen;
use crate::pseudonym::IdKind;
use crate::{ServiceError, StudyRuntime};
use attune_report::rows::{
    AnswerRow, AuditRow, BehaviourRow, CheckAnswer, CheckKind, CheckRow, ChoiceRow, ComparisonRow, FeatureRead, JobRow,
    ModelRow, PairRow, ParticipantRow, PriorRow, QualityRow, RewardRow, Row, StepRow, TrajectoryRow,
};
use attune_store::{ExternalIds, Store};
use attune_study::protocol::QuerySlot;
use attune_study::step_key::StepKey;
use attune_study::step_payload::StepPayload;
use serde_json::Value;

/// Where an export's rows go, one at a time.
pub trait RowSink {
    /// Why a row could not go (the export stops); a store's failure becomes one too.
    type Error: From<ServiceError>;
    /// Takes one row.
    fn row<R: Row>(&mut self, row: &R) -> Result<(), Self::Error>;
}

/// An id of `kind` as a reader with `ids` may see it: as given, as the study's pseudonym, or not
/// at all.
pub fn shown_id(study: &StudyRuntime, ids: ExternalIds, kind: IdKind, id: Option<&str>) -> Option<String> {
    let id = id?;
    match ids {
        ExternalIds::Real => Some(id.to_string()),
        ExternalIds::Pseudonymised => Some(study.pseudonyms.of(kind, id)),
        ExternalIds::Hidden => None,
    }
}

/// The `priors` rows: every population prior of the study, with what it was pooled from.
pub async fn priors(store: &Store, study: &StudyRuntime) -> Result<Vec<PriorRow>, ServiceError> {
    let mut rows = Vec::new();
    for r in store.priors(study.id).await? {
        let prior = store.prior(&r.version).await?;
        rows.push(PriorRow {
            version: r.version,
            round: r.round.to_string(),
            kind: r.kind.name().to_string(),
            participants: r.participants,
            answers: r.answers,
            created_ms: r.created_ms,
            prior: prior.as_ref().map(json_value).transpose()?,
        });
    }
    Ok(rows)
}

/// The `audit` rows: the study's audit log (an owner's exports only: the caller's to check).
pub async fn audit(store: &Store, study: &StudyRuntime) -> Result<Vec<AuditRow>, ServiceError> {
    Ok(store
        .audit_log(study.protocol.slug.as_str())
        .await?
        .into_iter()
        .map(|e| AuditRow {
            id: e.id,
            at_ms: e.at_ms,
            token_id: e.token_id,
            who: e.who,
            action: e.action.name().to_string(),
            detail: e.detail,
            address: e.address,
        })
        .collect())
}

/// A learned thing as the JSON cell it is exported as: through its text, as it is stored, so
/// that an `f32` is written as the shortest decimal that reads back as it (a `Value` made
/// directly would widen it to an `f64` and write its 17 digits).
fn json_value<T: serde::Serialize>(value: &T) -> Result<Value, ServiceError> {
    serde_json::to_string(value)
        .and_then(|text| serde_json::from_str(&text))
        .map_err(|e| ServiceError::Failed(format!("a stored record as JSON: {e}")))
}

/// One participant's rows of a table (one of the per-participant ones), written to `out`, with
/// external ids as `ids` says a reader may see them.
pub async fn participant_rows<S: RowSink>(
    store: &Store,
    study: &StudyRuntime,
    ids: ExternalIds,
    name: &str,
    seen: &Seen,
    out: &mut S,
) -> Result<(), S::Error> {
    let p = &seen.participant;
    let q = &seen.digest.quality;
    let number = p.number;
    let external = shown_id(study, ids, IdKind::Participant, p.external_id.as_deref());
    match name {
        "participants" => out.row(&participant_row(study, ids, seen)?)?,
        "quality" => {
            for r in &q.rounds {
                out.row(&QualityRow {
                    participant: number,
                    round: r.round.clone(),
                    repeats: r.repeats.of,
                    repeats_agreed: r.repeats.hits,
                    held_out: r.held_out.of,
                    held_out_agreed: r.held_out.hits,
                    answers: r.fast.of,
                    fast: r.fast.hits,
                })?;
            }
        }
        "choices" => {
            for c in store.choices(p.id).await.map_err(ServiceError::from)? {
                out.row(&ChoiceRow {
                    participant: number,
                    round: c.round.to_string(),
                    query: c.query,
                    first_state: c.states.0,
                    second_state: c.states.1,
                    strategy: c.strategy.name().to_string(),
                    score: c.score,
                    fallback: c.fallback,
                    chosen_ms: c.chosen_ms,
                })?;
            }
        }
        "answers" => {
            for (a, events) in store.answers_with_events(p.id).await.map_err(ServiceError::from)? {
                out.row(&answer_row(study, number, external.clone(), a, &events))?;
            }
        }
        "steps" => {
            for (step, payload) in &seen.digest.steps {
                out.row(&StepRow { participant: number, step: step.clone(), payload: payload.clone() })?;
            }
        }
        "checks" => {
            for (step, payload) in &seen.digest.steps {
                if let Some(row) = check_row(study, number, step, payload) {
                    out.row(&row)?;
                }
            }
        }
        "jobs" => {
            for j in &seen.digest.jobs {
                out.row(&JobRow {
                    participant: number,
                    round: j.round.to_string(),
                    n_answers: j.n_answers,
                    status: j.status.name().to_string(),
                    attempts: j.attempts,
                    error: j.error.clone(),
                })?;
            }
        }
        "models" => {
            for (round, n_answers, model) in store.models(p.id).await.map_err(ServiceError::from)? {
                let model = json_value(&model)?;
                out.row(&ModelRow { participant: number, round: round.to_string(), n_answers, model })?;
            }
        }
        "rewards" | "behaviours" => reward_tables(store, study, name, number, p.id, out).await?,
        "comparisons" => {
            for (step, payload) in &seen.digest.steps {
                if let Some(row) = comparison_row(number, step, payload) {
                    out.row(&row)?;
                }
            }
        }
        other => return Err(ServiceError::Failed(format!("no table `{other}` per participant")).into()),
    }
    Ok(())
}

/// A participant's row of `participants`, with external ids as `ids` says.
fn participant_row(study: &StudyRuntime, ids: ExternalIds, seen: &Seen) -> Result<ParticipantRow, ServiceError> {
    let p = &seen.participant;
    let q = &seen.digest.quality;
    Ok(ParticipantRow {
        participant: p.number,
        // Consent gives the number: before it, a participant holds none.
        condition_number: p.started_ms.map(|_| p.condition_number),
        external_id: shown_id(study, ids, IdKind::Participant, p.external_id.as_deref()),
        // Before a condition is given, the empty object the store held for one.
        condition: match &p.condition {
            Some(names) => json_value(names)?,
            None => Value::Object(serde_json::Map::new()),
        },
        completion_code: p.ending.as_ref().and_then(|e| e.code.clone()),
        joined_ms: p.joined_ms,
        finished_ms: p.finished_ms,
        device: p.device.map(|d| d.name().to_string()),
        screen: p.screen.clone(),
        flagged: q.flagged,
        flag_reasons: (!q.reasons.is_empty()).then(|| q.reasons.join("; ")),
        study_id: p.recruiter_study.clone(),
        session_id: shown_id(study, ids, IdKind::Submission, p.recruiter_session.as_deref()),
        pilot: p.pilot,
        outcome: p.ending.as_ref().map(|e| e.outcome.name().to_string()),
        outcome_ms: p.ending.as_ref().map(|e| e.at_ms),
        earlier_completed: p.earlier_completed,
    })
}

/// One participant's rows of `rewards` or `behaviours` (`name`), over their reward rounds.
async fn reward_tables<S: RowSink>(
    store: &Store,
    study: &StudyRuntime,
    name: &str,
    number: i64,
    id: attune_store::ParticipantId,
    out: &mut S,
) -> Result<(), S::Error> {
    for (round, learned) in store.rewards(id).await.map_err(ServiceError::from)? {
        let Some(k) = crate::reward_round::reward_round(&study.protocol, &round) else { continue };
        if name == "rewards" {
            for row in reward_rows(study, k, number, &learned) {
                out.row(&row)?;
            }
        } else {
            for row in behaviour_rows(study, k, number, &learned) {
                out.row(&row)?;
            }
        }
    }
    Ok(())
}

/// An answer's row of `answers`.
fn answer_row(
    study: &StudyRuntime,
    number: i64,
    external_id: Option<String>,
    a: attune_store::AnswerRecord,
    events: &Value,
) -> AnswerRow {
    let (pair_index, repeat) = answer_pair(study, &a);
    AnswerRow {
        participant: number,
        external_id,
        round: a.round.to_string(),
        query_index: a.query_index,
        pair_index,
        repeat,
        answer: a.answer,
        server_ms: a.server_ms,
        client_ms: a.client_ms,
        answered_ms: a.answered_ms,
        events: events.clone(),
    }
}

/// Which of the round's shared pairs an answer asked (`None` for an active round's chosen pair),
/// and whether it was a repeat (`None` for an answer of no round in the protocol).
fn answer_pair(study: &StudyRuntime, a: &attune_store::AnswerRecord) -> (Option<i64>, Option<bool>) {
    let round = study.protocol.rounds.iter().find(|r| r.id == a.round);
    let slot = round.and_then(|r| r.slot(a.query_index as usize));
    let shared = |j: usize| round.and_then(|r| r.selection).is_none_or(|sel| j < sel.warmup);
    let reward = crate::reward_round::reward_round(&study.protocol, &a.round).is_some();
    match slot {
        Some(QuerySlot::New(j)) => (shared(j).then_some(j as i64), Some(false)),
        Some(QuerySlot::Repeat(j)) => (shared(j).then_some(j as i64), Some(true)),
        // A reward query asks the round's pair of its own index.
        None if reward => (Some(a.query_index), Some(false)),
        None => (None, None),
    }
}

/// A completed step's row of `checks`, if it is a check.
fn check_row(study: &StudyRuntime, number: i64, step: &StepKey, payload: &StepPayload) -> Option<CheckRow> {
    let protocol = &study.protocol;
    let passed = !payload.failed_check();
    match (step, payload) {
        (StepKey::AttentionCheck { round, check }, StepPayload::Check { answer, expected }) => {
            let after = protocol.rounds.iter().find(|r| r.id == *round).and_then(|r| r.attention_checks.get(*check));
            Some(CheckRow {
                participant: number,
                check: CheckKind::Attention,
                round: Some(round.to_string()),
                index: *check,
                after: after.map(|c| c.after),
                expected: Some(CheckAnswer::Answer(*expected)),
                given: CheckAnswer::Answer(*answer),
                passed,
            })
        }
        (StepKey::Comprehension { attempt }, StepPayload::Quiz { chosen, .. }) => {
            let right = protocol.comprehension.as_ref().map(|q| q.questions.iter().map(|q| q.correct).collect());
            Some(CheckRow {
                participant: number,
                check: CheckKind::Comprehension,
                round: None,
                index: *attempt,
                after: None,
                expected: right.map(CheckAnswer::Options),
                given: CheckAnswer::Options(chosen.clone()),
                passed,
            })
        }
        _ => None,
    }
}

/// A completed step's row of `comparisons`, if it compared a reward round's behaviours.
fn comparison_row(number: i64, step: &StepKey, payload: &StepPayload) -> Option<ComparisonRow> {
    match (step, payload) {
        (
            StepKey::Behaviour { round, context },
            StepPayload::Behaviour { shown_first, preferred, calibrated_rating, comparison_rating, client_ms, events },
        ) => Some(ComparisonRow {
            participant: number,
            round: round.clone(),
            context: *context,
            shown_first: shown_first.name().to_string(),
            preferred: *preferred,
            calibrated_rating: *calibrated_rating,
            comparison_rating: *comparison_rating,
            client_ms: *client_ms,
            events: events.clone(),
        }),
        _ => None,
    }
}

/// The `rewards` rows of one participant's reward round `k`: the calibrated reward and the
/// round's comparison.
fn reward_rows(
    study: &StudyRuntime,
    k: usize,
    number: i64,
    learned: &attune_learn::reward_round::RoundRewards,
) -> Vec<RewardRow> {
    let r = &study.protocol.reward_rounds[k];
    let names = r.environment.features();
    [
        ("calibrated", &learned.calibrated, &learned.calibrated_features),
        ("comparison", &learned.comparison, &learned.comparison_features),
    ]
    .into_iter()
    .map(|(which, reward, reads)| RewardRow {
        participant: number,
        round: r.id.to_string(),
        reward: which.to_string(),
        weights: names.iter().zip(reward.weights).map(|(f, w)| (f.name().to_string(), w)).collect(),
        bias: reward.bias,
        reads: reads
            .iter()
            .map(|s| FeatureRead {
                feature: names.get(s.feature).map(|f| f.name().to_string()),
                round: s.round.clone(),
                n_answers: s.n_answers,
            })
            .collect(),
        pairs: reward.pairs.len(),
        seed: reward.seed,
    })
    .collect()
}

/// The `behaviours` rows of one participant's reward round `k`.
fn behaviour_rows(
    study: &StudyRuntime,
    k: usize,
    number: i64,
    learned: &attune_learn::reward_round::RoundRewards,
) -> Vec<BehaviourRow> {
    let r = &study.protocol.reward_rounds[k];
    let mut rows = Vec::new();
    for (c, b) in learned.behaviours.iter().enumerate() {
        for (which, t) in [("calibrated", &b.calibrated), ("comparison", &b.comparison)] {
            rows.push(BehaviourRow {
                participant: number,
                round: r.id.to_string(),
                context: c,
                context_1: b.context[0],
                context_2: b.context[1],
                reward: which.to_string(),
                trajectory: t.chosen,
                learned_return: t.returns.get(t.chosen).copied(),
                returns: t.returns.clone(),
            });
        }
    }
    rows
}

/// The `trajectories` rows: per reward round and context, every trajectory of its set.
pub fn trajectories(study: &StudyRuntime) -> Vec<TrajectoryRow> {
    let mut rows = Vec::new();
    for (r, rt) in study.protocol.reward_rounds.iter().zip(&study.rewards) {
        for (c, set) in rt.inspections.iter().enumerate() {
            for (i, t) in set.trajectories.iter().enumerate() {
                rows.push(TrajectoryRow {
                    round: r.id.to_string(),
                    context: c,
                    trajectory: i,
                    waypoints: t.iter().map(|w| w.to_array().to_vec()).collect(),
                    joints: set
                        .frames(&study.references[rt.source], i, t.len())
                        .map(|f| f.iter().map(|s| s.joints.0.to_vec()).collect())
                        .unwrap_or_default(),
                });
            }
        }
    }
    rows
}

/// The `pairs` rows: per round and query, state 1 then state 2; then each reward round's.
pub fn pairs(study: &StudyRuntime) -> Vec<PairRow> {
    let mut rows = Vec::new();
    let feature = study.protocol.rounds.iter().map(|r| (&r.id, r.environment)).zip(study.pairs.iter());
    let reward = study
        .protocol
        .reward_rounds
        .iter()
        .map(|r| (&r.id, r.environment))
        .zip(study.rewards.iter().map(|rt| &rt.pairs));
    for ((id, environment), pairs) in feature.chain(reward) {
        for (index, (first, second)) in pairs.iter().enumerate() {
            for (which, s) in [(1, first), (2, second)] {
                rows.push(PairRow::new(id, index, which, environment.name(), s.state.to_array(), s.joints.0));
            }
        }
    }
    rows
}
