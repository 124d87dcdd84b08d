//! The wire protocol between a UAV and the cloud server, defined once.
//!
//! Every message is one JSON object with a `"type"` tag (snake_case variant name), for
//! example
//!
//! ```json
//! {"type":"clock_sync_request","seq":3,"t0_uav_nanos":1200000000}
//! ```
//!
//! The same enums are the live protocol of the service (over WebSocket text frames) and
//! the messages the virtual-time experiments pass through emulated links, so the
//! simulation exercises the exact bytes the service sends.
//!
//! # Clocks and units
//! Every timestamp names its clock: `*_uav_nanos` is the UAV's clock, `*_server_nanos`
//! the server's, both integer nanoseconds (`i64`) since an arbitrary epoch of that
//! clock. The UAV estimates `offset = server − uav` with [`super::clock_sync`] and
//! reports it in its telemetry, so the server can place UAV stamps on its own clock.
//! Positions are metres, velocities and inputs m/s, in the inertial frame.
//!
//! # Timing rules (as implemented by [`super::session::Session`] and
//! [`super::uav_client::UavClient`])
//! - The UAV sends `hello` first and repeats it every `hello_retry_secs` (1 s) until
//!   `welcome`. The server answers `clock_sync_request` at any time (even before
//!   `hello`), refuses `telemetry` before `hello` (`unexpected_message`); a second
//!   `hello` is a reconnect and is welcomed again.
//! - Clock sync: after `welcome` the UAV sends a request every 50 ms until it has 4
//!   samples, then every 0.5 s. The reply's `t1` is the server's receive time and `t2` its
//!   send time; the UAV takes `t3` on arrival.
//! - Telemetry at the UAV's `telemetry_hz` (default 20 Hz), each with the UAV's current
//!   `clock_offset_nanos` (absent until synced: the server then cannot compensate).
//! - Horizons at the MPC rate (10 Hz), `stamp_server_nanos` = the tick time; the UAV
//!   flies `inputs[floor((now_server − stamp)/dt)]` of the newest horizon by stamp
//!   (holding each step), and holds position (failsafe) when the newest horizon is older
//!   than `max_horizon_age_secs` (1.5 s) or exhausted.
//! - The server stops sending horizons when its newest telemetry is older than
//!   `max_extrapolation_secs` (2 s), or when it accepted no telemetry for that long by
//!   its own clock, so a lost downlink also ends in the UAV's failsafe.
//! - Every time value is checked against a window around the receiver's clock
//!   ([`MessageLimits::check_stamp`]): telemetry stamps and `active_since` placed with
//!   the reported offset on the server (else [`ErrorCode::StampOutOfRange`]), horizon
//!   stamps on a synced UAV.
//!
//! # Example exchange
//! ```text
//! UAV → {"type":"hello","uav_id":"uav-1","protocol_version":1,"inner_loop_hz":100.0,"telemetry_hz":20.0}
//! S   → {"type":"welcome","uav_id":"uav-1","protocol_version":1,"mpc_dt_secs":0.1,"server_nanos":1000000000}
//! UAV → {"type":"clock_sync_request","seq":0,"t0_uav_nanos":5000000000}
//! S   → {"type":"clock_sync_reply","seq":0,"t0_uav_nanos":5000000000,"t1_server_nanos":1520000000,"t2_server_nanos":1520010000}
//! UAV → {"type":"telemetry","seq":0,"stamp_uav_nanos":5400000000,"state":[0.5,0.0,0.0,0.0],
//!        "command":[0.0,0.0],"applied":null,"failsafe":"hold","failsafe_reason":"no_horizon",
//!        "clock_offset_nanos":-3480000000,"clock_rtt_nanos":40000000}
//! S   → {"type":"horizon","seq":0,"stamp_server_nanos":2000000000,"dt_secs":0.1,
//!        "inputs":[[0.0,0.31],...],"predicted":[[0.5,0.02,0.0,0.1],...],"compensate_uplink":true}
//! UAV → {"type":"telemetry",...,"applied":{"horizon_seq":0,"index":3,"fraction":0.4,
//!        "active_since_uav_nanos":5700000000},"failsafe":"off","failsafe_reason":null,...}
//! S   → {"type":"error","code":"invalid_number","message":"`state` must be a finite number within ±10000"}
//! ```
//!
//! # Validation
//! Deserialising is not enough: JSON cannot carry NaN, but it can carry `1e308`, empty
//! or huge horizons, or an unknown protocol version. [`parse_uav_message`] and
//! [`parse_server_message`] check size, syntax and content and return a
//! [`ProtocolError`] whose [`ProtocolError::code`] is the [`ErrorCode`] to send back in
//! a [`ServerToUav::Error`]; the session stays alive.

