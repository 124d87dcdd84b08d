//! One tokio task per UAV runs that UAV's control session ([`ControlSession`]); this
//! module holds the task and the handle the fleet registry keeps for it.
//!
//! The task owns the session and is the only thing that touches it. It receives
//! the UAV's messages (stamped with the server clock when they were *read*, so a
//! busy session does not distort clock sync), operator commands and a 10 Hz tick.
//! A tick whose predecessor was fast (a solve of a few µs) runs on the task itself; a
//! slow one (a large GP's solve may take tens of ms) runs on the blocking pool
//! (`spawn_blocking`), and the WebSocket reader/writer tasks and every other session
//! keep running meanwhile; messages that arrive during a solve wait in the channel.
//! A UAV that reconnects attaches its new connection to the same task: the session,
//! its estimates and its flight continue. A session whose UAV has had no connection
//! for `idle_after_secs` stops ticking until the UAV returns.
//!
//! A panic of the control logic (a tick, a message, a command) stays in this task: it
//! raises a `session_panicked` fault, the UAV gets the protocol's error and its
//! connection is dropped, and a fresh session from the factory takes over the same
//! flight with the trajectory and settings the old one had; the UAV reconnects to it.
//!
//! The task gets narrow handles ([`TaskContext`]): the clock, the store (its flight's
//! id), the outlets its flight is recorded through (log writer, operator
//! stream, viz sink, see [`super::recorder`]) and the metrics; not the service state.

use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use crate::core::Nanos;
use crate::ncs::messages::FailsafeStatus;
use crate::ncs::session_events::SessionEvent;
use crate::separation::tracking::{TrackingErrorSettings, TrackingErrorTracker};
use crate::store::{NewFlight, Store};
use crate::trajectory::Trajectory;

use super::alarms::{AlarmKind, Alarms};
use super::clock::Clock;
use super::clock::unix_ms;
use super::control::{ControlSession, PredictedPath, SessionFactory, SessionOutput, UavCommand};
use super::faults::{FaultKind, Faults};
use super::metrics::Metrics;
use super::recorder::{FlightRecorder, Outlets};
use super::status::SessionStatus;

/// Runs one call of the control logic, catching a panic.
fn guarded<T>(call: impl FnOnce() -> T) -> Result<T, Panicked> {
    std::panic::catch_unwind(AssertUnwindSafe(call)).map_err(|_| Panicked)
}

/// What a session task may use (each handle cheap to clone).
#[derive(Clone)]
pub(crate) struct TaskContext {
    /// The server clock.
    pub clock: Clock,
    /// The flight store (the task's flight id).
    pub store: Store,
    /// Where the flight is recorded.
    pub outlets: Outlets,
    /// Tick and latency counters.
    pub metrics: Arc<Metrics>,
    /// Where a panicking session is reported.
    pub faults: Faults,
    /// The alarm list this task raises its UAV's alarms in (failsafe, link, tracking,
    /// refit; separation alarms are raised by the live monitor).
    pub alarms: Alarms,
    /// Tracking RMSE above which the UAV's tracking alarm is raised, m.
    pub tracking_alarm_m: f64,
    /// Makes the fresh session that replaces a panicked one.
    pub factory: Arc<dyn SessionFactory>,
    /// No connection for this long stops the tick, s.
    pub idle_after_secs: f64,
    /// Control period, s.
    pub tick_period_secs: f64,
    /// Commands queued per session before senders wait.
    pub queue: usize,
    /// How a UAV's recent tracking error (its separation margin) is measured.
    pub tracking: TrackingErrorSettings,
    /// Stops the task (service shutdown).
    pub cancel: CancellationToken,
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
    /// Frames of this UAV dropped over its inbound budget since the last report;
    /// `closed`: a socket of it is being closed for it.
    InboundDropped {
        dropped: u64,
        closed: bool,
    },
    SetTrajectory {
        trajectory: Trajectory,
        /// Recorded as an event after the assignment (an accepted separation conflict).
        note: Option<(String, serde_json::Value)>,
        done: oneshot::Sender<()>,
    },
    /// Separation resolution: hover at `at_m` until released; the trajectory flown so
    /// far is kept for the release.
    Hold {
        at_m: [f64; 2],
        detail: serde_json::Value,
    },
    /// The end of a hold: the kept trajectory again, its start `held_nanos` later.
    Release {
        held_nanos: Nanos,
        detail: serde_json::Value,
    },
    /// An event recorded in the UAV's flight (a separation alarm).
    Record {
        at_nanos: Nanos,
        kind: String,
        detail: serde_json::Value,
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
    pub separation: SeparationView,
}

/// What the separation checks read about a session.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct SeparationView {
    /// The trajectory it flies (assigned, or the hover of a hold) and the server time
    /// of its `t = 0`; `None` until one is assigned.
    pub assigned: Option<(Trajectory, Nanos)>,
    /// The UAV's recent tracking error (its separation margin), m.
    pub margin_m: f64,
    /// Its newest predicted path.
    pub path: Option<PredictedPath>,
    /// Whether it holds for a predicted conflict.
    pub holding: bool,
}

