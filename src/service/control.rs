//! The seam between the service and the control logic of one UAV: what a session task
//! hands a [`ControlSession`] (the UAV's text, link changes, ticks, operator commands,
//! all with the server time) and what it gets back ([`SessionOutput`]). The real
//! session is [`super::ncs_session`] (the core's `ncs::Session`); tests plug in stubs.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::core::Nanos;
use crate::ncs::CompensationMode;
use crate::ncs::session_events::SessionEvent;
use crate::trajectory::Trajectory;

use super::status::SessionStatus;

/// An operator command for one UAV (`POST /api/uavs/{id}/command`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "command", rename_all = "snake_case", deny_unknown_fields)]
pub enum UavCommand {
    // The commands without parameters are empty struct variants, not unit ones: serde
    // refuses unknown fields only for these (`{"command":"hover","now":true}` is a 422).
    /// Stop following the trajectory and hold the current position. The hover is an
    /// assignment like any other for the separation check (a stationary path at the
    /// UAV's current position): one that conflicts with another UAV's trajectory is
    /// refused with 409 (`separation_conflict`) unless `"override": true`.
    Hover {
        /// Accept the hover although it loses separation with other UAVs (recorded as a
        /// `separation_override` event).
        #[serde(default, rename = "override")]
        override_conflicts: bool,
    },
    /// Land now: forwarded to the UAV, which holds its position and reports `landing`
    /// until `resume` (the plane model has no altitude; docs/protocol.md §4.7).
    Land {},
    /// Leave a commanded land/hold and fly the server's horizons again.
    Resume {},
    /// Turn GP learning (online residual-model updates) on or off.
    GpLearning {
        /// On or off.
        enabled: bool,
    },
    /// Choose the delay-compensation mode.
    Compensation {
        /// The mode.
        #[schema(schema_with = super::schema::compensation_mode)]
        mode: CompensationMode,
    },
}

/// What a session call produced, for the session task to send, log and stream.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SessionOutput {
    /// Messages for the UAV, as JSON text.
    pub to_uav: Vec<String>,
    /// What the control logic reports: log samples, horizons sent, failsafe changes.
    pub events: Vec<SessionEvent>,
    /// Events of the session's own helpers (GP refits), logged as `(kind, detail)`.
    pub other_events: Vec<(String, serde_json::Value)>,
}

/// Why the service itself answers a UAV with an error message: the frame never reached
/// the session, or the session is gone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// A text frame larger than the protocol's limit.
    TooLarge,
    /// A binary frame (the protocol is JSON text).
    BinaryFrame,
    /// The control session failed.
    SessionFailed,
}

/// The control logic of one UAV's session, as the service drives it.
///
/// Every method gets the server clock (`now_nanos`, monotonic ns since the server
/// started). None may block on I/O; `on_tick` may be CPU-heavy (it runs on the
/// blocking pool).
pub trait ControlSession: Send + 'static {
    /// A text message from the UAV, already checked for size, read from the socket
    /// at `received_nanos` and handled at `now_nanos` (later if the session was busy).
    /// Parse errors and the like are answered with an error message in `to_uav`;
    /// the session survives.
    fn on_uav_text(&mut self, received_nanos: Nanos, now_nanos: Nanos, text: &str)
    -> SessionOutput;
    /// A UAV connection was attached (`true`) or dropped (`false`).
    fn on_link(&mut self, now_nanos: Nanos, connected: bool) -> SessionOutput;
    /// The 10 Hz control tick (MPC solve).
    fn on_tick(&mut self, now_nanos: Nanos) -> SessionOutput;
    /// Assigns a (validated) trajectory whose `t = 0` is server time `start_nanos`: now
    /// for an operator's assignment, later for a trajectory resumed after a hold.
    fn set_trajectory(&mut self, start_nanos: Nanos, trajectory: Trajectory) -> SessionOutput;
    /// Applies an operator command; `Err` says why it was refused.
    fn command(&mut self, now_nanos: Nanos, command: &UavCommand) -> Result<SessionOutput, String>;
    /// The session's status.
    fn status(&self) -> SessionStatus;
    /// The session settings, recorded with the flight.
    fn settings_json(&self) -> serde_json::Value;
    /// Where the UAV is predicted to be over the newest horizon, for the live
    /// separation check; `None` (the default) if the session has not planned.
    fn predicted_path(&self) -> Option<PredictedPath> {
        None
    }
}

/// A UAV's predicted path on the server clock: `positions_m[i]` at
/// `t0_server_nanos + i·dt_secs`, position 0 the compensated estimate `x̂(k)` and the
/// rest the MPC's predicted horizon `X(k)`.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictedPath {
    /// Time of position 0 (the tick the horizon was planned at), server clock.
    pub t0_server_nanos: Nanos,
    /// Step between positions, s.
    pub dt_secs: f64,
    /// Horizontal positions `[x, y]`, m.
    pub positions_m: Vec<[f64; 2]>,
}

/// Makes sessions, and the protocol's error messages for frames the service refuses.
pub trait SessionFactory: Send + Sync + 'static {
    /// A new session for this UAV, created at server time `now_nanos`; `Err` says why
    /// the factory's settings cannot make one.
    fn create(&self, uav_id: &str, now_nanos: Nanos) -> Result<Box<dyn ControlSession>, String>;
    /// The protocol's error message (JSON text) for `refusal`, with this detail.
    fn error_text(&self, refusal: Refusal, detail: &str) -> String;
}
