//! A finished virtual-time flight ([`FlightResult`]) replayed into a [`VizSink`]: what
//! `cloudpilot experiment --rerun` logs.

use crate::ncs::messages::FailsafeStatus;
use crate::sim::experiment::FlightResult;

use super::{DesiredPath, UavFrame, VizSink};

/// Frames are logged every this many 100 Hz ticks (10 Hz).
const EVERY: usize = 10;

/// Logs `flight` as `uav_id`: its desired path, then a frame every 0.1 s of virtual time
/// (true position, desired position, tracking error). The simulator keeps no horizons
/// and the UAV side knows no delays, so frames carry neither.
pub fn log_flight(sink: &dyn VizSink, uav_id: &str, flight: &FlightResult) {
    let points: Vec<[f64; 2]> = flight
        .samples
        .iter()
        .step_by(EVERY)
        .map(|s| [s.desired[0], s.desired[1]])
        .collect();
    sink.desired_path(DesiredPath {
        uav_id: uav_id.to_owned(),
        t_secs: flight.samples.first().map_or(0.0, |s| s.t_secs),
        points,
    });
    for s in flight.samples.iter().step_by(EVERY) {
        let (p, d) = ([s.state[0], s.state[1]], [s.desired[0], s.desired[1]]);
        sink.frame(UavFrame {
            uav_id: uav_id.to_owned(),
            t_secs: s.t_secs,
            desired_xy: d,
            position_xy: p,
            horizon_xy: Vec::new(),
            tau_u_secs: None,
            tau_d_secs: None,
            tracking_error_m: (p[0] - d[0]).hypot(p[1] - d[1]),
            failsafe: s.failsafe != FailsafeStatus::Off,
        });
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::model::nominal::{NominalModel, NominalParams};
    use crate::ncs::CompensationMode;
    use crate::ncs::planner::FeedbackPlanner;
    use crate::sim::experiment::{FlightSpec, fly};
    use crate::viz::MemoryViz;

    #[test]
    fn logs_the_path_and_a_frame_every_tenth_tick() {
        let mut spec = FlightSpec::thesis(CompensationMode::Thesis, Default::default(), 1);
        spec.duration_secs = 1.5;
        let p = NominalParams::default();
        let flight = fly(
            &spec,
            p,
            Arc::new(NominalModel::new(p, 0.1).unwrap()),
            Box::new(FeedbackPlanner::default()),
        )
        .unwrap();
        let sink = MemoryViz::new();
        log_flight(&sink, "s1-a", &flight);
        let frames = sink.frames();
        assert_eq!(frames.len(), flight.samples.len().div_ceil(EVERY));
        let (f, s) = (&frames[3], &flight.samples[3 * EVERY]);
        assert_eq!(f.uav_id, "s1-a");
        assert_eq!(f.t_secs, s.t_secs);
        assert_eq!(f.position_xy, [s.state[0], s.state[1]]);
        let e = (s.state[0] - s.desired[0]).hypot(s.state[1] - s.desired[1]);
        assert!((f.tracking_error_m - e).abs() < 1e-12);
        let paths = sink.paths();
        assert_eq!(paths.len(), 1);
        assert_eq!(paths[0].points.len(), frames.len());
    }
}
