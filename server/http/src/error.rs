//! Every failure of a route becomes a status and a JSON body naming the problem; internals are
//! logged, never sent.

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};

/// A route's failure.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The request is malformed or its values are invalid (400).
    #[error("{0}")]
    BadRequest(String),
    /// No or an unknown session / researcher token (401).
    #[error("{0}")]
    Unauthorized(String),
    /// The researcher token does not reach this study (403).
    #[error("{0}")]
    Forbidden(String),
    /// The researcher token's role may not do this (403); the message names the role it takes.
    #[error("{0}")]
    InsufficientRole(String),
    /// The study enrols no one new: it has its participants (403).
    #[error("{0}")]
    StudyFull(String),
    /// The study enrols no one new: the researcher closed it (403).
    #[error("{0}")]
    StudyClosed(String),
    /// The study does not accept the participant's kind of device (403); the message says which
    /// devices it accepts.
    #[error("{0}")]
    DeviceNotAccepted(String),
    /// A join whose external id names a participant, without their resume code (409).
    #[error("{0}")]
    ResumeCodeNeeded(String),
    /// A join with a resume code that is not the participant's (409).
    #[error("{0}")]
    WrongResumeCode(String),
    /// The join link lacks the id the protocol requires, or it has another shape (403).
    #[error("{0}")]
    ExternalIdNeeded(String),
    /// A join, with the participant's resume code, for a participant who has finished (409).
    #[error("{0}")]
    AlreadyFinished(String),
    /// The participant's part in the study has ended (completed, declined, timed out, ...):
    /// nothing more is taken from them (409); `GET /api/session/step` shows their end page.
    #[error("{0}")]
    StudyEnded(String),
    /// A body that is not of the one content type the route takes (415).
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// The named thing does not exist (404).
    #[error("{0}")]
    NotFound(String),
    /// The route does not take the request's method (405).
    #[error("{0}")]
    MethodNotAllowed(String),
    /// The request does not fit the participant's current step, or contradicts a stored record
    /// (409).
    #[error("{0}")]
    Conflict(String),
    /// The body could not be read as the route's JSON: too large (413), not JSON (400), the
    /// wrong shape or values (422), not declared as JSON (415). The status is the extractor's.
    #[error("{1}")]
    Rejected(StatusCode, String),
    /// The client is over a limit (429); waiting `retry_after_s` helps.
    #[error("{message}")]
    TooManyRequests {
        /// Which limit, in words.
        message: String,
        /// Seconds to wait (sent as `Retry-After`).
        retry_after_s: u64,
    },
    /// The request took longer than the server gives one (408).
    #[error("{0}")]
    TimedOut(String),
    /// The server is at capacity for now (503): its write queue or its streams are full.
    #[error("{message}")]
    Busy {
        /// What is full, in words.
        message: String,
        /// Seconds to wait (sent as `Retry-After`).
        retry_after_s: u64,
    },
    /// Something failed inside (500); the message is logged, not returned.
    #[error("internal error: {0}")]
    Internal(String),
}

impl From<attune_store::StoreError> for AppError {
    fn from(e: attune_store::StoreError) -> Self {
        match e {
            attune_store::StoreError::Conflict(m) => AppError::Conflict(m),
            attune_store::StoreError::Busy(m) => AppError::Busy { message: m, retry_after_s: 1 },
            attune_store::StoreError::Ended => AppError::StudyEnded(
                "your part in this study has ended, so nothing more is recorded; GET /api/session/step shows the end page"
                    .into(),
            ),
            other => AppError::Internal(other.to_string()),
        }
    }
}

impl From<attune_service::ServiceError> for AppError {
    fn from(e: attune_service::ServiceError) -> Self {
        use attune_service::ServiceError;
        match e {
            ServiceError::Store(e) => e.into(),
            ServiceError::NotReady(m) => AppError::Conflict(m),
            ServiceError::Unreadable(m) | ServiceError::Failed(m) => AppError::Internal(m),
        }
    }
}

impl From<attune_service::joins::RateReached> for AppError {
    fn from(e: attune_service::joins::RateReached) -> Self {
        AppError::TooManyRequests { message: e.to_string(), retry_after_s: e.retry_after_s }
    }
}

impl AppError {
    /// What the client is told: the problem, or for internal failures a generic line (the
    /// details are logged here). For messages that do not go through a response (the render
    /// stream, Server-Sent Events).
    pub fn public_message(&self) -> String {
        match self {
            AppError::Internal(m) => {
                tracing::error!(error = %m, "internal error");
                "the server failed; the problem was logged".to_string()
            }
            other => other.to_string(),
        }
    }
}

