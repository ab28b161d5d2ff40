//! Who is asking: extractors that authenticate a request before its handler runs, so a handler
//! that takes one cannot forget to check, and its signature says who may call it.

use crate::error::AppError;
use crate::{AppState, Session, bearer, hash_token};
use axum::extract::FromRequestParts;
use axum::http::request::Parts;

/// A participant's session, from the request's `Authorization: Bearer <session token>`.
pub struct ParticipantSession(pub Session);

impl FromRequestParts<AppState> for ParticipantSession {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, app: &AppState) -> Result<Self, AppError> {
        app.session(&parts.headers).await.map(ParticipantSession)
    }
}

/// A researcher, from the request's `Authorization: Bearer <researcher token>`: a token that is
/// known, not revoked and not expired. It may reach one study only ([`Researcher::may_open`]).
pub struct Researcher {
    /// The token's row id (streams are counted per token).
    pub token_id: i64,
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
}

impl FromRequestParts<AppState> for Researcher {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, app: &AppState) -> Result<Self, AppError> {
        let token = bearer(&parts.headers)?;
        researcher_of(app, &token).await
    }
}

/// A study a researcher may open: the request's researcher token (checked first, so a stranger
/// learns nothing of which studies exist) and the study the path's `{slug}` names, refused when
/// the token does not reach it. Every researcher route about one study takes this, so none can
/// forget the check.
pub struct ResearcherStudy {
    /// Who is asking.
    pub researcher: Researcher,
    /// The study's slug, as in the path.
    pub slug: String,
    /// The study.
    pub study: std::sync::Arc<crate::StudyRuntime>,
}

impl FromRequestParts<AppState> for ResearcherStudy {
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
        Ok(ResearcherStudy { researcher, slug, study })
    }
}

/// The researcher a token is, or why it is not one (401).
pub async fn researcher_of(app: &AppState, token: &str) -> Result<Researcher, AppError> {
    let Some(t) = app.store.researcher_token(&hash_token(token)).await? else {
        return Err(AppError::Unauthorized(
            "not a researcher token (create one with `attune researcher-token`)".into(),
        ));
    };
    if let Some(why) = t.refusal_at(attune_store::now_ms()) {
        return Err(AppError::Unauthorized(format!("{why} (`attune researcher-token list` shows the tokens)")));
    }
    Ok(Researcher { token_id: t.id, study: t.study })
}
