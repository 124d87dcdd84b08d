//! One tokio task per UAV runs that UAV's control session; this module holds the
//! seam to the control logic ([`ControlSession`]) and the task that drives it.
//!
//! The task owns the session and is the only thing that touches it. It receives
//! the UAV's messages (stamped with the server clock when they were *read*, so a
//! busy session does not distort clock sync), operator commands and a 10 Hz tick.
//! Each tick runs on the blocking pool (`spawn_blocking`): the MPC solve may take
//! tens of ms, and the WebSocket reader/writer tasks and every other session keep
//! running meanwhile; messages that arrive during a solve wait in the channel.
//! A UAV that reconnects attaches its new connection to the same task: the session,
//! its estimates and its flight continue.

use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;
use utoipa::ToSchema;

use crate::core::Nanos;
use crate::store::{Event, Horizon, LogRecord, NewFlight, Sample};
use crate::trajectory::Trajectory;

use super::operator::OperatorMsg;
use super::state::Shared;
use super::viz_feed;

/// An operator command for one UAV (`POST /api/uavs/{id}/command`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "command", rename_all = "snake_case")]
pub enum UavCommand {
    /// Stop following the trajectory and hold the current position.
    Hover,
    /// Land now (forwarded to the UAV, which descends and holds until `resume`).
    Land,
    /// Leave a commanded land/hold and fly the server's horizons again.
    Resume,
    /// Turn GP learning (online residual-model updates) on or off.
    GpLearning {
        /// On or off.
        enabled: bool,
    },
    /// Choose the delay-compensation mode.
    Compensation {
        /// The mode.
        mode: CompensationMode,
    },
}

/// Which delay compensation the session applies (mirrors the core's
/// `ncs::CompensationMode`, with an OpenAPI schema).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum CompensationMode {
    /// No compensation: the UAV applies the first input of the newest horizon and
    /// the MPC starts from the last received state (the thesis's case (a)).
    None,
    /// The thesis's compensation: uplink by horizon indexing, downlink by rolling
    /// the state forward assuming `u(k−i|k−i)` was applied.
    Thesis,
    /// Like `thesis`, but the downlink replays the inputs the UAV reports it applied.
    #[default]
    Exact,
}

/// What a session reports about itself, for `GET /api/uavs` and dashboards.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct SessionStatus {
    /// The server's current estimate of the state `[x, y, vx, vy]` (m, m/s).
    pub state: Option<[f64; 4]>,
    /// Estimated uplink delay τu, s.
    pub tau_u_secs: Option<f64>,
    /// Estimated downlink delay τd, s.
    pub tau_d_secs: Option<f64>,
    /// Estimated UAV clock minus server clock, s.
    pub clock_offset_secs: Option<f64>,
    /// The failsafe in force, if any (e.g. `link_lost`).
    pub failsafe: Option<String>,
    /// Position tracking RMSE over the flight so far, m.
    pub tracking_rmse_m: Option<f64>,
    /// The model the MPC uses.
    pub model: String,
    /// The trajectory being tracked.
    #[schema(value_type = Object)]
    pub trajectory: Option<Trajectory>,
    /// Whether GP learning is on.
    pub gp_learning: bool,
    /// The delay-compensation mode.
    pub compensation: CompensationMode,
}

/// One 10 Hz sample to log and stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickSample {
    /// Server-clock time the sample refers to (e.g. a telemetry stamp); `None`: now.
    pub t_nanos: Option<Nanos>,
    /// State used by the MPC `[x, y, vx, vy]`.
    pub state: [f64; 4],
    /// Input applied `[ux, uy]`, m/s.
    pub input: [f64; 2],
    /// Desired position `[x, y]`, m.
    pub desired: [f64; 2],
    /// Uplink delay estimate, s.
    pub tau_u_secs: Option<f64>,
    /// Downlink delay estimate, s.
    pub tau_d_secs: Option<f64>,
}

/// One horizon sent to the UAV, to log and stream.
#[derive(Debug, Clone, PartialEq)]
pub struct TickHorizon {
    /// Sequence number.
    pub seq: i64,
    /// `U(k)`, m/s.
    pub inputs: Vec<[f64; 2]>,
    /// `X(k)`.
    pub predicted: Vec<[f64; 4]>,
}