/// The handle the fleet registry keeps for a session task.
#[derive(Debug, Clone)]
pub(crate) struct SessionHandle {
    pub tx: mpsc::Sender<SessionCmd>,
    pub published: watch::Receiver<Published>,
}

/// Starts the task for one UAV on `tracker`. `failed_text` is the protocol's error
/// message the UAV gets if its session fails.
pub(crate) fn spawn_session(
    ctx: &TaskContext,
    tracker: &TaskTracker,
    uav_id: String,
    session: Box<dyn ControlSession>,
    failed_text: String,
) -> SessionHandle {
    let (tx, rx) = mpsc::channel(ctx.queue);
    let errors = TrackingErrorTracker::new(ctx.tracking).ok();
    let (published, pub_rx) = watch::channel(Published {
        status: session.status(),
        separation: SeparationView {
            margin_m: errors.as_ref().map_or(0.0, TrackingErrorTracker::margin_m),
            ..SeparationView::default()
        },
        ..Published::default()
    });
    let task = Task {
        recorder: FlightRecorder::new(&uav_id, ctx.outlets.clone()),
        ctx: ctx.clone(),
        uav_id,
        conn: None,
        published,
        last_seen_nanos: None,
        detached_nanos: None,
        failed_text,
        trajectory: None,
        held: None,
        pending: Vec::new(),
        tracker: errors,
        settings: Vec::new(),
        tracking_alarmed: false,
    };
    tracker.spawn(task.run(session, rx));
    SessionHandle {
        tx,
        published: pub_rx,
    }
}

struct Task {
    ctx: TaskContext,
    uav_id: String,
    conn: Option<(u64, mpsc::Sender<String>)>,
    recorder: FlightRecorder,
    published: watch::Sender<Published>,
    last_seen_nanos: Option<Nanos>,
    /// When the UAV's connection went away (`None` while connected).
    detached_nanos: Option<Nanos>,
    failed_text: String,
    /// What a replacement session must be given again: the trajectory (with the
    /// server time of its `t = 0`) and the last compensation / GP-learning commands.
    trajectory: Option<(Trajectory, Nanos)>,
    settings: Vec<UavCommand>,
    /// The trajectory a separation hold interrupted, resumed at its release.
    held: Option<(Trajectory, Nanos)>,
    /// Events of assignments made before the UAV's first connection (an accepted
    /// separation conflict), recorded at the start of its flight.
    pending: Vec<(String, serde_json::Value)>,
    /// The UAV's tracking errors since its assignment (`None` only with settings the
    /// service refuses to start with).
    tracker: Option<TrackingErrorTracker>,
    /// Whether this UAV's tracking alarm is up.
    tracking_alarmed: bool,
}

/// A tracking alarm clears once the RMSE is below this fraction of the threshold, so
/// an error hovering at the threshold does not raise and clear it every tick.
const TRACKING_CLEAR_FRACTION: f64 = 0.9;

/// The control logic panicked.
struct Panicked;

/// A tick whose predecessor took less than this, µs, runs on the session's own task:
/// a solve of a few µs costs less than handing it to the blocking pool and back. A
/// slower one (a large GP) runs on the blocking pool, so the async threads keep
/// serving sockets and other sessions meanwhile.
const INLINE_TICK_US: u64 = 500;

/// Why a tick gave no session back.
enum TickLost {
    /// The control logic panicked: the session is gone.
    Panicked,
    /// The runtime is shutting down.
    Stopped,
}

