//! Separation assurance: keeping the UAVs of a fleet apart.
//!
//! The service knows every UAV's assigned trajectory and, each tick, its predicted
//! horizon `X(k)`. This module holds the pure half of what it does with them; time
//! always comes in as an argument (server clock, [`Nanos`]).
//!
//! - At assignment, [`assignment::check_assignment`] checks a new trajectory against
//!   every other UAV's current one over a look-ahead ([`lookahead`]: a common period of
//!   periodic trajectories, the end of waypoint paths, at most a limit), finding the
//!   closest approach by dense sampling and refinement ([`approach`]).
//! - Live, [`live::LiveChecker`] compares the predicted horizons of nearby pairs, found
//!   with a uniform grid ([`grid`]), time-aligned, and reports predicted losses of
//!   separation within the horizon.
//! - [`alarm::AlarmBook`] turns those predictions into alarms with hysteresis (raised
//!   once per pair, cleared only after the pair has been predicted clear for a while).
//! - [`resolution::Resolver`] (opt-in) decides which UAV of an alarmed pair yields and
//!   holds it until the alarm clears.
//!
//! A pair needs `d_min + e95_a + e95_b` ([`required_separation_m`]), where `e95` is a
//! UAV's 95th-percentile tracking error over the last 30 s
//! ([`tracking::TrackingErrorTracker`]). Positions are horizontal (`[x, y]`, m): the
//! models have no altitude yet. `docs/separation.md` says what is checked, with which
//! margins, and the known limits.

use serde::{Deserialize, Serialize};

use crate::Nanos;
use crate::trajectory::TrajectoryError;

pub mod alarm;
pub mod approach;
pub mod assignment;
pub mod grid;
pub mod live;
pub mod lookahead;
pub mod resolution;
pub mod tracking;

/// Settings of the separation checks, shared by the assignment check, the live check
/// and the alarms. Validated once ([`SeparationSettings::validate`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SeparationSettings {
    /// Minimum horizontal separation between two UAVs before tracking-error margins, m.
    /// Default 0.5.
    pub d_min_m: f64,
    /// Longest look-ahead of the assignment check, s. Default 120 (twelve laps of the
    /// thesis's circle; the common period of the usual 10–20 s periods).
    pub lookahead_limit_secs: f64,
    /// Sampling step of the assignment check before refinement, s. Default 0.02; at most
    /// 0.1 (the MPC step).
    pub sample_step_secs: f64,
    /// Hysteresis band, m: the live check reports every pair predicted closer than
    /// `required + near_band_m`, and an alarm clears only once its pair is predicted
    /// beyond that. Default 0.1.
    pub near_band_m: f64,
    /// An alarm clears after its pair has been predicted clear (beyond the band) for this
    /// long, s. Default 2 (one MPC horizon).
    pub clear_after_secs: f64,
    /// The most pairs of horizons one live check compares, ≥ 1 (and it visits at most
    /// 16 times as many neighbouring pairs, most pruned by their bounding boxes).
    /// Default 4,096 (about 15 ms of comparisons on the development machine; the
    /// demo's layout at 2,000 UAVs has about 4,700 neighbouring pairs and compares
    /// none). A denser fleet is examined round-robin: each check goes on where the
    /// previous one stopped, so a pair that stays near is examined at least once every
    /// `⌈near pairs / this⌉` checks (docs/separation.md, "The monitor's bound").
    #[serde(default = "default_max_pairs_per_check")]
    pub max_pairs_per_check: usize,
}

fn default_max_pairs_per_check() -> usize {
    4_096
}

impl Default for SeparationSettings {
    fn default() -> Self {
        Self {
            d_min_m: 0.5,
            lookahead_limit_secs: 120.0,
            sample_step_secs: 0.02,
            near_band_m: 0.1,
            clear_after_secs: 2.0,
            max_pairs_per_check: default_max_pairs_per_check(),
        }
    }
}

