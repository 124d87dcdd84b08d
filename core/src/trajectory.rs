//! Desired trajectories `x_d(t) = [x, y, vx, vy]` for the MPC to track.
//!
//! Every trajectory is validated once, when it is assigned ([`Trajectory::validate`]):
//! all numbers finite, every point inside the geofence, the speed it asks for within
//! the limit. Sampling a validated trajectory never fails.

use std::f64::consts::TAU;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::model::State;

/// A desired trajectory, as assigned by an operator. Times are seconds since the
/// trajectory was assigned (its own `t = 0`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
// Unknown fields are refused: a typo (`"clockwise"`, `"radius"`) must not silently
// fly a different trajectory than the operator meant.
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Trajectory {
    /// Hold a point.
    Hover {
        /// Position to hold, m.
        x_m: f64,
        /// Position to hold, m.
        y_m: f64,
    },
    /// `c + r·[cos(φ + 2πt/T), sin(φ + 2πt/T)]`, counter-clockwise.
    Circle {
        /// Centre, m.
        center_x_m: f64,
        /// Centre, m.
        center_y_m: f64,
        /// Radius, m (the thesis flies 0.5).
        radius_m: f64,
        /// Period of one lap, s (the thesis flies 10).
        period_secs: f64,
        /// Phase at `t = 0`, rad.
        #[serde(default)]
        phase_rad: f64,
    },
    /// Lemniscate of Gerono, `c + [a·sin(ωt), a·sin(ωt)·cos(ωt)]`, `ω = 2π/T`.
    Lemniscate {
        /// Centre, m.
        center_x_m: f64,
        /// Centre, m.
        center_y_m: f64,
        /// Half-width, m.
        half_width_m: f64,
        /// Period of one figure-eight, s.
        period_secs: f64,
    },
    /// Straight segments between waypoints at a constant speed; holds the last point.
    Waypoints {
        /// `[x, y]` in m, at least one.
        points: Vec<[f64; 2]>,
        /// Speed along the path, m/s.
        speed_mps: f64,
    },
}

/// Limits a trajectory must respect.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryLimits {
    /// The geofence is the box `|x| ≤ geofence_half_width_m`, `|y| ≤ geofence_half_width_m`.
    pub geofence_half_width_m: f64,
    /// Largest speed a trajectory may ask for, m/s. Default 0.6, the MPC's input bound:
    /// a first-order velocity loop cannot go faster than it is commanded.
    pub max_speed_mps: f64,
}

impl Default for TrajectoryLimits {
    fn default() -> Self {
        Self {
            geofence_half_width_m: 5.0,
            max_speed_mps: 0.6,
        }
    }
}

/// Why a trajectory was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// A number was NaN or infinite.
    #[error("`{field}` must be a finite number")]
    NotFinite {
        /// The offending field.
        field: &'static str,
    },
    /// A parameter is out of its range.
    #[error("`{field}` = {value} is invalid: {reason}")]
    OutOfRange {
        /// The offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        reason: &'static str,
    },
    /// Some point of the trajectory leaves the geofence.
    #[error(
        "the trajectory leaves the geofence (|x|, |y| ≤ {half_width_m} m) at ({x_m:.3}, {y_m:.3})"
    )]
    OutsideGeofence {
        /// The geofence half-width.
        half_width_m: f64,
        /// The first point found outside.
        x_m: f64,
        /// The first point found outside.
        y_m: f64,
    },
    /// The trajectory asks for more speed than the limit.
    #[error("the trajectory needs {speed_mps:.3} m/s, above the limit of {limit_mps} m/s")]
    TooFast {
        /// The largest speed it asks for.
        speed_mps: f64,
        /// The limit.
        limit_mps: f64,
    },
}

impl Trajectory {
    /// The thesis's circle: radius 0.5 m, period 10 s, centred at the origin.
    pub fn thesis_circle() -> Self {
        Trajectory::Circle {
            center_x_m: 0.0,
            center_y_m: 0.0,
            radius_m: 0.5,
            period_secs: 10.0,
            phase_rad: 0.0,
        }
    }

