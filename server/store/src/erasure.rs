//! Erasing a participant: when they withdraw, or when a researcher erases them on request (an
//! ethics board and the GDPR require both). Every row that holds their data goes; a tombstone
//! stays (number, condition, outcome and its time, no id) so that participant numbers, counts and
//! counterbalancing stay right.
//!
//! On SQLite a deleted row's bytes would stay in the file's free space and in the write-ahead log
//! until overwritten: every connection runs with `secure_delete` (deleted content is overwritten
//! with zeros) and an erasure ends with a checkpoint that empties the log.

use crate::participants::Participant;
use crate::{Actor, AuditAction, Backend, Store, StoreError};
use attune_study::outcome::Outcome;
use sqlx::Row;

/// The tables that hold a participant's data, in the order they are emptied (models and rewards
/// refer to training jobs).
pub const PARTICIPANT_TABLES: [&str; 7] =
    ["models", "rewards", "training_jobs", "answers", "step_completions", "queries_served", "query_choices"];

/// What an erasure did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Erased {
    /// The participant's number (what the tombstone keeps).
    pub number: i64,
    /// Rows deleted, over every table.
    pub rows: u64,
    /// On SQLite, whether the write-ahead log was emptied (false when a reader held it open
    /// through every try: its copies go at the next checkpoint). Always true on PostgreSQL.
    pub log_emptied: bool,
}

impl Store {
    /// Erases `participant` of study `study_slug`: their answers, steps and written texts,
    /// serving times, query choices, training jobs and models are deleted, and what is left of
    /// them is a tombstone: their number, condition, [`Outcome::Withdrawn`] and the day (a
    /// participant who had ended otherwise is withdrawn now). Their ids, device, screen, codes,
    /// keys, token and exact times go: the code their end page showed is not kept either. One transaction with the audit
    /// log's line; from its first statement on, the database refuses new rows for them
    /// ([`StoreError::Ended`]), so nothing written concurrently survives it.
    pub async fn erase_participant(
        &self,
        study_slug: &str,
        participant: &Participant,
        by: &Actor,
    ) -> Result<Erased, StoreError> {
        // The gate is held through the checkpoint too: a transaction of this process that read and
        // then wants to write while a checkpoint waits for readers would be refused at once
        // (SQLite's SQLITE_BUSY, which it does not wait out, to avoid a deadlock).
        let _gate = self.gate().await;
        let erased = {
            let mut tx = self.pool.begin().await?;
            // First: the ending, which the triggers read (and on PostgreSQL the row lock that
            // makes a concurrent insert wait for this transaction and then be refused).
            // The tombstone keeps the number, condition, outcome and the day; codes, keys and
            // exact times go (the token's column must stay unique and holds a value no token
            // hashes to).
            let day = self.now_ms() - self.now_ms().rem_euclid(86_400_000);
            sqlx::query(
                "UPDATE participants SET outcome = 'withdrawn', outcome_ms = $1, outcome_code = NULL, finished_ms = NULL, \
                 joined_ms = $1, started_ms = NULL, last_active_ms = NULL, earlier_completed = NULL, \
                 token_hash = $2, join_key = NULL, completion_code = '', \
                 external_id = NULL, external_key = NULL, device = NULL, screen = NULL, recruiter_study = NULL, \
                 recruiter_session = NULL, resume_code = NULL, resume_nonce = NULL, legacy_resume_hash = NULL, \
                 resume_failures = 0 WHERE id = $3",
            )
            .bind(day)
            .bind(format!("erased-{}", participant.id))
            .bind(participant.id)
            .execute(&mut *tx)
            .await?;
            let mut rows = 0;
            for table in PARTICIPANT_TABLES {
                rows += sqlx::query(&format!("DELETE FROM {table} WHERE participant_id = $1"))
                    .bind(participant.id)
                    .execute(&mut *tx)
                    .await?
                    .rows_affected();
            }
            // Every population prior that pools their answers goes too (the models others
            // started from one keep only its version, which names no one).
            let pooled = format!("%\"{}\"%", participant.number);
            rows += sqlx::query("DELETE FROM population_priors WHERE study_id = $1 AND participants LIKE $2")
                .bind(participant.study)
                .bind(pooled)
                .execute(&mut *tx)
                .await?
                .rows_affected();
            let detail = format!("participant {}: erased, {rows} rows ({})", participant.number, Outcome::Withdrawn);
            crate::audit::append(
                &mut *tx,
                self.now_ms(),
                by,
                Some(study_slug),
                AuditAction::ParticipantErased,
                &detail,
            )
            .await?;
            tx.commit().await?;
            Erased { number: participant.number, rows, log_emptied: true }
        };
        let log_emptied = match self.backend {
            Backend::Sqlite => self.empty_write_ahead_log().await?,
            Backend::Postgres => true,
        };
        Ok(Erased { log_emptied, ..erased })
    }

    /// Copies the write-ahead log into the database and truncates it, so that the pages it held
    /// (the erased rows among them) leave it; tries a few times while readers finish.
    async fn empty_write_ahead_log(&self) -> Result<bool, StoreError> {
        for _ in 0..20 {
            let row = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").fetch_one(&self.pool).await?;
            let busy: i64 = row.try_get(0)?;
            if busy == 0 {
                return Ok(true);
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        Ok(false)
    }
}
