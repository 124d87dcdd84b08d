//! The assignment check: a new trajectory against every other UAV's current one.
//!
//! Each UAV is assumed to fly its trajectory from its own start time, each pair is
//! compared over its look-ahead ([`super::lookahead`]) from now, and a pair conflicts
//! when its distance drops below `d_min + margin_new + margin_other`. The service
//! refuses a conflicting assignment (409) with the [`Conflict`]s, unless the operator
//! overrides.

use serde::{Deserialize, Serialize};

use crate::trajectory::{Trajectory, TrajectoryLimits};
use crate::{Nanos, nanos_to_secs};

use super::approach::{Sampling, first_encounter};
use super::lookahead::{Motion, bounding_box, pair_lookahead_secs};
use super::{SeparationError, SeparationSettings, after, box_gap_m2, check_margin};

/// One UAV's assignment as the check sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Assigned<'a> {
    /// The UAV.
    pub uav_id: &'a str,
    /// Its trajectory.
    pub trajectory: &'a Trajectory,
    /// Server time of the trajectory's `t = 0` (for a new assignment, usually now).
    pub start_server_nanos: Nanos,
    /// Its tracking-error margin (the 95th-percentile tracking error), m.
    pub margin_m: f64,
}

/// A predicted loss of separation between a new trajectory and another UAV's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Conflict {
    /// The other UAV.
    pub other_uav_id: String,
    /// When the distance first drops below `required_m`, server clock.
    pub first_loss_server_nanos: Nanos,
    /// Time of the closest approach, server clock.
    pub closest_server_nanos: Nanos,
    /// Time of the closest approach, s from the check.
    pub closest_in_secs: f64,
    /// Where the UAV with the new trajectory is then, m.
    pub new_at_m: [f64; 2],
    /// Where the other UAV is then, m.
    pub other_at_m: [f64; 2],
    /// Their distance then, m.
    pub distance_m: f64,
    /// The separation they need, `d_min + both margins`, m.
    pub required_m: f64,
}

/// Why an assignment is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssignmentError {
    /// The new trajectory loses separation with these UAVs (at least one, in order of
    /// the closest approach).
    #[error(
        "conflicts with {} UAV(s); first `{}`: {:.3} m apart in {:.2} s, {:.3} m required",
        .0.len(),
        .0.first().map_or("", |c| c.other_uav_id.as_str()),
        .0.first().map_or(f64::NAN, |c| c.distance_m),
        .0.first().map_or(f64::NAN, |c| c.closest_in_secs),
        .0.first().map_or(f64::NAN, |c| c.required_m)
    )]
    Conflicts(Vec<Conflict>),
    /// Bad settings or input.
    #[error(transparent)]
    Invalid(#[from] SeparationError),
}

/// Checks `new` against every UAV in `others` (an entry with `new`'s id is its old
/// assignment, being replaced, and is skipped) over each pair's look-ahead from
/// `now_server_nanos`. `new` and every margin are validated; another UAV's trajectory
/// (validated when it was assigned) is validated again when its bounding box comes
/// within the required separation of `new`'s, which a non-finite one always does.
pub fn check_assignment(
    new: &Assigned<'_>,
    others: &[Assigned<'_>],
    now_server_nanos: Nanos,
    settings: &SeparationSettings,
) -> Result<(), AssignmentError> {
    settings.validate()?;
    validate(new)?;
    let new_box = bounding_box(new.trajectory);
    let mut conflicts = Vec::new();
    for other in others.iter().filter(|o| o.uav_id != new.uav_id) {
        check_margin(other.uav_id, other.margin_m)?;
        let required_m = settings.required_m(new.margin_m, other.margin_m);
        // Paths whose bounding boxes are that far apart never come closer.
        if box_gap_m2(&new_box, &bounding_box(other.trajectory)) >= required_m * required_m {
            continue;
        }
        validate(other)?;
        conflicts.extend(first_conflict(new, other, now_server_nanos, settings));
    }
    if conflicts.is_empty() {
        return Ok(());
    }
    conflicts.sort_by(|a, b| a.closest_in_secs.total_cmp(&b.closest_in_secs));
    Err(AssignmentError::Conflicts(conflicts))
}

fn validate(a: &Assigned<'_>) -> Result<(), SeparationError> {
    check_margin(a.uav_id, a.margin_m)?;
    // Only finiteness and ranges: the geofence and speed limit are the service's to
    // enforce, before this check.
    let unlimited = TrajectoryLimits {
        geofence_half_width_m: f64::INFINITY,
        max_speed_mps: f64::INFINITY,
    };
    a.trajectory
        .validate(&unlimited)
        .map_err(|source| SeparationError::Trajectory {
            uav_id: a.uav_id.to_string(),
            source,
        })
}

/// The first loss of separation between `new` and `other` (both valid) within their
/// look-ahead from `now_server_nanos`, or `None`.
fn first_conflict(
    new: &Assigned<'_>,
    other: &Assigned<'_>,
    now_server_nanos: Nanos,
    settings: &SeparationSettings,
) -> Option<Conflict> {
    let required_m = settings.required_m(new.margin_m, other.margin_m);
    let elapsed_new = nanos_to_secs(now_server_nanos - new.start_server_nanos);
    let elapsed_other = nanos_to_secs(now_server_nanos - other.start_server_nanos);
    let sampling = Sampling {
        duration_secs: pair_lookahead_secs(
            Motion::of(new.trajectory, elapsed_new),
            Motion::of(other.trajectory, elapsed_other),
            settings.lookahead_limit_secs,
        ),
        step_secs: settings.sample_step_secs,
        relative_speed_bound_mps: new.trajectory.max_speed_mps() + other.trajectory.max_speed_mps(),
    };
    let e = first_encounter(
        |t| position_m(new.trajectory, elapsed_new + t),
        |t| position_m(other.trajectory, elapsed_other + t),
        &sampling,
        required_m,
    )?;
    Some(Conflict {
        other_uav_id: other.uav_id.to_string(),
        first_loss_server_nanos: after(now_server_nanos, e.first_below_secs),
        closest_server_nanos: after(now_server_nanos, e.closest.t_secs),
        closest_in_secs: e.closest.t_secs,
        new_at_m: e.closest.a_m,
        other_at_m: e.closest.b_m,
        distance_m: e.closest.distance_m,
        required_m,
    })
}

fn position_m(trajectory: &Trajectory, t_secs: f64) -> [f64; 2] {
    let s = trajectory.sample(t_secs);
    [s[0], s[1]]
}
