//! How far ahead two trajectories must be compared to have seen every configuration
//! they will ever be in, and the bounds the assignment check uses to search and prune.
//!
//! Every trajectory is, from some time on, either stationary (a hover, or waypoints
//! after their last point) or periodic (circle, lemniscate). Two trajectories together
//! are therefore periodic after both have settled, with the common period of their
//! periods: the look-ahead is the later settling time plus that common period.
//! Periods whose ratio is not a fraction `m/n` with `m·T ≤` the limit
//! (incommensurate, or commensurate only beyond it) have no common period within the
//! limit; the look-ahead is then the limit, and the check covers only that much.

use crate::trajectory::Trajectory;

/// A trajectory's motion from a given time on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// From this many seconds on it is stationary or periodic, s (waiting for its start
    /// time, or the rest of a waypoint path).
    pub settles_after_secs: f64,
    /// Its period once settled, s; `None` when stationary.
    pub period_secs: Option<f64>,
}

impl Motion {
    /// The motion of `trajectory`, `elapsed_secs` after its `t = 0` (negative: it has
    /// not started and holds its start point until then). `trajectory` must be valid.
    pub fn of(trajectory: &Trajectory, elapsed_secs: f64) -> Self {
        let wait = (-elapsed_secs).max(0.0);
        match trajectory {
            Trajectory::Hover { .. } => Self {
                settles_after_secs: 0.0,
                period_secs: None,
            },
            Trajectory::Circle { period_secs, .. } | Trajectory::Lemniscate { period_secs, .. } => {
                Self {
                    settles_after_secs: wait,
                    period_secs: Some(*period_secs),
                }
            }
            Trajectory::Waypoints { points, speed_mps } => {
                let length_m: f64 = points
                    .windows(2)
                    .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
                    .sum();
                Self {
                    settles_after_secs: (length_m / speed_mps - elapsed_secs).max(0.0),
                    period_secs: None,
                }
            }
        }
    }
}

/// The look-ahead for a pair, s: the later settling time plus their common period,
/// at most `limit_secs`.
pub fn pair_lookahead_secs(a: Motion, b: Motion, limit_secs: f64) -> f64 {
    let settle = a.settles_after_secs.max(b.settles_after_secs);
    let period = match (a.period_secs, b.period_secs) {
        (None, None) => 0.0,
        (Some(t), None) | (None, Some(t)) => t,
        (Some(ta), Some(tb)) => common_period_secs(ta, tb, limit_secs).unwrap_or(limit_secs),
    };
    (settle + period).min(limit_secs)
}

/// The smallest `L ≤ limit_secs` that is a whole number of both periods (to a relative
/// 1e-9, so periods typed as decimals, e.g. 10/3 s and 10 s, match), or `None`.
pub fn common_period_secs(a_secs: f64, b_secs: f64, limit_secs: f64) -> Option<f64> {
    let (long, short) = if a_secs >= b_secs {
        (a_secs, b_secs)
    } else {
        (b_secs, a_secs)
    };
    let mut m = 1.0;
    while m * long <= limit_secs * (1.0 + 1e-12) {
        let l = m * long;
        let n = (l / short).round();
        if n >= 1.0 && (l - n * short).abs() <= 1e-9 * l {
            return Some(l);
        }
        m += 1.0;
    }
    None
}