impl Task {
    async fn run(mut self, session: Box<dyn ControlSession>, mut rx: mpsc::Receiver<SessionCmd>) {
        // `Option` so the tick can move the session to the blocking pool and back.
        let mut session = Some(session);
        let period_secs = self.ctx.tick_period_secs;
        let period_us = (period_secs * 1e6) as u64;
        let mut interval = tokio::time::interval(Duration::from_secs_f64(period_secs));
        // Ticks stay on the 10 Hz grid: a tick woken late (a loaded machine) does not
        // shift every later one, and a slow solve skips the ticks it overran instead of
        // causing a burst of catch-up ticks.
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let cancel = self.ctx.cancel.clone();
        // How long the last tick took: the first runs inline.
        let mut last_tick_us = 0;
        loop {
            let ticking = self.ticking();
            tokio::select! {
                _ = cancel.cancelled() => break,
                cmd = rx.recv() => {
                    let Some(cmd) = cmd else { break };
                    let Some(s) = session.as_mut() else { break };
                    if self.handle(s.as_mut(), cmd).is_err() {
                        session = self.replace_session("handling a message or command");
                    }
                }
                _ = interval.tick(), if ticking => {
                    let Some(mut s) = session.take() else { break };
                    let now = self.ctx.clock.now_nanos();
                    if let Some(tracker) = self.tracker.as_mut() {
                        tracker.expire(now);
                    }
                    let joined = if last_tick_us < INLINE_TICK_US {
                        let started = std::time::Instant::now();
                        let out = guarded(|| s.on_tick(now));
                        last_tick_us = started.elapsed().as_micros() as u64;
                        out.map(|out| (s, out, last_tick_us))
                            .map_err(|Panicked| TickLost::Panicked)
                    } else {
                        let solved = tokio::task::spawn_blocking(move || {
                            let started = std::time::Instant::now();
                            let out = s.on_tick(now);
                            (s, out, started.elapsed().as_micros() as u64)
                        })
                        .await;
                        match solved {
                            Ok((s, out, us)) => {
                                last_tick_us = us;
                                Ok((s, out, us))
                            }
                            Err(e) if e.is_panic() => Err(TickLost::Panicked),
                            Err(_) => Err(TickLost::Stopped),
                        }
                    };
                    match joined {
                        Ok((s, out, solve_us)) => {
                            let sent_horizon = out
                                .events
                                .iter()
                                .any(|e| matches!(e, SessionEvent::HorizonSent(_)));
                            self.emit(now, out);
                            let latency_us = sent_horizon.then(|| {
                                (self.ctx.clock.now_nanos() - now).max(0) as u64 / 1000
                            });
                            self.ctx.metrics.record_tick(latency_us, period_us);
                            if sent_horizon {
                                self.ctx.metrics.record_solve(solve_us);
                            }
                            self.publish(s.as_ref());
                            session = Some(s);
                        }
                        Err(TickLost::Panicked) => {
                            // The session panicked during its tick: it is gone.
                            session = self.replace_session("a control tick");
                        }
                        // The runtime is shutting down.
                        Err(TickLost::Stopped) => break,
                    }
                }
            }
        }
        // A UAV still connected at the stop: what the session still holds for the log
        // (the jitter buffer, the last sample's pairing) is logged before the flight ends.
        if self.conn.is_some()
            && let Some(s) = session.as_mut()
        {
            let now = self.ctx.clock.now_nanos();
            if let Ok(out) = guarded(|| s.on_link(now, false)) {
                self.emit(now, out);
            }
        }
        // Through the writer, after the flight's last records; the service flushes the
        // writer once every session task has ended.
        if let Some(flight_id) = self.recorder.flight_id()
            && !self.ctx.outlets.log.end_flight(flight_id, unix_ms())
        {
            tracing::warn!(uav = %self.uav_id, flight_id, "could not record the end of the flight: the log writer has stopped");
        }
        let mut p = self.published.borrow().clone();
        p.connected = false;
        self.published.send_replace(p);
    }

    /// Whether the control tick runs: after the UAV's first connection, while it is
    /// connected and for `idle_after_secs` after it went away.
    fn ticking(&self) -> bool {
        if self.recorder.flight_id().is_none() {
            return false;
        }
        match self.detached_nanos {
            None => true,
            Some(t) => {
                let idle_secs = crate::core::nanos_to_secs(self.ctx.clock.now_nanos() - t);
                idle_secs < self.ctx.idle_after_secs
            }
        }
    }

