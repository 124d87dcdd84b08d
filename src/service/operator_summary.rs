//! The fleet summary subscribed operators get every summary period: one compact row per
//! UAV (where it is, its link, failsafe, tracking error and alarm flags), so that a
//! dashboard can list and map thousands of UAVs without their full-rate streams.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::ncs::messages::FailsafeStatus;

use super::status::UavStatus;

/// Alarm flag: the UAV reports a failsafe (hold or landing).
pub const ALARM_FAILSAFE: u32 = 1;
/// Alarm flag: no UAV connection is attached.
pub const ALARM_LINK_DOWN: u32 = 2;
/// Alarm flag: the tracking RMSE is over the summary's `tracking_alarm_m`.
pub const ALARM_TRACKING: u32 = 4;
/// Alarm flag: the last live GP refit was rejected.
pub const ALARM_REFIT_REJECTED: u32 = 8;
/// Alarm flag: the UAV is in a pair with a separation alarm up (the live check).
pub const ALARM_SEPARATION: u32 = 16;

/// The names of a [`SummaryRow`]'s entries, in order.
pub const COLUMNS: [&str; 7] = [
    "id",
    "x_m",
    "y_m",
    "connected",
    "failsafe",
    "tracking_rmse_m",
    "alarms",
];

/// Positions and errors are sent to the millimetre.
const RESOLUTION_M: f64 = 1e-3;

/// The fleet, compactly: `rows` are arrays in the order of `columns`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FleetSummary {
    /// Server wall-clock time of the summary, Unix ms.
    pub t_unix_ms: i64,
    /// The geofence: every trajectory stays within |x|, |y| ≤ this, m.
    pub geofence_half_width_m: f64,
    /// Tracking RMSE above which a UAV's `ALARM_TRACKING` flag is set, m.
    pub tracking_alarm_m: f64,
    /// What each row's entries are ([`COLUMNS`]).
    pub columns: Vec<String>,
    /// One row per registered UAV, sorted by id.
    pub rows: Vec<SummaryRow>,
}

/// One UAV in the summary, serialised as an array: id, x (m, `null` before its first
/// state), y, connected, failsafe (`0` off, `1` hold, `2` landing), tracking RMSE (m or
/// `null`), alarm flags (the `ALARM_*` bits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SummaryRow(
    pub String,
    pub Option<f64>,
    pub Option<f64>,
    pub bool,
    pub u8,
    pub Option<f64>,
    pub u32,
);

impl SummaryRow {
    /// The row of one UAV's status; `tracking_alarm_m` sets the tracking flag.
    pub fn of(status: &UavStatus, tracking_alarm_m: f64) -> Self {
        let session = &status.session;
        let failsafe = match session.failsafe {
            None | Some(FailsafeStatus::Off) => 0,
            Some(FailsafeStatus::Hold) => 1,
            Some(FailsafeStatus::Landing) => 2,
        };
        let rmse = session.tracking_rmse_m.filter(|e| e.is_finite());
        let mut alarms = 0;
        if failsafe != 0 {
            alarms |= ALARM_FAILSAFE;
        }
        if !status.connected {
            alarms |= ALARM_LINK_DOWN;
        }
        if rmse.is_some_and(|e| e > tracking_alarm_m) {
            alarms |= ALARM_TRACKING;
        }
        if session.last_refit.as_ref().is_some_and(|r| !r.adopted) {
            alarms |= ALARM_REFIT_REJECTED;
        }
        if status.separation_alarmed {
            alarms |= ALARM_SEPARATION;
        }
        let state = session
            .state
            .filter(|s| s[0].is_finite() && s[1].is_finite());
        Self(
            status.id.clone(),
            state.map(|s| rounded(s[0])),
            state.map(|s| rounded(s[1])),
            status.connected,
            failsafe,
            rmse.map(rounded),
            alarms,
        )
    }

    /// The alarm flags.
    pub fn alarms(&self) -> u32 {
        self.6
    }
}

fn rounded(m: f64) -> f64 {
    (m / RESOLUTION_M).round() * RESOLUTION_M
}

impl FleetSummary {
    /// The summary of `fleet` at `t_unix_ms`.
    pub fn of(
        fleet: &[UavStatus],
        t_unix_ms: i64,
        geofence_half_width_m: f64,
        tracking_alarm_m: f64,
    ) -> Self {
        Self {
            t_unix_ms,
            geofence_half_width_m,
            tracking_alarm_m,
            columns: COLUMNS.iter().map(|c| (*c).to_owned()).collect(),
            rows: fleet
                .iter()
                .map(|s| SummaryRow::of(s, tracking_alarm_m))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::status::{RefitOutcome, SessionStatus};

    fn status(id: &str) -> UavStatus {
        UavStatus {
            id: id.into(),
            connected: true,
            last_seen_secs_ago: Some(0.1),
            flight_id: Some(1),
            priority: 0,
            separation_alarmed: false,
            session: SessionStatus {
                state: Some([1.234_56, -0.5, 0.1, 0.0]),
                tracking_rmse_m: Some(0.031_49),
                ..SessionStatus::default()
            },
        }
    }

    #[test]
    fn a_row_is_an_array_to_the_millimetre_in_the_documented_order() {
        let row = SummaryRow::of(&status("uav-1"), 0.5);
        let json = serde_json::to_value(&row).unwrap();
        assert_eq!(
            json,
            serde_json::json!(["uav-1", 1.235, -0.5, true, 0, 0.031, 0])
        );
        assert_eq!(COLUMNS.len(), json.as_array().unwrap().len());
    }

    #[test]
    fn each_alarm_sets_its_flag() {
        let mut s = status("uav-2");
        assert_eq!(SummaryRow::of(&s, 0.5).alarms(), 0);
        s.session.failsafe = Some(FailsafeStatus::Landing);
        let row = SummaryRow::of(&s, 0.5);
        assert_eq!((row.4, row.alarms()), (2, ALARM_FAILSAFE));
        s.session.failsafe = None;
        s.connected = false;
        assert_eq!(SummaryRow::of(&s, 0.5).alarms(), ALARM_LINK_DOWN);
        s.connected = true;
        s.session.tracking_rmse_m = Some(0.6);
        assert_eq!(SummaryRow::of(&s, 0.5).alarms(), ALARM_TRACKING);
        assert_eq!(SummaryRow::of(&s, 0.7).alarms(), 0);
        s.session.tracking_rmse_m = None;
        s.session.last_refit = Some(RefitOutcome {
            adopted: false,
            reason: "worse".into(),
            p_value: 0.4,
            gain: -0.1,
            windows: 8,
            refits_adopted: 0,
            refits_rejected: 1,
        });
        assert_eq!(SummaryRow::of(&s, 0.5).alarms(), ALARM_REFIT_REJECTED);
        s.session.last_refit = None;
        s.separation_alarmed = true;
        assert_eq!(SummaryRow::of(&s, 0.5).alarms(), ALARM_SEPARATION);
    }

    #[test]
    fn no_state_yet_is_null_not_zero() {
        let mut s = status("uav-3");
        s.session.state = None;
        let json = serde_json::to_value(SummaryRow::of(&s, 0.5)).unwrap();
        assert!(json[1].is_null() && json[2].is_null(), "{json}");
    }
}