use serde::{Deserialize, Serialize};

use crate::model::{Input, State};
use crate::{Nanos, nanos_to_secs};

/// The protocol version this build speaks. A `hello` with another version is refused
/// with [`ErrorCode::UnsupportedVersion`].
pub const PROTOCOL_VERSION: u32 = 1;

/// Limits applied to every incoming message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MessageLimits {
    /// Largest accepted message, bytes of JSON text. Default 64 KiB (a 20-step horizon
    /// with predictions is about 2 KiB).
    pub max_message_bytes: usize,
    /// Most steps a horizon may carry. Default 200 (20 s at the thesis's 0.1 s).
    pub max_horizon_len: usize,
    /// Largest absolute position accepted, m. Default 1e4.
    pub max_abs_position_m: f64,
    /// Largest absolute velocity or input accepted, m/s. Default 100: a sanity bound,
    /// not the MPC's input limit (the UAV clamps commands separately).
    pub max_abs_velocity_mps: f64,
    /// Longest accepted UAV id, bytes. Default 64.
    pub max_id_len: usize,
    /// A time value placed on the receiver's clock (a telemetry stamp or
    /// `active_since` plus the reported offset on the server; a horizon stamp on the
    /// UAV) may lie at most this far ahead of the receiver's now, s. Default 1: a real
    /// stamp is in the past (it travelled), so only the clock-sync error can put it
    /// ahead; anything more is a clock glitch that would otherwise pass as the newest
    /// sample for as long as it is ahead.
    pub max_stamp_ahead_secs: f64,
    /// ... and at most this far behind it, s. Default 5 (the link's delay is a fraction
    /// of a second; the server does not extrapolate past 2 s).
    pub max_stamp_behind_secs: f64,
}

impl Default for MessageLimits {
    fn default() -> Self {
        Self {
            max_message_bytes: 64 * 1024,
            max_horizon_len: 200,
            max_abs_position_m: 1e4,
            max_abs_velocity_mps: 100.0,
            max_id_len: 64,
            max_stamp_ahead_secs: 1.0,
            max_stamp_behind_secs: 5.0,
        }
    }
}

impl MessageLimits {
    /// Checks a time value `stamp_nanos`, already placed on the receiver's clock (`None`:
    /// placing it overflowed), against the window around `now_nanos`.
    pub fn check_stamp(
        &self,
        field: &'static str,
        stamp_nanos: Option<Nanos>,
        now_nanos: Nanos,
    ) -> Result<(), ProtocolError> {
        let ahead_nanos = stamp_nanos.map(|s| s.saturating_sub(now_nanos));
        let inside = ahead_nanos.is_some_and(|d| {
            let d = nanos_to_secs(d);
            d <= self.max_stamp_ahead_secs && -d <= self.max_stamp_behind_secs
        });
        if inside {
            return Ok(());
        }
        Err(ProtocolError::StampOutOfRange {
            field,
            ahead_secs: ahead_nanos.map_or(f64::INFINITY, nanos_to_secs),
            max_ahead_secs: self.max_stamp_ahead_secs,
            max_behind_secs: self.max_stamp_behind_secs,
        })
    }
}