    /// After a panic: reports it, sends the UAV the error and drops its connection
    /// (the socket's writer ends with its sender), and makes a fresh session for the
    /// same flight with the old one's trajectory and settings. `None` (the task ends)
    /// if the factory cannot make one.
    fn replace_session(&mut self, during: &str) -> Option<Box<dyn ControlSession>> {
        let now = self.ctx.clock.now_nanos();
        self.ctx.faults.raise(
            FaultKind::SessionPanicked,
            Some(&self.uav_id),
            format!("the control session panicked during {during}; a fresh session takes over"),
        );
        if let Some((_, out)) = self.conn.take() {
            let _ = out.try_send(self.failed_text.clone());
            self.detached_nanos = Some(now);
        }
        self.recorder.event(
            now,
            "session_restarted",
            serde_json::json!({ "during": during }),
        );
        let mut fresh = match self.ctx.factory.create(&self.uav_id, now) {
            Ok(s) => s,
            Err(e) => {
                tracing::error!(uav = %self.uav_id, error = %e, "no session could replace the panicked one");
                return None;
            }
        };
        let trajectory = self.trajectory.clone();
        let settings = self.settings.clone();
        let restored = std::panic::catch_unwind(AssertUnwindSafe(|| {
            let mut outs = Vec::new();
            if let Some((t, start)) = trajectory {
                outs.push(fresh.set_trajectory(start, t));
            }
            for command in &settings {
                if let Ok(out) = fresh.command(now, command) {
                    outs.push(out);
                }
            }
            outs
        }));
        match restored {
            Ok(outs) => {
                for out in outs {
                    self.emit(now, out);
                }
                self.publish(fresh.as_ref());
                Some(fresh)
            }
            Err(_) => {
                tracing::error!(uav = %self.uav_id, "the replacement session panicked too; the session ends");
                None
            }
        }
    }

    /// Handles one command; `Err` if the control logic panicked on it.
    fn handle(&mut self, s: &mut dyn ControlSession, cmd: SessionCmd) -> Result<(), Panicked> {
        let now = self.ctx.clock.now_nanos();
        match cmd {
            SessionCmd::Attach { conn_id, out } => {
                if self.recorder.flight_id().is_none() {
                    let flight = NewFlight {
                        uav_id: self.uav_id.clone(),
                        started_at_unix_ms: unix_ms(),
                        model: s.status().model,
                        settings: s.settings_json(),
                    };
                    self.start_flight(flight);
                }
                // A newer connection replaces an older one (the old socket's
                // writer ends when its sender is dropped).
                self.conn = Some((conn_id, out));
                self.detached_nanos = None;
                self.last_seen_nanos = Some(now);
                let out = guarded(|| s.on_link(now, true))?;
                self.emit(now, out);
                self.recorder
                    .event(now, "link", serde_json::json!({ "connected": true }));
                self.ctx.alarms.clear(AlarmKind::LinkLost, &[&self.uav_id]);
            }
            SessionCmd::Detach { conn_id } => {
                if self.conn.as_ref().is_some_and(|(id, _)| *id == conn_id) {
                    self.conn = None;
                    self.detached_nanos = Some(now);
                    let out = guarded(|| s.on_link(now, false))?;
                    self.emit(now, out);
                    self.recorder
                        .event(now, "link", serde_json::json!({ "connected": false }));
                    self.ctx.alarms.raise(
                        AlarmKind::LinkLost,
                        &[&self.uav_id],
                        "the UAV's connection closed".into(),
                        None,
                    );
                }
            }
            SessionCmd::Inbound {
                conn_id,
                received_nanos,
                text,
            } => {
                if self.conn.as_ref().is_some_and(|(id, _)| *id == conn_id) {
                    self.last_seen_nanos = Some(received_nanos);
                    let out = guarded(|| s.on_uav_text(received_nanos, now, &text))?;
                    self.emit(now, out);
                }
            }
            SessionCmd::InboundDropped { dropped, closed } => {
                self.recorder.event(
                    now,
                    "inbound_dropped",
                    serde_json::json!({ "dropped": dropped, "closed": closed }),
                );
            }
            SessionCmd::SetTrajectory {
                trajectory,
                note,
                done,
            } => {
                self.held = None;
                self.assign(s, now, now, trajectory)?;
                if let Some((kind, detail)) = note {
                    if self.recorder.flight_id().is_some() {
                        self.recorder.event(now, &kind, detail);
                    } else {
                        self.pending.push((kind, detail));
                    }
                }
                // Published before the caller hears back, so the next assignment's
                // separation check sees this one.
                self.publish(s);
                let _ = done.send(());
            }
            SessionCmd::Hold { at_m, detail } => {
                if self.held.is_none() {
                    self.held = self.trajectory.clone();
                }
                let hover = Trajectory::Hover {
                    x_m: at_m[0],
                    y_m: at_m[1],
                };
                self.assign(s, now, now, hover)?;
                self.recorder.event(now, "separation_hold", detail);
            }
            SessionCmd::Release { held_nanos, detail } => {
                if let Some((trajectory, start)) = self.held.take() {
                    self.assign(s, now, start + held_nanos, trajectory)?;
                    self.recorder.event(now, "separation_release", detail);
                }
            }
            SessionCmd::Record {
                at_nanos,
                kind,
                detail,
            } => self.recorder.event(at_nanos, &kind, detail),
            SessionCmd::Command { command, done } => {
                let result = guarded(|| s.command(now, &command))?.map(|out| {
                    self.emit(now, out);
                    let detail = serde_json::to_value(&command).unwrap_or_default();
                    self.recorder.event(now, "command", detail);
                });
                if result.is_ok() {
                    if matches!(command, UavCommand::Hover { .. }) {
                        self.took_hover(s, now);
                    }
                    self.remember_setting(command);
                }
                // Published before the caller hears back, so the next assignment's
                // separation check sees a hover.
                self.publish(s);
                let _ = done.send(result);
            }
        }
        self.publish(s);
        Ok(())
    }

