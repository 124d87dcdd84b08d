//! The server side of one UAV's connection, as a pure state machine.
//!
//! Messages in ([`Session::on_text`] / [`Session::on_message`]), time as an argument
//! (`now_server_nanos`, the server's clock), and out of every call a [`SessionOutput`]:
//! the messages for the UAV and the [`SessionEvent`]s a log or a viewer records (one
//! [`LogSample`](super::session_events::LogSample) per accepted telemetry, each horizon
//! sent, failsafe changes). The caller (the virtual-time harness or the service's session
//! task) calls [`Session::on_tick`] at the MPC rate (10 Hz in the thesis); each tick
//! estimates the current state with the downlink compensator, plans over `H` steps and
//! sends the [`Horizon`].
//!
//! Clock sync on this side is only stamping: the reply carries the receive time `t1`
//! and the send time `t2` (both `now` here; a live service that can stamp later should
//! build the reply with [`super::clock_sync::clock_sync_reply`]).

use std::collections::VecDeque;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::model::nominal::NominalParams;
use crate::model::{Dynamics, Input, State};
use crate::trajectory::Trajectory;
use crate::{Nanos, nanos_to_secs, secs_to_nanos};

use super::downlink::{
    CompensationMode, DownlinkCompensator, DownlinkEstimate, DownlinkSample, DownlinkSettings,
    InvalidDownlinkSetting, SampleOutcome,
};
use super::jitter_buffer::{Admission, JitterBuffer};
use super::messages::{
    FailsafeReason, FailsafeStatus, Horizon, MessageLimits, PROTOCOL_VERSION, ProtocolError,
    ServerToUav, Telemetry, UavCommand, UavToServer, input_from_wire, input_to_wire,
    parse_uav_message, state_from_wire, state_to_wire,
};
use super::planner::{Plan, PlanRequest, PlanStatus, Planner};
use super::session_events::{
    Implausibility, LogSample, SamplePairing, SessionEvent, SessionOutput,
};

/// Session settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SessionSettings {
    /// Delay compensation (also tells the UAV whether to compensate the uplink).
    /// Default [`CompensationMode::Exact`].
    pub compensation: CompensationMode,
    /// MPC horizon `H`, steps. Default 20 (the thesis). The step is the model's
    /// `dt_secs` (0.1 s in the thesis).
    pub horizon_len: usize,
    /// Send the predicted states `X(k)` with each horizon (for dashboards). Default true.
    pub send_predicted: bool,
    /// Downlink compensator settings.
    pub downlink: DownlinkSettings,
    /// Limits on incoming messages.
    pub limits: MessageLimits,
    /// Tracking RMSE is computed over the telemetry of the last this many seconds.
    /// Default 60.
    pub rmse_window_secs: f64,
    /// Telemetry is logged in stamp order after a window of this many seconds of stamps,
    /// so samples that overtook each other on the link are logged (and learned from)
    /// too; one that arrives later than that is not logged. 0: only the newest by stamp
    /// is logged, at once. Default 0.5 (the thesis's link reorders within ±0.4 s).
    pub jitter_window_secs: f64,
    /// Telemetry reporting a speed above this, or a position jump from the previous
    /// sample that would need it, is implausible for a multirotor: flagged
    /// ([`SessionEvent::Implausible`]), counted, and neither used for the estimate nor
    /// logged, m/s. Default 50.
    pub max_plausible_speed_mps: f64,
    /// Position noise allowed on top of the jump rule, m. Default 1.
    pub position_noise_m: f64,
}

impl Default for SessionSettings {
    fn default() -> Self {
        Self {
            compensation: CompensationMode::Exact,
            horizon_len: 20,
            send_predicted: true,
            downlink: DownlinkSettings::default(),
            limits: MessageLimits::default(),
            rmse_window_secs: 60.0,
            jitter_window_secs: 0.5,
            max_plausible_speed_mps: 50.0,
            position_noise_m: 1.0,
        }
    }
}

