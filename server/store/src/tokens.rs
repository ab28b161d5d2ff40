//! Researcher tokens: stored as hashes, with a label, a role, an optional study scope and expiry,
//! and revocation.

use crate::audit::{Actor, AuditAction, append};
use crate::{Store, StoreError};
use sqlx::Row;
use sqlx::any::AnyRow;

/// What a researcher token may do. A lab gives each person the least they need: the research
/// assistant who watches progress gets a `viewer`, the statistician an `analyst`, the principal
/// investigator an `owner`. Ordered by what they may do (`Viewer < Analyst < Owner`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Progress, jobs, balance and quality: no answers, no models, no exports.
    Viewer,
    /// Everything a viewer sees, and answers, models, analyses and exports; external ids are
    /// replaced by a keyed pseudonym unless the token was made with them.
    Analyst,
    /// Everything, including the audit log, helping participants back in and (with attune's
    /// command line) making and revoking tokens.
    Owner,
}

/// A name that is not a role.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown role `{0}` (expected owner, analyst or viewer)")]
pub struct UnknownRole(pub String);

impl Role {
    /// Every role, least first.
    pub const ALL: [Role; 3] = [Role::Viewer, Role::Analyst, Role::Owner];

    /// The role's name, as stored and as the command line takes it.
    pub fn name(self) -> &'static str {
        match self {
            Role::Viewer => "viewer",
            Role::Analyst => "analyst",
            Role::Owner => "owner",
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Role {
    type Err = UnknownRole;
    fn from_str(s: &str) -> Result<Role, UnknownRole> {
        Role::ALL.into_iter().find(|r| r.name() == s).ok_or_else(|| UnknownRole(s.to_string()))
    }
}

/// Whose external ids a token sees: the real ones, a keyed pseudonym of each, or none.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ExternalIds {
    /// As the join link carried them (owners; analysts an owner allowed).
    Real,
    /// A keyed pseudonym of each, the same in every table and export of a study (analysts).
    Pseudonymised,
    /// Not at all (viewers).
    Hidden,
}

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
    /// What it may do.
    pub role: Role,
    /// For an analyst: sees real external ids rather than pseudonyms (owners always do, viewers
    /// never).
    pub external_ids: bool,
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
    /// What it may do.
    pub role: Role,
    /// Stored for analysts: real external ids rather than pseudonyms.
    pub external_ids: bool,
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

    /// The token in words for the audit log: `token 3 \`ra\` (viewer, study demo, until ...)`.
    pub fn described(&self) -> String {
        let ids = match (self.role, self.external_ids) {
            (Role::Analyst, true) => ", real external ids",
            _ => "",
        };
        let scope = self.study.as_deref().map_or("every study".to_string(), |s| format!("study {s}"));
        let until = self.expires_ms.map_or(String::new(), |e| format!(", expires at {e} ms"));
        format!("token {} `{}` ({}{ids}, {scope}{until})", self.id, self.label, self.role)
    }

    /// Which external ids it sees.
    pub fn sees_external_ids(&self) -> ExternalIds {
        match self.role {
            Role::Owner => ExternalIds::Real,
            Role::Analyst if self.external_ids => ExternalIds::Real,
            Role::Analyst => ExternalIds::Pseudonymised,
            Role::Viewer => ExternalIds::Hidden,
        }
    }

    /// Whether it reaches the study `slug`.
    pub fn reaches(&self, slug: &str) -> bool {
        self.study.as_deref().is_none_or(|s| s == slug)
    }
}

const RESEARCHER_TOKEN_COLUMNS: &str = "id, label, study_slug, created_ms, expires_ms, revoked_ms, role, external_ids";

fn researcher_token_from(row: &AnyRow) -> Result<ResearcherToken, sqlx::Error> {
    Ok(ResearcherToken {
        id: row.try_get("id")?,
        label: row.try_get("label")?,
        study: row.try_get("study_slug")?,
        created_ms: row.try_get("created_ms")?,
        expires_ms: row.try_get("expires_ms")?,
        revoked_ms: row.try_get("revoked_ms")?,
        role: row.try_get::<String, _>("role")?.parse().map_err(|e: UnknownRole| sqlx::Error::Decode(e.into()))?,
        external_ids: row.try_get::<i64, _>("external_ids")? != 0,
    })
}

impl Store {
    /// Stores an owner's token hash: reaching every study, never expiring.
    pub async fn add_researcher_token(&self, token_hash: &str, label: &str) -> Result<(), StoreError> {
        let new = NewResearcherToken {
            token_hash,
            label,
            study: None,
            expires_ms: None,
            role: Role::Owner,
            external_ids: false,
        };
        self.create_researcher_token(&new, &Actor::server()).await.map(|_| ())
    }

    /// Stores a researcher token's hash with its role, scope and expiry, and the audit log's line
    /// saying who made it (in one transaction: no token without its line).
    pub async fn create_researcher_token(
        &self,
        new: &NewResearcherToken<'_>,
        by: &Actor,
    ) -> Result<ResearcherToken, StoreError> {
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        let row = sqlx::query(&format!(
            "INSERT INTO researcher_tokens (token_hash, label, created_ms, study_slug, expires_ms, role, external_ids) \
             VALUES ($1, $2, $3, $4, $5, $6, $7) RETURNING {RESEARCHER_TOKEN_COLUMNS}"
        ))
        .bind(new.token_hash)
        .bind(new.label)
        .bind(self.now_ms())
        .bind(new.study)
        .bind(new.expires_ms)
        .bind(new.role.name())
        .bind(i64::from(new.external_ids))
        .fetch_one(&mut *tx)
        .await?;
        let token = researcher_token_from(&row)?;
        append(&mut *tx, self.now_ms(), by, token.study.as_deref(), AuditAction::TokenCreated, &token.described())
            .await?;
        tx.commit().await?;
        Ok(token)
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

    /// Revokes a token from now on, with the audit log's line; `false` (and no line) when there
    /// is no token `id` or it was revoked before.
    pub async fn revoke_researcher_token(&self, id: i64, by: &Actor) -> Result<bool, StoreError> {
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        let row = sqlx::query(&format!(
            "UPDATE researcher_tokens SET revoked_ms = $1 WHERE id = $2 AND revoked_ms IS NULL \
             RETURNING {RESEARCHER_TOKEN_COLUMNS}"
        ))
        .bind(self.now_ms())
        .bind(id)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else { return Ok(false) };
        let token = researcher_token_from(&row)?;
        append(&mut *tx, self.now_ms(), by, token.study.as_deref(), AuditAction::TokenRevoked, &token.described())
            .await?;
        tx.commit().await?;
        Ok(true)
    }
}
