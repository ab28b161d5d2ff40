//! Population priors: each trained once from earlier participants' answers to a round and kept
//! under its version, so that every warm-started model can name the prior it started from and
//! the researcher can see what the crowd taught (see migration 0012).

use crate::participants::StudyId;
use crate::{Store, StoreError};
use attune_learn::warm_start::{PopulationPrior, PriorKind};
use attune_study::protocol::RoundId;
use sqlx::Row;

/// A stored prior, without the model itself.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct PriorRecord {
    /// Its version (SHA-256, hex).
    pub version: String,
    /// The round.
    pub round: RoundId,
    /// The kind of start.
    pub kind: PriorKind,
    /// The participant numbers whose answers it pools.
    pub participants: Vec<String>,
    /// Their answers in all.
    pub answers: i64,
    /// When it was trained.
    pub created_ms: i64,
}

impl Store {
    /// Keeps a prior under its version; one already kept stays (the same version is the same
    /// prior, so two workers racing to train it store one). Returns false, storing nothing, when
    /// a participant it pools has been erased since it was trained: in one transaction that
    /// holds their rows, so an erasure either comes first (and this refuses) or waits for it
    /// (and deletes the prior with the rest).
    pub async fn save_prior(
        &self,
        study: StudyId,
        record: &PriorRecord,
        prior: &PopulationPrior,
    ) -> Result<bool, StoreError> {
        let prior_json = crate::json_text(prior, "a prior")?;
        let participants = serde_json::to_string(&record.participants)
            .map_err(|e| StoreError::Corrupt(format!("a prior's participants: {e}")))?;
        let numbers: Vec<i64> = record
            .participants
            .iter()
            .map(|n| n.parse::<i64>())
            .collect::<Result<_, _>>()
            .map_err(|e| StoreError::Corrupt(format!("a prior's participant number: {e}")))?;
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        let lock = if self.backend == crate::Backend::Postgres { " FOR SHARE" } else { "" };
        let mut present = 0;
        for number in &numbers {
            let row =
                sqlx::query(&format!("SELECT outcome FROM participants WHERE study_id = $1 AND number = $2{lock}"))
                    .bind(study)
                    .bind(number)
                    .fetch_optional(&mut *tx)
                    .await?;
            let outcome: Option<String> = match row {
                Some(r) => r.try_get("outcome")?,
                None => continue,
            };
            present += usize::from(outcome.as_deref() != Some("withdrawn"));
        }
        if present != numbers.len() {
            return Ok(false);
        }
        sqlx::query(
            "INSERT INTO population_priors (version, study_id, round, kind, participants, answers, prior, created_ms) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8) ON CONFLICT (version) DO NOTHING",
        )
        .bind(&record.version)
        .bind(study)
        .bind(record.round.as_str())
        .bind(record.kind.name())
        .bind(participants)
        .bind(record.answers)
        .bind(&prior_json)
        .bind(self.now_ms())
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(true)
    }

    /// The prior of `version`, if kept.
    pub async fn prior(&self, version: &str) -> Result<Option<PopulationPrior>, StoreError> {
        let row = sqlx::query("SELECT prior FROM population_priors WHERE version = $1")
            .bind(version)
            .fetch_optional(&self.pool)
            .await?;
        let Some(row) = row else { return Ok(None) };
        let text: String = row.try_get("prior")?;
        crate::json_of(&text, format_args!("prior {version}")).map(Some)
    }

    /// Every prior kept for a study, newest first.
    pub async fn priors(&self, study: StudyId) -> Result<Vec<PriorRecord>, StoreError> {
        let rows = sqlx::query(
            "SELECT version, round, kind, participants, answers, created_ms FROM population_priors \
             WHERE study_id = $1 ORDER BY created_ms DESC, version",
        )
        .bind(study)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let participants: String = r.try_get("participants")?;
                Ok(PriorRecord {
                    version: r.try_get("version")?,
                    round: crate::round_of(r, "round")?,
                    kind: {
                        let kind: String = r.try_get("kind")?;
                        PriorKind::from_name(&kind)
                            .ok_or_else(|| StoreError::Corrupt(format!("`{kind}` is not a kind of prior")))?
                    },
                    participants: serde_json::from_str(&participants)
                        .map_err(|e| StoreError::Corrupt(format!("a prior's participants: {e}")))?,
                    answers: r.try_get("answers")?,
                    created_ms: r.try_get("created_ms")?,
                })
            })
            .collect()
    }
}