/// Why a session could not be built or changed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SessionError {
    /// A setting is out of range.
    #[error("invalid session setting `{field}`: {reason}")]
    InvalidSetting {
        /// The field.
        field: &'static str,
        /// The rule it breaks.
        reason: &'static str,
    },
    /// A downlink compensator setting (`SessionSettings::downlink`) is out of range.
    #[error(transparent)]
    Downlink(#[from] InvalidDownlinkSetting),
}

/// What the API shows about a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionStats {
    /// The UAV's id.
    pub uav_id: String,
    /// `hello` received on the current connection.
    pub connected: bool,
    /// Server time of the last message from the UAV.
    pub last_seen_server_nanos: Option<Nanos>,
    /// Mean measured uplink delay, s.
    pub tau_u_secs: Option<f64>,
    /// Mean measured downlink delay, s.
    pub tau_d_secs: Option<f64>,
    /// The UAV's clock offset `server − uav`, ns, as last reported.
    pub clock_offset_nanos: Option<Nanos>,
    /// Round trip of the UAV's best recent clock-sync exchange, ns.
    pub clock_rtt_nanos: Option<Nanos>,
    /// The UAV's failsafe state, as last reported.
    pub failsafe: FailsafeStatus,
    /// Why, if on.
    pub failsafe_reason: Option<FailsafeReason>,
    /// X-RMSE of the reported positions against the trajectory over the window, m.
    pub tracking_rmse_x_m: Option<f64>,
    /// Y-RMSE, m.
    pub tracking_rmse_y_m: Option<f64>,
    /// XY-RMSE `sqrt(x² + y²)` (as the thesis's Table 5.1), m.
    pub tracking_rmse_xy_m: Option<f64>,
    /// The model in use.
    pub model: String,
    /// The planner in use.
    pub planner: String,
    /// Compensation mode.
    pub compensation: CompensationMode,
    /// Last reported state `[x, y, vx, vy]`.
    pub last_state: Option<[f64; 4]>,
    /// Last compensated estimate `x̂(k)`.
    pub last_estimate: Option<[f64; 4]>,
    /// Outcome of the last plan.
    pub last_plan_status: Option<PlanStatus>,
    /// Horizons sent.
    pub horizons_sent: u64,
    /// Telemetry messages accepted.
    pub telemetry_received: u64,
    /// Incoming messages refused with an error.
    pub messages_refused: u64,
    /// Of those, telemetry whose stamp or `active_since` (placed with the reported
    /// offset) lay outside the window around the server clock.
    pub stamps_out_of_range: u64,
    /// Log samples emitted ([`SessionEvent::Sample`]).
    pub samples_logged: u64,
    /// Accepted telemetry that arrived after the jitter window: not logged.
    pub telemetry_late: u64,
    /// Accepted telemetry flagged as physically implausible: not used.
    pub telemetry_implausible: u64,
}

impl SessionStats {
    /// The session's best knowledge of the current state: the compensated estimate
    /// `x̂(k)` of the last tick, else the last reported state.
    pub fn state(&self) -> Option<[f64; 4]> {
        self.last_estimate.or(self.last_state)
    }

    /// The failsafe in force, `None` when it is off.
    pub fn failsafe_on(&self) -> Option<FailsafeStatus> {
        (self.failsafe != FailsafeStatus::Off).then_some(self.failsafe)
    }
}

/// How many entries a session's internal collections hold (each is bounded by a
/// constant or a setting, whatever the UAV sends).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SessionSizes {
    /// Sent horizons kept for replay (at most [`super::downlink::MAX_SENT`]).
    pub sent_horizons: usize,
    /// Telemetry held by the jitter buffer (at most [`super::jitter_buffer::MAX_HELD`]).
    pub held_for_log: usize,
    /// Entries of the tracking-RMSE window (at most [`MAX_TRACKING`]).
    pub tracking: usize,
}

