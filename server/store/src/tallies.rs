//! What the researcher's console is computed from, read the cheap way: per participant, where
//! their rows stand (one read of the participants' rows for a whole study, kept up to date by
//! the database's triggers, migration 0009), so that a view can tell who changed since it last
//! looked without reading anyone's rows; and a study's response times, the new ones only.

use crate::participants::ParticipantId;
use crate::participants::StudyId;
use crate::{Store, StoreError};
use attune_study::protocol::RoundId;
use sqlx::Row;

/// Where a participant's rows stand: a revision that every change to them moves (an answer,
/// a step, a job queued or moving on, a model, a query choice, and any of them deleted: kept by
/// triggers, so no write path can forget), their answer count, and when they were last active.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParticipantTally {
    /// The participant's row id.
    pub participant: ParticipantId,
    /// Moves with every change to their rows; equal revisions mean the same rows.
    pub revision: i64,
    /// Answers given.
    pub answers: i64,
    /// When they last did anything the server saw (joined, was served a query, answered,
    /// completed a step), ms since the epoch.
    pub last_active_ms: i64,
}

impl ParticipantTally {
    /// Whether `other` is of the same rows (when they were last active aside): whatever was
    /// computed from one holds for the other.
    pub fn same_rows(&self, other: &ParticipantTally) -> bool {
        (self.participant, self.revision) == (other.participant, other.revision)
    }
}

/// One answer's response times, for the study's statistics.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AnswerTime {
    /// The answer's row id (answers are numbered in the order stored).
    pub id: i64,
    /// The round's id.
    pub round: RoundId,
    /// Measured by the server, ms.
    pub server_ms: i64,
    /// Measured by the browser, ms.
    pub client_ms: Option<i64>,
}

impl Store {
    /// Every participant's tally of a study, in join order: one read of the participants' rows,
    /// whatever the study's size.
    pub async fn tallies(&self, study: StudyId) -> Result<Vec<ParticipantTally>, StoreError> {
        let rows = sqlx::query(
            "SELECT id, revision, answer_count, COALESCE(last_active_ms, joined_ms) AS last_active_ms \
             FROM participants WHERE study_id = $1 ORDER BY number",
        )
        .bind(study)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(ParticipantTally {
                    participant: r.try_get("id")?,
                    revision: r.try_get("revision")?,
                    answers: r.try_get("answer_count")?,
                    last_active_ms: r.try_get("last_active_ms")?,
                })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(StoreError::from)
    }

    /// How many participants a study has, and how many of them finished; pilots are not
    /// participants (they are counted nowhere).
    pub async fn participant_counts(&self, study: StudyId) -> Result<(i64, i64), StoreError> {
        let row = sqlx::query(
            "SELECT COUNT(*) AS n, COUNT(finished_ms) AS finished FROM participants WHERE study_id = $1 AND pilot = 0",
        )
        .bind(study)
        .fetch_one(&self.pool)
        .await?;
        Ok((row.try_get("n")?, row.try_get("finished")?))
    }

    /// The response times of a study's answers stored after answer row `after` (0: all), in the
    /// order stored: what the console's statistics add to what they had.
    pub async fn answer_times(&self, study: StudyId, after: i64) -> Result<Vec<AnswerTime>, StoreError> {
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
                    round: crate::round_of(r, "round")?,
                    server_ms: r.try_get("server_ms")?,
                    client_ms: r.try_get("client_ms")?,
                })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(StoreError::from)
    }
}
