//! Answers, the queries served to participants and the steps they completed; on SQLite, answers
//! and serving times go through the write batcher (group commit).

use crate::participants::ParticipantId;
use crate::{Store, StoreError};
use attune_sim::Answer;
use attune_study::interaction::InteractionEvent;
use attune_study::protocol::RoundId;
use attune_study::step_key::StepKey;
use attune_study::step_payload::StepPayload;
use sqlx::any::AnyRow;
use sqlx::{AnyPool, Row};

/// An answer to submit.
#[derive(Clone, Debug, PartialEq)]
pub struct NewAnswer {
    /// Participant row id.
    pub participant: ParticipantId,
    /// Round id.
    pub round: RoundId,
    /// Query index within the round.
    pub query_index: i64,
    /// Which state the participant chose.
    pub answer: Answer,
    /// Response time measured by the server, from serving the query to the answer (ms).
    pub server_ms: i64,
    /// Response time the browser reported (ms).
    pub client_ms: Option<i64>,
    /// What the participant did on the query screen before answering.
    pub events: Vec<InteractionEvent>,
}

/// A stored answer: the acknowledgement returned to the participant.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AnswerRecord {
    /// Row id.
    pub id: i64,
    /// Round id.
    pub round: RoundId,
    /// Query index.
    pub query_index: i64,
    /// The answer.
    pub answer: Answer,
    /// Server-measured response time (ms).
    pub server_ms: i64,
    /// Client-reported response time (ms).
    pub client_ms: Option<i64>,
    /// When it was stored.
    pub answered_ms: i64,
}

fn answer_from(row: &AnyRow) -> Result<AnswerRecord, sqlx::Error> {
    Ok(AnswerRecord {
        id: row.try_get("id")?,
        round: crate::round_of(row, "round")?,
        query_index: row.try_get("query_index")?,
        answer: {
            let text: String = row.try_get("answer")?;
            text.parse().map_err(|e| sqlx::Error::ColumnDecode { index: "answer".into(), source: Box::new(e) })?
        },
        server_ms: row.try_get("server_ms")?,
        client_ms: row.try_get("client_ms")?,
        answered_ms: row.try_get("answered_ms")?,
    })
}

/// An answer's columns but its interaction events: the events (up to 128 KiB an answer) are read
/// by the export alone ([`Store::answers_with_events`]), never by the views that poll.
const ANSWER_COLUMNS: &str = "id, round, query_index, answer, server_ms, client_ms, answered_ms";

/// An answer's events as stored, for the export: as the page that sent them logged them, which
/// for answers stored by an earlier page may be events this server no longer takes (so they are
/// read as JSON, not as [`InteractionEvent`]s); text that is not JSON is given as the text.
fn events_of(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|_| serde_json::Value::String(text.to_string()))
}

/// A query's first serving, to record.
pub(crate) struct Served {
    participant: ParticipantId,
    round: RoundId,
    query_index: i64,
    at_ms: i64,
}

pub(crate) type Reply<T> = tokio::sync::oneshot::Sender<Result<T, StoreError>>;

/// A write the SQLite batcher commits together with the others waiting.
pub(crate) enum WriteOp {
    /// An answer, its jobs and when it was given (by the store's clock, when it was queued).
    Answer(NewAnswer, Vec<i64>, i64, Reply<AnswerRecord>),
    Served(Served, Reply<i64>),
}

type Tx = sqlx::Transaction<'static, sqlx::Any>;

async fn served_in(tx: &mut Tx, op: &Served) -> Result<i64, StoreError> {
    sqlx::query(
        "INSERT INTO queries_served (participant_id, round, query_index, served_ms) VALUES ($1, $2, $3, $4) \
         ON CONFLICT (participant_id, round, query_index) DO NOTHING",
    )
    .bind(op.participant)
    .bind(op.round.as_str())
    .bind(op.query_index)
    .bind(op.at_ms)
    .execute(&mut **tx)
    .await?;
    let row = sqlx::query(
        "SELECT served_ms FROM queries_served WHERE participant_id = $1 AND round = $2 AND query_index = $3",
    )
    .bind(op.participant)
    .bind(op.round.as_str())
    .bind(op.query_index)
    .fetch_one(&mut **tx)
    .await?;
    Ok(row.try_get("served_ms")?)
}