/// One planning problem taken out of a session by [`Session::prepare_plan`].
#[derive(Clone)]
pub struct PlanJob {
    /// The tick time: `u(k|k)` of the resulting horizon starts here (server clock).
    pub stamp_server_nanos: Nanos,
    /// `x̂(k)`.
    pub x0: State,
    /// `x_d(k+i)`, i = 0..=H.
    pub reference: Vec<State>,
    /// The model in use at the tick.
    pub model: Arc<dyn Dynamics>,
    /// The compensation mode at the tick.
    pub compensation: CompensationMode,
    /// The command in force at `x0` (the one `u(k|k)` replaces).
    pub applied: Input,
}

impl PlanJob {
    /// Solves the job with `planner`.
    pub fn solve(&self, planner: &mut dyn Planner) -> Plan {
        planner.plan(&PlanRequest {
            x0: self.x0,
            reference: &self.reference,
            model: self.model.as_ref(),
            applied: self.applied,
        })
    }
}

/// The server-side state machine for one UAV.
pub struct Session {
    uav_id: String,
    settings: SessionSettings,
    model: Arc<dyn Dynamics>,
    planner: Box<dyn Planner>,
    trajectory: Trajectory,
    trajectory_start_server_nanos: Nanos,
    downlink: DownlinkCompensator,
    connected: bool,
    next_horizon_seq: u64,
    last_seen_server_nanos: Option<Nanos>,
    /// Server time of the last telemetry accepted (inside the time window): the
    /// session's own measure of how stale its state estimate is, whatever the stamps say.
    last_accepted_server_nanos: Option<Nanos>,
    last_telemetry: Option<Telemetry>,
    last_estimate: Option<DownlinkEstimate>,
    last_horizon: Option<Horizon>,
    last_plan_status: Option<PlanStatus>,
    /// Accepted telemetry put back in stamp order before it is logged.
    jitter: JitterBuffer<(Telemetry, LogSample)>,
    /// Logged telemetry waiting for its successor to become a log sample.
    pairing: SamplePairing,
    /// Stamp and position of the previous telemetry, for the jump rule.
    previous_position: Option<(Nanos, [f64; 2])>,
    tracking: VecDeque<(Nanos, f64, f64)>,
    horizons_sent: u64,
    telemetry_received: u64,
    messages_refused: u64,
    stamps_out_of_range: u64,
    samples_logged: u64,
    telemetry_late: u64,
    telemetry_implausible: u64,
}

/// Most entries of the tracking window, whatever the stamps (60 s at 200 Hz).
pub const MAX_TRACKING: usize = 12_000;

