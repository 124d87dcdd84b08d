//! Who may pass: the token checks of REST and the WebSockets, behind the wrong-token
//! throttle. An address that sent `auth_failures` wrong tokens within
//! `auth_failure_window` is answered 429 with `Retry-After` for `auth_lockout`, on
//! every route that needs a token (the right token too, so guessing gains nothing);
//! other addresses are unaffected.

use std::net::SocketAddr;
use std::time::Instant;

use axum::extract::{ConnectInfo, FromRequestParts};
use axum::http::request::Parts;

use super::auth::{Tokens, bearer_token, upgrade_token};
use super::error::ApiError;
use super::state::AppState;

/// The client address of a request (set by the HTTP server loop; absent when the
/// router is driven some other way, which then is not throttled).
pub fn peer(parts: &Parts) -> Option<SocketAddr> {
    parts
        .extensions
        .get::<ConnectInfo<SocketAddr>>()
        .map(|ConnectInfo(a)| *a)
}

/// Runs `check` on the token table for a request from `peer` carrying `token`, behind
/// the throttle: a locked-out address gets 429 without a check; a wrong token
/// (one given, not known) counts as a failure of its address.
pub fn authorize<T>(
    state: &AppState,
    peer: Option<SocketAddr>,
    token: Option<&str>,
    check: impl FnOnce(&Tokens, Option<&str>) -> Result<T, ApiError>,
) -> Result<T, ApiError> {
    let throttle = &state.shared.throttle;
    let now = Instant::now();
    if let Some(wait) = peer.and_then(|p| throttle.locked_out(p.ip(), now)) {
        let retry_after_secs = wait.as_secs_f64().ceil().max(1.0) as u64;
        return Err(ApiError::TooManyRequests {
            message: format!(
                "too many wrong tokens from this address; try again in {retry_after_secs} s"
            ),
            retry_after_secs,
        });
    }
    let tokens = state
        .shared
        .tokens
        .read()
        .map_err(|_| ApiError::Internal("token table poisoned".into()))?;
    let result = check(&tokens, token);
    if let (Err(ApiError::Unauthorized(_)), Some(_), Some(p)) = (&result, token, peer) {
        throttle.failed(p.ip(), now);
    }
    result
}

fn require_operator(
    state: &AppState,
    parts: &Parts,
    token: Option<String>,
) -> Result<(), ApiError> {
    authorize(
        state,
        peer(parts),
        token.as_deref(),
        Tokens::require_operator,
    )
}

/// Proof that the request carries the operator token in its `Authorization` header
/// (an extractor; REST never reads a token from the URL).
#[derive(Debug, Clone, Copy)]
pub struct Operator;

impl FromRequestParts<AppState> for Operator {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        require_operator(state, parts, bearer_token(&parts.headers)).map(|()| Operator)
    }
}

/// Proof that a WebSocket upgrade carries the operator token, in the `Authorization`
/// header or (browsers cannot set headers here) the `token` query parameter.
#[derive(Debug, Clone, Copy)]
pub struct UpgradeOperator;

impl FromRequestParts<AppState> for UpgradeOperator {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        require_operator(
            state,
            parts,
            upgrade_token(&parts.headers, parts.uri.query()),
        )
        .map(|()| UpgradeOperator)
    }
}

/// A request's client address, if the server loop set one (an extractor): who the
/// service knows an operator as, beside the token.
#[derive(Debug, Clone, Copy)]
pub struct ClientAddr(pub Option<SocketAddr>);

impl<S: Send + Sync> FromRequestParts<S> for ClientAddr {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        Ok(Self(peer(parts)))
    }
}

/// A request's client address and the token of its WebSocket upgrade (an
/// extractor), for handlers that check the token against their own path.
#[derive(Debug, Clone)]
pub struct UpgradeCredentials {
    peer: Option<SocketAddr>,
    token: Option<String>,
}

impl<S: Send + Sync> FromRequestParts<S> for UpgradeCredentials {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        Ok(Self {
            peer: peer(parts),
            token: upgrade_token(&parts.headers, parts.uri.query()),
        })
    }
}

impl UpgradeCredentials {
    /// Requires the token of UAV `uav_id`, behind the throttle.
    pub fn require_uav(&self, state: &AppState, uav_id: &str) -> Result<(), ApiError> {
        authorize(state, self.peer, self.token.as_deref(), |t, token| {
            t.require_uav(uav_id, token)
        })
    }
}
