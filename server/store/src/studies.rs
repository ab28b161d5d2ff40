//! Studies: the rows every participant belongs to, keyed by slug, with their protocol.

use crate::audit::{Actor, AuditAction, append};
use crate::participants::StudyId;
use crate::{Store, StoreError};
use sqlx::Row;

impl Store {
    /// The study's row id, inserting it if new. A study stored with another protocol takes the
    /// new one while no one has joined it (a protocol edited before the study starts, or
    /// updated with attune); once a participant other than a pilot has, it is a conflict unless
    /// only who may enrol changed ([`attune_study::protocol::same_study`]: closing or resizing a
    /// study is fine): changing a protocol under participants would make their data mean
    /// something else. Registering and replacing are written to the audit log.
    pub async fn ensure_study(
        &self,
        slug: &str,
        title: &str,
        seed: u64,
        protocol: &str,
    ) -> Result<StudyId, StoreError> {
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        let inserted = sqlx::query(
            "INSERT INTO studies (slug, title, seed, protocol, created_ms) VALUES ($1, $2, $3, $4, $5) \
             ON CONFLICT (slug) DO NOTHING",
        )
        .bind(slug)
        .bind(title)
        // Seeds are u64; stored as the same 64 bits in a signed column.
        .bind(seed as i64)
        .bind(protocol)
        .bind(self.now_ms())
        .execute(&mut *tx)
        .await?
        .rows_affected()
            == 1;
        let row =
            sqlx::query("SELECT id, protocol FROM studies WHERE slug = $1").bind(slug).fetch_one(&mut *tx).await?;
        let stored: String = row.try_get("protocol")?;
        let id: StudyId = row.try_get("id")?;
        if stored != protocol {
            // Pilots collected no data anyone analyses: they never hold a protocol in place.
            let joined: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM participants WHERE study_id = $1 AND pilot = 0")
                .bind(id)
                .fetch_one(&mut *tx)
                .await?;
            if joined > 0 && !attune_study::protocol::same_study(&stored, protocol) {
                return Err(StoreError::Conflict(format!(
                    "study `{slug}` has {joined} participants under another version of its protocol: give the \
                     changed protocol a new slug, or serve the version they joined (protocol.toml in the study's \
                     bundle)"
                )));
            }
            sqlx::query("UPDATE studies SET title = $1, seed = $2, protocol = $3 WHERE id = $4")
                .bind(title)
                .bind(seed as i64)
                .bind(protocol)
                .bind(id)
                .execute(&mut *tx)
                .await?;
            let detail = if joined > 0 {
                format!(
                    "protocol replaced with {joined} participants: only who may enrol changed ({} bytes, was {} bytes)",
                    protocol.len(),
                    stored.len()
                )
            } else {
                format!("protocol replaced ({} bytes, was {} bytes)", protocol.len(), stored.len())
            };
            append(&mut *tx, self.now_ms(), &Actor::server(), Some(slug), AuditAction::StudyChanged, &detail).await?;
        } else if inserted {
            let detail = format!("protocol registered ({} bytes, seed {seed})", protocol.len());
            append(&mut *tx, self.now_ms(), &Actor::server(), Some(slug), AuditAction::StudyRegistered, &detail)
                .await?;
        }
        tx.commit().await?;
        Ok(id)
    }

    /// The key of the study's pseudonyms: the one stored, or `fresh` (stored now) when it has
    /// none yet. Made once per study, so an external id has one pseudonym in every export.
    pub async fn pseudonym_key(&self, study: StudyId, fresh: &str) -> Result<String, StoreError> {
        let _gate = self.gate().await;
        sqlx::query("UPDATE studies SET pseudonym_key = $1 WHERE id = $2 AND pseudonym_key IS NULL")
            .bind(fresh)
            .bind(study)
            .execute(&self.pool)
            .await?;
        let key: Option<String> = sqlx::query_scalar("SELECT pseudonym_key FROM studies WHERE id = $1")
            .bind(study)
            .fetch_one(&self.pool)
            .await?;
        key.ok_or_else(|| StoreError::Corrupt(format!("study {study} has no pseudonym key")))
    }

    /// The slugs of the studies this database holds.
    pub async fn study_slugs(&self) -> Result<Vec<String>, StoreError> {
        let rows = sqlx::query("SELECT slug FROM studies ORDER BY slug").fetch_all(&self.pool).await?;
        Ok(rows.iter().map(|r| r.try_get("slug")).collect::<Result<_, _>>()?)
    }

    /// The row id of the study `slug`, if this database holds it.
    pub async fn study_id(&self, slug: &str) -> Result<Option<StudyId>, StoreError> {
        let row = sqlx::query("SELECT id FROM studies WHERE slug = $1").bind(slug).fetch_optional(&self.pool).await?;
        Ok(row.map(|r| r.try_get("id")).transpose()?)
    }
}
