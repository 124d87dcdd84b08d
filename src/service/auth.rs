//! Tokens: one operator token and one token per UAV, kept only as salted SHA-256
//! hashes and compared in constant time. Each UAV token has a salt of its own, so its
//! [`StoredToken`] (salt + hash) can be kept in the database and still match after a
//! restart, without the token itself ever being stored.
//!
//! Who may do what: the operator token opens every REST and operator endpoint; a UAV
//! token opens only `/ws/uav/{that UAV}`. A token we do not know (or none) is 401;
//! a token we know used for something it may not do is 403.

use std::collections::HashMap;

use axum::http::HeaderMap;
use axum::http::header::AUTHORIZATION;
use sha2::{Digest, Sha256};

use super::error::ApiError;

/// Length of generated tokens, bytes of randomness (hex-encoded: twice as many chars).
const TOKEN_BYTES: usize = 24;

/// A salted SHA-256 hash of a token.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct TokenHash([u8; 32]);

impl std::fmt::Debug for TokenHash {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TokenHash(..)")
    }
}

impl TokenHash {
    /// Compares in time independent of where the hashes differ.
    fn ct_eq(&self, other: &TokenHash) -> bool {
        self.0
            .iter()
            .zip(other.0.iter())
            .fold(0u8, |acc, (a, b)| acc | (a ^ b))
            == 0
    }
}

/// A new random token (48 hex characters).
pub fn generate_token() -> String {
    let mut bytes = [0u8; TOKEN_BYTES];
    rand::fill(&mut bytes);
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A UAV token as it is kept (in memory and in the UAV registry): its salt and the
/// salted SHA-256 hash. The token itself cannot be recovered from it.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct StoredToken {
    /// Random salt drawn when the token was set.
    pub salt: [u8; 16],
    /// SHA-256 of salt followed by the token.
    pub hash: [u8; 32],
}

impl std::fmt::Debug for StoredToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("StoredToken(..)")
    }
}

impl StoredToken {
    /// Salts and hashes `token` with a fresh random salt.
    pub fn new(token: &str) -> Self {
        let mut salt = [0u8; 16];
        rand::fill(&mut salt);
        Self {
            salt,
            hash: salted_hash(&salt, token).0,
        }
    }

    /// Whether `token` is the one this was made from (constant time in the hash).
    fn matches(&self, token: &str) -> bool {
        salted_hash(&self.salt, token).ct_eq(&TokenHash(self.hash))
    }
}

fn salted_hash(salt: &[u8; 16], token: &str) -> TokenHash {
    let mut h = Sha256::new();
    h.update(salt);
    h.update(token.as_bytes());
    TokenHash(h.finalize().into())
}

/// Who a request's token says it is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Caller {
    /// The operator.
    Operator,
    /// A UAV, by id.
    Uav(String),
}

/// The token table. The operator token's salt is drawn per server instance (the
/// operator token is given at start, never stored); each UAV token has its own salt.
#[derive(Debug)]
pub struct Tokens {
    salt: [u8; 16],
    operator: TokenHash,
    uavs: HashMap<String, StoredToken>,
}

impl Tokens {
    /// A table with this operator token and no UAVs.
    pub fn new(operator_token: &str) -> Self {
        let mut salt = [0u8; 16];
        rand::fill(&mut salt);
        let mut t = Tokens {
            salt,
            operator: TokenHash([0; 32]),
            uavs: HashMap::new(),
        };
        t.operator = t.hash(operator_token);
        t
    }

    fn hash(&self, token: &str) -> TokenHash {
        salted_hash(&self.salt, token)
    }

    /// Whether `token` may become `uav_id`'s token: long enough, printable ASCII
    /// without spaces, and neither the operator's nor another UAV's.
    pub fn check_uav(&self, uav_id: &str, token: &str) -> Result<(), TokenError> {
        check_token_form(token)?;
        if self.operator.ct_eq(&self.hash(token)) {
            return Err(TokenError::OperatorToken);
        }
        // Each UAV token has its own salt: the check hashes the candidate once per UAV.
        if self
            .uavs
            .iter()
            .any(|(id, stored)| id != uav_id && stored.matches(token))
        {
            return Err(TokenError::Duplicate);
        }
        Ok(())
    }

    /// Sets (or replaces) a UAV's token, after [`Tokens::check_uav`]; returns what is
    /// kept of it.
    pub fn set_uav(&mut self, uav_id: &str, token: &str) -> Result<StoredToken, TokenError> {
        self.check_uav(uav_id, token)?;
        let stored = StoredToken::new(token);
        self.uavs.insert(uav_id.to_owned(), stored);
        Ok(stored)
    }

