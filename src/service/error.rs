//! The one error type of the HTTP API, mapped to status codes and a JSON body
//! `{"error": "<code>", "message": "<what to do>"}`. Internal errors are logged
//! here and answered with a generic message: database details never reach clients.
//! Each one gets a fresh request id that both the log line and the answer carry, so
//! "see the server log" leads to the line.

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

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
    /// 409: the request conflicts with the current state (e.g. UAV already exists).
    #[error("{0}")]
    Conflict(String),
    /// 422: a well-formed request that breaks a rule (e.g. a trajectory outside the
    /// geofence); the message says which.
    #[error("{0}")]
    Unprocessable(String),
    /// 413: a request body over the endpoint's documented size limit.
    #[error("{0}")]
    PayloadTooLarge(String),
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
    /// `conflict`, `unprocessable`, `payload_too_large`, `unavailable`, `internal`.
    pub error: String,
    /// What went wrong, for a human.
    pub message: String,
    /// For `internal`: the id the server log's line about this failure carries.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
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
            ApiError::Conflict(_) => (StatusCode::CONFLICT, "conflict"),
            ApiError::Unprocessable(_) => (StatusCode::UNPROCESSABLE_ENTITY, "unprocessable"),
            ApiError::PayloadTooLarge(_) => (StatusCode::PAYLOAD_TOO_LARGE, "payload_too_large"),
            ApiError::Unavailable(_) => (StatusCode::SERVICE_UNAVAILABLE, "unavailable"),
            ApiError::Internal(_) => (StatusCode::INTERNAL_SERVER_ERROR, "internal"),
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
        let body = ErrorBody {
            error: code.to_owned(),
            message,
            request_id,
        };
        (status, Json(body)).into_response()
    }
}