async fn answer_in(tx: &mut Tx, a: &NewAnswer, jobs: &[i64], at_ms: i64) -> Result<AnswerRecord, StoreError> {
    let events = crate::json_text(&a.events, "an answer's events")?;
    let inserted = sqlx::query(&format!(
        "INSERT INTO answers (participant_id, round, query_index, answer, server_ms, client_ms, events, answered_ms) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8) ON CONFLICT (participant_id, round, query_index) DO NOTHING \
         RETURNING {ANSWER_COLUMNS}"
    ))
    .bind(a.participant)
    .bind(a.round.as_str())
    .bind(a.query_index)
    .bind(a.answer.name())
    .bind(a.server_ms)
    .bind(a.client_ms)
    .bind(&events)
    .bind(at_ms)
    .fetch_optional(&mut **tx)
    .await?;
    let record = match inserted {
        Some(row) => answer_from(&row)?,
        None => {
            let row = sqlx::query(&format!(
                "SELECT {ANSWER_COLUMNS} FROM answers WHERE participant_id = $1 AND round = $2 AND query_index = $3"
            ))
            .bind(a.participant)
            .bind(a.round.as_str())
            .bind(a.query_index)
            .fetch_one(&mut **tx)
            .await?;
            let existing = answer_from(&row)?;
            if existing.answer != a.answer {
                return Err(StoreError::Conflict(format!(
                    "query {} of round `{}` was already answered `{}`",
                    a.query_index,
                    a.round,
                    existing.answer.name()
                )));
            }
            existing
        }
    };
    for &n in jobs {
        sqlx::query(
            "INSERT INTO training_jobs (participant_id, round, n_answers, status, created_ms) VALUES ($1, $2, $3, 'queued', $4) \
             ON CONFLICT (participant_id, round, n_answers) DO NOTHING",
        )
        .bind(a.participant)
        .bind(a.round.as_str())
        .bind(n)
        .bind(at_ms)
        .execute(&mut **tx)
        .await?;
    }
    Ok(record)
}

/// Writes waiting for the SQLite batcher before new ones are refused with [`StoreError::Busy`]:
/// memory stays bounded under any load, and a refused client retries instead of waiting on a
/// queue that grows (at the ~5,000 commits a second a batch of 256 sustains, about 2 s of work).
pub const WRITE_QUEUE: usize = 8192;

/// Most writes committed in one SQLite transaction.
const MAX_BATCH: usize = 256;