    /// Sets (or replaces) a UAV's token from its stored form (the UAV registry).
    pub fn set_uav_stored(&mut self, uav_id: &str, stored: StoredToken) {
        self.uavs.insert(uav_id.to_owned(), stored);
    }

    /// Whether a UAV has a token.
    pub fn has_uav(&self, uav_id: &str) -> bool {
        self.uavs.contains_key(uav_id)
    }

    /// Who this token belongs to, or `None`. Checks every entry, so the time taken
    /// does not depend on which one matches.
    pub fn identify(&self, token: &str) -> Option<Caller> {
        let hash = self.hash(token);
        let mut found = self.operator.ct_eq(&hash).then_some(Caller::Operator);
        for (id, stored) in &self.uavs {
            if stored.matches(token) && found.is_none() {
                found = Some(Caller::Uav(id.clone()));
            }
        }
        found
    }

    /// Requires the operator token.
    pub fn require_operator(&self, token: Option<&str>) -> Result<(), ApiError> {
        match token.and_then(|t| self.identify(t)) {
            Some(Caller::Operator) => Ok(()),
            Some(Caller::Uav(_)) => Err(ApiError::Forbidden(
                "a UAV token cannot use operator endpoints".into(),
            )),
            None => Err(missing_or_bad(token)),
        }
    }

    /// Requires the token of UAV `uav_id`.
    pub fn require_uav(&self, uav_id: &str, token: Option<&str>) -> Result<(), ApiError> {
        match token.and_then(|t| self.identify(t)) {
            Some(Caller::Uav(id)) if id == uav_id => Ok(()),
            Some(Caller::Uav(_)) => Err(ApiError::Forbidden(format!(
                "this token belongs to another UAV and cannot act as `{uav_id}`"
            ))),
            Some(Caller::Operator) => Err(ApiError::Forbidden(
                "the operator token cannot act as a UAV; use the UAV's own token".into(),
            )),
            None => Err(missing_or_bad(token)),
        }
    }
}

fn missing_or_bad(token: Option<&str>) -> ApiError {
    match token {
        None => ApiError::Unauthorized(
            "missing token: send `Authorization: Bearer <token>` (only WebSocket upgrades may use `?token=`)"
                .into(),
        ),
        Some(_) => ApiError::Unauthorized("invalid token".into()),
    }
}

/// The token of `Authorization: Bearer <token>`, the only place REST calls may carry it
/// (tokens in URLs end up in logs and browser history).
pub fn bearer_token(headers: &HeaderMap) -> Option<String> {
    let value = headers.get(AUTHORIZATION)?.to_str().ok()?.trim();
    let rest = value
        .strip_prefix("Bearer ")
        .or_else(|| value.strip_prefix("bearer "))?;
    Some(rest.trim().to_owned())
}

/// The token of a WebSocket upgrade: the `Authorization` header, or the `token` query
/// parameter, since browsers cannot set headers on WebSockets. Only the WebSocket
/// handlers call this.
pub fn upgrade_token(headers: &HeaderMap, query: Option<&str>) -> Option<String> {
    bearer_token(headers).or_else(|| query.and_then(query_token))
}

/// Shortest token accepted (UAV or operator), characters.
pub const MIN_TOKEN_CHARS: usize = 16;
/// Longest token accepted (UAV or operator), characters.
pub const MAX_TOKEN_CHARS: usize = 256;

/// The form every token must have, the operator's and each UAV's:
/// `MIN_TOKEN_CHARS..=MAX_TOKEN_CHARS` printable ASCII characters without spaces.
pub fn check_token_form(token: &str) -> Result<(), TokenError> {
    let chars = token.chars().count();
    if !(MIN_TOKEN_CHARS..=MAX_TOKEN_CHARS).contains(&chars) {
        return Err(TokenError::Length(chars));
    }
    if !token.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(TokenError::Characters);
    }
    Ok(())
}

/// Why a token is refused: a UAV's at registration, the operator's at start.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TokenError {
    /// Too short to resist guessing, or absurdly long.
    #[error("a token must be {MIN_TOKEN_CHARS}-{MAX_TOKEN_CHARS} characters (got {0})")]
    Length(usize),
    /// Whitespace or control characters do not survive headers and copy-paste intact.
    #[error("a token must be printable ASCII without spaces")]
    Characters,
    /// The operator's token: the UAV would hold operator rights.
    #[error("a UAV token must differ from the operator token")]
    OperatorToken,
    /// Another UAV's token: one of the two could never connect as itself.
    #[error("this token already belongs to another UAV; tokens must be unique")]
    Duplicate,
}