/// What the UAV applied at the sample time of a telemetry message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AppliedInput {
    /// Sequence number of the horizon the command came from.
    pub horizon_seq: u64,
    /// Index `i` of `u(k+i|k)` within that horizon: `floor((now − stamp) / dt)`.
    pub index: u32,
    /// `(now − stamp)/dt − index`, at most 1: how far into step `index` the sample is.
    /// In `[0, 1)` with uplink compensation; without it the UAV holds `inputs[0]` past
    /// its step and reports 1 once the step is over. The UAV holds `u(k+i|k)` for the
    /// whole step (zero-order hold); the log uses this (and `active_since`) to place
    /// where the command started.
    pub fraction: f64,
    /// When this horizon became the one in use on the UAV (its arrival, if it was the
    /// newest by stamp then), UAV clock. With the horizon's stamp this measures `τu`.
    pub active_since_uav_nanos: Nanos,
}

/// The UAV's failsafe state, reported in every telemetry message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FailsafeStatus {
    /// Flying the server's horizons.
    #[default]
    Off,
    /// Holding the position where the failsafe began (P-controller on position).
    Hold,
    /// Descending: held too long without fresh horizons, or commanded to land. In this
    /// 2-D model the horizontal command is the hold controller's.
    Landing,
}

impl FailsafeStatus {
    /// Every state (for lists and schemas of the allowed values).
    pub const ALL: [FailsafeStatus; 3] = [
        FailsafeStatus::Off,
        FailsafeStatus::Hold,
        FailsafeStatus::Landing,
    ];
}

/// Why the UAV is not flying a server horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailsafeReason {
    /// No horizon received yet (or since the failsafe was reset).
    NoHorizon,
    /// The clock is not synchronised yet, so horizon stamps cannot be placed in time.
    ClockNotSynced,
    /// The newest horizon has no step for the current time.
    HorizonExhausted,
    /// The newest horizon's stamp is older than the configured maximum age.
    HorizonTooOld,
    /// The server (operator) commanded it.
    Commanded,
}

/// UAV → server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum UavToServer {
    /// First message on a connection.
    Hello {
        /// The UAV's id (as in `/ws/uav/{id}`).
        uav_id: String,
        /// Must equal [`PROTOCOL_VERSION`].
        protocol_version: u32,
        /// Inner-loop rate of the UAV, Hz (informational).
        inner_loop_hz: f64,
        /// Telemetry rate of the UAV, Hz (informational).
        telemetry_hz: f64,
    },
    /// Clock-sync request: `t0` of the four NTP timestamps.
    ClockSyncRequest {
        /// Exchange number, echoed in the reply.
        seq: u64,
        /// When the UAV sent this, UAV clock.
        t0_uav_nanos: Nanos,
    },
    /// A state sample.
    Telemetry(Telemetry),
}

/// One telemetry sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Increasing per connection.
    pub seq: u64,
    /// When `state` was sampled, UAV clock.
    pub stamp_uav_nanos: Nanos,
    /// `[x, y, vx, vy]` in m and m/s at `stamp_uav_nanos`.
    pub state: [f64; 4],
    /// The velocity command applied from the sample time on, `[ux, uy]` m/s.
    pub command: [f64; 2],
    /// Which horizon step produced `command`; `None` in failsafe.
    pub applied: Option<AppliedInput>,
    /// Failsafe state at the sample time.
    pub failsafe: FailsafeStatus,
    /// Why the failsafe is on (`None` when it is off).
    pub failsafe_reason: Option<FailsafeReason>,
    /// The UAV's estimate of `server − uav` at `stamp_uav_nanos`, ns; `None` before the
    /// first clock-sync estimate.
    pub clock_offset_nanos: Option<Nanos>,
    /// Round-trip delay of the best recent clock-sync exchange, ns.
    pub clock_rtt_nanos: Option<Nanos>,
}

/// A command from the server (operator) to the UAV.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UavCommand {
    /// Hold the current position (failsafe hold) until `resume`.
    Hold,
    /// Land now.
    Land,
    /// Leave a commanded hold/land and fly horizons again.
    Resume,
}