/// The SQLite batcher: takes every write waiting, runs them in one transaction, syncs once, then
/// answers each. A write's own conflict is its answer alone; a failed commit fails the batch.
pub(crate) async fn run_batcher(
    pool: AnyPool,
    gate: std::sync::Arc<tokio::sync::Mutex<()>>,
    mut rx: tokio::sync::mpsc::Receiver<WriteOp>,
) {
    while let Some(first) = rx.recv().await {
        let mut ops = vec![first];
        while ops.len() < MAX_BATCH {
            match rx.try_recv() {
                Ok(op) => ops.push(op),
                Err(_) => break,
            }
        }
        let _gate = gate.lock().await;
        let mut tx = match pool.begin().await {
            Ok(tx) => tx,
            Err(e) => {
                fail_all(ops, &e.to_string());
                continue;
            }
        };
        // Each write, its outcome, and the answer's row id for the events written after it.
        type Done = (WriteOp, Result<Option<AnswerRecord>, StoreError>, Option<i64>);
        let mut done: Vec<Done> = Vec::with_capacity(ops.len());
        for op in ops {
            match &op {
                WriteOp::Answer(a, jobs, at_ms, _) => {
                    let r = answer_in(&mut tx, a, jobs, *at_ms).await.map(Some);
                    done.push((op, r, None));
                }
                WriteOp::Served(s, _) => {
                    let r = served_in(&mut tx, s).await;
                    let (res, t) = match r {
                        Ok(t) => (Ok(None), Some(t)),
                        Err(e) => (Err(e), None),
                    };
                    done.push((op, res, t));
                }
            }
        }
        if let Err(e) = tx.commit().await {
            fail_all(done.into_iter().map(|(op, ..)| op).collect(), &e.to_string());
            continue;
        }
        for (op, result, served) in done {
            match op {
                WriteOp::Answer(_, _, _, reply) => {
                    let _ = reply
                        .send(result.and_then(|r| r.ok_or_else(|| StoreError::Unavailable("no answer record".into()))));
                }
                WriteOp::Served(_, reply) => {
                    let _ = reply.send(result.map(|_| served.unwrap_or(0)));
                }
            }
        }
    }
}

/// Hands a write to the batcher, or refuses it at once when the queue is full.
fn queue(tx: &tokio::sync::mpsc::Sender<WriteOp>, op: WriteOp) -> Result<(), StoreError> {
    tx.try_send(op).map_err(|e| match e {
        tokio::sync::mpsc::error::TrySendError::Full(_) => {
            StoreError::Busy(format!("{WRITE_QUEUE} writes are waiting to be stored; try again in a moment"))
        }
        tokio::sync::mpsc::error::TrySendError::Closed(_) => {
            StoreError::Unavailable("the store is shutting down".into())
        }
    })
}

fn fail_all(ops: Vec<WriteOp>, error: &str) {
    for op in ops {
        let e = StoreError::Unavailable(format!("the batch failed to commit: {error}"));
        match op {
            WriteOp::Answer(_, _, _, reply) => {
                let _ = reply.send(Err(e));
            }
            WriteOp::Served(_, reply) => {
                let _ = reply.send(Err(e));
            }
        }
    }
}

impl Store {
    /// Records that a query was served at `at_ms`; a query served again keeps its first time,
    /// which is returned (the server measures response times from it).
    pub async fn mark_served(
        &self,
        participant: ParticipantId,
        round: &RoundId,
        query_index: i64,
        at_ms: i64,
    ) -> Result<i64, StoreError> {
        // Served before (a reload, or the answer after its query): a read, no write.
        if let Some(t) = self.served_at(participant, round, query_index).await? {
            return Ok(t);
        }
        let op = Served { participant, round: round.clone(), query_index, at_ms };
        match &self.batcher {
            Some(tx) => {
                let (reply, rx) = tokio::sync::oneshot::channel();
                queue(tx, WriteOp::Served(op, reply))?;
                rx.await.map_err(|_| StoreError::Unavailable("the store is shutting down".into()))?
            }
            None => {
                let mut tx = self.pool.begin().await?;
                let r = served_in(&mut tx, &op).await?;
                tx.commit().await?;
                Ok(r)
            }
        }
    }