impl Session {
    /// A session for `uav_id` flying `trajectory` from `now_server_nanos` on. The
    /// trajectory must already be validated against the service's limits.
    /// `nominal_params` are used for the fractional steps of the downlink compensator.
    pub fn new(
        uav_id: impl Into<String>,
        settings: SessionSettings,
        nominal_params: NominalParams,
        model: Arc<dyn Dynamics>,
        planner: Box<dyn Planner>,
        trajectory: Trajectory,
        now_server_nanos: Nanos,
    ) -> Result<Self, SessionError> {
        if settings.horizon_len == 0 || settings.horizon_len > settings.limits.max_horizon_len {
            return Err(SessionError::InvalidSetting {
                field: "horizon_len",
                reason: "must be in 1..=limits.max_horizon_len",
            });
        }
        if !(settings.rmse_window_secs.is_finite() && settings.rmse_window_secs > 0.0) {
            return Err(SessionError::InvalidSetting {
                field: "rmse_window_secs",
                reason: "must be finite and > 0",
            });
        }
        for (field, value) in [
            ("jitter_window_secs", settings.jitter_window_secs),
            ("max_plausible_speed_mps", settings.max_plausible_speed_mps),
            ("position_noise_m", settings.position_noise_m),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SessionError::InvalidSetting {
                    field,
                    reason: "must be finite and ≥ 0",
                });
            }
        }
        settings.downlink.validate()?;
        let dt = model.dt_secs();
        if !(dt.is_finite() && dt > 0.0) {
            return Err(SessionError::InvalidSetting {
                field: "model.dt_secs",
                reason: "must be finite and > 0",
            });
        }
        Ok(Self {
            uav_id: uav_id.into(),
            downlink: DownlinkCompensator::new(settings.downlink, nominal_params),
            settings,
            model,
            planner,
            trajectory,
            trajectory_start_server_nanos: now_server_nanos,
            connected: false,
            next_horizon_seq: 0,
            last_seen_server_nanos: None,
            last_accepted_server_nanos: None,
            last_telemetry: None,
            last_estimate: None,
            last_horizon: None,
            last_plan_status: None,
            jitter: JitterBuffer::new(secs_to_nanos(settings.jitter_window_secs)),
            pairing: SamplePairing::default(),
            previous_position: None,
            tracking: VecDeque::new(),
            horizons_sent: 0,
            telemetry_received: 0,
            messages_refused: 0,
            stamps_out_of_range: 0,
            samples_logged: 0,
            telemetry_late: 0,
            telemetry_implausible: 0,
        })
    }

    /// The UAV's id.
    pub fn uav_id(&self) -> &str {
        &self.uav_id
    }

    /// The settings.
    pub fn settings(&self) -> &SessionSettings {
        &self.settings
    }

    /// A text frame from the UAV: parsed, validated, handled. A bad message is answered
    /// with [`ServerToUav::Error`] and changes nothing else.
    pub fn on_text(&mut self, text: &str, now_server_nanos: Nanos) -> SessionOutput {
        match parse_uav_message(text, &self.settings.limits) {
            Ok(msg) => self.on_message(msg, now_server_nanos),
            Err(e) => self.refuse(e.to_message()),
        }
    }

    fn refuse(&mut self, error: ServerToUav) -> SessionOutput {
        self.messages_refused += 1;
        SessionOutput::message(error)
    }

    /// A parsed message from the UAV (validated here again, cheaply, so callers that
    /// skip [`Session::on_text`] get the same guarantees).
    pub fn on_message(&mut self, msg: UavToServer, now_server_nanos: Nanos) -> SessionOutput {
        if let Err(e) = msg.validate(&self.settings.limits) {
            return self.refuse(e.to_message());
        }
        self.last_seen_server_nanos = Some(now_server_nanos);
        match msg {
            UavToServer::Hello { uav_id, .. } => {
                if uav_id != self.uav_id {
                    let message =
                        format!("this session is for UAV `{}`, not `{uav_id}`", self.uav_id);
                    return self.refuse(ServerToUav::Error {
                        code: super::messages::ErrorCode::Forbidden,
                        message,
                    });
                }
                // A repeated hello is a reconnect: the session carries on.
                self.connected = true;
                SessionOutput::message(ServerToUav::Welcome {
                    uav_id,
                    protocol_version: PROTOCOL_VERSION,
                    mpc_dt_secs: self.model.dt_secs(),
                    server_nanos: now_server_nanos,
                })
            }
            UavToServer::ClockSyncRequest { seq, t0_uav_nanos } => {
                // Answered even before `hello`: stamping is harmless and a reordering
                // link may deliver the first request ahead of the hello.
                SessionOutput::message(ServerToUav::ClockSyncReply {
                    seq,
                    t0_uav_nanos,
                    t1_server_nanos: now_server_nanos,
                    t2_server_nanos: now_server_nanos,
                })
            }
            UavToServer::Telemetry(t) => {
                if !self.connected {
                    return self
                        .refuse(ProtocolError::Unexpected("telemetry before hello").to_message());
                }
                match self.place_stamps(&t, now_server_nanos) {
                    Ok((stamp, active_since)) => SessionOutput {
                        to_uav: Vec::new(),
                        events: self.on_telemetry(t, stamp, active_since, now_server_nanos),
                    },
                    Err(e) => {
                        self.stamps_out_of_range += 1;
                        self.refuse(e.to_message())
                    }
                }
            }
        }
    }

    /// The telemetry's stamp and `active_since` on the server clock, each checked
    /// against the window around `now_server_nanos`. Without a clock estimate the
    /// stamp cannot be placed: the sample is taken as fresh (no compensation is possible
    /// until the UAV has synced).
    fn place_stamps(
        &self,
        t: &Telemetry,
        now_server_nanos: Nanos,
    ) -> Result<(Nanos, Option<Nanos>), ProtocolError> {
        let limits = &self.settings.limits;
        let Some(offset) = t.clock_offset_nanos else {
            return Ok((now_server_nanos, None));
        };
        let stamp = t.stamp_uav_nanos.checked_add(offset);
        limits.check_stamp(
            "stamp_uav_nanos + clock_offset_nanos",
            stamp,
            now_server_nanos,
        )?;
        let active_since = match t.applied {
            Some(a) => {
                let since = a.active_since_uav_nanos.checked_add(offset);
                limits.check_stamp(
                    "applied.active_since_uav_nanos + clock_offset_nanos",
                    since,
                    now_server_nanos,
                )?;
                since
            }
            None => None,
        };
        Ok((stamp.unwrap_or(now_server_nanos), active_since))
    }

    /// Whether a sample is physically implausible: a reported speed, or a jump from the
    /// previous sample (whatever its verdict: after a genuine position reset only the
    /// sample at the jump is lost, after one wild sample also the one that follows it),
    /// above `max_plausible_speed_mps`.
    fn implausibility(&mut self, t: &Telemetry, stamp: Nanos) -> Option<Implausibility> {
        let max = self.settings.max_plausible_speed_mps;
        let position = [t.state[0], t.state[1]];
        let previous = self.previous_position.replace((stamp, position));
        let speed_mps = t.state[2].hypot(t.state[3]);
        if speed_mps > max {
            return Some(Implausibility::ReportedSpeed { speed_mps });
        }
        let (before, was) = previous?;
        let dt_secs = nanos_to_secs(stamp.saturating_sub(before)).abs();
        let jump_m = (position[0] - was[0]).hypot(position[1] - was[1]);
        (jump_m > max * dt_secs + self.settings.position_noise_m).then(|| {
            Implausibility::PositionJump {
                jump_m,
                dt_secs,
                speed_mps: jump_m / dt_secs.max(1e-3),
            }
        })
    }

    /// Takes a telemetry sample into the tracking window, the downlink compensator (the
    /// newest by stamp is what the estimate starts from) and the jitter buffer, which
    /// hands it in stamp order to the log (see [`super::session_events`]).
    fn on_telemetry(
        &mut self,
        t: Telemetry,
        stamp: Nanos,
        active_since: Option<Nanos>,
        now_server_nanos: Nanos,
    ) -> Vec<SessionEvent> {
        self.telemetry_received += 1;
        if let Some(reason) = self.implausibility(&t, stamp) {
            self.telemetry_implausible += 1;
            return vec![SessionEvent::Implausible {
                stamp_server_nanos: stamp,
                seq: t.seq,
                reason,
            }];
        }
        self.last_accepted_server_nanos = Some(now_server_nanos);
        let state = state_from_wire(&t.state);
        let desired = self.trajectory.sample(nanos_to_secs(
            stamp.saturating_sub(self.trajectory_start_server_nanos),
        ));
        self.tracking
            .push_back((stamp, state[0] - desired[0], state[1] - desired[1]));
        let window_from = stamp.saturating_sub(secs_to_nanos(self.settings.rmse_window_secs));
        while self
            .tracking
            .front()
            .is_some_and(|(s, _, _)| *s < window_from)
            || self.tracking.len() > MAX_TRACKING
        {
            self.tracking.pop_front();
        }
        let sample = DownlinkSample {
            stamp_server_nanos: stamp,
            state,
            command: input_from_wire(&t.command),
            applied: t.applied,
            active_since_server_nanos: active_since,
        };
        let mut events = Vec::new();
        if self.downlink.on_sample(sample, now_server_nanos) == SampleOutcome::Newest {
            let before = self
                .last_telemetry
                .as_ref()
                .map_or((FailsafeStatus::Off, None), |p| {
                    (p.failsafe, p.failsafe_reason)
                });
            if (t.failsafe, t.failsafe_reason) != before {
                events.push(SessionEvent::Failsafe {
                    stamp_server_nanos: stamp,
                    status: t.failsafe,
                    reason: t.failsafe_reason,
                });
            }
            self.last_telemetry = Some(t.clone());
        }
        let logged = LogSample {
            stamp_server_nanos: stamp,
            stamp_uav_nanos: t.stamp_uav_nanos,
            state: t.state,
            input: t.command,
            desired: [desired[0], desired[1]],
            tau_u_secs: self.downlink.tau_u_secs(),
            tau_d_secs: self.downlink.tau_d_secs(),
            failsafe: t.failsafe,
        };
        let (admission, released) = self.jitter.push(stamp, now_server_nanos, (t, logged));
        if admission == Admission::Late {
            self.telemetry_late += 1;
        }
        self.log_in_order(released, &mut events);
        events
    }

    /// Pairs samples released by the jitter buffer (in stamp order) into log samples.
    fn log_in_order(
        &mut self,
        released: Vec<(Nanos, (Telemetry, LogSample))>,
        events: &mut Vec<SessionEvent>,
    ) {
        let dt = self.model.dt_secs();
        for (_, (t, logged)) in released {
            if let Some(done) = self.pairing.push(t, logged, dt) {
                self.samples_logged += 1;
                events.push(SessionEvent::Sample(done));
            }
        }
    }

    /// The MPC step at `now_server_nanos`: estimate `x̂(k)`, plan with the session's
    /// planner, send the horizon (a [`ServerToUav::Horizon`] and its
    /// [`SessionEvent::HorizonSent`]). Nothing before the first telemetry, when the newest
    /// telemetry is too old to roll forward, when no telemetry was accepted for
    /// `max_extrapolation_secs` of server time (stale by the session's own clock,
    /// whatever the stamps say; the UAV's failsafe then takes over), or when planning
    /// failed. Equivalent to [`Session::prepare_plan`], solving the job with the
    /// session's planner, and [`Session::finish_plan`].
    /// Telemetry the jitter buffer has held for its window is logged first
    /// ([`Session::release_held`]), whether a horizon is sent or not.
    pub fn on_tick(&mut self, now_server_nanos: Nanos) -> SessionOutput {
        let mut out = self.release_held(now_server_nanos);
        let Some(job) = self.prepare_plan(now_server_nanos) else {
            return out;
        };
        let plan = job.solve(self.planner.as_mut());
        let planned = self.finish_plan(&job, plan);
        out.to_uav.extend(planned.to_uav);
        out.events.extend(planned.events);
        out
    }

    /// Logs the telemetry that arrived at least the jitter window before
    /// `now_server_nanos` (and any stamped before it), so a UAV that goes quiet does not
    /// leave its last samples held. When no telemetry was accepted for the window (and
    /// the window is not 0), the last sample, which waits for its successor, is logged
    /// too, with the command it reported, as at a disconnect. [`Session::on_tick`] calls
    /// it; a caller that plans with [`Session::prepare_plan`] itself calls it on its tick.
    pub fn release_held(&mut self, now_server_nanos: Nanos) -> SessionOutput {
        let released = self.jitter.release_due(now_server_nanos);
        let mut events = Vec::new();
        self.log_in_order(released, &mut events);
        let window_nanos = secs_to_nanos(self.settings.jitter_window_secs);
        let quiet = window_nanos > 0
            && self.jitter.is_empty()
            && self
                .last_accepted_server_nanos
                .is_some_and(|t| now_server_nanos.saturating_sub(t) >= window_nanos);
        if quiet && let Some(last) = self.pairing.flush() {
            self.samples_logged += 1;
            events.push(SessionEvent::Sample(last));
        }
        SessionOutput {
            to_uav: Vec::new(),
            events,
        }
    }

    /// The first half of a tick: the compensated state and the reference, packaged so
    /// the solve can run elsewhere (e.g. on a blocking thread pool with its own
    /// planner) without borrowing the session.
    pub fn prepare_plan(&mut self, now_server_nanos: Nanos) -> Option<PlanJob> {
        if !self.fresh(now_server_nanos) {
            return None;
        }
        let mode = self.settings.compensation;
        let estimate = self
            .downlink
            .estimate(mode, self.model.as_ref(), now_server_nanos)?;
        self.last_estimate = Some(estimate);
        let dt = self.model.dt_secs();
        // A model with an input delay plans from the state the first input will meet,
        // `d` later (the estimate above), so the reference starts there too.
        let ahead_secs = match mode {
            CompensationMode::None => 0.0,
            _ => self.model.input_delay_secs().max(0.0),
        };
        let t0_secs =
            nanos_to_secs(now_server_nanos.saturating_sub(self.trajectory_start_server_nanos))
                + ahead_secs;
        let reference: Vec<State> = (0..=self.settings.horizon_len)
            .map(|i| self.trajectory.sample(t0_secs + i as f64 * dt))
            .collect();
        Some(PlanJob {
            stamp_server_nanos: now_server_nanos,
            x0: estimate.state,
            reference,
            model: Arc::clone(&self.model),
            compensation: mode,
            applied: estimate.command,
        })
    }

    /// Whether telemetry was accepted within `max_extrapolation_secs` of server time.
    fn fresh(&self, now_server_nanos: Nanos) -> bool {
        self.last_accepted_server_nanos.is_some_and(|t| {
            nanos_to_secs(now_server_nanos.saturating_sub(t))
                <= self.settings.downlink.max_extrapolation_secs
        })
    }

    /// The second half of a tick: records the plan as sent and sends the horizon.
    /// Nothing if the plan failed, is not finite, or is not newer than the last horizon
    /// sent (a late job must not go out after a newer one).
    pub fn finish_plan(&mut self, job: &PlanJob, plan: Plan) -> SessionOutput {
        self.last_plan_status = Some(plan.status);
        let finite = plan.inputs.iter().all(|u| u.iter().all(|v| v.is_finite()));
        let stale = self
            .last_horizon
            .as_ref()
            .is_some_and(|h| h.stamp_server_nanos >= job.stamp_server_nanos);
        if plan.status == PlanStatus::Failed || plan.inputs.is_empty() || !finite || stale {
            return SessionOutput::default();
        }
        let dt = job.model.dt_secs();
        let seq = self.next_horizon_seq;
        self.next_horizon_seq += 1;
        let horizon = Horizon {
            seq,
            stamp_server_nanos: job.stamp_server_nanos,
            dt_secs: dt,
            inputs: plan.inputs.iter().map(input_to_wire).collect(),
            predicted: if self.settings.send_predicted {
                plan.predicted.iter().map(state_to_wire).collect()
            } else {
                Vec::new()
            },
            compensate_uplink: job.compensation != CompensationMode::None,
        };
        self.horizons_sent += 1;
        self.downlink.record_sent(horizon.clone());
        self.last_horizon = Some(horizon.clone());
        SessionOutput {
            to_uav: vec![ServerToUav::Horizon(horizon.clone())],
            events: vec![SessionEvent::HorizonSent(horizon)],
        }
    }

    /// Assigns a new (validated) trajectory, starting at `now_server_nanos`.
    pub fn set_trajectory(&mut self, trajectory: Trajectory, now_server_nanos: Nanos) {
        self.trajectory = trajectory;
        self.trajectory_start_server_nanos = now_server_nanos;
        self.tracking.clear();
        self.planner.reset();
    }

    /// The trajectory and the server time its `t = 0` corresponds to.
    pub fn trajectory(&self) -> (&Trajectory, Nanos) {
        (&self.trajectory, self.trajectory_start_server_nanos)
    }

    /// Swaps the model (e.g. a refitted GP). Its step must stay the MPC step.
    pub fn set_model(&mut self, model: Arc<dyn Dynamics>) -> Result<(), SessionError> {
        if (model.dt_secs() - self.model.dt_secs()).abs() > 1e-12 {
            return Err(SessionError::InvalidSetting {
                field: "model.dt_secs",
                reason: "a swapped-in model must keep the MPC step",
            });
        }
        self.model = model;
        Ok(())
    }

    /// The model in use.
    pub fn model(&self) -> &Arc<dyn Dynamics> {
        &self.model
    }

    /// Swaps the planner.
    pub fn set_planner(&mut self, planner: Box<dyn Planner>) {
        self.planner = planner;
    }

    /// Changes the compensation mode (takes effect at the next tick).
    pub fn set_compensation(&mut self, mode: CompensationMode) {
        self.settings.compensation = mode;
    }

    /// An operator command to forward to the UAV.
    pub fn command(&self, command: UavCommand) -> ServerToUav {
        ServerToUav::Command { command }
    }

    /// The connection closed; the session (history, trajectory, delay statistics) stays
    /// for a reconnect, but not the newest sample: a fresh connection's telemetry is
    /// judged on its own. The last log sample has no successor on this connection: it
    /// is emitted with the command it reported.
    pub fn on_disconnect(&mut self) -> SessionOutput {
        self.connected = false;
        self.downlink.forget_latest();
        self.last_accepted_server_nanos = None;
        self.previous_position = None;
        let mut events = Vec::new();
        let held = self.jitter.flush();
        self.log_in_order(held, &mut events);
        self.jitter.reset();
        if let Some(last) = self.pairing.flush() {
            self.samples_logged += 1;
            events.push(SessionEvent::Sample(last));
        }
        SessionOutput {
            to_uav: Vec::new(),
            events,
        }
    }

    /// The downlink compensator (delay estimates, sent horizons).
    pub fn downlink(&self) -> &DownlinkCompensator {
        &self.downlink
    }

    /// The last horizon sent.
    pub fn last_horizon(&self) -> Option<&Horizon> {
        self.last_horizon.as_ref()
    }

    /// The last compensated estimate.
    pub fn last_estimate(&self) -> Option<&DownlinkEstimate> {
        self.last_estimate.as_ref()
    }

    /// The sizes of the internal collections.
    pub fn sizes(&self) -> SessionSizes {
        SessionSizes {
            sent_horizons: self.downlink.sent().count(),
            held_for_log: self.jitter.len(),
            tracking: self.tracking.len(),
        }
    }

    /// Everything the API shows.
    pub fn stats(&self) -> SessionStats {
        let n = self.tracking.len() as f64;
        let (sx, sy) = self
            .tracking
            .iter()
            .fold((0.0, 0.0), |(a, b), (_, ex, ey)| (a + ex * ex, b + ey * ey));
        let rmse = (n > 0.0).then(|| ((sx / n).sqrt(), (sy / n).sqrt()));
        let t = self.last_telemetry.as_ref();
        SessionStats {
            uav_id: self.uav_id.clone(),
            connected: self.connected,
            last_seen_server_nanos: self.last_seen_server_nanos,
            tau_u_secs: self.downlink.tau_u_secs(),
            tau_d_secs: self.downlink.tau_d_secs(),
            clock_offset_nanos: t.and_then(|t| t.clock_offset_nanos),
            clock_rtt_nanos: t.and_then(|t| t.clock_rtt_nanos),
            failsafe: t.map(|t| t.failsafe).unwrap_or_default(),
            failsafe_reason: t.and_then(|t| t.failsafe_reason),
            tracking_rmse_x_m: rmse.map(|r| r.0),
            tracking_rmse_y_m: rmse.map(|r| r.1),
            tracking_rmse_xy_m: rmse.map(|r| (r.0 * r.0 + r.1 * r.1).sqrt()),
            model: self.model.name(),
            planner: self.planner.name(),
            compensation: self.settings.compensation,
            last_state: t.map(|t| t.state),
            last_estimate: self.last_estimate.map(|e| state_to_wire(&e.state)),
            last_plan_status: self.last_plan_status,
            horizons_sent: self.horizons_sent,
            telemetry_received: self.telemetry_received,
            messages_refused: self.messages_refused,
            stamps_out_of_range: self.stamps_out_of_range,
            samples_logged: self.samples_logged,
            telemetry_late: self.telemetry_late,
            telemetry_implausible: self.telemetry_implausible,
        }
    }
}
