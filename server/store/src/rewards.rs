//! What reward jobs learned (see migration 0013): a reward round's job stores its outcome here
//! rather than in `models`, which hold calibrated features only, so that everything reading
//! models keeps reading one kind of thing.

use crate::jobs::TrainingJob;
use crate::{ParticipantId, Store, StoreError, now_ms};
use sqlx::Row;

impl Store {
    /// Stores a reward job's outcome (JSON) and marks the job done, in one transaction.
    pub async fn finish_reward_job(&self, job: &TrainingJob, outcome: &str) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "INSERT INTO rewards (job_id, participant_id, round, outcome, created_ms) VALUES ($1, $2, $3, $4, $5) \
             ON CONFLICT (job_id) DO NOTHING",
        )
        .bind(job.id)
        .bind(job.participant)
        .bind(&job.round)
        .bind(outcome)
        .bind(now_ms())
        .execute(&mut *tx)
        .await?;
        crate::jobs::mark_done(&mut tx, job).await?;
        tx.commit().await?;
        Ok(())
    }

    /// The outcome (JSON) of a participant's reward round, once its job is done.
    pub async fn reward(&self, participant: ParticipantId, round: &str) -> Result<Option<String>, StoreError> {
        let row =
            sqlx::query("SELECT outcome FROM rewards WHERE participant_id = $1 AND round = $2 ORDER BY job_id LIMIT 1")
                .bind(participant)
                .bind(round)
                .fetch_optional(&self.pool)
                .await?;
        Ok(row.map(|r| r.try_get("outcome")).transpose()?)
    }

    /// Every reward round outcome of a participant: round and JSON, by round.
    pub async fn rewards(&self, participant: ParticipantId) -> Result<Vec<(String, String)>, StoreError> {
        let rows = sqlx::query("SELECT round, outcome FROM rewards WHERE participant_id = $1 ORDER BY round, job_id")
            .bind(participant)
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(|r| Ok((r.try_get("round")?, r.try_get("outcome")?))).collect()
    }
}