    /// When a query was first served to a participant, if it was.
    pub async fn served_at(
        &self,
        participant: ParticipantId,
        round: &RoundId,
        query_index: i64,
    ) -> Result<Option<i64>, StoreError> {
        let row = sqlx::query(
            "SELECT served_ms FROM queries_served WHERE participant_id = $1 AND round = $2 AND query_index = $3",
        )
        .bind(participant)
        .bind(round.as_str())
        .bind(query_index)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| r.try_get("served_ms")).transpose()?)
    }

    /// Stores an answer, once: the same answer again returns the first acknowledgement; a
    /// different answer to an answered query is a [`StoreError::Conflict`]. `jobs` are the
    /// training jobs this answer completes (answer counts of the round's models), queued in the
    /// same transaction, so a crash never keeps the answer and loses its jobs. The transaction is
    /// committed (and, on SQLite, synced) before this returns.
    pub async fn record_answer(&self, a: &NewAnswer, jobs: &[i64]) -> Result<AnswerRecord, StoreError> {
        match &self.batcher {
            Some(tx) => {
                let (reply, rx) = tokio::sync::oneshot::channel();
                queue(tx, WriteOp::Answer(a.clone(), jobs.to_vec(), self.now_ms(), reply))?;
                rx.await.map_err(|_| StoreError::Unavailable("the store is shutting down".into()))?
            }
            None => {
                let mut tx = self.pool.begin().await?;
                let r = answer_in(&mut tx, a, jobs, self.now_ms()).await?;
                tx.commit().await?;
                Ok(r)
            }
        }
    }

    /// A participant's answers, by round and query index.
    pub async fn answers(&self, participant: ParticipantId) -> Result<Vec<AnswerRecord>, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT {ANSWER_COLUMNS} FROM answers WHERE participant_id = $1 ORDER BY round, query_index"
        ))
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.iter().map(answer_from).collect::<Result<_, _>>()?)
    }

    /// A participant's answers with their interaction events (JSON, as submitted), for the
    /// export: the one reader of the events.
    pub async fn answers_with_events(
        &self,
        participant: ParticipantId,
    ) -> Result<Vec<(AnswerRecord, serde_json::Value)>, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT {ANSWER_COLUMNS}, events FROM answers WHERE participant_id = $1 ORDER BY round, query_index"
        ))
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
            .iter()
            .map(|r| Ok((answer_from(r)?, events_of(&r.try_get::<String, _>("events")?))))
            .collect::<Result<_, sqlx::Error>>()?)
    }

    /// How many answers a participant has given in each round (what deciding the step needs,
    /// without reading the answers and their interaction events).
    pub async fn answer_counts(&self, participant: ParticipantId) -> Result<Vec<(RoundId, i64)>, StoreError> {
        let rows = sqlx::query(
            "SELECT round, COUNT(*) AS n FROM answers WHERE participant_id = $1 GROUP BY round ORDER BY round",
        )
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(|r| Ok((crate::round_of(r, "round")?, r.try_get("n")?))).collect()
    }

    /// Records that a participant completed a step (consent, a page, a questionnaire) with its
    /// payload; returns `false` when it was already recorded (the first payload is kept).
    pub async fn complete_step(
        &self,
        participant: ParticipantId,
        step: &StepKey,
        payload: &StepPayload,
    ) -> Result<bool, StoreError> {
        let payload = serde_json::to_string(payload).map_err(|e| StoreError::Unavailable(e.to_string()))?;
        let _gate = self.gate().await;
        let r = sqlx::query(
            "INSERT INTO step_completions (participant_id, step, payload, completed_ms) VALUES ($1, $2, $3, $4) \
             ON CONFLICT (participant_id, step) DO NOTHING",
        )
        .bind(participant)
        .bind(step.to_string())
        .bind(payload)
        .bind(self.now_ms())
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// The steps a participant completed, with payloads, in completion order.
    pub async fn completed_steps(&self, participant: ParticipantId) -> Result<Vec<(StepKey, StepPayload)>, StoreError> {
        let rows = sqlx::query(
            "SELECT step, payload FROM step_completions WHERE participant_id = $1 ORDER BY completed_ms, step",
        )
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let step: String = r.try_get("step")?;
                let payload: String = r.try_get("payload")?;
                let corrupt =
                    |e: String| StoreError::Corrupt(format!("participant row {participant}, step `{step}`: {e}"));
                let key = step.parse::<StepKey>().map_err(|e| corrupt(e.to_string()))?;
                Ok((key, serde_json::from_str(&payload).map_err(|e| corrupt(e.to_string()))?))
            })
            .collect()
    }
}
