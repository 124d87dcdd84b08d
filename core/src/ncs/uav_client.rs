//! The UAV side of the connection, as a pure state machine.
//!
//! The caller runs the inner loop: every `1/inner_loop_hz` it calls
//! [`UavClient::on_tick`] with the UAV's own clock and its measured state, hands the
//! returned command to the velocity controller, and sends the returned messages. Every
//! message from the server goes to [`UavClient::on_text`] / [`UavClient::on_message`]
//! with the time it arrived.
//!
//! Lifecycle: [`UavClient::connect`] produces `hello` (repeated every second until a
//! `welcome` arrives, in case it is lost); after `welcome` the client runs clock sync
//! (a burst, then periodic) and sends telemetry at `telemetry_hz`. Until horizons arrive
//! and the clock is synced the uplink compensator holds position (failsafe).

use serde::{Deserialize, Serialize};

use crate::model::State;
use crate::{Nanos, secs_to_nanos};

use super::clock_sync::{ClockSyncClient, ClockSyncSettings, ReplyOutcome};
use super::messages::{
    ErrorCode, MessageLimits, PROTOCOL_VERSION, ProtocolError, ServerToUav, Telemetry, UavToServer,
    input_to_wire, parse_server_message, state_to_wire,
};
use super::uplink::{HorizonOutcome, UplinkCommand, UplinkCompensator, UplinkSettings};

/// UAV client settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UavClientSettings {
    /// The UAV's id.
    pub uav_id: String,
    /// Inner-loop rate, Hz. Default 100 (the thesis's motion-capture rate).
    pub inner_loop_hz: f64,
    /// Telemetry rate, Hz. Default 20.
    pub telemetry_hz: f64,
    /// `hello` is repeated at this interval until `welcome`, s. Default 1.
    pub hello_retry_secs: f64,
    /// Clock sync.
    pub clock_sync: ClockSyncSettings,
    /// Uplink compensator and failsafe.
    pub uplink: UplinkSettings,
    /// Limits on incoming messages.
    pub limits: MessageLimits,
}

impl Default for UavClientSettings {
    fn default() -> Self {
        Self {
            uav_id: "uav-1".to_string(),
            inner_loop_hz: 100.0,
            telemetry_hz: 20.0,
            hello_retry_secs: 1.0,
            clock_sync: ClockSyncSettings::default(),
            uplink: UplinkSettings::default(),
            limits: MessageLimits::default(),
        }
    }
}

