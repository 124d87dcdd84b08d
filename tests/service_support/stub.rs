//! A stand-in control session with no controller, for tests of the service's
//! plumbing (auth, REST, logging, streaming) independent of the control core. It speaks
//! a protocol of its own, so the tests see that the service only moves its bytes.
//!
//! Protocol (JSON text frames): the UAV sends `{"type":"state","state":[x,y,vx,vy]}`;
//! the session answers `{"type":"ack","seq":n}`. Anything else gets
//! `{"type":"error","code":"malformed"|"invalid_number"|"unknown_type","message":...}`.
//! Each tick after the first state logs a sample (input 0, desired = trajectory)
//! and a two-step horizon that holds the state. `{"type":"panic"}` panics right away,
//! `{"type":"panic","in":"tick"}` is acknowledged and panics at the next tick (tests
//! of fault containment).

use serde_json::{Value, json};

use cloudpilot::core::{Nanos, nanos_to_secs};
use cloudpilot::ncs::CompensationMode;
use cloudpilot::ncs::messages::{FailsafeStatus, Horizon};
use cloudpilot::ncs::session_events::{LogSample, SessionEvent};
use cloudpilot::service::{
    ControlSession, Refusal, SessionFactory, SessionOutput, SessionStatus, UavCommand,
};
use cloudpilot::trajectory::Trajectory;

/// Makes [`StubSession`]s.
#[derive(Debug, Clone, Copy, Default)]
pub struct StubFactory;

impl SessionFactory for StubFactory {
    fn create(&self, _uav_id: &str, _now_nanos: Nanos) -> Result<Box<dyn ControlSession>, String> {
        Ok(Box::new(StubSession::default()))
    }
    fn error_text(&self, refusal: Refusal, detail: &str) -> String {
        let code = match refusal {
            Refusal::TooLarge => "too_large",
            Refusal::BinaryFrame => "binary_frame",
            Refusal::SessionFailed => "internal",
        };
        error_text(code, detail)
    }
}

fn error_text(code: &str, detail: &str) -> String {
    json!({ "type": "error", "code": code, "message": detail }).to_string()
}

/// See the module documentation.
#[derive(Debug, Clone, Default)]
pub struct StubSession {
    state: Option<[f64; 4]>,
    acks: i64,
    seq: u64,
    trajectory: Option<(Trajectory, Nanos)>,
    gp_learning: bool,
    compensation: CompensationMode,
    connected: bool,
    panic_on_tick: bool,
}

impl StubSession {
    fn parse(text: &str) -> Result<[f64; 4], (&'static str, String)> {
        let v: Value = serde_json::from_str(text).map_err(|e| ("malformed", e.to_string()))?;
        match v.get("type").and_then(Value::as_str) {
            Some("state") => {}
            Some(other) => return Err(("unknown_type", format!("unknown message type `{other}`"))),
            None => return Err(("malformed", "missing `type`".into())),
        }
        let arr = v
            .get("state")
            .and_then(Value::as_array)
            .filter(|a| a.len() == 4)
            .ok_or((
                "malformed",
                "`state` must be an array of 4 numbers".to_owned(),
            ))?;
        let mut s = [0.0; 4];
        for (slot, x) in s.iter_mut().zip(arr) {
            *slot = x.as_f64().filter(|f| f.is_finite()).ok_or((
                "invalid_number",
                "`state` must hold finite numbers".to_owned(),
            ))?;
        }
        Ok(s)
    }
}

impl ControlSession for StubSession {
    fn on_uav_text(
        &mut self,
        _received_nanos: Nanos,
        _now_nanos: Nanos,
        text: &str,
    ) -> SessionOutput {
        if let Ok(v) = serde_json::from_str::<Value>(text)
            && v["type"] == "panic"
        {
            assert!(v["in"] == "tick", "stub session: asked to panic");
            self.panic_on_tick = true;
            self.acks += 1;
            return SessionOutput {
                to_uav: vec![json!({ "type": "ack", "seq": self.acks }).to_string()],
                ..SessionOutput::default()
            };
        }
        let reply = match Self::parse(text) {
            Ok(s) => {
                self.state = Some(s);
                self.acks += 1;
                json!({ "type": "ack", "seq": self.acks }).to_string()
            }
            Err((code, detail)) => error_text(code, &detail),
        };
        SessionOutput {
            to_uav: vec![reply],
            ..SessionOutput::default()
        }
    }

    fn on_link(&mut self, _now_nanos: Nanos, connected: bool) -> SessionOutput {
        self.connected = connected;
        SessionOutput::default()
    }

    fn on_tick(&mut self, now_nanos: Nanos) -> SessionOutput {
        assert!(
            !self.panic_on_tick,
            "stub session: asked to panic at a tick"
        );
        let Some(state) = self.state else {
            return SessionOutput::default();
        };
        let desired = self
            .trajectory
            .as_ref()
            .map_or([state[0], state[1]], |(t, since)| {
                let d = t.sample(nanos_to_secs(now_nanos - since));
                [d[0], d[1]]
            });
        self.seq += 1;
        let sample = LogSample {
            stamp_server_nanos: now_nanos,
            stamp_uav_nanos: now_nanos,
            state,
            input: [0.0, 0.0],
            desired,
            tau_u_secs: None,
            tau_d_secs: None,
            failsafe: FailsafeStatus::Off,
        };
        let horizon = Horizon {
            seq: self.seq,
            stamp_server_nanos: now_nanos,
            dt_secs: 0.1,
            inputs: vec![[0.0, 0.0]; 2],
            predicted: vec![state; 2],
            compensate_uplink: true,
        };
        SessionOutput {
            events: vec![
                SessionEvent::Sample(sample),
                SessionEvent::HorizonSent(horizon),
            ],
            ..SessionOutput::default()
        }
    }

    fn set_trajectory(&mut self, now_nanos: Nanos, trajectory: Trajectory) -> SessionOutput {
        self.trajectory = Some((trajectory, now_nanos));
        SessionOutput::default()
    }

    fn command(
        &mut self,
        _now_nanos: Nanos,
        command: &UavCommand,
    ) -> Result<SessionOutput, String> {
        match command {
            UavCommand::Hover { .. } | UavCommand::Land {} | UavCommand::Resume {} => {
                if let Some(s) = self.state {
                    self.trajectory = Some((
                        Trajectory::Hover {
                            x_m: s[0],
                            y_m: s[1],
                        },
                        0,
                    ));
                }
            }
            UavCommand::GpLearning { enabled } => self.gp_learning = *enabled,
            UavCommand::Compensation { mode } => self.compensation = *mode,
        }
        Ok(SessionOutput::default())
    }

    fn status(&self) -> SessionStatus {
        SessionStatus {
            state: self.state,
            model: "stub".into(),
            trajectory: self.trajectory.as_ref().map(|(t, _)| t.clone()),
            gp_learning: self.gp_learning,
            compensation: self.compensation,
            ..SessionStatus::default()
        }
    }

    fn settings_json(&self) -> Value {
        json!({ "session": "stub" })
    }
}
