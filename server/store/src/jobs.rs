//! Training jobs (queued, claimed under a lease, retried, done or failed) and the models they store.

use crate::participants::ParticipantId;
use crate::{Backend, Store, StoreError};
use attune_learn::CalibratedFeature;
use attune_study::protocol::RoundId;
use sqlx::Row;
use sqlx::any::AnyRow;

/// A training job.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TrainingJob {
    /// Row id.
    pub id: i64,
    /// Participant row id.
    pub participant: ParticipantId,
    /// Round id.
    pub round: RoundId,
    /// Train on the round's first `n_answers` answers.
    pub n_answers: i64,
    /// Where it stands.
    pub status: JobStatus,
    /// How many times it was claimed.
    pub attempts: i64,
    /// The last try's error (kept when a retry is queued, cleared when the job is done).
    pub error: Option<String>,
    /// Who holds it while it runs: the worker that claimed it.
    pub claimed_by: Option<String>,
}

/// Where a training job stands; stored as its [`JobStatus::name`].
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    /// Waiting for a trainer.
    Queued,
    /// Claimed by a trainer.
    Running,
    /// The model is stored.
    Done,
    /// Training failed; the error is stored with the job.
    Failed,
}

impl JobStatus {
    /// Every status.
    pub const ALL: [JobStatus; 4] = [JobStatus::Queued, JobStatus::Running, JobStatus::Done, JobStatus::Failed];

    /// The stored and exported name (the same as its serde name).
    pub fn name(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Done => "done",
            JobStatus::Failed => "failed",
        }
    }
}

/// A stored status that is not one of [`JobStatus::ALL`]: the table was written by something else.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a job status")]
pub struct UnknownJobStatus(pub String);

impl std::str::FromStr for JobStatus {
    type Err = UnknownJobStatus;
    fn from_str(s: &str) -> Result<JobStatus, UnknownJobStatus> {
        JobStatus::ALL.into_iter().find(|j| j.name() == s).ok_or_else(|| UnknownJobStatus(s.to_string()))
    }
}

fn job_from(row: &AnyRow) -> Result<TrainingJob, sqlx::Error> {
    let status: String = row.try_get("status")?;
    Ok(TrainingJob {
        id: row.try_get("id")?,
        participant: row.try_get("participant_id")?,
        round: crate::round_of(row, "round")?,
        n_answers: row.try_get("n_answers")?,
        status: status.parse().map_err(|e: UnknownJobStatus| sqlx::Error::Decode(Box::new(e)))?,
        attempts: row.try_get("attempts")?,
        error: row.try_get("error")?,
        claimed_by: row.try_get("claimed_by")?,
    })
}

const JOB_COLUMNS: &str = "id, participant_id, round, n_answers, status, attempts, error, claimed_by";

