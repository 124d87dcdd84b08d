//! A stored flight (its samples, horizons and events from the flight log) as the frames the
//! live stream would have sent: what `GET /api/flights/{id}/export.rrd` and
//! `cloudpilot export` record, on the same entity paths and timeline as `--rerun`.

use crate::store::{Event, Horizon, Sample};

use super::frame::{DesiredPath, UavFrame};

/// A stored flight, ready for a [`VizSink`](super::VizSink) or an `.rrd`.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredFlightViz {
    /// The path the flight was asked to fly: its samples' desired positions, one polyline
    /// (the flight log keeps the reference each sample was flown against, not the
    /// trajectory object, which may have been reassigned mid-flight).
    pub path: DesiredPath,
    /// One frame per sample, in time order.
    pub frames: Vec<UavFrame>,
}

/// Builds the frames of a stored flight of UAV `uav_id`: one per sample, each carrying the
/// newest horizon sent at or before it (as the live feed does) and the failsafe state the
/// flight's `failsafe` events give at its time. Times are the flight's own (seconds since
/// it started), so two exported flights line up from their starts.
pub fn stored_flight_viz(
    uav_id: &str,
    samples: &[Sample],
    horizons: &[Horizon],
    events: &[Event],
) -> StoredFlightViz {
    let mut horizons: Vec<&Horizon> = horizons.iter().collect();
    horizons.sort_by(|a, b| a.t_secs.total_cmp(&b.t_secs));
    let mut failsafe_changes: Vec<(f64, bool)> = events
        .iter()
        .filter(|e| e.kind == "failsafe")
        .map(|e| {
            let on = e
                .detail
                .get("status")
                .and_then(|s| s.as_str())
                .is_some_and(|s| s != "off");
            (e.t_secs, on)
        })
        .collect();
    failsafe_changes.sort_by(|a, b| a.0.total_cmp(&b.0));

    let mut samples: Vec<&Sample> = samples.iter().collect();
    samples.sort_by(|a, b| a.t_secs.total_cmp(&b.t_secs));
    let (mut next_horizon, mut next_change) = (0, 0);
    let (mut horizon_xy, mut failsafe): (Vec<[f64; 2]>, bool) = (Vec::new(), false);
    let mut frames = Vec::with_capacity(samples.len());
    for s in &samples {
        while let Some(h) = horizons.get(next_horizon).filter(|h| h.t_secs <= s.t_secs) {
            horizon_xy = h.predicted.iter().map(|x| [x[0], x[1]]).collect();
            next_horizon += 1;
        }
        while let Some(&(_, on)) = failsafe_changes
            .get(next_change)
            .filter(|(t, _)| *t <= s.t_secs)
        {
            failsafe = on;
            next_change += 1;
        }
        frames.push(UavFrame {
            uav_id: uav_id.to_owned(),
            t_secs: s.t_secs,
            desired_xy: [s.desired_x, s.desired_y],
            position_xy: [s.x, s.y],
            // A UAV in failsafe hovers on its own; the horizon sent before is not its plan.
            horizon_xy: if failsafe {
                Vec::new()
            } else {
                horizon_xy.clone()
            },
            tau_u_secs: s.tau_u_secs,
            tau_d_secs: s.tau_d_secs,
            tracking_error_m: (s.x - s.desired_x).hypot(s.y - s.desired_y),
            failsafe,
        });
    }
    StoredFlightViz {
        path: DesiredPath {
            uav_id: uav_id.to_owned(),
            t_secs: samples.first().map_or(0.0, |s| s.t_secs),
            points: samples.iter().map(|s| [s.desired_x, s.desired_y]).collect(),
        },
        frames,
    }
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    fn sample(t_secs: f64) -> Sample {
        Sample {
            flight_id: 7,
            t_secs,
            x: t_secs,
            y: 0.0,
            vx: 1.0,
            vy: 0.0,
            ux: 1.0,
            uy: 0.0,
            tau_u_secs: (t_secs > 0.1).then_some(0.05),
            tau_d_secs: None,
            desired_x: t_secs + 0.3,
            desired_y: 0.4,
        }
    }

    fn horizon(t_secs: f64, x0: f64) -> Horizon {
        Horizon {
            flight_id: 7,
            t_secs,
            seq: 0,
            inputs: vec![[0.0, 0.0]; 2],
            predicted: vec![[x0, 1.0, 0.0, 0.0], [x0 + 0.1, 1.0, 0.0, 0.0]],
        }
    }

    fn failsafe(t_secs: f64, status: &str) -> Event {
        Event {
            flight_id: 7,
            t_secs,
            kind: "failsafe".into(),
            detail: json!({ "status": status, "reason": "no_horizon" }),
        }
    }

    #[test]
    fn each_sample_carries_the_newest_horizon_and_the_failsafe_state_at_its_time() {
        let samples: Vec<_> = (0..6).map(|i| sample(f64::from(i) * 0.05)).collect();
        // Out of order on purpose: the log's order is not trusted.
        let horizons = [horizon(0.1, 5.0), horizon(0.0, 2.0)];
        let events = [
            failsafe(0.2, "hold"),
            Event {
                flight_id: 7,
                t_secs: 0.0,
                kind: "command".into(),
                detail: json!({}),
            },
        ];
        let v = stored_flight_viz("uav-3", &samples, &horizons, &events);
        assert_eq!(v.frames.len(), 6);
        let xs: Vec<Option<f64>> = v
            .frames
            .iter()
            .map(|f| f.horizon_xy.first().map(|p| p[0]))
            .collect();
        assert_eq!(xs, [Some(2.0), Some(2.0), Some(5.0), Some(5.0), None, None]);
        let fs: Vec<bool> = v.frames.iter().map(|f| f.failsafe).collect();
        assert_eq!(fs, [false, false, false, false, true, true]);
        let f = &v.frames[3];
        assert_eq!(f.uav_id, "uav-3");
        assert_eq!(f.position_xy, [0.15000000000000002, 0.0]);
        assert_eq!(f.desired_xy, [0.15000000000000002 + 0.3, 0.4]);
        assert!((f.tracking_error_m - 0.5).abs() < 1e-12);
        assert_eq!(f.tau_u_secs, Some(0.05));
        assert_eq!(v.path.points.len(), 6);
        assert_eq!(v.path.t_secs, 0.0);
    }

    #[test]
    fn a_failsafe_that_ends_gives_the_horizon_back() {
        let samples: Vec<_> = (0..4).map(|i| sample(f64::from(i))).collect();
        let v = stored_flight_viz(
            "u",
            &samples,
            &[horizon(0.0, 1.0)],
            &[failsafe(1.0, "hold"), failsafe(2.0, "off")],
        );
        let fs: Vec<(bool, usize)> = v
            .frames
            .iter()
            .map(|f| (f.failsafe, f.horizon_xy.len()))
            .collect();
        assert_eq!(fs, [(false, 2), (true, 0), (false, 2), (false, 2)]);
    }
}