/// Server → UAV.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerToUav {
    /// Answer to `hello`.
    Welcome {
        /// Echo of the UAV id.
        uav_id: String,
        /// [`PROTOCOL_VERSION`].
        protocol_version: u32,
        /// The server's MPC step, s (0.1 in the thesis).
        mpc_dt_secs: f64,
        /// Server clock when the welcome was sent (a coarse first clock hint).
        server_nanos: Nanos,
    },
    /// Clock-sync reply: the four NTP timestamps but `t3`, which the UAV takes itself.
    ClockSyncReply {
        /// Echo of the request's `seq`.
        seq: u64,
        /// Echo of the request's `t0`, UAV clock.
        t0_uav_nanos: Nanos,
        /// When the server received the request, server clock.
        t1_server_nanos: Nanos,
        /// When the server sent this reply, server clock.
        t2_server_nanos: Nanos,
    },
    /// An MPC solution `U(k)` (2.2).
    Horizon(Horizon),
    /// An operator command.
    Command {
        /// What to do.
        command: UavCommand,
    },
    /// A message from the UAV was refused; the connection stays open.
    Error {
        /// Machine-readable reason.
        code: ErrorCode,
        /// Human-readable detail.
        message: String,
    },
}

/// An input horizon `U(k) = {u(k+i|k)}`, i = 0..H−1, with its stamp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Horizon {
    /// Increasing per session.
    pub seq: u64,
    /// The time `u(k|k)` starts, server clock: step `i` covers
    /// `[stamp + i·dt, stamp + (i+1)·dt)`.
    pub stamp_server_nanos: Nanos,
    /// Step length, s.
    pub dt_secs: f64,
    /// `u(k+i|k)`, `[ux, uy]` m/s.
    pub inputs: Vec<[f64; 2]>,
    /// `x(k+i|k)` for i = 1..=H (the prediction horizon X(k)), optional.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub predicted: Vec<[f64; 4]>,
    /// `true` (default): the UAV picks `u(k|k−τu)` by the current time (uplink
    /// compensation, (2.3)). `false`: the UAV applies `inputs[0]` of the newest horizon
    /// (the thesis's uncompensated case (a)).
    #[serde(default = "default_true")]
    pub compensate_uplink: bool,
}

fn default_true() -> bool {
    true
}

/// Machine-readable error codes carried by [`ServerToUav::Error`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// Not valid JSON, or not a known message shape.
    Malformed,
    /// Larger than [`MessageLimits::max_message_bytes`].
    TooLarge,
    /// A binary WebSocket frame (the protocol is JSON text; used by the service).
    BinaryFrame,
    /// A number is NaN, infinite or beyond the sanity bounds.
    InvalidNumber,
    /// A field is out of range (empty horizon, too many steps, bad dt, bad id ...).
    InvalidField,
    /// `hello` with a protocol version this server does not speak.
    UnsupportedVersion,
    /// `telemetry` before `hello`.
    UnexpectedMessage,
    /// Authentication failed (used by the service).
    Unauthorized,
    /// Authenticated, but not as this UAV (used by the service).
    Forbidden,
    /// The server failed; not the client's fault.
    Internal,
    /// A time value, placed on the receiver's clock, is outside the accepted window
    /// around its now ([`MessageLimits::max_stamp_ahead_secs`], `max_stamp_behind_secs`).
    StampOutOfRange,
}