/// What a session call produced.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SessionOutput {
    /// Messages for the UAV, as JSON text.
    pub to_uav: Vec<String>,
    /// A sample for the log and the operators.
    pub sample: Option<TickSample>,
    /// A horizon for the log and the operators.
    pub horizon: Option<TickHorizon>,
    /// Events `(kind, detail)` for the log and the operators.
    pub events: Vec<(String, serde_json::Value)>,
}

/// The control logic of one UAV's session, as the service drives it. The real one
/// wraps the core's `ncs::Session`; tests plug in stubs.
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
    /// Assigns a (validated) trajectory.
    fn set_trajectory(&mut self, now_nanos: Nanos, trajectory: Trajectory) -> SessionOutput;
    /// Applies an operator command; `Err` says why it was refused.
    fn command(&mut self, now_nanos: Nanos, command: &UavCommand) -> Result<SessionOutput, String>;
    /// The session's status.
    fn status(&self) -> SessionStatus;
    /// The session settings, recorded with the flight.
    fn settings_json(&self) -> serde_json::Value;
}

/// Makes sessions, and the protocol's error message.
pub trait SessionFactory: Send + Sync + 'static {
    /// A new session for this UAV, created at server time `now_nanos`.
    fn create(&self, uav_id: &str, now_nanos: Nanos) -> Box<dyn ControlSession>;
    /// The protocol's error message (JSON text) with this code and detail, for
    /// errors the service detects before the session sees the message (oversized,
    /// binary frames).
    fn error_text(&self, code: &str, detail: &str) -> String;
}

/// Commands into a session task.
pub(crate) enum SessionCmd {
    Attach {
        conn_id: u64,
        out: mpsc::Sender<String>,
    },
    Detach {
        conn_id: u64,
    },
    Inbound {
        conn_id: u64,
        received_nanos: Nanos,
        text: String,
    },
    SetTrajectory {
        trajectory: Trajectory,
        done: oneshot::Sender<()>,
    },
    Command {
        command: UavCommand,
        done: oneshot::Sender<Result<(), String>>,
    },
}

/// What the REST API reads about a session, published by its task.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Published {
    pub status: SessionStatus,
    pub connected: bool,
    pub last_seen_nanos: Option<Nanos>,
    pub flight_id: Option<i64>,
}

/// The handle the fleet registry keeps for a session task.
#[derive(Debug, Clone)]
pub(crate) struct SessionHandle {
    pub tx: mpsc::Sender<SessionCmd>,
    pub published: watch::Receiver<Published>,
}

/// Starts the task for one UAV.
pub(crate) fn spawn_session(
    shared: Arc<Shared>,
    uav_id: String,
    session: Box<dyn ControlSession>,
) -> SessionHandle {
    let (tx, rx) = mpsc::channel(shared.config.session_queue);
    let (pub_tx, pub_rx) = watch::channel(Published {
        status: session.status(),
        ..Published::default()
    });
    let cancel = shared.cancel.clone();
    shared.tracker.spawn(run_session(
        shared.clone(),
        uav_id,
        session,
        rx,
        pub_tx,
        cancel,
    ));
    SessionHandle {
        tx,
        published: pub_rx,
    }
}

struct Task {
    shared: Arc<Shared>,
    uav_id: String,
    conn: Option<(u64, mpsc::Sender<String>)>,
    flight: Option<(i64, Nanos)>,
    published: watch::Sender<Published>,
    last_seen_nanos: Option<Nanos>,
    /// Positions of the newest predicted horizon, for the visualisation frames.
    horizon_xy: Vec<[f64; 2]>,
}

