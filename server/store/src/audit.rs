//! The audit log: who exported, erased, made or revoked what, when, and from where. attune only
//! appends to it (the database's triggers refuse changes and deletions, whoever asks), so an
//! ethics board can ask "who took the data with the Prolific ids, and when" and get an answer
//! nobody could have tidied up.

use crate::{Store, StoreError};
use sqlx::Row;
use sqlx::any::AnyRow;

/// What was done. Each is one kind of act an ethics board asks about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum AuditAction {
    /// A table or the bundle left the server (the detail names the file and the external ids in it).
    Export,
    /// A researcher token was made (the detail gives its id, label, role and scope).
    TokenCreated,
    /// A researcher token was revoked.
    TokenRevoked,
    /// A study's protocol was registered for the first time.
    StudyRegistered,
    /// A study's protocol was replaced (possible only before anyone joined).
    StudyChanged,
    /// A participant who lost or locked their resume code was given a new one.
    ResumeCodeReset,
    /// A participant's data was erased (they withdrew, or a researcher erased it on request);
    /// the detail names their number, never an id.
    ParticipantErased,
    /// A pilot session was opened (a session token minted for a researcher to walk the study);
    /// the detail names the pilot's number.
    PilotOpened,
}

/// A name that is not an audit action.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown audit action `{0}`")]
pub struct UnknownAuditAction(pub String);

impl AuditAction {
    /// Every action.
    pub const ALL: [AuditAction; 8] = [
        AuditAction::Export,
        AuditAction::TokenCreated,
        AuditAction::TokenRevoked,
        AuditAction::StudyRegistered,
        AuditAction::StudyChanged,
        AuditAction::ResumeCodeReset,
        AuditAction::ParticipantErased,
        AuditAction::PilotOpened,
    ];

    /// Its name, as stored and exported.
    pub fn name(self) -> &'static str {
        match self {
            AuditAction::Export => "export",
            AuditAction::TokenCreated => "token_created",
            AuditAction::TokenRevoked => "token_revoked",
            AuditAction::StudyRegistered => "study_registered",
            AuditAction::StudyChanged => "study_changed",
            AuditAction::ResumeCodeReset => "resume_code_reset",
            AuditAction::ParticipantErased => "participant_erased",
            AuditAction::PilotOpened => "pilot_opened",
        }
    }
}

impl std::str::FromStr for AuditAction {
    type Err = UnknownAuditAction;
    fn from_str(s: &str) -> Result<AuditAction, UnknownAuditAction> {
        AuditAction::ALL.into_iter().find(|a| a.name() == s).ok_or_else(|| UnknownAuditAction(s.to_string()))
    }
}

/// Who did it, as the log records them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Actor {
    /// The researcher token used; `None` for the command line or the server itself.
    pub token_id: Option<i64>,
    /// The token's label, or who ran the command line, or `server`.
    pub who: String,
    /// The address the request came from; `None` on this machine's command line.
    pub address: Option<String>,
}

impl Actor {
    /// A researcher token, from the address a request came from.
    pub fn token(id: i64, label: &str, address: impl ToString) -> Actor {
        Actor { token_id: Some(id), who: label.to_string(), address: Some(address.to_string()) }
    }

    /// attune's command line, run by the operating system's user `user`.
    pub fn command_line(user: &str) -> Actor {
        Actor { token_id: None, who: format!("command line ({user})"), address: None }
    }

    /// A participant acting on their own data (withdrawing), named by their number only.
    pub fn participant(number: i64) -> Actor {
        Actor { token_id: None, who: format!("participant {number}"), address: None }
    }

    /// The server itself (loading its protocols at start).
    pub fn server() -> Actor {
        Actor { token_id: None, who: "server".to_string(), address: None }
    }
}

/// One line of the audit log.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct AuditEntry {
    /// In the order written.
    pub id: i64,
    /// When (ms since the epoch).
    pub at_ms: i64,
    /// The study it concerns; `None`: every study (a token that reaches them all).
    pub study: Option<String>,
    /// The researcher token used, if one was.
    pub token_id: Option<i64>,
    /// The token's label, `command line (USER)` or `server`.
    pub who: String,
    /// What was done.
    pub action: AuditAction,
    /// What it was done to, in words (a file, a token, a participant's number).
    pub detail: String,
    /// From which address; `None` on the server's own machine.
    pub address: Option<String>,
}

const AUDIT_COLUMNS: &str = "id, at_ms, study_slug, token_id, who, action, detail, address";

fn audit_entry_from(row: &AnyRow) -> Result<AuditEntry, sqlx::Error> {
    Ok(AuditEntry {
        id: row.try_get("id")?,
        at_ms: row.try_get("at_ms")?,
        study: row.try_get("study_slug")?,
        token_id: row.try_get("token_id")?,
        who: row.try_get("who")?,
        action: row
            .try_get::<String, _>("action")?
            .parse()
            .map_err(|e: UnknownAuditAction| sqlx::Error::Decode(Box::new(e)))?,
        detail: row.try_get("detail")?,
        address: row.try_get("address")?,
    })
}

/// Appends one line, on the connection or transaction `on`: a change and its line are written
/// together or not at all.
pub(crate) async fn append<'c, E>(
    on: E,
    at_ms: i64,
    by: &Actor,
    study: Option<&str>,
    action: AuditAction,
    detail: &str,
) -> Result<(), sqlx::Error>
where
    E: sqlx::Executor<'c, Database = sqlx::Any>,
{
    sqlx::query(
        "INSERT INTO audit_log (at_ms, study_slug, token_id, who, action, detail, address) \
         VALUES ($1, $2, $3, $4, $5, $6, $7)",
    )
    .bind(at_ms)
    .bind(study)
    .bind(by.token_id)
    .bind(&by.who)
    .bind(action.name())
    .bind(detail)
    .bind(by.address.as_deref())
    .execute(on)
    .await?;
    Ok(())
}

impl Store {
    /// Appends a line to the audit log.
    pub async fn audit(
        &self,
        by: &Actor,
        study: Option<&str>,
        action: AuditAction,
        detail: &str,
    ) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        Ok(append(&self.pool, self.now_ms(), by, study, action, detail).await?)
    }

    /// The audit log of the study `slug`, oldest first: its own lines and those of every-study
    /// tokens (made or revoked), which reach it too.
    pub async fn audit_log(&self, slug: &str) -> Result<Vec<AuditEntry>, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT {AUDIT_COLUMNS} FROM audit_log WHERE study_slug = $1 OR study_slug IS NULL ORDER BY id"
        ))
        .bind(slug)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.iter().map(audit_entry_from).collect::<Result<_, _>>()?)
    }
}
