//! What the REST API and the operator stream show about a UAV and its session.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::ncs::CompensationMode;
use crate::ncs::messages::FailsafeStatus;
use crate::ncs::session::SessionStats;
use crate::trajectory::Trajectory;

/// What a session reports about itself, for `GET /api/uavs` and dashboards.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct SessionStatus {
    /// The server's current estimate of the state `[x, y, vx, vy]` (m, m/s).
    pub state: Option<[f64; 4]>,
    /// Estimated uplink delay τu, s.
    pub tau_u_secs: Option<f64>,
    /// Estimated downlink delay τd, s.
    pub tau_d_secs: Option<f64>,
    /// Server clock minus UAV clock, s, as the UAV estimates and reports it
    /// (`offset = server − uav`, docs/protocol.md §3).
    pub clock_offset_secs: Option<f64>,
    /// The failsafe the UAV last reported (`hold`, `landing`), `null` when it reported
    /// `off`. While `connected` is false this is that last report, not the present
    /// state: a UAV whose horizons stop holds on its own (docs/protocol.md §4.6).
    #[schema(schema_with = super::schema::failsafe_on)]
    pub failsafe: Option<FailsafeStatus>,
    /// Position tracking RMSE over the flight so far, m.
    pub tracking_rmse_m: Option<f64>,
    /// The model the MPC uses.
    pub model: String,
    /// The trajectory being tracked.
    #[schema(schema_with = super::schema::trajectory_or_null)]
    pub trajectory: Option<Trajectory>,
    /// Whether GP learning is on.
    pub gp_learning: bool,
    /// How the last live GP refit went (adopted or rejected, and why); `null` before
    /// the first one finishes.
    #[serde(default)]
    pub last_refit: Option<RefitOutcome>,
    /// The delay-compensation mode.
    #[schema(schema_with = super::schema::compensation_mode)]
    pub compensation: CompensationMode,
    /// Horizons the session has sent its UAV.
    #[serde(default)]
    pub horizons_sent: u64,
}

/// The outcome of the last live GP refit, as the status reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RefitOutcome {
    /// Whether the refit was swapped in (else the session kept its model).
    pub adopted: bool,
    /// Why, in one sentence.
    pub reason: String,
    /// One-sided p-value of "the refit predicts the held-out telemetry better".
    pub p_value: f64,
    /// Relative reduction of the held-out window loss (negative: worse).
    pub gain: f64,
    /// Held-out windows compared.
    pub windows: usize,
    /// Refits adopted so far in this session.
    pub refits_adopted: u64,
    /// Refits rejected so far in this session.
    pub refits_rejected: u64,
}

impl SessionStatus {
    /// The status of a core session: its stats as the API words them, the trajectory it
    /// flies, whether the service's learner is on and how its last refit went.
    pub fn from_core(
        stats: SessionStats,
        trajectory: &Trajectory,
        gp_learning: bool,
        last_refit: Option<RefitOutcome>,
    ) -> Self {
        Self {
            state: stats.state(),
            tau_u_secs: stats.tau_u_secs,
            tau_d_secs: stats.tau_d_secs,
            clock_offset_secs: stats.clock_offset_nanos.map(crate::core::nanos_to_secs),
            failsafe: stats.failsafe_on(),
            tracking_rmse_m: stats.tracking_rmse_xy_m,
            model: stats.model,
            trajectory: Some(trajectory.clone()),
            gp_learning,
            last_refit,
            compensation: stats.compensation,
            horizons_sent: stats.horizons_sent,
        }
    }
}

/// A UAV's status as the REST API and the operator stream report it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct UavStatus {
    /// UAV id.
    pub id: String,
    /// Whether a UAV connection is attached.
    pub connected: bool,
    /// Time since the last message from the UAV, s; `null` if never seen.
    pub last_seen_secs_ago: Option<f64>,
    /// The flight being recorded, if the UAV has connected.
    pub flight_id: Option<i64>,
    /// Its separation priority: of a conflicting pair the lower one yields (resolution;
    /// equal priorities: the id that sorts last). Default 0.
    #[serde(default)]
    pub priority: i32,
    /// Whether it is in a pair with a separation alarm up.
    #[serde(default)]
    pub separation_alarmed: bool,
    /// What the control session reports.
    pub session: SessionStatus,
}
