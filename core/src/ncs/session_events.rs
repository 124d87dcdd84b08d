//! What a server [`Session`](super::session::Session) call produces: the messages for the
//! UAV and the events a flight log, an operator stream or a viewer records, so the caller
//! only moves bytes, time and these values and re-derives nothing.
//!
//! - [`SessionEvent::Sample`]: one [`LogSample`] per accepted telemetry, in stamp order:
//!   a jitter buffer ([`super::jitter_buffer`]) puts telemetry that overtook each other
//!   back in order within `jitter_window_secs` of stamps; duplicates and samples later
//!   than that log nothing. A sample is emitted when its successor in stamp order is
//!   released, because its input is the mean of what the UAV applied until then
//!   ([`mean_applied_input`]). The last one before a disconnect is emitted with the
//!   command it reported.
//! - [`SessionEvent::Implausible`]: telemetry no multirotor could produce (not used).
//! - [`SessionEvent::HorizonSent`]: the horizon as it went out.
//! - [`SessionEvent::Failsafe`]: the UAV's reported failsafe state changed.

use serde::{Deserialize, Serialize};

use super::messages::{FailsafeReason, FailsafeStatus, Horizon, ServerToUav, Telemetry};
use crate::Nanos;

/// One logged sample of a flight: the measured state at a telemetry stamp and what the
/// UAV applied from then until the next sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LogSample {
    /// When the state was measured, server clock: the UAV's stamp placed with the clock
    /// offset the UAV reported, or the receive time before it has synced.
    pub stamp_server_nanos: Nanos,
    /// The same instant on the UAV's clock. Monotonic per UAV, unlike the server-clock
    /// placement, which moves with the offset estimate (the GP learner's time axis).
    pub stamp_uav_nanos: Nanos,
    /// Measured state `[x, y, vx, vy]`, m and m/s.
    pub state: [f64; 4],
    /// The input `[ux, uy]` the UAV applied from this sample to the next, as a
    /// time-weighted mean ([`mean_applied_input`]), m/s; for the last sample before a
    /// disconnect, the command it reported.
    pub input: [f64; 2],
    /// The trajectory's desired position `[x, y]` at the stamp, m.
    pub desired: [f64; 2],
    /// Mean measured uplink delay τu when the sample arrived, s.
    pub tau_u_secs: Option<f64>,
    /// Mean measured downlink delay τd when the sample arrived, s.
    pub tau_d_secs: Option<f64>,
    /// The UAV's failsafe state at the sample.
    pub failsafe: FailsafeStatus,
}

/// Something a session did that a log or a viewer records.
#[derive(Debug, Clone, PartialEq)]
pub enum SessionEvent {
    /// A flight-log sample (see [`LogSample`]).
    Sample(LogSample),
    /// A horizon sent to the UAV, exactly as sent (its stamp is the tick time).
    HorizonSent(Horizon),
    /// Telemetry no multirotor could produce; refused for the estimate and the log.
    Implausible {
        /// Its stamp, server clock.
        stamp_server_nanos: Nanos,
        /// Its `seq`.
        seq: u64,
        /// What gave it away.
        reason: Implausibility,
    },
    /// The UAV reported a different failsafe state (or reason) than before.
    Failsafe {
        /// The stamp of the telemetry that reported it, server clock.
        stamp_server_nanos: Nanos,
        /// The new state.
        status: FailsafeStatus,
        /// Why, if on.
        reason: Option<FailsafeReason>,
    },
}

/// Why telemetry was flagged as physically implausible.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Implausibility {
    /// The reported velocity's magnitude is above the limit.
    ReportedSpeed {
        /// `|v|`, m/s.
        speed_mps: f64,
    },
    /// The position moved further from the previous sample than the limit allows.
    PositionJump {
        /// Distance, m.
        jump_m: f64,
        /// Between the stamps, s.
        dt_secs: f64,
        /// The speed it would take, m/s (over at least 1 ms).
        speed_mps: f64,
    },
}

/// What one call into a session produced.
#[derive(Debug, Clone, PartialEq, Default)]
#[must_use = "the messages must be sent to the UAV"]
pub struct SessionOutput {
    /// Messages for the UAV, in order.
    pub to_uav: Vec<ServerToUav>,
    /// Events for the log, the operators and viewers, in order.
    pub events: Vec<SessionEvent>,
}

impl SessionOutput {
    /// One message for the UAV, no events.
    pub fn message(message: ServerToUav) -> Self {
        Self {
            to_uav: vec![message],
            events: Vec::new(),
        }
    }

    /// The horizon among the messages, if the call sent one.
    pub fn horizon(&self) -> Option<&Horizon> {
        self.to_uav.iter().find_map(|m| match m {
            ServerToUav::Horizon(h) => Some(h),
            _ => None,
        })
    }
}

/// Pairs consecutive accepted telemetry into [`LogSample`]s: a sample waits for its
/// successor, which says what the UAV applied in between.
#[derive(Debug, Clone, Default)]
pub(crate) struct SamplePairing {
    pending: Option<(Telemetry, LogSample)>,
}

