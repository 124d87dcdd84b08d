//! What an operator may send on `/ws/operator`: `subscribe`, which turns the firehose
//! into a fleet summary plus the full-rate samples and horizons of the UAVs it selects
//! (docs/operator-stream.md). Validated here; a refused one is answered with an
//! `error` message and changes nothing.

use std::collections::BTreeSet;

use serde::Deserialize;

use super::state::valid_uav_id;

/// Most UAVs one listener may select (a zoomed-in map's view, a group being watched).
pub const MAX_SELECTED_UAVS: usize = 256;
/// Shortest period between summaries, s.
pub const MIN_SUMMARY_PERIOD_SECS: f64 = 0.5;
/// Longest period between summaries, s.
pub const MAX_SUMMARY_PERIOD_SECS: f64 = 10.0;
/// The summary period when `subscribe` does not give one, s.
pub const DEFAULT_SUMMARY_PERIOD_SECS: f64 = 1.0;
/// Largest message an operator may send, bytes (a full selection of 64-character ids
/// fits with room to spare).
pub const MAX_OPERATOR_MESSAGE_BYTES: usize = 32 * 1024;

/// A valid subscription.
#[derive(Debug, Clone, PartialEq)]
pub struct Subscription {
    /// The UAVs whose samples and horizons the listener gets.
    pub uavs: BTreeSet<String>,
    /// Seconds between summaries.
    pub summary_period_secs: f64,
}

impl Default for Subscription {
    fn default() -> Self {
        Self {
            uavs: BTreeSet::new(),
            summary_period_secs: DEFAULT_SUMMARY_PERIOD_SECS,
        }
    }
}

/// Why a message from an operator was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SubscribeError {
    /// Not JSON, or not a message of this stream.
    #[error("{0}")]
    BadMessage(String),
    /// A `subscribe` outside its limits.
    #[error("{0}")]
    BadSubscribe(String),
}

impl SubscribeError {
    /// The error code sent back.
    pub fn code(&self) -> &'static str {
        match self {
            SubscribeError::BadMessage(_) => "bad_message",
            SubscribeError::BadSubscribe(_) => "bad_subscribe",
        }
    }
}

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum Incoming {
    Subscribe {
        #[serde(default)]
        uavs: Vec<String>,
        summary_period_secs: Option<f64>,
    },
}

/// Reads one text message of an operator.
pub fn parse(text: &str) -> Result<Subscription, SubscribeError> {
    if text.len() > MAX_OPERATOR_MESSAGE_BYTES {
        return Err(SubscribeError::BadMessage(format!(
            "the message is {} bytes, more than the {MAX_OPERATOR_MESSAGE_BYTES} accepted",
            text.len()
        )));
    }
    let Incoming::Subscribe {
        uavs,
        summary_period_secs,
    } = serde_json::from_str(text).map_err(|e| {
        SubscribeError::BadMessage(format!(
            "expected {{\"type\": \"subscribe\", \"uavs\": [...], \"summary_period_secs\": ...}}: {e}"
        ))
    })?;
    let period = summary_period_secs.unwrap_or(DEFAULT_SUMMARY_PERIOD_SECS);
    if !(MIN_SUMMARY_PERIOD_SECS..=MAX_SUMMARY_PERIOD_SECS).contains(&period) {
        return Err(SubscribeError::BadSubscribe(format!(
            "`summary_period_secs` = {period} must be in [{MIN_SUMMARY_PERIOD_SECS}, {MAX_SUMMARY_PERIOD_SECS}]"
        )));
    }
    if let Some(bad) = uavs.iter().find(|id| !valid_uav_id(id)) {
        return Err(SubscribeError::BadSubscribe(format!(
            "`{bad}` is not a UAV id (1-64 characters of [A-Za-z0-9_-], starting with a letter or digit)"
        )));
    }
    let uavs: BTreeSet<String> = uavs.into_iter().collect();
    if uavs.len() > MAX_SELECTED_UAVS {
        return Err(SubscribeError::BadSubscribe(format!(
            "{} UAVs selected, at most {MAX_SELECTED_UAVS}",
            uavs.len()
        )));
    }
    Ok(Subscription {
        uavs,
        summary_period_secs: period,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_subscribe_is_read_with_its_defaults() {
        let s = parse(r#"{"type":"subscribe","uavs":["uav-2","uav-1","uav-2"]}"#).unwrap();
        assert_eq!(
            s.uavs.iter().map(String::as_str).collect::<Vec<_>>(),
            ["uav-1", "uav-2"]
        );
        assert_eq!(s.summary_period_secs, DEFAULT_SUMMARY_PERIOD_SECS);
        let s = parse(r#"{"type":"subscribe","summary_period_secs":2}"#).unwrap();
        assert!(s.uavs.is_empty());
        assert_eq!(s.summary_period_secs, 2.0);
    }

    #[test]
    fn what_is_out_of_limits_is_refused_with_its_code() {
        let code = |text: &str| parse(text).unwrap_err().code();
        assert_eq!(code("hello"), "bad_message");
        assert_eq!(code(r#"{"type":"unsubscribe"}"#), "bad_message");
        assert_eq!(code(r#"{"type":"subscribe","uavz":[]}"#), "bad_message");
        assert_eq!(
            code(r#"{"type":"subscribe","uavs":"uav-1"}"#),
            "bad_message"
        );
        assert_eq!(
            code(r#"{"type":"subscribe","summary_period_secs":0.1}"#),
            "bad_subscribe"
        );
        assert_eq!(
            code(r#"{"type":"subscribe","summary_period_secs":11}"#),
            "bad_subscribe"
        );
        assert_eq!(
            code(r#"{"type":"subscribe","uavs":["../x"]}"#),
            "bad_subscribe"
        );
        let many: Vec<String> = (0..=MAX_SELECTED_UAVS).map(|n| format!("u{n}")).collect();
        let text = serde_json::json!({"type": "subscribe", "uavs": many}).to_string();
        assert_eq!(code(&text), "bad_subscribe");
        let huge = format!(
            r#"{{"type":"subscribe","uavs":["{}"]}}"#,
            "a".repeat(MAX_OPERATOR_MESSAGE_BYTES)
        );
        assert_eq!(code(&huge), "bad_message");
    }
}