    /// Desired state at `t_secs` since assignment. Times before 0 are clamped to 0.
    pub fn sample(&self, t_secs: f64) -> State {
        let t = t_secs.max(0.0);
        match self {
            Trajectory::Hover { x_m, y_m } => State::new(*x_m, *y_m, 0.0, 0.0),
            Trajectory::Circle {
                center_x_m,
                center_y_m,
                radius_m,
                period_secs,
                phase_rad,
            } => {
                let w = TAU / period_secs;
                let th = phase_rad + w * t;
                State::new(
                    center_x_m + radius_m * th.cos(),
                    center_y_m + radius_m * th.sin(),
                    -radius_m * w * th.sin(),
                    radius_m * w * th.cos(),
                )
            }
            Trajectory::Lemniscate {
                center_x_m,
                center_y_m,
                half_width_m,
                period_secs,
            } => {
                let w = TAU / period_secs;
                let (s, c) = (w * t).sin_cos();
                State::new(
                    center_x_m + half_width_m * s,
                    center_y_m + half_width_m * s * c,
                    half_width_m * w * c,
                    half_width_m * w * (c * c - s * s),
                )
            }
            Trajectory::Waypoints { points, speed_mps } => sample_waypoints(points, *speed_mps, t),
        }
    }

    /// The largest speed the trajectory asks for, m/s: what [`Trajectory::validate`]
    /// holds against the speed limit, and a bound the separation check prunes with.
    /// Attained: by the circle everywhere, by the lemniscate at `t = 0`.
    pub fn max_speed_mps(&self) -> f64 {
        match self {
            Trajectory::Hover { .. } => 0.0,
            Trajectory::Circle {
                radius_m,
                period_secs,
                ..
            } => radius_m * TAU / period_secs,
            // |v|² = a²ω²(cos²(ωt) + cos²(2ωt)) ≤ 2a²ω².
            Trajectory::Lemniscate {
                half_width_m,
                period_secs,
                ..
            } => half_width_m * TAU / period_secs * std::f64::consts::SQRT_2,
            Trajectory::Waypoints { speed_mps, .. } => *speed_mps,
        }
    }

    /// Checks finiteness, ranges, the geofence and the speed limit.
    pub fn validate(&self, limits: &TrajectoryLimits) -> Result<(), TrajectoryError> {
        let finite = |field: &'static str, v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(TrajectoryError::NotFinite { field })
            }
        };
        let positive = |field: &'static str, v: f64| {
            finite(field, v)?;
            if v > 0.0 {
                Ok(v)
            } else {
                Err(TrajectoryError::OutOfRange {
                    field,
                    value: v,
                    reason: "must be > 0",
                })
            }
        };
        match self {
            Trajectory::Hover { x_m, y_m } => {
                finite("x_m", *x_m)?;
                finite("y_m", *y_m)?;
            }
            Trajectory::Circle {
                center_x_m,
                center_y_m,
                radius_m,
                period_secs,
                phase_rad,
            } => {
                finite("center_x_m", *center_x_m)?;
                finite("center_y_m", *center_y_m)?;
                finite("phase_rad", *phase_rad)?;
                positive("radius_m", *radius_m)?;
                positive("period_secs", *period_secs)?;
            }
            Trajectory::Lemniscate {
                center_x_m,
                center_y_m,
                half_width_m,
                period_secs,
            } => {
                finite("center_x_m", *center_x_m)?;
                finite("center_y_m", *center_y_m)?;
                positive("half_width_m", *half_width_m)?;
                positive("period_secs", *period_secs)?;
            }
            Trajectory::Waypoints { points, speed_mps } => {
                if points.is_empty() {
                    return Err(TrajectoryError::OutOfRange {
                        field: "points",
                        value: 0.0,
                        reason: "needs at least one waypoint",
                    });
                }
                for p in points {
                    finite("points", p[0])?;
                    finite("points", p[1])?;
                }
                positive("speed_mps", *speed_mps)?;
            }
        }
        let max_speed = self.max_speed_mps();
        if max_speed > limits.max_speed_mps {
            return Err(TrajectoryError::TooFast {
                speed_mps: max_speed,
                limit_mps: limits.max_speed_mps,
            });
        }
        // Geofence: waypoints are checked exactly (segments are convex combinations of
        // their ends, the fence is convex); closed curves are sampled densely.
        let hw = limits.geofence_half_width_m;
        let outside = |x: f64, y: f64| x.abs() > hw || y.abs() > hw;
        let first_outside = match self {
            Trajectory::Waypoints { points, .. } => points
                .iter()
                .find(|p| outside(p[0], p[1]))
                .map(|p| (p[0], p[1])),
            Trajectory::Hover { x_m, y_m } => outside(*x_m, *y_m).then_some((*x_m, *y_m)),
            Trajectory::Circle {
                period_secs: period,
                ..
            }
            | Trajectory::Lemniscate {
                period_secs: period,
                ..
            } => (0..=720)
                .map(|i| self.sample(period * i as f64 / 720.0))
                .find(|s| outside(s[0], s[1]))
                .map(|s| (s[0], s[1])),
        };
        match first_outside {
            Some((x_m, y_m)) => Err(TrajectoryError::OutsideGeofence {
                half_width_m: hw,
                x_m,
                y_m,
            }),
            None => Ok(()),
        }
    }
}