fn query_token(query: &str) -> Option<String> {
    query.split('&').find_map(|pair| {
        let (k, v) = pair.split_once('=')?;
        (k == "token").then(|| percent_decode(v))
    })
}

/// Minimal `%XX` / `+` decoding (our tokens are hex, but be lenient to clients).
fn percent_decode(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'%' if i + 2 < bytes.len() => {
                let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).ok();
                match hex.and_then(|h| u8::from_str_radix(h, 16).ok()) {
                    Some(b) => {
                        out.push(b);
                        i += 3;
                    }
                    None => {
                        out.push(b'%');
                        i += 1;
                    }
                }
            }
            b'+' => {
                out.push(b' ');
                i += 1;
            }
            b => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_identify_their_owner_only() {
        let ta = "token-of-uav-a-0001";
        let tb = "token-of-uav-b-0002";
        let mut t = Tokens::new("op");
        t.set_uav("a", ta).unwrap();
        t.set_uav("b", tb).unwrap();
        assert_eq!(t.identify("op"), Some(Caller::Operator));
        assert_eq!(t.identify(ta), Some(Caller::Uav("a".into())));
        assert_eq!(t.identify(&format!("{tb} ")), None);
        // The stored form alone (as the registry keeps it) recognises the token.
        let tc = "token-of-uav-c-0003";
        let stored = t.set_uav("c", tc).unwrap();
        let mut fresh = Tokens::new("op2");
        fresh.set_uav_stored("c", stored);
        assert_eq!(fresh.identify(tc), Some(Caller::Uav("c".into())));
        assert_eq!(fresh.identify(ta), None);
        assert!(t.require_uav("a", Some(ta)).is_ok());
        assert!(matches!(
            t.require_uav("a", Some(tb)),
            Err(ApiError::Forbidden(_))
        ));
        assert!(matches!(
            t.require_uav("a", None),
            Err(ApiError::Unauthorized(_))
        ));
        assert!(matches!(
            t.require_operator(Some(ta)),
            Err(ApiError::Forbidden(_))
        ));
        assert!(matches!(
            t.require_operator(Some("x")),
            Err(ApiError::Unauthorized(_))
        ));
    }

    /// On the old code `set_uav` took any token, and `identify` let the first match
    /// win: a UAV registered with the operator's token, or a second UAV with the
    /// first's, silently shadowed (or was shadowed by) the other.
    #[test]
    fn uav_tokens_must_be_unique_long_and_plain() {
        let op = "operator-token-0001";
        let mut t = Tokens::new(op);
        t.set_uav("a", "token-of-uav-a-0001").unwrap();
        assert_eq!(t.set_uav("b", op), Err(TokenError::OperatorToken));
        assert_eq!(
            t.set_uav("b", "token-of-uav-a-0001"),
            Err(TokenError::Duplicate)
        );
        assert_eq!(t.set_uav("b", "short"), Err(TokenError::Length(5)));
        assert_eq!(
            t.set_uav("b", "token with spaces 01"),
            Err(TokenError::Characters)
        );
        assert_eq!(
            t.set_uav("b", "token-with-tab\t-0001"),
            Err(TokenError::Characters)
        );
        assert!(!t.has_uav("b"));
        // Re-registering a UAV with its own token is a replacement, not a duplicate.
        assert!(t.set_uav("a", "token-of-uav-a-0001").is_ok());
        assert_eq!(t.identify(op), Some(Caller::Operator));
    }

    #[test]
    fn only_the_header_carries_a_rest_token() {
        let mut headers = HeaderMap::new();
        assert_eq!(bearer_token(&headers), None);
        assert_eq!(
            upgrade_token(&headers, Some("token=abc")),
            Some("abc".into())
        );
        headers.insert(AUTHORIZATION, "Bearer xyz".parse().unwrap());
        assert_eq!(bearer_token(&headers), Some("xyz".into()));
        assert_eq!(
            upgrade_token(&headers, Some("token=abc")),
            Some("xyz".into())
        );
    }

    #[test]
    fn query_tokens_are_decoded() {
        assert_eq!(query_token("speed=2&token=ab%2Fc"), Some("ab/c".into()));
        assert_eq!(query_token("speed=2"), None);
        assert_eq!(percent_decode("a%2"), "a%2");
    }
}
