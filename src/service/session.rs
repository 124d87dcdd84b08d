//! One tokio task per UAV runs that UAV's control session ([`ControlSession`]); this
//! module holds the task and the handle the fleet registry keeps for it.
//!
//! The task owns the session and is the only thing that touches it. It receives
//! the UAV's messages (stamped with the server clock when they were *read*, so a
//! busy session does not distort clock sync), operator commands and a 10 Hz tick.
//! Each tick runs on the blocking pool (`spawn_blocking`): the MPC solve may take
//! tens of ms, and the WebSocket reader/writer tasks and every other session keep
//! running meanwhile; messages that arrive during a solve wait in the channel.
//! A UAV that reconnects attaches its new connection to the same task: the session,
//! its estimates and its flight continue.
//!
//! The task gets narrow handles ([`TaskContext`]): the clock, the store (to create and
//! end its flight), the outlets its flight is recorded through (log writer, operator
//! stream, viz sink, see [`super::recorder`]) and the metrics; not the service state.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use crate::core::Nanos;
use crate::ncs::session_events::SessionEvent;
use crate::store::{NewFlight, Store};
use crate::trajectory::Trajectory;

use super::clock::Clock;
use super::control::{ControlSession, SessionOutput, UavCommand};
use super::metrics::Metrics;
use super::recorder::{FlightRecorder, Outlets};
use super::status::SessionStatus;

/// What a session task may use (each handle cheap to clone).
#[derive(Clone)]
pub(crate) struct TaskContext {
    /// The server clock.
    pub clock: Clock,
    /// The flight store (creating and ending the task's flight).
    pub store: Store,
    /// Where the flight is recorded.
    pub outlets: Outlets,
    /// Tick and latency counters.
    pub metrics: Arc<Metrics>,
    /// Control period, s.
    pub tick_period_secs: f64,
    /// Commands queued per session before senders wait.
    pub queue: usize,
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
    let (published, pub_rx) = watch::channel(Published {
        status: session.status(),
        ..Published::default()
    });
    let task = Task {
        recorder: FlightRecorder::new(&uav_id, ctx.outlets.clone()),
        ctx: ctx.clone(),
        uav_id,
        conn: None,
        published,
        last_seen_nanos: None,
        failed_text,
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
    failed_text: String,
}

impl Task {
    async fn run(mut self, session: Box<dyn ControlSession>, mut rx: mpsc::Receiver<SessionCmd>) {
        // `Option` so the tick can move the session to the blocking pool and back.
        let mut session = Some(session);
        let period_secs = self.ctx.tick_period_secs;
        let period_us = (period_secs * 1e6) as u64;
        let mut interval = tokio::time::interval(Duration::from_secs_f64(period_secs));
        // A slow solve delays the next tick instead of causing a burst of catch-up ticks.
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let cancel = self.ctx.cancel.clone();
        loop {
            tokio::select! {
                _ = cancel.cancelled() => break,
                cmd = rx.recv() => {
                    let Some(cmd) = cmd else { break };
                    let Some(s) = session.as_mut() else { break };
                    self.handle(s.as_mut(), cmd).await;
                }
                _ = interval.tick() => {
                    // Nothing to control before the UAV's first connection.
                    if self.recorder.flight_id().is_none() {
                        continue;
                    }
                    let Some(mut s) = session.take() else { break };
                    let now = self.ctx.clock.now_nanos();
                    let joined = tokio::task::spawn_blocking(move || {
                        let out = s.on_tick(now);
                        (s, out)
                    })
                    .await;
                    match joined {
                        Ok((s, out)) => {
                            let sent_horizon = out
                                .events
                                .iter()
                                .any(|e| matches!(e, SessionEvent::HorizonSent(_)));
                            self.emit(now, out);
                            let latency_us = sent_horizon.then(|| {
                                (self.ctx.clock.now_nanos() - now).max(0) as u64 / 1000
                            });
                            self.ctx.metrics.record_tick(latency_us, period_us);
                            self.publish(s.as_ref());
                            session = Some(s);
                        }
                        Err(e) => {
                            // The session panicked: it is gone. Keep the socket open
                            // so the UAV sees the error, and end the task.
                            tracing::error!(uav = %self.uav_id, error = %e, "session tick panicked");
                            if let Some((_, out)) = &self.conn {
                                let _ = out.try_send(self.failed_text.clone());
                            }
                            break;
                        }
                    }
                }
            }
        }
        if let Some(flight_id) = self.recorder.flight_id()
            && let Err(e) = self.ctx.store.end_flight(flight_id, unix_ms()).await
        {
            tracing::warn!(uav = %self.uav_id, error = %e, "could not record the end of the flight");
        }
        let mut p = self.published.borrow().clone();
        p.connected = false;
        self.published.send_replace(p);
    }

    async fn handle(&mut self, s: &mut dyn ControlSession, cmd: SessionCmd) {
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
                    self.start_flight(flight).await;
                }
                // A newer connection replaces an older one (the old socket's
                // writer ends when its sender is dropped).
                self.conn = Some((conn_id, out));
                self.last_seen_nanos = Some(now);
                let out = s.on_link(now, true);
                self.emit(now, out);
                self.recorder
                    .event(now, "link", serde_json::json!({ "connected": true }));
            }
            SessionCmd::Detach { conn_id } => {
                if self.conn.as_ref().is_some_and(|(id, _)| *id == conn_id) {
                    self.conn = None;
                    let out = s.on_link(now, false);
                    self.emit(now, out);
                    self.recorder
                        .event(now, "link", serde_json::json!({ "connected": false }));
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
                self.recorder.desired_path(now, &trajectory);
                let out = s.set_trajectory(now, trajectory);
                self.emit(now, out);
                self.recorder.event(now, "trajectory", detail);
                let _ = done.send(());
            }
            SessionCmd::Command { command, done } => {
                let result = s.command(now, &command).map(|out| {
                    self.emit(now, out);
                    let detail = serde_json::to_value(&command).unwrap_or_default();
                    self.recorder.event(now, "command", detail);
                });
                let _ = done.send(result);
            }
        }
        self.publish(s);
    }

    async fn start_flight(&mut self, flight: NewFlight) {
        let id = match self.ctx.store.create_flight(&flight).await {
            Ok(id) => {
                // The registry names the UAV's newest flight (what a fail-over continues).
                if let Err(e) = self
                    .ctx
                    .store
                    .set_uav_flight(&self.uav_id, id, &flight.model)
                    .await
                {
                    tracing::warn!(uav = %self.uav_id, error = %e, "could not record the flight in the UAV registry");
                }
                id
            }
            Err(e) => {
                // Flying matters more than logging: fly with flight id 0 (its
                // rows fail their foreign key and are counted as failed).
                tracing::error!(uav = %self.uav_id, error = %e, "could not record a new flight");
                0
            }
        };
        self.recorder.start(id, self.ctx.clock.now_nanos());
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
            self.recorder.session_event(event);
        }
        for (kind, detail) in out.other_events {
            self.recorder.event(now, &kind, detail);
        }
    }

    fn publish(&self, s: &dyn ControlSession) {
        self.published.send_replace(Published {
            status: s.status(),
            connected: self.conn.is_some(),
            last_seen_nanos: self.last_seen_nanos,
            flight_id: self.recorder.flight_id(),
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