async fn run_session(
    shared: Arc<Shared>,
    uav_id: String,
    session: Box<dyn ControlSession>,
    mut rx: mpsc::Receiver<SessionCmd>,
    published: watch::Sender<Published>,
    cancel: CancellationToken,
) {
    let mut task = Task {
        shared: shared.clone(),
        uav_id,
        conn: None,
        flight: None,
        published,
        last_seen_nanos: None,
        horizon_xy: Vec::new(),
    };
    // `Option` so the tick can move the session to the blocking pool and back.
    let mut session = Some(session);
    let period_us = (shared.config.tick_period_secs * 1e6) as u64;
    let mut interval =
        tokio::time::interval(Duration::from_secs_f64(shared.config.tick_period_secs));
    // A slow solve delays the next tick instead of causing a burst of catch-up ticks.
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = cancel.cancelled() => break,
            cmd = rx.recv() => {
                let Some(cmd) = cmd else { break };
                let Some(s) = session.as_mut() else { break };
                task.handle(s.as_mut(), cmd).await;
            }
            _ = interval.tick() => {
                // Nothing to control before the UAV's first connection.
                if task.flight.is_none() {
                    continue;
                }
                let Some(mut s) = session.take() else { break };
                let now = shared.clock.now_nanos();
                let joined = tokio::task::spawn_blocking(move || {
                    let out = s.on_tick(now);
                    (s, out)
                })
                .await;
                match joined {
                    Ok((s, out)) => {
                        let sent_horizon = out.horizon.is_some();
                        task.emit(now, out);
                        let latency_us = sent_horizon
                            .then(|| (shared.clock.now_nanos() - now).max(0) as u64 / 1000);
                        shared.metrics.record_tick(latency_us, period_us);
                        task.publish(s.as_ref());
                        session = Some(s);
                    }
                    Err(e) => {
                        // The session panicked: it is gone. Keep the socket open
                        // so the UAV sees the error, and end the task.
                        tracing::error!(uav = %task.uav_id, error = %e, "session tick panicked");
                        task.send_error("internal", "the control session failed");
                        break;
                    }
                }
            }
        }
    }
    if let Some((flight_id, _)) = task.flight {
        let now_ms = unix_ms();
        if let Err(e) = shared.store.end_flight(flight_id, now_ms).await {
            tracing::warn!(uav = %task.uav_id, error = %e, "could not record the end of the flight");
        }
    }
    let mut p = task.published.borrow().clone();
    p.connected = false;
    task.published.send_replace(p);
}

impl Task {
    async fn handle(&mut self, s: &mut dyn ControlSession, cmd: SessionCmd) {
        let now = self.shared.clock.now_nanos();
        match cmd {
            SessionCmd::Attach { conn_id, out } => {
                if self.flight.is_none() {
                    let flight = NewFlight {
                        uav_id: self.uav_id.clone(),
                        started_at_unix_ms: unix_ms(),
                        model: s.status().model,
                        settings: s.settings_json(),
                    };
                    self.start_flight(flight).await;
                }
                // A newer connection replaces an older one (the old socket's
                // writer ends when its sender is dropped).
                self.conn = Some((conn_id, out));
                self.last_seen_nanos = Some(now);
                let out = s.on_link(now, true);
                self.emit(now, out);
                self.event(now, "link", serde_json::json!({ "connected": true }));
            }
            SessionCmd::Detach { conn_id } => {
                if self.conn.as_ref().is_some_and(|(id, _)| *id == conn_id) {
                    self.conn = None;
                    let out = s.on_link(now, false);
                    self.emit(now, out);
                    self.event(now, "link", serde_json::json!({ "connected": false }));
                }
            }
            SessionCmd::Inbound {
                conn_id,
                received_nanos,
                text,
            } => {
                if self.conn.as_ref().is_some_and(|(id, _)| *id == conn_id) {
                    self.last_seen_nanos = Some(received_nanos);
                    let out = s.on_uav_text(received_nanos, now, &text);
                    self.emit(now, out);
                }
            }
            SessionCmd::SetTrajectory { trajectory, done } => {
                let detail = serde_json::to_value(&trajectory).unwrap_or_default();
                if self.shared.viz.is_active() {
                    self.shared.viz.desired_path(viz_feed::desired_path(
                        &self.uav_id,
                        crate::core::nanos_to_secs(now),
                        &trajectory,
                    ));
                }
                let out = s.set_trajectory(now, trajectory);
                self.emit(now, out);
                self.event(now, "trajectory", detail);
                let _ = done.send(());
            }
            SessionCmd::Command { command, done } => {
                let result = s.command(now, &command).map(|out| {
                    self.emit(now, out);
                    let detail = serde_json::to_value(&command).unwrap_or_default();
                    self.event(now, "command", detail);
                });
                let _ = done.send(result);
            }
        }
        self.publish(s);
    }

