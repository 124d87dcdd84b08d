//! What the separation checks show: an alarm's change as the operator stream sends it
//! and the flight log records it, and the checks' counters in `GET /api/metrics`.
//! Plain records with no service imports, so the operator stream and the metrics can
//! name them without depending on the sessions the checks read.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// One change of the separation alarms, as the operator stream sends it
/// (`"type": "separation"`) and the flight log records it (`separation_alarm`). It is
/// about its pair only, so its size does not grow with the fleet; which UAVs are
/// alarmed is each summary row's `ALARM_SEPARATION` flag and `UavStatus`'s
/// `separation_alarmed`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SeparationAlarm {
    /// `raised` (a loss of separation is predicted) or `cleared`.
    pub state: String,
    /// The pair, in id order.
    pub uav_a: String,
    /// The pair's other UAV.
    pub uav_b: String,
    /// Seconds from now to the predicted closest approach (raised only).
    pub closest_in_secs: Option<f64>,
    /// Seconds from now to the predicted loss of separation (raised only).
    pub first_loss_in_secs: Option<f64>,
    /// The predicted closest distance, m (raised only).
    pub min_distance_m: Option<f64>,
    /// The separation the pair needs, `d_min` plus both margins, m (raised only).
    pub required_m: Option<f64>,
    /// Where `uav_a` is predicted at the closest approach, `[x, y]` m (raised only).
    pub a_at_m: Option<[f64; 2]>,
    /// Where `uav_b` is predicted then (raised only).
    pub b_at_m: Option<[f64; 2]>,
}

/// The separation checks' counters (`GET /api/metrics`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct SeparationMetrics {
    /// Alarms up now.
    pub alarms_active: usize,
    /// Alarms raised since start.
    pub alarms_raised: u64,
    /// Alarms cleared since start.
    pub alarms_cleared: u64,
    /// Holds started by resolution since start.
    pub holds: u64,
    /// Assignments refused for a conflict (409).
    pub assignments_refused: u64,
    /// Conflicting assignments accepted with `"override": true`.
    pub assignments_overridden: u64,
    /// Live checks run (one per control period).
    pub checks: u64,
    /// Pairs the newest live check compared.
    pub pairs_compared: usize,
    /// Neighbouring pairs the newest live check examined (at most the bound,
    /// `max_pairs_per_check`).
    pub pairs_examined: usize,
    /// Neighbouring pairs the newest live check left to the next checks (over the
    /// bound; 0 when it examined all).
    pub pairs_deferred: usize,
    /// Live checks since start that had more neighbouring pairs than the bound.
    pub checks_over_bound: u64,
    /// Median cost of the recent live checks (alarms and resolution included), µs.
    pub check_p50_us: f64,
    /// Largest recent cost, µs.
    pub check_max_us: f64,
}
