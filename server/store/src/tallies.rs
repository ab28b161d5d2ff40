//! What the researcher's console is computed from, read the cheap way: per participant, how much
//! of each kind they have stored (one query for a whole study), so that a view can tell who
//! changed since it last looked without reading anyone's rows; and a study's rows in one query
//! each where a view needs them all.
//!
//! Every count here is read from an index, never from a row that holds an answer's events or a
//! model's network.

use crate::jobs::{JOB_COLUMNS, TrainingJob, job_from};
use crate::participants::ParticipantId;
use crate::{Store, StoreError};
use sqlx::Row;

/// How much a participant has stored of each kind, and when they were last active.
///
/// Answers, steps, choices and models are only ever added (erasing a participant removes them
/// all), and a job only moves towards done or failed, so two equal tallies (but for
/// `last_active_ms`) mean the same rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParticipantTally {
    /// The participant's row id.
    pub participant: ParticipantId,
    /// Answers given.
    pub answers: i64,
    /// The newest answer's row id.
    pub last_answer: Option<i64>,
    /// Steps completed.
    pub steps: i64,
    /// Training jobs queued for them.
    pub jobs: i64,
    /// Of those, done or failed.
    pub jobs_ended: i64,
    /// Of those, failed for good.
    pub jobs_failed: i64,
    /// Models stored.
    pub models: i64,
    /// Active selection's choices stored.
    pub choices: i64,
    /// When they last did anything the server saw (joined, was served a query, answered,
    /// completed a step), ms since the epoch.
    pub last_active_ms: i64,
}

impl ParticipantTally {
    /// Whether `other` counts the same rows (when they were last active aside): whatever was
    /// computed from one holds for the other.
    pub fn same_rows(&self, other: &ParticipantTally) -> bool {
        ParticipantTally { last_active_ms: 0, ..*self } == ParticipantTally { last_active_ms: 0, ..*other }
    }
}

/// One answer's response times, for the study's statistics.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AnswerTime {
    /// The answer's row id (answers are numbered in the order stored).
    pub id: i64,
    /// The round's id.
    pub round: String,
    /// Measured by the server, ms.
    pub server_ms: i64,
    /// Measured by the browser, ms.
    pub client_ms: Option<i64>,
}

impl Store {
    /// Every participant's tally of a study, in join order: one query, whatever the study's size.
    pub async fn tallies(&self, study: i64) -> Result<Vec<ParticipantTally>, StoreError> {
        let rows = sqlx::query(
            "SELECT p.id, p.joined_ms, \
             (SELECT COUNT(*) FROM answers a WHERE a.participant_id = p.id) AS answers, \
             (SELECT MAX(a.id) FROM answers a WHERE a.participant_id = p.id) AS last_answer, \
             (SELECT MAX(a.answered_ms) FROM answers a WHERE a.participant_id = p.id) AS answered, \
             (SELECT COUNT(*) FROM step_completions c WHERE c.participant_id = p.id) AS steps, \
             (SELECT MAX(c.completed_ms) FROM step_completions c WHERE c.participant_id = p.id) AS completed, \
             (SELECT MAX(q.served_ms) FROM queries_served q WHERE q.participant_id = p.id) AS served, \
             (SELECT COUNT(*) FROM training_jobs j WHERE j.participant_id = p.id) AS jobs, \
             (SELECT COUNT(*) FROM training_jobs j WHERE j.participant_id = p.id \
                AND j.status IN ('done', 'failed')) AS jobs_ended, \
             (SELECT COUNT(*) FROM training_jobs j WHERE j.participant_id = p.id AND j.status = 'failed') AS jobs_failed, \
             (SELECT COUNT(*) FROM models m WHERE m.participant_id = p.id) AS models, \
             (SELECT COUNT(*) FROM query_choices x WHERE x.participant_id = p.id) AS choices \
             FROM participants p WHERE p.study_id = $1 ORDER BY p.number",
        )
        .bind(study)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let mut last: i64 = r.try_get("joined_ms")?;
                for column in ["answered", "completed", "served"] {
                    if let Some(t) = r.try_get::<Option<i64>, _>(column)? {
                        last = last.max(t);
                    }
                }
                Ok(ParticipantTally {
                    participant: r.try_get("id")?,
                    answers: r.try_get("answers")?,
                    last_answer: r.try_get("last_answer")?,
                    steps: r.try_get("steps")?,
                    jobs: r.try_get("jobs")?,
                    jobs_ended: r.try_get("jobs_ended")?,
                    jobs_failed: r.try_get("jobs_failed")?,
                    models: r.try_get("models")?,
                    choices: r.try_get("choices")?,
                    last_active_ms: last,
                })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(StoreError::from)
    }

    /// How many participants a study has, and how many of them finished.
    pub async fn participant_counts(&self, study: i64) -> Result<(i64, i64), StoreError> {
        let row =
            sqlx::query("SELECT COUNT(*) AS n, COUNT(finished_ms) AS finished FROM participants WHERE study_id = $1")
                .bind(study)
                .fetch_one(&self.pool)
                .await?;
        Ok((row.try_get("n")?, row.try_get("finished")?))
    }

    /// The response times of a study's answers stored after answer row `after` (0: all), in the
    /// order stored: what the console's statistics add to what they had.
    pub async fn answer_times(&self, study: i64, after: i64) -> Result<Vec<AnswerTime>, StoreError> {
        let rows = sqlx::query(
            "SELECT a.id, a.round, a.server_ms, a.client_ms FROM answers a \
             WHERE a.id > $2 AND a.participant_id IN (SELECT p.id FROM participants p WHERE p.study_id = $1) \
             ORDER BY a.id",
        )
        .bind(study)
        .bind(after)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(AnswerTime {
                    id: r.try_get("id")?,
                    round: r.try_get("round")?,
                    server_ms: r.try_get("server_ms")?,
                    client_ms: r.try_get("client_ms")?,
                })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(StoreError::from)
    }

    /// Every training job of a study with its participant's number, by participant and in the
    /// order queued.
    pub async fn study_jobs(&self, study: i64) -> Result<Vec<(i64, TrainingJob)>, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT (SELECT p.number FROM participants p WHERE p.id = training_jobs.participant_id) AS number, \
             {JOB_COLUMNS} FROM training_jobs \
             WHERE participant_id IN (SELECT p.id FROM participants p WHERE p.study_id = $1) ORDER BY number, id"
        ))
        .bind(study)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| Ok((r.try_get("number")?, job_from(r)?)))
            .collect::<Result<_, sqlx::Error>>()
            .map_err(StoreError::from)
    }
}
