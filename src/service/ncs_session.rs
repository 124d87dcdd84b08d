//! The real control session: the core's `ncs::Session` behind the service's
//! [`ControlSession`] seam.

use std::sync::Arc;

use serde_json::json;

use crate::core::Nanos;
use crate::model::Dynamics;
use crate::model::nominal::NominalParams;
use crate::ncs::CompensationMode as NcsCompensation;
use crate::ncs::learning::mean_applied_input;
use crate::ncs::messages::Telemetry;
use crate::ncs::messages::{self, ErrorCode, ServerToUav, UavCommand as WireCommand};
use crate::ncs::planner::Planner;
use crate::ncs::session::{Session, SessionSettings};
use crate::trajectory::Trajectory;

use super::learning::{GpLearner, LearnerEvent, LearningConfig};
use super::session::{
    CompensationMode, ControlSession, SessionFactory, SessionOutput, SessionStatus, TickHorizon,
    TickSample, UavCommand,
};

/// Makes a planner for a new session (each session owns its planner and warm start).
pub type PlannerFactory = Arc<dyn Fn() -> Box<dyn Planner> + Send + Sync>;

/// Makes [`NcsSession`]s.
pub struct NcsFactory {
    /// Settings of every session.
    pub settings: SessionSettings,
    /// Nominal time constants (the downlink compensator's fractional steps).
    pub nominal: NominalParams,
    /// The model the MPC plans with.
    pub model: Arc<dyn Dynamics>,
    /// The planner (the MPC, or the feedback planner).
    pub planner: PlannerFactory,
    /// Trajectory flown until the operator assigns one.
    pub initial_trajectory: Trajectory,
    /// Live GP learning; `None`: sessions fly `model` only and refuse `gp_learning`.
    pub learning: Option<LearningConfig>,
}

impl SessionFactory for NcsFactory {
    fn create(&self, uav_id: &str, now_nanos: Nanos) -> Box<dyn ControlSession> {
        let session = Session::new(
            uav_id,
            self.settings,
            self.nominal,
            self.model.clone(),
            (self.planner)(),
            self.initial_trajectory.clone(),
            now_nanos,
        );
        let learner = self.learning.clone().map(|config| {
            GpLearner::new(config, self.model.clone())
                .unwrap_or_else(|e| panic!("invalid learning settings: {e}"))
        });
        match session {
            Ok(s) => Box::new(NcsSession {
                session: s,
                last_logged_stamp: None,
                learner,
                pending_sample: None,
            }),
            // Settings are validated when the factory is built (`NcsFactory::check`),
            // so this is unreachable in practice; fail loudly rather than fly wrong.
            Err(e) => panic!("invalid session settings: {e}"),
        }
    }

    fn error_text(&self, code: &str, message: &str) -> String {
        let code: ErrorCode = serde_json::from_value(json!(code)).unwrap_or(ErrorCode::Malformed);
        messages::to_json(&ServerToUav::Error {
            code,
            message: message.to_owned(),
        })
    }
}

/// `ncs::Session` as a [`ControlSession`].
pub struct NcsSession {
    session: Session,
    last_logged_stamp: Option<Nanos>,
    learner: Option<GpLearner>,
    /// The newest telemetry and its sample, waiting for the next telemetry.
    pending_sample: Option<(Telemetry, TickSample)>,
}

impl NcsSession {
    /// One sample per telemetry (20 Hz by default), logged when the next telemetry
    /// arrives: the measured state at its stamp (placed on the server clock), the
    /// desired position then, and as input the mean of what the UAV applied until the
    /// next sample ([`mean_applied_input`]), so a stored flight's zero-order-hold
    /// inputs line up with the state. The same pair feeds the GP learner. Duplicate and
    /// stale telemetry (the session keeps the newest) log nothing.
    fn on_new_telemetry(&mut self, now_nanos: Nanos) -> Option<TickSample> {
        let t = self.session.last_telemetry()?;
        if self.last_logged_stamp == Some(t.stamp_uav_nanos) {
            return None;
        }
        self.last_logged_stamp = Some(t.stamp_uav_nanos);
        let t = t.clone();
        let stamp = t
            .clock_offset_nanos
            .map_or(now_nanos, |o| t.stamp_uav_nanos + o);
        let (trajectory, start) = self.session.trajectory();
        let d = trajectory.sample(crate::core::nanos_to_secs(stamp - start));
        let downlink = self.session.downlink();
        let sample = TickSample {
            t_nanos: Some(stamp),
            state: t.state,
            input: t.command,
            desired: [d[0], d[1]],
            tau_u_secs: downlink.tau_u_secs(),
            tau_d_secs: downlink.tau_d_secs(),
        };
        let step_secs = self.session.model().dt_secs();
        let done = self.pending_sample.take().map(|(prev, mut sample)| {
            sample.input = mean_applied_input(&prev, &t, step_secs);
            if let Some(learner) = self.learner.as_mut() {
                learner.observe(
                    crate::core::nanos_to_secs(prev.stamp_uav_nanos),
                    prev.state.into(),
                    sample.input.into(),
                );
            }
            sample
        });
        self.pending_sample = Some((t, sample));
        done
    }

    /// Installs a finished refit (between two ticks) and starts the next when due.
    fn poll_learner(&mut self, out: &mut SessionOutput) {
        let Some(learner) = self.learner.as_mut() else {
            return;
        };
        match learner.poll() {
            Some(LearnerEvent::Installed { model, report }) => {
                match self.session.set_model(model) {
                    Ok(()) => out.events.push((
                        "gp_refit".into(),
                        json!({ "model": self.session.model().name(), "refits": learner.refits(), "report": report }),
                    )),
                    Err(e) => out
                        .events
                        .push(("gp_refit_failed".into(), json!({ "reason": e.to_string() }))),
                }
            }
            Some(LearnerEvent::Failed { reason }) => {
                tracing::warn!(uav = %self.session.uav_id(), %reason, "GP refit failed");
                out.events
                    .push(("gp_refit_failed".into(), json!({ "reason": reason })));
            }
            None => {}
        }
    }
}

