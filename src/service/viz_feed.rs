//! What the service hands to the visualisation sink ([`crate::viz::VizSink`], rerun
//! with `--rerun`): one [`UavFrame`] per logged sample and a [`DesiredPath`] per
//! assigned trajectory. The sink never blocks (it drops and counts), so feeding it
//! from the session task cannot delay a control tick.

use crate::ncs::messages::FailsafeStatus;
use crate::ncs::session_events::LogSample;
use crate::trajectory::Trajectory;
use crate::viz::{DesiredPath, UavFrame};

/// Points of a trajectory's path for display: one period of a closed curve (its first
/// point repeated at the end), a waypoint polyline as given, a hover point.
pub fn path_points(trajectory: &Trajectory) -> Vec<[f64; 2]> {
    const CURVE_POINTS: usize = 200;
    let closed = |period_secs: f64| -> Vec<[f64; 2]> {
        (0..=CURVE_POINTS)
            .map(|i| {
                let p = trajectory.sample(period_secs * i as f64 / CURVE_POINTS as f64);
                [p[0], p[1]]
            })
            .collect()
    };
    match trajectory {
        Trajectory::Hover { x_m, y_m } => vec![[*x_m, *y_m]],
        Trajectory::Circle { period_secs, .. } | Trajectory::Lemniscate { period_secs, .. } => {
            closed(*period_secs)
        }
        Trajectory::Waypoints { points, .. } => points.clone(),
    }
}

/// The desired path of a newly assigned trajectory, at server time `t_secs`.
pub fn desired_path(uav_id: &str, t_secs: f64, trajectory: &Trajectory) -> DesiredPath {
    DesiredPath {
        uav_id: uav_id.to_owned(),
        t_secs,
        points: path_points(trajectory),
    }
}

/// A frame from a logged sample (at server time `t_secs`, its stamp) and the newest
/// predicted horizon's positions.
pub fn frame(uav_id: &str, t_secs: f64, sample: &LogSample, horizon_xy: &[[f64; 2]]) -> UavFrame {
    let [x, y, ..] = sample.state;
    let [dx, dy] = sample.desired;
    UavFrame {
        uav_id: uav_id.to_owned(),
        t_secs,
        desired_xy: sample.desired,
        position_xy: [x, y],
        horizon_xy: horizon_xy.to_vec(),
        tau_u_secs: sample.tau_u_secs,
        tau_d_secs: sample.tau_d_secs,
        tracking_error_m: (x - dx).hypot(y - dy),
        failsafe: sample.failsafe != FailsafeStatus::Off,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_circle_path_is_one_closed_period_on_the_circle() {
        let t = Trajectory::Circle {
            center_x_m: 1.0,
            center_y_m: -1.0,
            radius_m: 0.5,
            period_secs: 10.0,
            phase_rad: 0.3,
        };
        let p = path_points(&t);
        assert_eq!(p.len(), 201);
        for q in &p {
            assert!(((q[0] - 1.0).hypot(q[1] + 1.0) - 0.5).abs() < 1e-12);
        }
        assert!((p[0][0] - p[200][0]).abs() < 1e-12 && (p[0][1] - p[200][1]).abs() < 1e-12);
        let w = Trajectory::Waypoints {
            points: vec![[0.0, 0.0], [1.0, 0.0]],
            speed_mps: 0.3,
        };
        assert_eq!(path_points(&w), vec![[0.0, 0.0], [1.0, 0.0]]);
    }

    #[test]
    fn a_frame_carries_the_tracking_error() {
        let s = LogSample {
            stamp_server_nanos: 2_000_000_000,
            stamp_uav_nanos: 0,
            state: [1.0, 1.0, 0.0, 0.0],
            input: [0.0, 0.0],
            desired: [1.3, 1.4],
            tau_u_secs: Some(0.5),
            tau_d_secs: None,
            failsafe: FailsafeStatus::Off,
        };
        let f = frame("u", 2.0, &s, &[[1.0, 1.0]]);
        assert!((f.tracking_error_m - 0.5).abs() < 1e-12);
        assert_eq!(f.position_xy, [1.0, 1.0]);
        assert_eq!(f.horizon_xy.len(), 1);
    }
}