impl Store {
    /// Queues a training job (once per participant, round and answer count).
    pub async fn enqueue_job(
        &self,
        participant: ParticipantId,
        round: &RoundId,
        n_answers: i64,
    ) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        sqlx::query(
            "INSERT INTO training_jobs (participant_id, round, n_answers, status, created_ms) VALUES ($1, $2, $3, 'queued', $4) \
             ON CONFLICT (participant_id, round, n_answers) DO NOTHING",
        )
        .bind(participant)
        .bind(round.as_str())
        .bind(n_answers)
        .bind(self.now_ms())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Claims the oldest job that is due for `worker` and leases it for `lease_ms`: a queued job
    /// whose retry time has come, or a running one whose lease expired (its process died). Each
    /// job is claimed by one worker, also with several server processes on one PostgreSQL
    /// database; a job whose holder renews its lease ([`Store::renew_lease`]) is never taken.
    pub async fn claim_job(&self, worker: &str, lease_ms: i64) -> Result<Option<TrainingJob>, StoreError> {
        let _gate = self.gate().await;
        let due = "(status = 'queued' AND (retry_at_ms IS NULL OR retry_at_ms <= $2)) \
                   OR (status = 'running' AND (lease_until_ms IS NULL OR lease_until_ms < $2))";
        let pick = match self.backend {
            // Row locks let concurrent claimers skip each other's rows.
            Backend::Postgres => {
                format!("SELECT id FROM training_jobs WHERE {due} ORDER BY id LIMIT 1 FOR UPDATE SKIP LOCKED")
            }
            // SQLite serialises writers; the check in the UPDATE makes the claim atomic.
            Backend::Sqlite => format!("SELECT id FROM training_jobs WHERE {due} ORDER BY id LIMIT 1"),
        };
        let sql = format!(
            "UPDATE training_jobs SET status = 'running', claimed_by = $1, claimed_ms = $2, lease_until_ms = $3, \
             attempts = attempts + 1 WHERE id = ({pick}) AND ({due}) RETURNING {JOB_COLUMNS}"
        );
        let now = self.now_ms();
        let row = sqlx::query(&sql).bind(worker).bind(now).bind(now + lease_ms).fetch_optional(&self.pool).await?;
        Ok(row.as_ref().map(job_from).transpose()?)
    }

    /// SQLite only: ends the leases of running jobs, so that a server restarted after a crash
    /// trains them at once instead of after their lease. A SQLite database is served by one
    /// process (it is a file on one machine), so a job running there at start-up belongs to a
    /// process that is gone. On PostgreSQL, where several live processes share the queue, this
    /// does nothing: only an expired lease gives a job back. Returns the jobs taken back.
    pub async fn reclaim_abandoned_jobs(&self) -> Result<u64, StoreError> {
        if self.backend != Backend::Sqlite {
            return Ok(0);
        }
        let _gate = self.gate().await;
        let r = sqlx::query("UPDATE training_jobs SET lease_until_ms = 0 WHERE status = 'running'")
            .execute(&self.pool)
            .await?;
        Ok(r.rows_affected())
    }

    /// Extends the lease of a running job its worker still holds; `false` when the job is no
    /// longer the worker's (its lease expired and another worker took it, or it ended).
    pub async fn renew_lease(&self, job: &TrainingJob, worker: &str, lease_ms: i64) -> Result<bool, StoreError> {
        let _gate = self.gate().await;
        let r = sqlx::query(
            "UPDATE training_jobs SET lease_until_ms = $1 WHERE id = $2 AND claimed_by = $3 AND status = 'running'",
        )
        .bind(self.now_ms() + lease_ms)
        .bind(job.id)
        .bind(worker)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// Gives a running job back to the queue at once (its worker is stopping before it could
    /// train it); the try does not count.
    pub async fn release_job(&self, job: &TrainingJob, worker: &str) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        sqlx::query(
            "UPDATE training_jobs SET status = 'queued', claimed_by = NULL, lease_until_ms = NULL, \
             attempts = attempts - 1 WHERE id = $1 AND claimed_by = $2 AND status = 'running'",
        )
        .bind(job.id)
        .bind(worker)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Gives back every job still running under `worker`'s claim, its try not counted: what a
    /// stopping process does last for workers that did not end in time (a claim that committed
    /// as the process stopped would otherwise wait out its lease and count a second try).
    pub async fn release_jobs_of(&self, worker: &str) -> Result<u64, StoreError> {
        let _gate = self.gate().await;
        let r = sqlx::query(
            "UPDATE training_jobs SET status = 'queued', claimed_by = NULL, lease_until_ms = NULL, \
             attempts = attempts - 1 WHERE claimed_by = $1 AND status = 'running'",
        )
        .bind(worker)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }

    /// Stores a job's model and marks the job done, in one transaction.
    pub async fn finish_job(&self, job: &TrainingJob, model: &CalibratedFeature) -> Result<(), StoreError> {
        let model = crate::json_text(model, "a model")?;
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "INSERT INTO models (job_id, participant_id, round, n_answers, model, created_ms) VALUES ($1, $2, $3, $4, $5, $6) \
             ON CONFLICT (job_id) DO NOTHING",
        )
        .bind(job.id)
        .bind(job.participant)
        .bind(job.round.as_str())
        .bind(job.n_answers)
        .bind(&model)
        .bind(self.now_ms())
        .execute(&mut *tx)
        .await?;
        mark_done(&mut tx, job, self.now_ms()).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Records a failed try: the job is queued again for `retry_at_ms` (`Some`), or, after its
    /// last try (`None`), `failed` for good. The error is kept with the job either way.
    pub async fn fail_job(&self, job: &TrainingJob, error: &str, retry_at_ms: Option<i64>) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        let q = match retry_at_ms {
            Some(at) => sqlx::query(
                "UPDATE training_jobs SET status = 'queued', claimed_by = NULL, lease_until_ms = NULL, retry_at_ms = $1, \
                 error = $2 WHERE id = $3 AND status = 'running'",
            )
            .bind(at),
            None => sqlx::query(
                "UPDATE training_jobs SET status = 'failed', finished_ms = $1, lease_until_ms = NULL, error = $2 \
                 WHERE id = $3 AND status = 'running'",
            )
            .bind(self.now_ms()),
        };
        q.bind(error).bind(job.id).execute(&self.pool).await?;
        Ok(())
    }