    /// Hands the session a trajectory starting at `start_nanos` and records it; its
    /// tracking errors start afresh, as the session's own do.
    fn assign(
        &mut self,
        s: &mut dyn ControlSession,
        now: Nanos,
        start_nanos: Nanos,
        trajectory: Trajectory,
    ) -> Result<(), Panicked> {
        let detail = serde_json::to_value(&trajectory).unwrap_or_default();
        self.recorder.desired_path(now, &trajectory);
        self.trajectory = Some((trajectory.clone(), start_nanos));
        if let Some(tracker) = self.tracker.as_mut() {
            tracker.clear();
        }
        let out = guarded(|| s.set_trajectory(start_nanos, trajectory))?;
        self.emit(now, out);
        self.recorder.event(now, "trajectory", detail);
        Ok(())
    }

    /// The session took a hover command: the hover (stationary at the position it
    /// flew to) is its trajectory from now on, for the separation checks and a
    /// replacement session; a separation hold it was in is over.
    fn took_hover(&mut self, s: &dyn ControlSession, now: Nanos) {
        if let Some(hover @ Trajectory::Hover { .. }) = s.status().trajectory {
            self.held = None;
            self.trajectory = Some((hover, now));
        }
    }

    /// Keeps the last compensation and GP-learning command (a replacement session
    /// gets them again).
    fn remember_setting(&mut self, command: UavCommand) {
        let same_kind =
            |c: &UavCommand| std::mem::discriminant(c) == std::mem::discriminant(&command);
        if matches!(
            command,
            UavCommand::Compensation { .. } | UavCommand::GpLearning { .. }
        ) {
            self.settings.retain(|c| !same_kind(c));
            self.settings.push(command);
        }
    }

    /// Starts recording a new flight now: its id is allocated at once and its row
    /// follows through the log writer, so a slow database neither delays control nor
    /// loses the flight's first records.
    fn start_flight(&mut self, flight: NewFlight) {
        let id = self.ctx.store.allocate_flight_id();
        if !self.ctx.outlets.log.start_flight(id, flight) {
            tracing::error!(uav = %self.uav_id, flight_id = id, "could not record a new flight: the log writer has stopped");
        }
        let now = self.ctx.clock.now_nanos();
        self.recorder.start(id, now);
        for (kind, detail) in std::mem::take(&mut self.pending) {
            self.recorder.event(now, &kind, detail);
        }
    }

