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

/// A researcher, from the request's `Authorization: Bearer <researcher token>`.
pub struct Researcher;

impl FromRequestParts<AppState> for Researcher {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, app: &AppState) -> Result<Self, AppError> {
        let token = bearer(&parts.headers)?;
        if app.store.researcher_token_exists(&hash_token(&token)).await? {
            Ok(Researcher)
        } else {
            Err(AppError::Unauthorized("not a researcher token (create one with `attune researcher-token`)".into()))
        }
    }
}