/// Why an incoming message was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtocolError {
    /// Larger than the limit.
    #[error("message of {bytes} bytes exceeds the limit of {limit} bytes")]
    TooLarge {
        /// Size received.
        bytes: usize,
        /// The limit.
        limit: usize,
    },
    /// Not JSON or not a known message.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// A non-finite or absurd number.
    #[error("`{field}` must be a finite number within ±{bound}")]
    InvalidNumber {
        /// Where.
        field: &'static str,
        /// The sanity bound.
        bound: f64,
    },
    /// A field out of range.
    #[error("`{field}` is invalid: {reason}")]
    InvalidField {
        /// Where.
        field: &'static str,
        /// The rule it breaks.
        reason: String,
    },
    /// Unknown protocol version.
    #[error("protocol version {got} is not supported (this side speaks {PROTOCOL_VERSION})")]
    UnsupportedVersion {
        /// The version offered.
        got: u32,
    },
    /// Out-of-order message in the session's lifecycle.
    #[error("unexpected message: {0}")]
    Unexpected(&'static str),
    /// A time value outside the window around the receiver's clock.
    #[error(
        "`{field}` is {ahead_secs:.3} s from the receiver's clock; accepted: \
         {max_behind_secs} s behind to {max_ahead_secs} s ahead"
    )]
    StampOutOfRange {
        /// Which value (with the offset it was placed with).
        field: &'static str,
        /// How far ahead of the receiver's now it lies, s (negative: behind; infinite:
        /// placing it overflowed).
        ahead_secs: f64,
        /// The window's ahead bound, s.
        max_ahead_secs: f64,
        /// The window's behind bound, s.
        max_behind_secs: f64,
    },
}

impl ProtocolError {
    /// The code to send back.
    pub fn code(&self) -> ErrorCode {
        match self {
            ProtocolError::TooLarge { .. } => ErrorCode::TooLarge,
            ProtocolError::Malformed(_) => ErrorCode::Malformed,
            ProtocolError::InvalidNumber { .. } => ErrorCode::InvalidNumber,
            ProtocolError::InvalidField { .. } => ErrorCode::InvalidField,
            ProtocolError::UnsupportedVersion { .. } => ErrorCode::UnsupportedVersion,
            ProtocolError::Unexpected(_) => ErrorCode::UnexpectedMessage,
            ProtocolError::StampOutOfRange { .. } => ErrorCode::StampOutOfRange,
        }
    }

    /// The [`ServerToUav::Error`] reply for this error.
    pub fn to_message(&self) -> ServerToUav {
        ServerToUav::Error {
            code: self.code(),
            message: self.to_string(),
        }
    }
}

fn check_numbers(field: &'static str, values: &[f64], bound: f64) -> Result<(), ProtocolError> {
    if values.iter().all(|v| v.is_finite() && v.abs() <= bound) {
        Ok(())
    } else {
        Err(ProtocolError::InvalidNumber { field, bound })
    }
}

fn check_state(
    field: &'static str,
    s: &[f64; 4],
    limits: &MessageLimits,
) -> Result<(), ProtocolError> {
    check_numbers(field, &s[..2], limits.max_abs_position_m)?;
    check_numbers(field, &s[2..], limits.max_abs_velocity_mps)
}

impl UavToServer {
    /// Checks every number and size against `limits`.
    pub fn validate(&self, limits: &MessageLimits) -> Result<(), ProtocolError> {
        match self {
            UavToServer::Hello {
                uav_id,
                protocol_version,
                inner_loop_hz,
                telemetry_hz,
            } => {
                if uav_id.is_empty() || uav_id.len() > limits.max_id_len {
                    return Err(ProtocolError::InvalidField {
                        field: "uav_id",
                        reason: format!("must be 1..={} bytes", limits.max_id_len),
                    });
                }
                check_numbers("inner_loop_hz", &[*inner_loop_hz], 1e6)?;
                check_numbers("telemetry_hz", &[*telemetry_hz], 1e6)?;
                if *protocol_version != PROTOCOL_VERSION {
                    return Err(ProtocolError::UnsupportedVersion {
                        got: *protocol_version,
                    });
                }
                Ok(())
            }
            UavToServer::ClockSyncRequest { .. } => Ok(()),
            UavToServer::Telemetry(t) => {
                check_state("state", &t.state, limits)?;
                check_numbers("command", &t.command, limits.max_abs_velocity_mps)?;
                if let Some(a) = &t.applied
                    && !(a.fraction.is_finite() && (0.0..=1.0).contains(&a.fraction))
                {
                    return Err(ProtocolError::InvalidField {
                        field: "applied.fraction",
                        reason: "must be in [0, 1]".to_string(),
                    });
                }
                if t.clock_rtt_nanos.is_some_and(|r| r < 0) {
                    return Err(ProtocolError::InvalidField {
                        field: "clock_rtt_nanos",
                        reason: "must be ≥ 0".to_string(),
                    });
                }
                Ok(())
            }
        }
    }
}