/// What kind of failure a response reports, by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// 400: malformed or invalid values.
    BadRequest,
    /// 401: no or an unknown token.
    Unauthorized,
    /// 403: the researcher token does not reach this study.
    Forbidden,
    /// 403: the researcher token's role may not do this (a viewer reading answers, an analyst
    /// reading the audit log).
    InsufficientRole,
    /// 403: the study has all the participants it enrols.
    StudyFull,
    /// 403: the study is closed to new participants.
    StudyClosed,
    /// 403: the study does not accept this kind of device.
    DeviceNotAccepted,
    /// The join's external id has joined before: it needs that participant's resume code.
    ResumeCodeNeeded,
    /// The resume code given does not resume anyone (wrong, locked, or an id that never took part).
    WrongResumeCode,
    /// 403: the join link lacks the participant id the study requires, or it has another shape.
    ExternalIdNeeded,
    /// The participant has finished the study.
    AlreadyFinished,
    /// 409: the participant's part in the study has ended; nothing more is recorded for them.
    StudyEnded,
    /// The request's body is not `application/json`.
    UnsupportedMediaType,
    /// 404: no such thing.
    NotFound,
    /// 405: the route does not take this method.
    MethodNotAllowed,
    /// 409: not the current step, or contradicts a stored record.
    Conflict,
    /// 4xx: the path, query or body could not be read as the route's.
    InvalidBody,
    /// 408: the request took too long to arrive or to be answered.
    TimedOut,
    /// 429: over a limit (joins per minute, streams per session); see `Retry-After`.
    TooManyRequests,
    /// 503: the server is at capacity for now; see `Retry-After`.
    Busy,
    /// 500: the server failed (the details are in its log).
    Internal,
}

/// The body of every error response.
#[derive(Debug, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// The kind of failure.
    pub error: ErrorCode,
    /// The problem in words, naming the field or value at fault.
    pub message: String,
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let (status, error) = match &self {
            AppError::BadRequest(_) => (StatusCode::BAD_REQUEST, ErrorCode::BadRequest),
            AppError::Unauthorized(_) => (StatusCode::UNAUTHORIZED, ErrorCode::Unauthorized),
            AppError::Forbidden(_) => (StatusCode::FORBIDDEN, ErrorCode::Forbidden),
            AppError::InsufficientRole(_) => (StatusCode::FORBIDDEN, ErrorCode::InsufficientRole),
            AppError::StudyFull(_) => (StatusCode::FORBIDDEN, ErrorCode::StudyFull),
            AppError::StudyClosed(_) => (StatusCode::FORBIDDEN, ErrorCode::StudyClosed),
            AppError::DeviceNotAccepted(_) => (StatusCode::FORBIDDEN, ErrorCode::DeviceNotAccepted),
            AppError::ResumeCodeNeeded(_) => (StatusCode::CONFLICT, ErrorCode::ResumeCodeNeeded),
            AppError::WrongResumeCode(_) => (StatusCode::CONFLICT, ErrorCode::WrongResumeCode),
            AppError::ExternalIdNeeded(_) => (StatusCode::FORBIDDEN, ErrorCode::ExternalIdNeeded),
            AppError::AlreadyFinished(_) => (StatusCode::CONFLICT, ErrorCode::AlreadyFinished),
            AppError::StudyEnded(_) => (StatusCode::CONFLICT, ErrorCode::StudyEnded),
            AppError::UnsupportedMediaType(_) => (StatusCode::UNSUPPORTED_MEDIA_TYPE, ErrorCode::UnsupportedMediaType),
            AppError::NotFound(_) => (StatusCode::NOT_FOUND, ErrorCode::NotFound),
            AppError::MethodNotAllowed(_) => (StatusCode::METHOD_NOT_ALLOWED, ErrorCode::MethodNotAllowed),
            AppError::Conflict(_) => (StatusCode::CONFLICT, ErrorCode::Conflict),
            AppError::Rejected(status, _) => (*status, ErrorCode::InvalidBody),
            AppError::TooManyRequests { .. } => (StatusCode::TOO_MANY_REQUESTS, ErrorCode::TooManyRequests),
            AppError::TimedOut(_) => (StatusCode::REQUEST_TIMEOUT, ErrorCode::TimedOut),
            AppError::Busy { .. } => (StatusCode::SERVICE_UNAVAILABLE, ErrorCode::Busy),
            AppError::Internal(_) => (StatusCode::INTERNAL_SERVER_ERROR, ErrorCode::Internal),
        };
        let retry_after = match &self {
            AppError::TooManyRequests { retry_after_s, .. } | AppError::Busy { retry_after_s, .. } => {
                Some(*retry_after_s)
            }
            _ => None,
        };
        let mut res = (status, Json(ErrorBody { error, message: self.public_message() })).into_response();
        if let Some(s) = retry_after {
            res.headers_mut().insert(axum::http::header::RETRY_AFTER, axum::http::HeaderValue::from(s));
        }
        res
    }
}
