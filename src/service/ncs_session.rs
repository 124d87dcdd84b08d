//! The real control session: the core's `ncs::Session` behind the service's
//! [`ControlSession`] seam. The core decides what is sent, logged and shown
//! ([`SessionEvent`]s); this adapter serialises the messages, feeds the GP learner the
//! core's log samples and installs its refits between two ticks.

use std::sync::Arc;

use serde_json::json;

use crate::core::Nanos;
use crate::model::effects::ModelVersion;
use crate::model::nominal::{NominalModel, NominalParams};
use crate::model::{Dynamics, ModelError};
use crate::mpc::{MpcError, MpcSettings};
use crate::ncs::messages::{self, ErrorCode, ServerToUav, UavCommand as WireCommand};
use crate::ncs::planner::{MpcPlanner, Planner};
use crate::ncs::session::{Session, SessionSettings};
use crate::ncs::session_events::{self as core_events, SessionEvent};
use crate::trajectory::Trajectory;

use super::control::{
    ControlSession, PredictedPath, Refusal, SessionFactory, SessionOutput, UavCommand,
};
use super::learning::{GpLearner, LearnerEvent, LearningConfig};
use super::status::{RefitOutcome, SessionStatus};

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

/// Why [`NcsFactory::mpc`] could not build a factory.
#[derive(Debug, thiserror::Error)]
pub enum FactoryError {
    /// The MPC settings are invalid.
    #[error("MPC settings: {0}")]
    Mpc(#[from] MpcError),
    /// The model (version) does not build at the MPC step.
    #[error("the model: {0}")]
    Model(#[from] ModelError),
}

impl NcsFactory {
    /// The factory every live session is made by: the thesis's MPC on the nominal model
    /// (or on `model`, a nominal + effects version), exact delay compensation, hovering
    /// at the origin until told otherwise, with live GP learning if `learning`.
    pub fn mpc(
        model: Option<&ModelVersion>,
        learning: Option<LearningConfig>,
    ) -> Result<Self, FactoryError> {
        let settings = MpcSettings::default();
        // Fail here, once, rather than in every session.
        MpcPlanner::new(settings.clone())?;
        let (nominal, model): (NominalParams, Arc<dyn Dynamics>) = match model {
            Some(version) => {
                let built = version.build(settings.dt_secs)?;
                // The downlink compensator rolls the state forward with first-order
                // steps: give it the model's own time constants.
                (version.effective_time_constants(), Arc::new(built))
            }
            None => {
                let nominal = NominalParams::default();
                let model = NominalModel::new(nominal, settings.dt_secs)?;
                (nominal, Arc::new(model))
            }
        };
        Ok(Self {
            settings: SessionSettings::default(),
            nominal,
            model,
            planner: Arc::new(move || match MpcPlanner::new(settings.clone()) {
                Ok(p) => Box::new(p) as Box<dyn Planner>,
                Err(e) => unreachable!("settings were validated above: {e}"),
            }),
            initial_trajectory: Trajectory::Hover { x_m: 0.0, y_m: 0.0 },
            learning,
        })
    }
}

impl SessionFactory for NcsFactory {
    fn create(&self, uav_id: &str, now_nanos: Nanos) -> Result<Box<dyn ControlSession>, String> {
        let session = Session::new(
            uav_id,
            self.settings,
            self.nominal,
            self.model.clone(),
            (self.planner)(),
            self.initial_trajectory.clone(),
            now_nanos,
        )
        .map_err(|e| e.to_string())?;
        let learner = self
            .learning
            .clone()
            .map(|config| GpLearner::new(config, self.model.clone()))
            .transpose()
            .map_err(|e| format!("invalid learning settings: {e}"))?;
        Ok(Box::new(NcsSession { session, learner }))
    }

    fn error_text(&self, refusal: Refusal, message: &str) -> String {
        let code = match refusal {
            Refusal::TooLarge => ErrorCode::TooLarge,
            Refusal::BinaryFrame => ErrorCode::BinaryFrame,
            Refusal::SessionFailed => ErrorCode::Internal,
        };
        messages::to_json(&ServerToUav::Error {
            code,
            message: message.to_owned(),
        })
    }
}

/// `ncs::Session` as a [`ControlSession`].
pub struct NcsSession {
    session: Session,
    learner: Option<GpLearner>,
}

impl NcsSession {
    /// The service's output for what the core produced: the messages as JSON text, the
    /// events as they are, each log sample also fed to the GP learner.
    fn relay(&mut self, out: core_events::SessionOutput, now_nanos: Nanos) -> SessionOutput {
        if let Some(learner) = self.learner.as_mut() {
            for event in &out.events {
                if let SessionEvent::Sample(sample) = event {
                    learner.on_sample(sample);
                }
            }
        }
        SessionOutput {
            to_uav: texts(out.to_uav, now_nanos),
            events: out.events,
            other_events: Vec::new(),
        }
    }

    /// Installs a finished refit (between two ticks) and starts the next when due; the
    /// event to log, if a refit finished.
    fn poll_learner(&mut self) -> Option<(String, serde_json::Value)> {
        let learner = self.learner.as_mut()?;
        match learner.poll()? {
            LearnerEvent::Installed { model, report } => match self.session.set_model(model) {
                Ok(()) => Some((
                    "gp_refit".into(),
                    json!({
                        "model": self.session.model().name(),
                        "adopted": true,
                        "reason": report.adoption.reason,
                        "refits": learner.refits(),
                        "rejected": learner.refits_rejected(),
                        "report": report,
                    }),
                )),
                Err(e) => Some(("gp_refit_failed".into(), json!({ "reason": e.to_string() }))),
            },
            LearnerEvent::Rejected { report } => {
                tracing::info!(
                    uav = %self.session.uav_id(),
                    reason = %report.adoption.reason,
                    "GP refit rejected; the session keeps its model"
                );
                Some((
                    "gp_refit".into(),
                    json!({
                        "model": self.session.model().name(),
                        "adopted": false,
                        "reason": report.adoption.reason,
                        "refits": learner.refits(),
                        "rejected": learner.refits_rejected(),
                        "report": report,
                    }),
                ))
            }
            LearnerEvent::Failed { reason } => {
                tracing::warn!(uav = %self.session.uav_id(), %reason, "GP refit failed");
                Some(("gp_refit_failed".into(), json!({ "reason": reason })))
            }
        }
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
        let out = self.session.on_text(text, received_nanos);
        self.relay(out, now_nanos)
    }

    fn on_link(&mut self, now_nanos: Nanos, connected: bool) -> SessionOutput {
        if connected {
            return SessionOutput::default();
        }
        let out = self.session.on_disconnect();
        self.relay(out, now_nanos)
    }

    fn on_tick(&mut self, now_nanos: Nanos) -> SessionOutput {
        // A finished refit goes in before this tick plans.
        let refit = self.poll_learner();
        let planned = self.session.on_tick(now_nanos);
        let mut out = self.relay(planned, now_nanos);
        out.other_events.extend(refit);
        out
    }

    fn set_trajectory(&mut self, start_nanos: Nanos, trajectory: Trajectory) -> SessionOutput {
        self.session.set_trajectory(trajectory, start_nanos);
        SessionOutput::default()
    }

    fn predicted_path(&self) -> Option<PredictedPath> {
        let horizon = self.session.last_horizon()?;
        let estimate = self.session.last_estimate()?;
        let x0 = [estimate.state[0], estimate.state[1]];
        Some(PredictedPath {
            t0_server_nanos: horizon.stamp_server_nanos,
            dt_secs: horizon.dt_secs,
            positions_m: std::iter::once(x0)
                .chain(horizon.predicted.iter().map(|x| [x[0], x[1]]))
                .collect(),
        })
    }

    fn command(&mut self, now_nanos: Nanos, command: &UavCommand) -> Result<SessionOutput, String> {
        let mut out = SessionOutput::default();
        match command {
            UavCommand::Hover { .. } => {
                let at = self
                    .session
                    .stats()
                    .state()
                    .ok_or("the UAV has not reported a state yet; nothing to hover at")?;
                self.session.set_trajectory(
                    Trajectory::Hover {
                        x_m: at[0],
                        y_m: at[1],
                    },
                    now_nanos,
                );
            }
            UavCommand::Land {} => {
                out.to_uav
                    .push(messages::to_json(&self.session.command(WireCommand::Land)));
            }
            UavCommand::Resume {} => {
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
            UavCommand::Compensation { mode } => self.session.set_compensation(*mode),
        }
        Ok(out)
    }

    fn status(&self) -> SessionStatus {
        SessionStatus::from_core(
            self.session.stats(),
            self.session.trajectory().0,
            self.learner.as_ref().is_some_and(GpLearner::enabled),
            self.learner.as_ref().and_then(|l| {
                l.last_refit().map(|r| RefitOutcome {
                    adopted: r.adopted,
                    reason: r.adoption.reason.clone(),
                    p_value: r.adoption.p_value,
                    gain: r.adoption.gain,
                    windows: r.adoption.windows,
                    refits_adopted: l.refits(),
                    refits_rejected: l.refits_rejected(),
                })
            }),
        )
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