impl Horizon {
    /// Checks the step, the length and every number against `limits`.
    pub fn validate(&self, limits: &MessageLimits) -> Result<(), ProtocolError> {
        if !(self.dt_secs.is_finite() && self.dt_secs > 0.0 && self.dt_secs <= 10.0) {
            return Err(ProtocolError::InvalidField {
                field: "dt_secs",
                reason: "must be finite and in (0, 10] s".to_string(),
            });
        }
        if self.inputs.is_empty() || self.inputs.len() > limits.max_horizon_len {
            return Err(ProtocolError::InvalidField {
                field: "inputs",
                reason: format!("must hold 1..={} steps", limits.max_horizon_len),
            });
        }
        if self.predicted.len() > limits.max_horizon_len {
            return Err(ProtocolError::InvalidField {
                field: "predicted",
                reason: format!("must hold at most {} states", limits.max_horizon_len),
            });
        }
        for u in &self.inputs {
            check_numbers("inputs", u, limits.max_abs_velocity_mps)?;
        }
        for s in &self.predicted {
            check_state("predicted", s, limits)?;
        }
        Ok(())
    }

    /// `u(k+i|k)` as a nalgebra vector; `None` past the end.
    pub fn input(&self, index: usize) -> Option<Input> {
        self.inputs.get(index).map(|u| Input::new(u[0], u[1]))
    }
}

impl ServerToUav {
    /// Checks every number and size against `limits`.
    pub fn validate(&self, limits: &MessageLimits) -> Result<(), ProtocolError> {
        match self {
            ServerToUav::Horizon(h) => h.validate(limits),
            ServerToUav::Welcome { mpc_dt_secs, .. } => {
                check_numbers("mpc_dt_secs", &[*mpc_dt_secs], 10.0)
            }
            _ => Ok(()),
        }
    }
}

fn parse_checked<T: serde::de::DeserializeOwned>(
    text: &str,
    limits: &MessageLimits,
) -> Result<T, ProtocolError> {
    if text.len() > limits.max_message_bytes {
        return Err(ProtocolError::TooLarge {
            bytes: text.len(),
            limit: limits.max_message_bytes,
        });
    }
    serde_json::from_str(text).map_err(|e| ProtocolError::Malformed(e.to_string()))
}

/// Parses and validates a UAV → server message.
pub fn parse_uav_message(text: &str, limits: &MessageLimits) -> Result<UavToServer, ProtocolError> {
    let msg: UavToServer = parse_checked(text, limits)?;
    msg.validate(limits)?;
    Ok(msg)
}

/// Parses and validates a server → UAV message.
pub fn parse_server_message(
    text: &str,
    limits: &MessageLimits,
) -> Result<ServerToUav, ProtocolError> {
    let msg: ServerToUav = parse_checked(text, limits)?;
    msg.validate(limits)?;
    Ok(msg)
}

/// Serialises any protocol message to its JSON text.
pub fn to_json<T: Serialize>(msg: &T) -> String {
    // Serialising these plain structs cannot fail: no maps with non-string keys, no
    // custom serialisers; non-finite floats become `null`, which the peer refuses.
    serde_json::to_string(msg).expect("protocol messages always serialise")
}

/// `[x, y, vx, vy]` → [`State`].
pub fn state_from_wire(s: &[f64; 4]) -> State {
    State::new(s[0], s[1], s[2], s[3])
}

/// [`State`] → `[x, y, vx, vy]`.
pub fn state_to_wire(s: &State) -> [f64; 4] {
    [s[0], s[1], s[2], s[3]]
}

/// `[ux, uy]` → [`Input`].
pub fn input_from_wire(u: &[f64; 2]) -> Input {
    Input::new(u[0], u[1])
}

/// [`Input`] → `[ux, uy]`.
pub fn input_to_wire(u: &Input) -> [f64; 2] {
    [u[0], u[1]]
}