impl SamplePairing {
    /// Takes the newest telemetry `t` and its sample (with the reported command as the
    /// input); returns the previous sample, its input now the mean applied until `t`.
    /// `step_secs` is the UAV's horizon step (the model step).
    pub(crate) fn push(
        &mut self,
        t: Telemetry,
        sample: LogSample,
        step_secs: f64,
    ) -> Option<LogSample> {
        let done = self.pending.take().map(|(prev, mut done)| {
            done.input = mean_applied_input(&prev, &t, step_secs);
            done
        });
        self.pending = Some((t, sample));
        done
    }

    /// The link ended: the waiting sample, with the command it reported (nothing follows
    /// it on this connection).
    pub(crate) fn flush(&mut self) -> Option<LogSample> {
        self.pending.take().map(|(_, sample)| sample)
    }
}

/// The mean of the command the UAV applied between two telemetry samples — what a
/// zero-order-hold log (`input[k]` held over `[t_k, t_{k+1})`) should record.
///
/// The UAV holds each horizon step's input for one model step `step_secs` and its
/// steps do not line up with the telemetry stamps: a command reported at `t_{k+1}`
/// usually started part-way through `[t_k, t_{k+1})`. Telemetry says where: `fraction`
/// of the step had passed at `t_{k+1}`, or the horizon itself only became active at
/// `active_since`. Logging the reported command as if it started at `t_k` would make
/// every input look late by half a sample on average — the data would show a faster
/// velocity loop than the true one (found by running the discrepancy workflow on
/// stored flights). In failsafe there is no step information and the command is
/// taken to switch at `t_{k+1}`.
pub fn mean_applied_input(prev: &Telemetry, next: &Telemetry, step_secs: f64) -> [f64; 2] {
    let (t0, t1) = (prev.stamp_uav_nanos as f64, next.stamp_uav_nanos as f64);
    if t1 <= t0 || prev.command == next.command {
        return prev.command;
    }
    let switch = match next.applied {
        Some(a) => {
            (t1 - a.fraction.clamp(0.0, 1.0) * step_secs * 1e9).max(a.active_since_uav_nanos as f64)
        }
        None => t1,
    }
    .clamp(t0, t1);
    let w = (switch - t0) / (t1 - t0);
    [
        w * prev.command[0] + (1.0 - w) * next.command[0],
        w * prev.command[1] + (1.0 - w) * next.command[1],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ncs::messages::AppliedInput;

    fn telemetry(stamp_ms: i64, command: [f64; 2], applied: Option<(f64, i64)>) -> Telemetry {
        Telemetry {
            seq: 0,
            stamp_uav_nanos: stamp_ms * 1_000_000,
            state: [0.0; 4],
            command,
            applied: applied.map(|(fraction, since_ms)| AppliedInput {
                horizon_seq: 1,
                index: 0,
                fraction,
                active_since_uav_nanos: since_ms * 1_000_000,
            }),
            failsafe: FailsafeStatus::default(),
            failsafe_reason: None,
            clock_offset_nanos: None,
            clock_rtt_nanos: None,
        }
    }

    #[test]
    fn the_mean_input_weights_each_command_by_how_long_it_was_applied() {
        // Samples at 0 and 50 ms; the new command's 100 ms step was 30 % in at 50 ms,
        // so it started at 20 ms: 20 ms of the old command, 30 ms of the new.
        let a = telemetry(0, [1.0, 0.0], Some((0.5, -1000)));
        let b = telemetry(50, [0.0, 1.0], Some((0.3, -1000)));
        let m = mean_applied_input(&a, &b, 0.1);
        assert!(
            (m[0] - 0.4).abs() < 1e-12 && (m[1] - 0.6).abs() < 1e-12,
            "{m:?}"
        );
        // A horizon that became active at 40 ms started the new command then.
        let b = telemetry(50, [0.0, 1.0], Some((0.3, 40)));
        let m = mean_applied_input(&a, &b, 0.1);
        assert!((m[0] - 0.8).abs() < 1e-12, "{m:?}");
        // A step that started before the previous sample: clamped, all new command...
        let b = telemetry(50, [0.0, 1.0], Some((0.9, -1000)));
        assert_eq!(mean_applied_input(&a, &b, 0.1), [0.0, 1.0]);
        // ...in failsafe (no step information) the switch is taken at the new sample,
        // and an unchanged command or out-of-order stamps keep the old one.
        let b = telemetry(50, [0.0, 1.0], None);
        assert_eq!(mean_applied_input(&a, &b, 0.1), [1.0, 0.0]);
        let b = telemetry(50, [1.0, 0.0], Some((0.3, -1000)));
        assert_eq!(mean_applied_input(&a, &b, 0.1), [1.0, 0.0]);
        let b = telemetry(0, [0.0, 1.0], Some((0.3, -1000)));
        assert_eq!(mean_applied_input(&a, &b, 0.1), [1.0, 0.0]);
    }
}