    async fn start_flight(&mut self, flight: NewFlight) {
        match self.shared.store.create_flight(&flight).await {
            Ok(id) => self.flight = Some((id, self.shared.clock.now_nanos())),
            Err(e) => {
                // Flying matters more than logging: fly with flight id 0 (its
                // rows fail their foreign key and are counted as failed).
                tracing::error!(uav = %self.uav_id, error = %e, "could not record a new flight");
                self.flight = Some((0, self.shared.clock.now_nanos()));
            }
        }
    }

    fn t_secs(&self, now: Nanos) -> f64 {
        let start = self.flight.map_or(now, |(_, start)| start);
        crate::core::nanos_to_secs(now - start)
    }

    fn flight_id(&self) -> i64 {
        self.flight.map_or(0, |(id, _)| id)
    }

    fn send_error(&self, code: &str, detail: &str) {
        if let Some((_, out)) = &self.conn {
            let _ = out.try_send(self.shared.factory.error_text(code, detail));
        }
    }

    fn event(&self, now: Nanos, kind: &str, detail: serde_json::Value) {
        if self.flight.is_none() {
            return;
        }
        let event = Event {
            flight_id: self.flight_id(),
            t_secs: self.t_secs(now),
            kind: kind.to_owned(),
            detail,
        };
        self.shared
            .operators
            .send(&OperatorMsg::event(&self.uav_id, &event));
        self.shared.log.log(LogRecord::Event(event));
    }

    /// Sends the output's messages (never waiting: a UAV that does not read its
    /// socket loses messages, not the session), logs and streams the rest.
    fn emit(&mut self, now: Nanos, out: SessionOutput) {
        if let Some((_, tx)) = &self.conn {
            for text in out.to_uav {
                if tx.try_send(text).is_err() {
                    tracing::debug!(uav = %self.uav_id, "UAV send queue full; message dropped");
                }
            }
        }
        if self.flight.is_none() {
            return;
        }
        let t_secs = self.t_secs(now);
        if let Some(s) = out.sample {
            let sample = Sample {
                flight_id: self.flight_id(),
                t_secs: s.t_nanos.map_or(t_secs, |t| self.t_secs(t)),
                x: s.state[0],
                y: s.state[1],
                vx: s.state[2],
                vy: s.state[3],
                ux: s.input[0],
                uy: s.input[1],
                tau_u_secs: s.tau_u_secs,
                tau_d_secs: s.tau_d_secs,
                desired_x: s.desired[0],
                desired_y: s.desired[1],
            };
            self.shared
                .operators
                .send(&OperatorMsg::sample(&self.uav_id, &sample));
            self.shared.log.log(LogRecord::Sample(sample));
            if self.shared.viz.is_active() {
                let failsafe = self.published.borrow().status.failsafe.is_some();
                self.shared.viz.frame(viz_feed::frame(
                    &self.uav_id,
                    crate::core::nanos_to_secs(s.t_nanos.unwrap_or(now)),
                    &s,
                    &self.horizon_xy,
                    failsafe,
                ));
            }
        }
        if let Some(h) = out.horizon {
            if self.shared.viz.is_active() {
                self.horizon_xy = h.predicted.iter().map(|x| [x[0], x[1]]).collect();
            }
            let horizon = Horizon {
                flight_id: self.flight_id(),
                t_secs,
                seq: h.seq,
                inputs: h.inputs,
                predicted: h.predicted,
            };
            self.shared
                .operators
                .send(&OperatorMsg::horizon(&self.uav_id, &horizon));
            self.shared.log.log(LogRecord::Horizon(horizon));
        }
        for (kind, detail) in out.events {
            self.event(now, &kind, detail);
        }
    }

    fn publish(&self, s: &dyn ControlSession) {
        self.published.send_replace(Published {
            status: s.status(),
            connected: self.conn.is_some(),
            last_seen_nanos: self.last_seen_nanos,
            flight_id: self.flight.map(|(id, _)| id),
        });
    }
}

/// Wall-clock now, Unix ms (for flight start/end only; control uses the monotonic
/// server clock).
pub(crate) fn unix_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}
