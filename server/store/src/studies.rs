//! Studies: the rows every participant belongs to, keyed by slug, with their protocol.

use crate::{Store, StoreError, now_ms};
use sqlx::Row;

impl Store {
    /// The study's row id, inserting it if new. A study stored with another protocol takes the
    /// new one while no one has joined it (a protocol edited before the study starts, or
    /// updated with attune); once someone has, it is a conflict: changing a protocol under
    /// participants would make their data mean something else.
    pub async fn ensure_study(&self, slug: &str, title: &str, seed: u64, protocol: &str) -> Result<i64, StoreError> {
        let _gate = self.gate().await;
        sqlx::query(
            "INSERT INTO studies (slug, title, seed, protocol, created_ms) VALUES ($1, $2, $3, $4, $5) \
             ON CONFLICT (slug) DO NOTHING",
        )
        .bind(slug)
        .bind(title)
        // Seeds are u64; stored as the same 64 bits in a signed column.
        .bind(seed as i64)
        .bind(protocol)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        let row =
            sqlx::query("SELECT id, protocol FROM studies WHERE slug = $1").bind(slug).fetch_one(&self.pool).await?;
        let stored: String = row.try_get("protocol")?;
        let id: i64 = row.try_get("id")?;
        if stored != protocol {
            let joined: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM participants WHERE study_id = $1")
                .bind(id)
                .fetch_one(&self.pool)
                .await?;
            if joined > 0 {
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
                .execute(&self.pool)
                .await?;
        }
        Ok(id)
    }

    /// The slugs of the studies this database holds.
    pub async fn study_slugs(&self) -> Result<Vec<String>, StoreError> {
        let rows = sqlx::query("SELECT slug FROM studies ORDER BY slug").fetch_all(&self.pool).await?;
        Ok(rows.iter().map(|r| r.try_get("slug")).collect::<Result<_, _>>()?)
    }
}
