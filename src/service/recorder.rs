//! Where one session's flight goes: the flight log (through its writer), the operator
//! stream and the visualisation sink. A session task holds a [`FlightRecorder`] made of
//! these narrow handles ([`Outlets`]) and hands it what its session emits; the recorder
//! places each event on the flight's time axis (seconds since the flight started) and
//! never waits: the writer and the operator fan-out drop rather than block, and the viz
//! sink drops and counts.

use std::sync::Arc;

use serde_json::json;

use crate::core::{Nanos, nanos_to_secs};
use crate::ncs::messages::Horizon as WireHorizon;
use crate::ncs::session_events::{LogSample, SessionEvent};
use crate::store::{Event, Horizon, LogRecord, LogWriter, Sample};
use crate::trajectory::Trajectory;
use crate::viz::VizSink;

use super::operator::{OperatorMsg, Operators};
use super::viz_feed;

/// The handles a flight is recorded through (each cheap to clone).
#[derive(Clone)]
pub struct Outlets {
    /// The flight log's writer.
    pub log: LogWriter,
    /// The live operator stream.
    pub operators: Operators,
    /// The visualisation sink (rerun, or nothing).
    pub viz: Arc<dyn VizSink>,
}

/// One UAV's flight as it is recorded (see the module docs).
pub struct FlightRecorder {
    uav_id: String,
    outlets: Outlets,
    /// The flight's id and its start on the server clock, once the UAV connected.
    flight: Option<(i64, Nanos)>,
    /// Positions of the newest predicted horizon, for the visualisation frames.
    horizon_xy: Vec<[f64; 2]>,
}

impl FlightRecorder {
    /// A recorder for `uav_id` that records nothing until [`FlightRecorder::start`].
    pub fn new(uav_id: &str, outlets: Outlets) -> Self {
        Self {
            uav_id: uav_id.to_owned(),
            outlets,
            flight: None,
            horizon_xy: Vec::new(),
        }
    }

    /// Records from now on into flight `flight_id`, which started at `start_nanos`.
    pub fn start(&mut self, flight_id: i64, start_nanos: Nanos) {
        self.flight = Some((flight_id, start_nanos));
    }

    /// The flight being recorded.
    pub fn flight_id(&self) -> Option<i64> {
        self.flight.map(|(id, _)| id)
    }

    /// Server time `t` as seconds since the flight started.
    fn t_secs(&self, t: Nanos) -> f64 {
        let start = self.flight.map_or(t, |(_, start)| start);
        nanos_to_secs(t - start)
    }

    /// What the session emitted, at the time the event carries (a sample's stamp, a
    /// horizon's tick, the telemetry that reported a failsafe change).
    pub fn session_event(&mut self, event: &SessionEvent) {
        let Some((flight_id, _)) = self.flight else {
            return;
        };
        match event {
            SessionEvent::Sample(s) => self.sample(flight_id, s),
            SessionEvent::HorizonSent(h) => self.horizon(flight_id, h),
            SessionEvent::Implausible {
                stamp_server_nanos,
                seq,
                reason,
            } => self.event(
                *stamp_server_nanos,
                "implausible_telemetry",
                json!({ "seq": seq, "reason": reason }),
            ),
            SessionEvent::Failsafe {
                stamp_server_nanos,
                status,
                reason,
            } => self.event(
                *stamp_server_nanos,
                "failsafe",
                json!({ "status": status, "reason": reason }),
            ),
        }
    }

    fn sample(&mut self, flight_id: i64, s: &LogSample) {
        let sample = Sample {
            flight_id,
            t_secs: self.t_secs(s.stamp_server_nanos),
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
        self.outlets
            .operators
            .send(&OperatorMsg::sample(&self.uav_id, &sample));
        self.outlets.log.log(LogRecord::Sample(sample));
        if self.outlets.viz.is_active() {
            self.outlets.viz.frame(viz_feed::frame(
                &self.uav_id,
                nanos_to_secs(s.stamp_server_nanos),
                s,
                &self.horizon_xy,
            ));
        }
    }

    fn horizon(&mut self, flight_id: i64, h: &WireHorizon) {
        if self.outlets.viz.is_active() {
            self.horizon_xy = h.predicted.iter().map(|x| [x[0], x[1]]).collect();
        }
        let horizon = Horizon {
            flight_id,
            t_secs: self.t_secs(h.stamp_server_nanos),
            seq: h.seq as i64,
            inputs: h.inputs.clone(),
            predicted: h.predicted.clone(),
        };
        self.outlets
            .operators
            .send(&OperatorMsg::horizon(&self.uav_id, &horizon));
        self.outlets.log.log(LogRecord::Horizon(horizon));
    }

    /// An event of kind `kind` at server time `now_nanos` (link, command, trajectory,
    /// GP refit, failsafe).
    pub fn event(&self, now_nanos: Nanos, kind: &str, detail: serde_json::Value) {
        let Some((flight_id, _)) = self.flight else {
            return;
        };
        let event = Event {
            flight_id,
            t_secs: self.t_secs(now_nanos),
            kind: kind.to_owned(),
            detail,
        };
        self.outlets
            .operators
            .send(&OperatorMsg::event(&self.uav_id, &event));
        self.outlets.log.log(LogRecord::Event(event));
    }

    /// A newly assigned trajectory, at server time `now_nanos`, for the viewer.
    pub fn desired_path(&self, now_nanos: Nanos, trajectory: &Trajectory) {
        if self.outlets.viz.is_active() {
            self.outlets.viz.desired_path(viz_feed::desired_path(
                &self.uav_id,
                nanos_to_secs(now_nanos),
                trajectory,
            ));
        }
    }
}
