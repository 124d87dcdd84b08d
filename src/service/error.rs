//! The one error type of the HTTP API, mapped to status codes and a JSON body
//! `{"error": "<code>", "message": "<what to do>"}`. Internal errors are logged
//! here and answered with a generic message: database details never reach clients.
//! Each one gets a fresh request id that both the log line and the answer carry, so
//! "see the server log" leads to the line.

use axum::Json;
use axum::http::header::RETRY_AFTER;
use axum::http::{HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::separation::assignment::Conflict;
use crate::store::StoreError;

/// An error answer of the API.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// 401: no token, or a token we do not know.
    #[error("{0}")]
    Unauthorized(String),
    /// 403: a known token used for something it may not do.
    #[error("{0}")]
    Forbidden(String),
    /// 404: no such UAV or flight.
    #[error("{0}")]
    NotFound(String),
    /// 400: a request we cannot parse.
    #[error("{0}")]
    BadRequest(String),
    /// 413: a request body over the route's limit.
    #[error("{0}")]
    PayloadTooLarge(String),
    /// 415: a body without `Content-Type: application/json` where JSON is expected.
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// 429: too many failed authentication attempts from this address; retry after
    /// `retry_after_secs` (also sent as the `Retry-After` header).
    #[error("{message}")]
    TooManyRequests {
        /// What happened and what to do.
        message: String,
        /// Seconds until the address may try again.
        retry_after_secs: u64,
    },
    /// 409: the request conflicts with the current state (e.g. UAV already exists).
    #[error("{0}")]
    Conflict(String),
    /// 409: the trajectory loses separation with other UAVs' (the body lists them).
    #[error("{message}")]
    SeparationConflict {
        /// What happened and how to accept it anyway.
        message: String,
        /// Each conflicting UAV with the closest approach, in order of time.
        conflicts: Vec<Conflict>,
    },
    /// 422: a well-formed request that breaks a rule (e.g. a trajectory outside the
    /// geofence); the message says which.
    #[error("{0}")]
    Unprocessable(String),
    /// 503: the service is shutting down or a session has stopped.
    #[error("{0}")]
    Unavailable(String),
    /// 500: something failed inside; details are logged, not returned.
    #[error("internal error")]
    Internal(String),
}

/// The JSON body of every error answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ErrorBody {
    /// Machine-readable code: `unauthorized`, `forbidden`, `not_found`, `bad_request`,
    /// `payload_too_large`, `unsupported_media_type`, `too_many_requests`, `conflict`,
    /// `separation_conflict`, `unprocessable`, `unavailable`, `internal`.
    pub error: String,
    /// What went wrong, for a human.
    pub message: String,
    /// For `internal`: the id the server log's line about this failure carries.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
    /// For `separation_conflict`: the UAVs the trajectory loses separation with.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(schema_with = super::schema::conflicts)]
    pub conflicts: Vec<Conflict>,
}

/// A fresh id for one failed request: 16 random hex digits.
fn new_request_id() -> String {
    let mut bytes = [0u8; 8];
    rand::fill(&mut bytes);
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

impl ApiError {
    /// The status code and machine-readable code.
    pub fn status(&self) -> (StatusCode, &'static str) {
        match self {
            ApiError::Unauthorized(_) => (StatusCode::UNAUTHORIZED, "unauthorized"),
            ApiError::Forbidden(_) => (StatusCode::FORBIDDEN, "forbidden"),
            ApiError::NotFound(_) => (StatusCode::NOT_FOUND, "not_found"),
            ApiError::BadRequest(_) => (StatusCode::BAD_REQUEST, "bad_request"),
            ApiError::PayloadTooLarge(_) => (StatusCode::PAYLOAD_TOO_LARGE, "payload_too_large"),
            ApiError::UnsupportedMediaType(_) => {
                (StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type")
            }
            ApiError::TooManyRequests { .. } => {
                (StatusCode::TOO_MANY_REQUESTS, "too_many_requests")
            }
            ApiError::Conflict(_) => (StatusCode::CONFLICT, "conflict"),
            ApiError::SeparationConflict { .. } => (StatusCode::CONFLICT, "separation_conflict"),
            ApiError::Unprocessable(_) => (StatusCode::UNPROCESSABLE_ENTITY, "unprocessable"),
            ApiError::Unavailable(_) => (StatusCode::SERVICE_UNAVAILABLE, "unavailable"),
            ApiError::Internal(_) => (StatusCode::INTERNAL_SERVER_ERROR, "internal"),
        }
    }

    /// An extractor's rejection (path, query, body) as the error of the same status,
    /// so every refusal is answered with the JSON error body.
    pub fn from_rejection(status: StatusCode, text: String) -> Self {
        match status {
            StatusCode::PAYLOAD_TOO_LARGE => ApiError::PayloadTooLarge(text),
            StatusCode::UNSUPPORTED_MEDIA_TYPE => ApiError::UnsupportedMediaType(text),
            StatusCode::UNPROCESSABLE_ENTITY => ApiError::Unprocessable(text),
            StatusCode::NOT_FOUND => ApiError::NotFound(text),
            s if s.is_server_error() => ApiError::Internal(text),
            _ => ApiError::BadRequest(text),
        }
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        ApiError::Internal(e.to_string())
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, code) = self.status();
        let (message, request_id) = match &self {
            ApiError::Internal(detail) => {
                let request_id = new_request_id();
                tracing::error!(%request_id, %detail, "internal error answering a request");
                (
                    format!("internal error; see the server log (request id {request_id})"),
                    Some(request_id),
                )
            }
            other => (other.to_string(), None),
        };
        let conflicts = match &self {
            ApiError::SeparationConflict { conflicts, .. } => conflicts.clone(),
            _ => Vec::new(),
        };
        let body = ErrorBody {
            error: code.to_owned(),
            message,
            request_id,
            conflicts,
        };
        let mut response = (status, Json(body)).into_response();
        if let ApiError::TooManyRequests {
            retry_after_secs, ..
        } = self
        {
            response
                .headers_mut()
                .insert(RETRY_AFTER, HeaderValue::from(retry_after_secs));
        }
        response
    }
}