    /// A participant's jobs.
    pub async fn jobs(&self, participant: ParticipantId) -> Result<Vec<TrainingJob>, StoreError> {
        let rows =
            sqlx::query(&format!("SELECT {JOB_COLUMNS} FROM training_jobs WHERE participant_id = $1 ORDER BY id"))
                .bind(participant)
                .fetch_all(&self.pool)
                .await?;
        Ok(rows.iter().map(job_from).collect::<Result<_, _>>()?)
    }

    /// A stored model, by participant, round and answer count.
    pub async fn model(
        &self,
        participant: ParticipantId,
        round: &RoundId,
        n_answers: i64,
    ) -> Result<Option<CalibratedFeature>, StoreError> {
        let row = sqlx::query("SELECT model FROM models WHERE participant_id = $1 AND round = $2 AND n_answers = $3")
            .bind(participant)
            .bind(round.as_str())
            .bind(n_answers)
            .fetch_optional(&self.pool)
            .await?;
        let Some(row) = row else { return Ok(None) };
        let text: String = row.try_get("model")?;
        let what =
            format_args!("participant row {participant}: the model of round `{round}` after {n_answers} answers");
        crate::json_of(&text, what).map(Some)
    }

    /// A participant's models: round, answer count and the model.
    pub async fn models(
        &self,
        participant: ParticipantId,
    ) -> Result<Vec<(RoundId, i64, CalibratedFeature)>, StoreError> {
        let rows = sqlx::query(
            "SELECT round, n_answers, model FROM models WHERE participant_id = $1 ORDER BY round, n_answers",
        )
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let round = crate::round_of(r, "round")?;
                let n_answers: i64 = r.try_get("n_answers")?;
                let text: String = r.try_get("model")?;
                let what = format_args!(
                    "participant row {participant}: the model of round `{round}` after {n_answers} answers"
                );
                Ok((round.clone(), n_answers, crate::json_of(&text, what)?))
            })
            .collect()
    }
}

/// Marks `job` done within `tx`, the transaction that stores what it made.
pub(crate) async fn mark_done(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    job: &TrainingJob,
    at_ms: i64,
) -> Result<(), StoreError> {
    sqlx::query(
        "UPDATE training_jobs SET status = 'done', finished_ms = $1, error = NULL, lease_until_ms = NULL WHERE id = $2",
    )
    .bind(at_ms)
    .bind(job.id)
    .execute(&mut **tx)
    .await?;
    Ok(())
}
