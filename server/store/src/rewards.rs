//! What reward jobs learned (see migration 0013): a reward round's job stores its outcome here
//! rather than in `models`, which hold calibrated features only, so that everything reading
//! models keeps reading one kind of thing.

use crate::jobs::TrainingJob;
use crate::{ParticipantId, Store, StoreError};
use attune_learn::reward_round::RoundRewards;
use attune_study::protocol::RoundId;
use sqlx::Row;

impl Store {
    /// Stores a reward job's outcome and marks the job done, in one transaction.
    pub async fn finish_reward_job(&self, job: &TrainingJob, outcome: &RoundRewards) -> Result<(), StoreError> {
        let outcome = crate::json_text(outcome, "a reward round's outcome")?;
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "INSERT INTO rewards (job_id, participant_id, round, outcome, created_ms) VALUES ($1, $2, $3, $4, $5) \
             ON CONFLICT (job_id) DO NOTHING",
        )
        .bind(job.id)
        .bind(job.participant)
        .bind(job.round.as_str())
        .bind(&outcome)
        .bind(self.now_ms())
        .execute(&mut *tx)
        .await?;
        crate::jobs::mark_done(&mut tx, job, self.now_ms()).await?;
        tx.commit().await?;
        Ok(())
    }

    /// The outcome of a participant's reward round, once its job is done.
    pub async fn reward(
        &self,
        participant: ParticipantId,
        round: &RoundId,
    ) -> Result<Option<RoundRewards>, StoreError> {
        let row =
            sqlx::query("SELECT outcome FROM rewards WHERE participant_id = $1 AND round = $2 ORDER BY job_id LIMIT 1")
                .bind(participant)
                .bind(round.as_str())
                .fetch_optional(&self.pool)
                .await?;
        let Some(row) = row else { return Ok(None) };
        let text: String = row.try_get("outcome")?;
        crate::json_of(&text, format_args!("participant row {participant}: the rewards of round `{round}`")).map(Some)
    }

    /// Every reward round outcome of a participant, by round.
    pub async fn rewards(&self, participant: ParticipantId) -> Result<Vec<(RoundId, RoundRewards)>, StoreError> {
        let rows = sqlx::query("SELECT round, outcome FROM rewards WHERE participant_id = $1 ORDER BY round, job_id")
            .bind(participant)
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| {
                let round = crate::round_of(r, "round")?;
                let text: String = r.try_get("outcome")?;
                let what = format_args!("participant row {participant}: the rewards of round `{round}`");
                Ok((round.clone(), crate::json_of(&text, what)?))
            })
            .collect()
    }
}
