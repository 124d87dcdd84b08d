//! The plain data the rest of the program hands to a [`VizSink`](super::VizSink).
//!
//! Nothing here knows about rerun: the service, the demo and the experiments build these
//! values and the sink decides what (if anything) to do with them.

use serde::{Deserialize, Serialize};

/// One UAV's state at one instant, as the control loop sees it.
///
/// Positions are in the world frame, metres, `[x, y]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UavFrame {
    /// The UAV's id (the one in `/ws/uav/{id}`); used verbatim as one entity-path part.
    pub uav_id: String,
    /// Time of this frame in seconds: server time since start, or the experiment's
    /// virtual time. Frames with a non-finite time are ignored by the logger.
    pub t_secs: f64,
    /// Reference position the trajectory asks for at `t_secs`, metres.
    pub desired_xy: [f64; 2],
    /// Estimated (delay-compensated) position at `t_secs`, metres.
    pub position_xy: [f64; 2],
    /// The predicted horizon X(k): positions of the MPC's predicted states, metres,
    /// first element nearest in time. May be empty (no solve yet, or failsafe).
    pub horizon_xy: Vec<[f64; 2]>,
    /// Current uplink delay estimate τu in seconds, if known.
    pub tau_u_secs: Option<f64>,
    /// Current downlink delay estimate τd in seconds, if known.
    pub tau_d_secs: Option<f64>,
    /// Distance between desired and estimated position, metres.
    pub tracking_error_m: f64,
    /// Whether the UAV is in its failsafe (link lost, hovering on its own).
    pub failsafe: bool,
}

/// The desired path of a UAV, sent when a trajectory is assigned (or re-assigned).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesiredPath {
    /// The UAV's id, as in [`UavFrame::uav_id`].
    pub uav_id: String,
    /// Time of the assignment in seconds, on the same clock as [`UavFrame::t_secs`]: the
    /// viewer shows this path from then on, until the next assignment.
    pub t_secs: f64,
    /// The path sampled as a polyline, metres, `[x, y]` (e.g. one point every 0.1 s of
    /// trajectory time; a closed curve should repeat its first point at the end).
    pub points: Vec<[f64; 2]>,
}