/// An axis-aligned box `[min, max]` containing every point of `trajectory`, m.
pub fn bounding_box(trajectory: &Trajectory) -> [[f64; 2]; 2] {
    match trajectory {
        Trajectory::Hover { x_m, y_m } => [[*x_m, *y_m], [*x_m, *y_m]],
        Trajectory::Circle {
            center_x_m,
            center_y_m,
            radius_m,
            ..
        } => [
            [center_x_m - radius_m, center_y_m - radius_m],
            [center_x_m + radius_m, center_y_m + radius_m],
        ],
        // y = a·sin·cos = (a/2)·sin(2ωt).
        Trajectory::Lemniscate {
            center_x_m,
            center_y_m,
            half_width_m,
            ..
        } => [
            [center_x_m - half_width_m, center_y_m - 0.5 * half_width_m],
            [center_x_m + half_width_m, center_y_m + 0.5 * half_width_m],
        ],
        Trajectory::Waypoints { points, .. } => points.iter().fold(
            [[f64::INFINITY; 2], [f64::NEG_INFINITY; 2]],
            |[lo, hi], p| {
                [
                    [lo[0].min(p[0]), lo[1].min(p[1])],
                    [hi[0].max(p[0]), hi[1].max(p[1])],
                ]
            },
        ),
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::SQRT_2;

    use super::*;

    fn circle(period_secs: f64) -> Trajectory {
        Trajectory::Circle {
            center_x_m: 0.0,
            center_y_m: 0.0,
            radius_m: 0.5,
            period_secs,
            phase_rad: 0.0,
        }
    }

    #[test]
    fn common_periods_of_commensurate_periods_are_found() {
        assert_eq!(common_period_secs(10.0, 15.0, 120.0), Some(30.0));
        assert_eq!(common_period_secs(10.0, 10.0, 120.0), Some(10.0));
        assert_eq!(common_period_secs(12.5, 10.0, 120.0), Some(50.0));
        let third = common_period_secs(10.0 / 3.0, 10.0, 120.0).unwrap();
        assert!((third - 10.0).abs() < 1e-9);
        // Commensurate only beyond the limit, or not at all.
        assert_eq!(common_period_secs(10.0, 11.0, 100.0), None);
        assert_eq!(common_period_secs(10.0, 10.0 * SQRT_2, 1000.0), None);
    }

    #[test]
    fn the_pair_lookahead_covers_settling_and_the_common_period() {
        let limit = 120.0;
        let hover = Motion::of(&Trajectory::Hover { x_m: 0.0, y_m: 0.0 }, 3.0);
        let c10 = Motion::of(&circle(10.0), 3.0);
        let c15 = Motion::of(&circle(15.0), 0.0);
        assert_eq!(pair_lookahead_secs(hover, hover, limit), 0.0);
        assert_eq!(pair_lookahead_secs(hover, c10, limit), 10.0);
        assert_eq!(pair_lookahead_secs(c10, c15, limit), 30.0);
        // 5 m of waypoints at 0.5 m/s, 4 s in: 6 s left, then a lap of the circle.
        let path = Trajectory::Waypoints {
            points: vec![[0.0, 0.0], [3.0, 4.0]],
            speed_mps: 0.5,
        };
        let w = Motion::of(&path, 4.0);
        assert!((w.settles_after_secs - 6.0).abs() < 1e-12);
        assert!((pair_lookahead_secs(w, c10, limit) - 16.0).abs() < 1e-12);
        // A circle that starts in 5 s holds its start point until then.
        let later = Motion::of(&circle(10.0), -5.0);
        assert_eq!(pair_lookahead_secs(later, hover, limit), 15.0);
        // Incommensurate periods: the limit.
        let odd = Motion::of(&circle(10.0 * SQRT_2), 0.0);
        assert_eq!(pair_lookahead_secs(c10, odd, limit), limit);
        assert_eq!(pair_lookahead_secs(c10, c15, 20.0), 20.0);
    }

    #[test]
    fn bounds_contain_every_sample_and_the_speed_bound_is_attained() {
        let trajectories = [
            circle(10.0),
            Trajectory::Lemniscate {
                center_x_m: 0.5,
                center_y_m: -0.2,
                half_width_m: 0.6,
                period_secs: 12.0,
            },
            Trajectory::Waypoints {
                points: vec![[0.0, 0.0], [1.0, 0.0], [1.0, -2.0]],
                speed_mps: 0.3,
            },
            Trajectory::Hover { x_m: 1.0, y_m: 2.0 },
        ];
        for t in &trajectories {
            let [lo, hi] = bounding_box(t);
            let v = t.max_speed_mps();
            let mut fastest: f64 = 0.0;
            for i in 0..=2400 {
                let s = t.sample(i as f64 * 0.005);
                assert!(s[0] >= lo[0] - 1e-12 && s[0] <= hi[0] + 1e-12, "{t:?}");
                assert!(s[1] >= lo[1] - 1e-12 && s[1] <= hi[1] + 1e-12, "{t:?}");
                fastest = fastest.max(s[2].hypot(s[3]));
            }
            assert!(fastest <= v + 1e-12 && fastest >= v - 1e-9, "{t:?}");
        }
    }
}