fn sample_waypoints(points: &[[f64; 2]], speed_mps: f64, t_secs: f64) -> State {
    let mut remaining = t_secs * speed_mps;
    for pair in points.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        if len <= 0.0 {
            continue;
        }
        if remaining <= len {
            let s = remaining / len;
            return State::new(
                a[0] + s * dx,
                a[1] + s * dy,
                speed_mps * dx / len,
                speed_mps * dy / len,
            );
        }
        remaining -= len;
    }
    let last = points.last().copied().unwrap_or([0.0, 0.0]);
    State::new(last[0], last[1], 0.0, 0.0)
}

/// In words, for report headers: e.g. `circle r = 0.5 m, T = 10 s about (0, 0)`.
impl fmt::Display for Trajectory {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Trajectory::Hover { x_m, y_m } => write!(f, "hover at ({x_m}, {y_m})"),
            Trajectory::Circle {
                center_x_m,
                center_y_m,
                radius_m,
                period_secs,
                ..
            } => write!(
                f,
                "circle r = {radius_m} m, T = {period_secs} s about ({center_x_m}, {center_y_m})"
            ),
            Trajectory::Lemniscate {
                center_x_m,
                center_y_m,
                half_width_m,
                period_secs,
            } => write!(
                f,
                "lemniscate a = {half_width_m} m, T = {period_secs} s about ({center_x_m}, {center_y_m})"
            ),
            Trajectory::Waypoints { points, speed_mps } => {
                write!(f, "{} waypoints at {speed_mps} m/s", points.len())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numeric_velocity(t: &Trajectory, at: f64) -> (f64, f64) {
        let h = 1e-6;
        let (a, b) = (t.sample(at - h), t.sample(at + h));
        ((b[0] - a[0]) / (2.0 * h), (b[1] - a[1]) / (2.0 * h))
    }

    #[test]
    fn sampled_velocity_is_the_derivative_of_position() {
        let trajectories = [
            Trajectory::thesis_circle(),
            Trajectory::Lemniscate {
                center_x_m: 0.5,
                center_y_m: -0.2,
                half_width_m: 0.6,
                period_secs: 12.0,
            },
            Trajectory::Waypoints {
                points: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]],
                speed_mps: 0.3,
            },
        ];
        for traj in &trajectories {
            for at in [0.7, 2.3, 4.9] {
                let s = traj.sample(at);
                let (vx, vy) = numeric_velocity(traj, at);
                assert!(
                    (s[2] - vx).abs() < 1e-6 && (s[3] - vy).abs() < 1e-6,
                    "{traj:?} at {at}"
                );
            }
        }
    }

    #[test]
    fn circle_has_its_radius_and_speed() {
        let c = Trajectory::thesis_circle();
        for at in [0.0, 1.0, 7.5] {
            let s = c.sample(at);
            assert!((s[0].hypot(s[1]) - 0.5).abs() < 1e-12);
            assert!((s[2].hypot(s[3]) - 0.5 * TAU / 10.0).abs() < 1e-12);
        }
    }

    #[test]
    fn waypoints_hold_the_last_point() {
        let w = Trajectory::Waypoints {
            points: vec![[0.0, 0.0], [0.3, 0.4]],
            speed_mps: 0.5,
        };
        assert_eq!(w.sample(0.5), State::new(0.15, 0.2, 0.3, 0.4));
        assert_eq!(w.sample(10.0), State::new(0.3, 0.4, 0.0, 0.0));
    }

    #[test]
    fn validation_refuses_bad_trajectories_with_the_reason() {
        let limits = TrajectoryLimits::default();
        assert!(Trajectory::thesis_circle().validate(&limits).is_ok());
        let nan = Trajectory::Hover {
            x_m: f64::NAN,
            y_m: 0.0,
        };
        assert_eq!(
            nan.validate(&limits),
            Err(TrajectoryError::NotFinite { field: "x_m" })
        );
        let fast = Trajectory::Circle {
            center_x_m: 0.0,
            center_y_m: 0.0,
            radius_m: 2.0,
            period_secs: 5.0,
            phase_rad: 0.0,
        };
        assert!(matches!(
            fast.validate(&limits),
            Err(TrajectoryError::TooFast { .. })
        ));
        let far = Trajectory::Waypoints {
            points: vec![[0.0, 0.0], [9.0, 0.0]],
            speed_mps: 0.3,
        };
        assert!(matches!(
            far.validate(&limits),
            Err(TrajectoryError::OutsideGeofence { .. })
        ));
        let empty = Trajectory::Waypoints {
            points: vec![],
            speed_mps: 0.3,
        };
        assert!(matches!(
            empty.validate(&limits),
            Err(TrajectoryError::OutOfRange { .. })
        ));
        let zero_period = Trajectory::Lemniscate {
            center_x_m: 0.0,
            center_y_m: 0.0,
            half_width_m: 0.5,
            period_secs: 0.0,
        };
        assert!(matches!(
            zero_period.validate(&limits),
            Err(TrajectoryError::OutOfRange {
                field: "period_secs",
                ..
            })
        ));
        let off_center = Trajectory::Circle {
            center_x_m: 4.8,
            center_y_m: 0.0,
            radius_m: 0.5,
            period_secs: 10.0,
            phase_rad: 0.0,
        };
        assert!(matches!(
            off_center.validate(&limits),
            Err(TrajectoryError::OutsideGeofence { .. })
        ));
    }

    #[test]
    fn trajectories_round_trip_through_json() {
        let json =
            r#"{"kind":"circle","center_x_m":0,"center_y_m":0,"radius_m":0.5,"period_secs":10}"#;
        let t: Trajectory = serde_json::from_str(json).unwrap();
        assert_eq!(t, Trajectory::thesis_circle());
    }

    #[test]
    fn display_names_the_shape_and_its_size() {
        assert_eq!(
            Trajectory::thesis_circle().to_string(),
            "circle r = 0.5 m, T = 10 s about (0, 0)"
        );
        let w = Trajectory::Waypoints {
            points: vec![[0.0, 0.0], [1.0, 0.0]],
            speed_mps: 0.3,
        };
        assert_eq!(w.to_string(), "2 waypoints at 0.3 m/s");
        assert_eq!(
            Trajectory::Hover {
                x_m: 1.0,
                y_m: -0.5
            }
            .to_string(),
            "hover at (1, -0.5)"
        );
    }
}
