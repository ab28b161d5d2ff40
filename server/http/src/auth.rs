//! Who is asking: extractors that authenticate a request before its handler runs, so a handler
//! that takes one cannot forget to check, and its signature says who may call it.

use crate::error::AppError;
use crate::{AppState, Session, bearer, hash_token};
use attune_store::{Actor, ExternalIds, Role};
use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use std::marker::PhantomData;

/// A participant's session, from the request's `Authorization: Bearer <session token>`.
pub struct ParticipantSession(pub Session);

impl FromRequestParts<AppState> for ParticipantSession {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, app: &AppState) -> Result<Self, AppError> {
        app.session(&parts.headers).await.map(ParticipantSession)
    }
}

/// A researcher, from the request's `Authorization: Bearer <researcher token>`: a token that is
/// known, not revoked and not expired. It may reach one study only ([`Researcher::may_open`]), and
/// its role bounds what it may do there ([`ResearcherStudy`]'s clearance).
pub struct Researcher {
    /// The token's row id (streams are counted per token; the audit log names it).
    pub token_id: i64,
    /// The token's label, for the audit log.
    pub label: String,
    /// What the token may do.
    pub role: Role,
    /// Which external ids it sees.
    pub external_ids: ExternalIds,
    /// The one study the token reaches; `None`: every study.
    pub study: Option<String>,
}

impl Researcher {
    /// Refuses a study the token does not reach (403, naming the one it does).
    pub fn may_open(&self, slug: &str) -> Result<(), AppError> {
        match &self.study {
            Some(only) if only != slug => {
                Err(AppError::Forbidden(format!("this researcher token reaches study `{only}` only, not `{slug}`")))
            }
            _ => Ok(()),
        }
    }

    /// Refuses what the token's role may not do (403 `insufficient_role`, naming the role it takes).
    pub fn may<C: Clearance>(&self) -> Result<(), AppError> {
        if self.role >= C::LEAST {
            return Ok(());
        }
        let takes = match C::LEAST {
            Role::Owner => "an `owner` token",
            _ => "an `analyst` or `owner` token",
        };
        Err(AppError::InsufficientRole(format!(
            "this researcher token is a `{}`, which may not {}: that takes {takes}",
            self.role,
            C::WHAT
        )))
    }

    /// An id of `kind` as this token may see it: as given, as the study's pseudonym, or not at all.
    pub fn external_id(
        &self,
        study: &crate::StudyRuntime,
        kind: attune_service::pseudonym::IdKind,
        id: Option<&str>,
    ) -> Option<String> {
        attune_service::export::shown_id(study, self.external_ids, kind, id)
    }

    /// Who this is, for the audit log, from the request's address.
    pub fn actor(&self, from: &crate::limits::ClientAddress) -> Actor {
        Actor::token(self.token_id, &self.label, from.0)
    }
}

/// What a researcher route lets a token do, by the least role it takes. A route says which in its
/// extractor's type (`ResearcherStudy<Read>`), so its signature shows who may call it.
pub trait Clearance {
    /// The least role that may.
    const LEAST: Role;
    /// What it is, in words after "may not".
    const WHAT: &'static str;
}

/// Watching a study: progress, jobs, balance, quality. Every role.
pub struct Watch;
impl Clearance for Watch {
    const LEAST: Role = Role::Viewer;
    const WHAT: &'static str = "watch this study";
}

/// Reading what participants gave: answers, models, analyses, plots, response times, exports.
/// Analysts and owners.
pub struct Read;
impl Clearance for Read {
    const LEAST: Role = Role::Analyst;
    const WHAT: &'static str = "read answers, models, analyses or exports";
}

/// Running the study: its audit log, helping participants back in. Owners.
pub struct Own;
impl Clearance for Own {
    const LEAST: Role = Role::Owner;
    const WHAT: &'static str = "read the audit log or change participants' records";
}

impl FromRequestParts<AppState> for Researcher {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, app: &AppState) -> Result<Self, AppError> {
        let token = bearer(&parts.headers)?;
        researcher_of(app, &token).await
    }
}

/// A study a researcher may open with clearance `C`: the request's researcher token (checked
/// first, so a stranger learns nothing of which studies exist), the study the path's `{slug}`
/// names, refused when the token does not reach it, and the token's role, refused when it is below
/// `C`'s. Every researcher route about one study takes this, so none can forget either check.
pub struct ResearcherStudy<C: Clearance = Watch> {
    /// Who is asking.
    pub researcher: Researcher,
    /// The study's slug, as in the path.
    pub slug: String,
    /// The study.
    pub study: std::sync::Arc<crate::StudyRuntime>,
    /// The clearance checked.
    pub clearance: PhantomData<C>,
}

impl<C: Clearance> FromRequestParts<AppState> for ResearcherStudy<C> {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, app: &AppState) -> Result<Self, AppError> {
        /// The one path parameter this extractor reads; a route's others are its handler's.
        #[derive(serde::Deserialize)]
        struct Slug {
            slug: String,
        }
        let researcher = Researcher::from_request_parts(parts, app).await?;
        let crate::extract::Path(Slug { slug }) = crate::extract::Path::from_request_parts(parts, app).await?;
        researcher.may_open(&slug)?;
        let study =
            app.studies.get(slug.as_str()).cloned().ok_or_else(|| AppError::NotFound(format!("no study `{slug}`")))?;
        researcher.may::<C>()?;
        Ok(ResearcherStudy { researcher, slug, study, clearance: PhantomData })
    }
}

/// The researcher a token is, or why it is not one (401).
pub async fn researcher_of(app: &AppState, token: &str) -> Result<Researcher, AppError> {
    let Some(t) = app.store.researcher_token(&hash_token(token)).await? else {
        return Err(AppError::Unauthorized(
            "not a researcher token (create one with `attune researcher-token`)".into(),
        ));
    };
    if let Some(why) = t.refusal_at(app.store.now_ms()) {
        return Err(AppError::Unauthorized(format!("{why} (`attune researcher-token list` shows the tokens)")));
    }
    Ok(Researcher { token_id: t.id, external_ids: t.sees_external_ids(), role: t.role, label: t.label, study: t.study })
}