    /// Sends the output's messages (never waiting: a UAV that does not read its
    /// socket loses messages, not the session), records the rest.
    fn emit(&mut self, now: Nanos, out: SessionOutput) {
        if let Some((_, tx)) = &self.conn {
            for text in out.to_uav {
                if tx.try_send(text).is_err() {
                    tracing::debug!(uav = %self.uav_id, "UAV send queue full; message dropped");
                }
            }
        }
        for event in &out.events {
            if let (SessionEvent::Sample(sample), Some(tracker)) = (event, self.tracker.as_mut())
                && self.trajectory.is_some()
            {
                let error_m = (sample.state[0] - sample.desired[0])
                    .hypot(sample.state[1] - sample.desired[1]);
                // A non-finite error (refused by the tracker) leaves the margin as it was.
                let _ = tracker.push(sample.stamp_server_nanos, error_m);
            }
            if let SessionEvent::Failsafe { status, reason, .. } = event {
                self.ctx.metrics.record_failsafe(*status);
                let me = [self.uav_id.as_str()];
                match status {
                    FailsafeStatus::Off => self.ctx.alarms.clear(AlarmKind::Failsafe, &me),
                    on => {
                        let why = reason.map_or_else(
                            || "no reason given".to_owned(),
                            |r| {
                                serde_json::to_value(r)
                                    .ok()
                                    .and_then(|v| v.as_str().map(str::to_owned))
                                    .unwrap_or_default()
                            },
                        );
                        let status = if *on == FailsafeStatus::Hold {
                            "hold"
                        } else {
                            "landing"
                        };
                        self.ctx.alarms.raise(
                            AlarmKind::Failsafe,
                            &me,
                            format!("failsafe {status}: {why}"),
                            None,
                        );
                    }
                }
            }
            self.recorder.session_event(event);
        }
        for (kind, detail) in out.other_events {
            // A finished live GP refit (`service::ncs_session`), adopted or not.
            if kind == "gp_refit"
                && let Some(adopted) = detail.get("adopted").and_then(|a| a.as_bool())
            {
                self.ctx.metrics.record_refit(adopted);
                let me = [self.uav_id.as_str()];
                if adopted {
                    self.ctx.alarms.clear(AlarmKind::RefitRejected, &me);
                } else {
                    let reason = detail.get("reason").and_then(|r| r.as_str()).unwrap_or("");
                    self.ctx.alarms.raise(
                        AlarmKind::RefitRejected,
                        &me,
                        format!("the live GP refit was rejected, the model stays: {reason}"),
                        None,
                    );
                }
            }
            self.recorder.event(now, &kind, detail);
        }
    }

    /// Raises or clears the tracking alarm on the newest tracking RMSE.
    fn watch_tracking(&mut self, rmse_m: Option<f64>) {
        let threshold = self.ctx.tracking_alarm_m;
        let rmse = rmse_m.filter(|e| e.is_finite());
        let me = [self.uav_id.as_str()];
        match rmse {
            Some(e) if e > threshold && !self.tracking_alarmed => {
                self.tracking_alarmed = true;
                self.ctx.alarms.raise(
                    AlarmKind::Tracking,
                    &me,
                    format!("tracking RMSE {e:.2} m over {threshold} m"),
                    None,
                );
            }
            e if self.tracking_alarmed
                && e.is_none_or(|e| e <= threshold * TRACKING_CLEAR_FRACTION) =>
            {
                self.tracking_alarmed = false;
                self.ctx.alarms.clear(AlarmKind::Tracking, &me);
            }
            _ => {}
        }
    }

    fn publish(&mut self, s: &dyn ControlSession) {
        let status = s.status();
        self.watch_tracking(status.tracking_rmse_m);
        self.published.send_replace(Published {
            status,
            connected: self.conn.is_some(),
            last_seen_nanos: self.last_seen_nanos,
            flight_id: self.recorder.flight_id(),
            separation: SeparationView {
                assigned: self.trajectory.clone(),
                margin_m: self.tracker.as_ref().map_or(0.0, |t| t.margin_m()),
                path: s.predicted_path(),
                holding: self.held.is_some(),
            },
        });
    }
}