fn to_ncs(mode: CompensationMode) -> NcsCompensation {
    match mode {
        CompensationMode::None => NcsCompensation::None,
        CompensationMode::Thesis => NcsCompensation::Thesis,
        CompensationMode::Exact => NcsCompensation::Exact,
    }
}

fn from_ncs(mode: NcsCompensation) -> CompensationMode {
    match mode {
        NcsCompensation::None => CompensationMode::None,
        NcsCompensation::Thesis => CompensationMode::Thesis,
        NcsCompensation::Exact => CompensationMode::Exact,
    }
}

fn texts(msgs: Vec<ServerToUav>, now_nanos: Nanos) -> Vec<String> {
    msgs.into_iter()
        .map(|m| match m {
            // t2 is "when the reply leaves": stamp it now, after any wait in the
            // session queue (t1 stays the time the request was read).
            ServerToUav::ClockSyncReply {
                seq,
                t0_uav_nanos,
                t1_server_nanos,
                ..
            } => ServerToUav::ClockSyncReply {
                seq,
                t0_uav_nanos,
                t1_server_nanos,
                t2_server_nanos: now_nanos.max(t1_server_nanos),
            },
            other => other,
        })
        .map(|m| messages::to_json(&m))
        .collect()
}

impl ControlSession for NcsSession {
    fn on_uav_text(
        &mut self,
        received_nanos: Nanos,
        now_nanos: Nanos,
        text: &str,
    ) -> SessionOutput {
        let replies = self.session.on_text(text, received_nanos);
        SessionOutput {
            to_uav: texts(replies, now_nanos),
            sample: self.on_new_telemetry(now_nanos),
            ..SessionOutput::default()
        }
    }

    fn on_link(&mut self, _now_nanos: Nanos, connected: bool) -> SessionOutput {
        let mut out = SessionOutput::default();
        if !connected {
            self.session.on_disconnect();
            // The last sample has no successor: log it with the command it reported.
            out.sample = self.pending_sample.take().map(|(_, s)| s);
        }
        out
    }

    fn on_tick(&mut self, now_nanos: Nanos) -> SessionOutput {
        let mut out = SessionOutput::default();
        self.poll_learner(&mut out);
        let sent = self.session.on_tick(now_nanos);
        if let Some(ServerToUav::Horizon(h)) = &sent {
            out.horizon = Some(TickHorizon {
                seq: h.seq as i64,
                inputs: h.inputs.clone(),
                predicted: h.predicted.clone(),
            });
        }
        out.to_uav = sent.into_iter().map(|m| messages::to_json(&m)).collect();
        out
    }

    fn set_trajectory(&mut self, now_nanos: Nanos, trajectory: Trajectory) -> SessionOutput {
        self.session.set_trajectory(trajectory, now_nanos);
        SessionOutput::default()
    }

    fn command(&mut self, now_nanos: Nanos, command: &UavCommand) -> Result<SessionOutput, String> {
        let mut out = SessionOutput::default();
        match command {
            UavCommand::Hover => {
                let stats = self.session.stats();
                let at = stats
                    .last_estimate
                    .or(stats.last_state)
                    .ok_or("the UAV has not reported a state yet; nothing to hover at")?;
                self.session.set_trajectory(
                    Trajectory::Hover {
                        x_m: at[0],
                        y_m: at[1],
                    },
                    now_nanos,
                );
            }
            UavCommand::Land => {
                out.to_uav
                    .push(messages::to_json(&self.session.command(WireCommand::Land)));
            }
            UavCommand::Resume => {
                out.to_uav.push(messages::to_json(
                    &self.session.command(WireCommand::Resume),
                ));
            }
            UavCommand::GpLearning { enabled } => {
                let learner = self.learner.as_mut().ok_or(
                    "GP learning is not available: this server has no GP learner configured",
                )?;
                learner.set_enabled(*enabled);
                if !*enabled {
                    // Fly the base model again; the window keeps filling.
                    let base = learner.base().clone();
                    self.session
                        .set_model(base)
                        .map_err(|e| format!("could not restore the base model: {e}"))?;
                }
            }
            UavCommand::Compensation { mode } => self.session.set_compensation(to_ncs(*mode)),
        }
        Ok(out)
    }

    fn status(&self) -> SessionStatus {
        let s = self.session.stats();
        let failsafe = serde_json::to_value(s.failsafe)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned))
            .filter(|f| f != "off");
        SessionStatus {
            state: s.last_estimate.or(s.last_state),
            tau_u_secs: s.tau_u_secs,
            tau_d_secs: s.tau_d_secs,
            clock_offset_secs: s.clock_offset_nanos.map(crate::core::nanos_to_secs),
            failsafe,
            tracking_rmse_m: s.tracking_rmse_xy_m,
            model: s.model,
            trajectory: Some(self.session.trajectory().0.clone()),
            gp_learning: self.learner.as_ref().is_some_and(GpLearner::enabled),
            compensation: from_ncs(s.compensation),
        }
    }

    fn settings_json(&self) -> serde_json::Value {
        let stats = self.session.stats();
        json!({
            "session": self.session.settings(),
            "planner": stats.planner,
            "model": stats.model,
            "learning": self.learner.as_ref().map(|l| json!({
                "enabled": l.enabled(),
                "settings": l.settings(),
            })),
        })
    }
}