/// Invalid client settings.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UavClientError {
    /// A rate or interval is not positive.
    #[error("invalid UAV client setting `{field}`: must be finite and > 0")]
    InvalidSetting {
        /// The field.
        field: &'static str,
    },
    /// Clock-sync settings.
    #[error(transparent)]
    ClockSync(#[from] super::clock_sync::ClockSyncSettingsError),
    /// Uplink settings.
    #[error(transparent)]
    Uplink(#[from] super::uplink::UplinkSettingsError),
}

/// The result of one inner-loop step.
#[derive(Debug, Clone, PartialEq)]
pub struct ClientTick {
    /// Velocity command for the velocity loop, with where it came from.
    pub uplink: UplinkCommand,
    /// Messages to send now.
    pub outgoing: Vec<UavToServer>,
}

/// The UAV-side state machine.
#[derive(Debug, Clone)]
pub struct UavClient {
    settings: UavClientSettings,
    clock: ClockSyncClient,
    uplink: UplinkCompensator,
    welcomed: bool,
    last_hello_uav_nanos: Option<Nanos>,
    telemetry_seq: u64,
    last_telemetry_uav_nanos: Option<Nanos>,
    last_error: Option<(ErrorCode, String)>,
    last_outcome: Option<HorizonOutcome>,
    horizons_out_of_range: u64,
}

impl UavClient {
    /// A client that has not connected yet.
    pub fn new(settings: UavClientSettings) -> Result<Self, UavClientError> {
        for (field, v) in [
            ("inner_loop_hz", settings.inner_loop_hz),
            ("telemetry_hz", settings.telemetry_hz),
            ("hello_retry_secs", settings.hello_retry_secs),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(UavClientError::InvalidSetting { field });
            }
        }
        Ok(Self {
            clock: ClockSyncClient::new(settings.clock_sync)?,
            uplink: UplinkCompensator::new(settings.uplink)?,
            settings,
            welcomed: false,
            last_hello_uav_nanos: None,
            telemetry_seq: 0,
            last_telemetry_uav_nanos: None,
            last_error: None,
            last_outcome: None,
            horizons_out_of_range: 0,
        })
    }

    /// The settings.
    pub fn settings(&self) -> &UavClientSettings {
        &self.settings
    }

    /// (Re)connects: returns the `hello`. Clock-sync samples and the horizon in use are
    /// kept across a reconnect.
    pub fn connect(&mut self, now_uav_nanos: Nanos) -> Vec<UavToServer> {
        self.welcomed = false;
        self.last_hello_uav_nanos = Some(now_uav_nanos);
        vec![self.hello()]
    }

    fn hello(&self) -> UavToServer {
        UavToServer::Hello {
            uav_id: self.settings.uav_id.clone(),
            protocol_version: PROTOCOL_VERSION,
            inner_loop_hz: self.settings.inner_loop_hz,
            telemetry_hz: self.settings.telemetry_hz,
        }
    }

    /// A text frame from the server. A malformed one is refused (and not answered: the
    /// server is the authority; the caller may log the error).
    pub fn on_text(
        &mut self,
        text: &str,
        now_uav_nanos: Nanos,
    ) -> Result<Vec<UavToServer>, ProtocolError> {
        let msg = parse_server_message(text, &self.settings.limits)?;
        Ok(self.on_message(msg, now_uav_nanos))
    }

    /// A parsed message from the server, received at `now_uav_nanos`.
    pub fn on_message(&mut self, msg: ServerToUav, now_uav_nanos: Nanos) -> Vec<UavToServer> {
        if msg.validate(&self.settings.limits).is_err() {
            return Vec::new();
        }
        match msg {
            ServerToUav::Welcome { .. } => {
                self.welcomed = true;
            }
            reply @ ServerToUav::ClockSyncReply { .. } => {
                let _: ReplyOutcome = self.clock.on_reply(&reply, now_uav_nanos);
            }
            ServerToUav::Horizon(h) => {
                // A stamp outside the window around the synced clock is a glitch: taken
                // as the newest, it would shadow every real horizon while it is ahead.
                // Before sync it cannot be judged; `on_tick` checks it once synced.
                let now_server = self.clock.to_server_nanos(now_uav_nanos);
                let outcome = match now_server.map(|now| {
                    self.settings.limits.check_stamp(
                        "stamp_server_nanos",
                        Some(h.stamp_server_nanos),
                        now,
                    )
                }) {
                    Some(Err(_)) => {
                        self.horizons_out_of_range += 1;
                        HorizonOutcome::OutOfRange
                    }
                    _ => self.uplink.on_horizon(h, now_uav_nanos),
                };
                self.last_outcome = Some(outcome);
            }
            ServerToUav::Command { command } => self.uplink.on_command(command),
            ServerToUav::Error { code, message } => self.last_error = Some((code, message)),
        }
        Vec::new()
    }

    /// One inner-loop step at `now_uav_nanos` with the measured state: the command to
    /// apply until the next step, and the messages to send.
    pub fn on_tick(&mut self, now_uav_nanos: Nanos, measured: &State) -> ClientTick {
        let mut outgoing = Vec::new();
        if !self.welcomed {
            let retry = secs_to_nanos(self.settings.hello_retry_secs);
            if self
                .last_hello_uav_nanos
                .is_none_or(|t| now_uav_nanos.saturating_sub(t) >= retry)
            {
                self.last_hello_uav_nanos = Some(now_uav_nanos);
                outgoing.push(self.hello());
            }
        } else if let Some(req) = self.clock.poll(now_uav_nanos) {
            outgoing.push(req);
        }
        let now_server = self.clock.to_server_nanos(now_uav_nanos);
        if let Some(now) = now_server {
            let ahead = secs_to_nanos(self.settings.limits.max_stamp_ahead_secs);
            if self
                .uplink
                .active_horizon()
                .is_some_and(|h| h.stamp_server_nanos.saturating_sub(now) > ahead)
            {
                // Accepted before the clock was synced, and in the future by it.
                self.horizons_out_of_range += 1;
                self.uplink.discard_active();
            }
        }
        let uplink = self.uplink.step(now_uav_nanos, now_server, measured);
        if self.welcomed && self.telemetry_due(now_uav_nanos) {
            self.last_telemetry_uav_nanos = Some(now_uav_nanos);
            let seq = self.telemetry_seq;
            self.telemetry_seq += 1;
            outgoing.push(UavToServer::Telemetry(Telemetry {
                seq,
                stamp_uav_nanos: now_uav_nanos,
                state: state_to_wire(measured),
                command: input_to_wire(&uplink.command),
                applied: uplink.applied,
                failsafe: uplink.failsafe,
                failsafe_reason: uplink.failsafe_reason,
                clock_offset_nanos: self.clock.offset_nanos_at(now_uav_nanos),
                clock_rtt_nanos: self.clock.estimate().map(|e| e.best_delay_nanos),
            }));
        }
        ClientTick { uplink, outgoing }
    }

    fn telemetry_due(&self, now_uav_nanos: Nanos) -> bool {
        // Half an inner period of slack so a clock that ticks a hair fast does not skip
        // every other telemetry slot.
        let period = 1.0 / self.settings.telemetry_hz - 0.5 / self.settings.inner_loop_hz;
        self.last_telemetry_uav_nanos
            .is_none_or(|t| now_uav_nanos.saturating_sub(t) >= secs_to_nanos(period.max(0.0)))
    }

    /// Whether `welcome` has arrived on this connection.
    pub fn welcomed(&self) -> bool {
        self.welcomed
    }

    /// Clock sync.
    pub fn clock(&self) -> &ClockSyncClient {
        &self.clock
    }

    /// The uplink compensator.
    pub fn uplink(&self) -> &UplinkCompensator {
        &self.uplink
    }

    /// The last error the server sent.
    pub fn last_error(&self) -> Option<&(ErrorCode, String)> {
        self.last_error.as_ref()
    }

    /// What happened to the last horizon received.
    pub fn last_horizon_outcome(&self) -> Option<HorizonOutcome> {
        self.last_outcome
    }

    /// Horizons refused or dropped because their stamp lay outside the window around
    /// the synced clock ([`MessageLimits::check_stamp`]).
    pub fn horizons_out_of_range(&self) -> u64 {
        self.horizons_out_of_range
    }
}