impl SeparationSettings {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), SeparationError> {
        let check = |field: &'static str, value: f64, ok: bool, reason: &'static str| {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(SeparationError::InvalidSetting {
                    field,
                    value,
                    reason,
                })
            }
        };
        check("d_min_m", self.d_min_m, self.d_min_m > 0.0, "must be > 0")?;
        check(
            "lookahead_limit_secs",
            self.lookahead_limit_secs,
            self.lookahead_limit_secs > 0.0,
            "must be > 0",
        )?;
        check(
            "sample_step_secs",
            self.sample_step_secs,
            self.sample_step_secs > 0.0 && self.sample_step_secs <= 0.1,
            "must be in (0, 0.1] (at most the MPC step)",
        )?;
        check(
            "near_band_m",
            self.near_band_m,
            self.near_band_m >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            "clear_after_secs",
            self.clear_after_secs,
            self.clear_after_secs >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            "max_pairs_per_check",
            self.max_pairs_per_check as f64,
            self.max_pairs_per_check >= 1,
            "must be ≥ 1",
        )
    }

    /// The separation UAVs with tracking-error margins `margin_a_m` and `margin_b_m`
    /// need under these settings, m.
    pub fn required_m(&self, margin_a_m: f64, margin_b_m: f64) -> f64 {
        required_separation_m(self.d_min_m, margin_a_m, margin_b_m)
    }
}

/// The separation two UAVs need: `d_min + e_a + e_b`, each `e` the UAV's recent
/// tracking error (its 95th percentile), because each may be that far off the
/// trajectory or horizon the check looks at.
pub fn required_separation_m(d_min_m: f64, margin_a_m: f64, margin_b_m: f64) -> f64 {
    d_min_m + margin_a_m + margin_b_m
}

/// Bad settings or bad input to a separation check.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SeparationError {
    /// A setting is out of its range.
    #[error("invalid separation setting `{field}` = {value}: {reason}")]
    InvalidSetting {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        reason: &'static str,
    },
    /// Something given for one UAV is unusable.
    #[error("UAV `{uav_id}`: `{field}` is invalid: {reason}")]
    InvalidInput {
        /// The UAV.
        uav_id: String,
        /// The offending field.
        field: &'static str,
        /// The rule it breaks.
        reason: &'static str,
    },
    /// A measured value is unusable.
    #[error("`{field}` = {value} is invalid: {reason}")]
    InvalidSample {
        /// The offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        reason: &'static str,
    },
    /// A UAV's trajectory is not valid (not finite, or a parameter out of range).
    #[error("UAV `{uav_id}`: {source}")]
    Trajectory {
        /// The UAV.
        uav_id: String,
        /// What is wrong with its trajectory.
        source: TrajectoryError,
    },
}

fn check_margin(uav_id: &str, margin_m: f64) -> Result<(), SeparationError> {
    if margin_m.is_finite() && margin_m >= 0.0 {
        Ok(())
    } else {
        Err(SeparationError::InvalidInput {
            uav_id: uav_id.to_string(),
            field: "margin_m",
            reason: "must be finite and ≥ 0",
        })
    }
}

/// Euclidean distance between two horizontal positions, m.
fn distance_m(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The squared distance between two axis-aligned boxes `[min, max]`, m² (0 if they
/// overlap).
fn box_gap_m2(a: &[[f64; 2]; 2], b: &[[f64; 2]; 2]) -> f64 {
    let gap = |k: usize| (a[0][k] - b[1][k]).max(b[0][k] - a[1][k]).max(0.0);
    let (x, y) = (gap(0), gap(1));
    x * x + y * y
}

/// `from + secs`, rounded to the nanosecond.
fn after(from: Nanos, secs: f64) -> Nanos {
    from + crate::secs_to_nanos(secs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_settings_are_valid_and_bad_ones_are_named() {
        assert_eq!(SeparationSettings::default().validate(), Ok(()));
        let bad = SeparationSettings {
            sample_step_secs: 0.5,
            ..SeparationSettings::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(SeparationError::InvalidSetting {
                field: "sample_step_secs",
                ..
            })
        ));
        let nan = SeparationSettings {
            d_min_m: f64::NAN,
            ..SeparationSettings::default()
        };
        assert!(matches!(
            nan.validate(),
            Err(SeparationError::InvalidSetting {
                field: "d_min_m",
                ..
            })
        ));
    }

    #[test]
    fn box_gaps_are_euclidean() {
        let a = [[0.0, 0.0], [1.0, 1.0]];
        assert_eq!(box_gap_m2(&a, &[[0.5, 0.5], [2.0, 2.0]]), 0.0);
        assert!((box_gap_m2(&a, &[[4.0, 5.0], [6.0, 6.0]]) - 25.0).abs() < 1e-12);
        assert!((box_gap_m2(&a, &[[-3.0, 0.2], [-2.0, 0.3]]) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn the_required_separation_adds_both_margins() {
        let s = SeparationSettings::default();
        assert!((s.required_m(0.1, 0.05) - 0.65).abs() < 1e-12);
    }
}
