//! Researcher tokens: stored as hashes, with a label, an optional study scope and expiry, and
//! revocation.

use crate::{Store, StoreError, now_ms};
use sqlx::Row;
use sqlx::any::AnyRow;

/// A researcher token to store.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NewResearcherToken<'a> {
    /// The token's hash (the token itself is shown once and never stored).
    pub token_hash: &'a str,
    /// Who or where it is used.
    pub label: &'a str,
    /// The one study it reaches (by slug); `None`: every study.
    pub study: Option<&'a str>,
    /// When it stops working (ms since the epoch); `None`: never.
    pub expires_ms: Option<i64>,
}

/// A researcher token as stored: never the token, only what it may do.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ResearcherToken {
    /// Row id, what `revoke` takes.
    pub id: i64,
    /// Who or where it is used.
    pub label: String,
    /// The one study it reaches; `None`: every study.
    pub study: Option<String>,
    /// When it was made.
    pub created_ms: i64,
    /// When it stops working.
    pub expires_ms: Option<i64>,
    /// When it was revoked.
    pub revoked_ms: Option<i64>,
}

impl ResearcherToken {
    /// Why it does not work at `now_ms`, or `None` when it does.
    pub fn refusal_at(&self, now_ms: i64) -> Option<&'static str> {
        if self.revoked_ms.is_some() {
            Some("this researcher token was revoked")
        } else if self.expires_ms.is_some_and(|e| now_ms >= e) {
            Some("this researcher token has expired")
        } else {
            None
        }
    }

    /// Whether it reaches the study `slug`.
    pub fn reaches(&self, slug: &str) -> bool {
        self.study.as_deref().is_none_or(|s| s == slug)
    }
}

const RESEARCHER_TOKEN_COLUMNS: &str = "id, label, study_slug, created_ms, expires_ms, revoked_ms";

fn researcher_token_from(row: &AnyRow) -> Result<ResearcherToken, sqlx::Error> {
    Ok(ResearcherToken {
        id: row.try_get("id")?,
        label: row.try_get("label")?,
        study: row.try_get("study_slug")?,
        created_ms: row.try_get("created_ms")?,
        expires_ms: row.try_get("expires_ms")?,
        revoked_ms: row.try_get("revoked_ms")?,
    })
}

impl Store {
    /// Stores a researcher token's hash: reaching every study, never expiring.
    pub async fn add_researcher_token(&self, token_hash: &str, label: &str) -> Result<(), StoreError> {
        let new = NewResearcherToken { token_hash, label, study: None, expires_ms: None };
        self.create_researcher_token(&new).await.map(|_| ())
    }

    /// Stores a researcher token's hash with its scope and expiry.
    pub async fn create_researcher_token(&self, new: &NewResearcherToken<'_>) -> Result<ResearcherToken, StoreError> {
        let _gate = self.gate().await;
        let row = sqlx::query(&format!(
            "INSERT INTO researcher_tokens (token_hash, label, created_ms, study_slug, expires_ms) VALUES ($1, $2, $3, $4, $5) \
             RETURNING {RESEARCHER_TOKEN_COLUMNS}"
        ))
        .bind(new.token_hash)
        .bind(new.label)
        .bind(now_ms())
        .bind(new.study)
        .bind(new.expires_ms)
        .fetch_one(&self.pool)
        .await?;
        Ok(researcher_token_from(&row)?)
    }

    /// The researcher token with this hash, valid or not.
    pub async fn researcher_token(&self, token_hash: &str) -> Result<Option<ResearcherToken>, StoreError> {
        let row =
            sqlx::query(&format!("SELECT {RESEARCHER_TOKEN_COLUMNS} FROM researcher_tokens WHERE token_hash = $1"))
                .bind(token_hash)
                .fetch_optional(&self.pool)
                .await?;
        Ok(row.as_ref().map(researcher_token_from).transpose()?)
    }

    /// Every researcher token, oldest first.
    pub async fn researcher_tokens(&self) -> Result<Vec<ResearcherToken>, StoreError> {
        let rows = sqlx::query(&format!("SELECT {RESEARCHER_TOKEN_COLUMNS} FROM researcher_tokens ORDER BY id"))
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.iter().map(researcher_token_from).collect::<Result<_, _>>()?)
    }

    /// Revokes a token from now on; `false` when there is no token `id` or it was revoked before.
    pub async fn revoke_researcher_token(&self, id: i64) -> Result<bool, StoreError> {
        let _gate = self.gate().await;
        let r = sqlx::query("UPDATE researcher_tokens SET revoked_ms = $1 WHERE id = $2 AND revoked_ms IS NULL")
            .bind(now_ms())
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(r.rows_affected() == 1)
    }
}
