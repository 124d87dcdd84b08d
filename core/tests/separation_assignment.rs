//! The assignment check against closed forms (crossing circles, a waypoint line past a
//! hover, phase-shifted identical circles) and against dense sampling (circles whose
//! first conflict needs the common period of their periods).

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::f64::consts::{FRAC_PI_2, FRAC_PI_3, FRAC_PI_6, TAU};

use cloudpilot_core::separation::assignment::{
    Assigned, AssignmentError, Conflict, check_assignment,
};
use cloudpilot_core::separation::{SeparationError, SeparationSettings};
use cloudpilot_core::trajectory::Trajectory;
use cloudpilot_core::{Nanos, nanos_to_secs, secs_to_nanos};

/// The MPC step: the acceptance bound on the closest-approach time.
const MPC_DT_SECS: f64 = 0.1;

/// "Now" on the server clock, far from 0 so absolute and relative times differ.
const NOW: Nanos = 1_000_000_000_000;

fn circle(cx: f64, cy: f64, radius_m: f64, period_secs: f64, phase_rad: f64) -> Trajectory {
    Trajectory::Circle {
        center_x_m: cx,
        center_y_m: cy,
        radius_m,
        period_secs,
        phase_rad,
    }
}

fn assigned<'a>(id: &'a str, t: &'a Trajectory, start: Nanos, margin_m: f64) -> Assigned<'a> {
    Assigned {
        uav_id: id,
        trajectory: t,
        start_server_nanos: start,
        margin_m,
    }
}

fn conflicts(
    new: Assigned<'_>,
    others: &[Assigned<'_>],
    settings: &SeparationSettings,
) -> Vec<Conflict> {
    match check_assignment(&new, others, NOW, settings) {
        Ok(()) => Vec::new(),
        Err(AssignmentError::Conflicts(c)) => c,
        Err(e) => panic!("unexpected error: {e}"),
    }
}

/// The conflicts of a new trajectory (UAV "new") with one other ("other"), both
/// starting now, with those margins.
fn two(
    new: &Trajectory,
    new_margin_m: f64,
    other: &Trajectory,
    other_margin_m: f64,
    settings: &SeparationSettings,
) -> Vec<Conflict> {
    conflicts(
        assigned("new", new, NOW, new_margin_m),
        &[assigned("other", other, NOW, other_margin_m)],
        settings,
    )
}

#[test]
fn crossing_circles_conflict_at_the_closed_form_time() {
    // Two unit circles centred 1 m apart, same period, B a sixth of a lap ahead: both
    // reach (0, √3/2) at t = T/6 and |pA − pB| = √(2 − 2 sin(ωt + π/6)).
    let period = 20.0;
    let w = TAU / period;
    let a = circle(-0.5, 0.0, 1.0, period, 0.0);
    // B was assigned 7 s ago, its phase chosen so it is at angle π/3 now.
    let b = circle(0.5, 0.0, 1.0, period, FRAC_PI_3 - w * 7.0);
    let settings = SeparationSettings::default();
    let found = conflicts(
        assigned("a", &a, NOW, 0.0),
        &[assigned("b", &b, NOW - secs_to_nanos(7.0), 0.0)],
        &settings,
    );
    assert_eq!(found.len(), 1);
    let c = &found[0];
    assert_eq!(c.other_uav_id, "b");
    let t_star = period / 6.0;
    assert!(
        (c.closest_in_secs - t_star).abs() < MPC_DT_SECS,
        "closest at {} s, closed form {t_star} s",
        c.closest_in_secs
    );
    // The refinement is much better than one step.
    assert!((c.closest_in_secs - t_star).abs() < 1e-4, "{c:?}");
    assert!(c.distance_m < 1e-6, "{c:?}");
    assert!(
        (nanos_to_secs(c.closest_server_nanos - NOW) - c.closest_in_secs).abs() < 1e-9,
        "absolute and relative times agree"
    );
    let crossing = [0.0, 0.75f64.sqrt()];
    for p in [c.new_at_m, c.other_at_m] {
        assert!((p[0] - crossing[0]).abs() < 1e-4 && (p[1] - crossing[1]).abs() < 1e-4);
    }
    // First below 0.5 m: 2 − 2 sin(x) = 0.25.
    let t_loss = ((0.875f64).asin() - FRAC_PI_6) / w;
    assert!((nanos_to_secs(c.first_loss_server_nanos - NOW) - t_loss).abs() < 1e-4);
    assert_eq!(c.required_m, 0.5);
}

#[test]
fn several_conflicts_are_all_named_in_order_of_closest_approach() {
    let period = 20.0;
    let a = circle(-0.5, 0.0, 1.0, period, 0.0);
    // B crosses A at T/6, C (mirrored, B's crossing point's mirror image) at 5T/6
    // (the circle through the lower crossing point, a sixth of a lap behind at 5T/6).
    let b = circle(0.5, 0.0, 1.0, period, FRAC_PI_3);
    let c = circle(0.5, 0.0, 1.0, period, -FRAC_PI_3);
    let far = circle(4.0, 4.0, 0.5, 10.0, 0.0);
    let settings = SeparationSettings::default();
    let found = conflicts(
        assigned("a", &a, NOW, 0.0),
        &[
            assigned("c", &c, NOW, 0.0),
            assigned("far", &far, NOW, 0.0),
            assigned("b", &b, NOW, 0.0),
        ],
        &settings,
    );
    let names: Vec<&str> = found.iter().map(|c| c.other_uav_id.as_str()).collect();
    assert_eq!(names, ["b", "c"], "{found:?}");
    // A at angle −π/3 (its lower crossing) at 5T/6; C at angle 4π/3 then.
    assert!((found[1].closest_in_secs - 5.0 * period / 6.0).abs() < 1e-4);
    assert!(found[1].distance_m < 1e-6);
}

#[test]
fn a_waypoint_line_past_a_hover_point() {
    let hover = Trajectory::Hover { x_m: 0.0, y_m: 0.0 };
    let line = Trajectory::Waypoints {
        points: vec![[-2.0, 0.3], [2.0, 0.3]],
        speed_mps: 0.5,
    };
    let settings = SeparationSettings::default();
    let others = [assigned("h", &hover, NOW - secs_to_nanos(100.0), 0.0)];
    let c = conflicts(assigned("w", &line, NOW, 0.0), &others, &settings);
    assert_eq!(c.len(), 1);
    // Closest at x = 0: 4 s, 0.3 m; below 0.5 m from x = −0.4 (3.2 s).
    assert!((c[0].closest_in_secs - 4.0).abs() < 1e-4, "{:?}", c[0]);
    assert!((c[0].distance_m - 0.3).abs() < 1e-9);
    assert!((c[0].new_at_m[0]).abs() < 1e-4 && (c[0].new_at_m[1] - 0.3).abs() < 1e-12);
    assert_eq!(c[0].other_at_m, [0.0, 0.0]);
    assert!((nanos_to_secs(c[0].first_loss_server_nanos - NOW) - 3.2).abs() < 1e-4);
    // The same line assigned 1 s ago is a second further on.
    let c = conflicts(
        assigned("w", &line, NOW - secs_to_nanos(1.0), 0.0),
        &others,
        &settings,
    );
    assert!((c[0].closest_in_secs - 3.0).abs() < 1e-4);
    // Already past: no conflict ahead.
    assert!(
        conflicts(
            assigned("w", &line, NOW - secs_to_nanos(6.0), 0.0),
            &others,
            &settings
        )
        .is_empty()
    );
    // 0.3 m clears d_min = 0.25 m with margins 0.02 each (required 0.29 m), not 0.03.
    let tight = SeparationSettings {
        d_min_m: 0.25,
        ..settings
    };
    let hover_with = |m| [assigned("h", &hover, NOW, m)];
    assert!(conflicts(assigned("w", &line, NOW, 0.02), &hover_with(0.02), &tight).is_empty());
    let c = conflicts(assigned("w", &line, NOW, 0.03), &hover_with(0.03), &tight);
    assert!((c[0].required_m - 0.31).abs() < 1e-12);
}

#[test]
fn identical_circles_phase_shifted_stay_two_r_sin_half_the_shift_apart() {
    let r = 1.0;
    let settings = SeparationSettings::default();
    for (shift, margins, conflict) in [
        (0.5, 0.0, true),   // 2 sin 0.25 = 0.4948 < 0.5
        (0.6, 0.0, false),  // 0.5910 > 0.5
        (0.6, 0.05, true),  // < 0.6 with both margins
        (1.0, 0.05, false), // 0.9589
    ] {
        let a = circle(0.0, 0.0, r, 10.0, 0.0);
        let b = circle(0.0, 0.0, r, 10.0, shift);
        let found = two(&a, margins, &b, margins, &settings);
        assert_eq!(
            !found.is_empty(),
            conflict,
            "shift {shift} margins {margins}"
        );
        if let Some(c) = found.first() {
            let expected = 2.0 * r * (0.5 * shift).sin();
            assert!((c.distance_m - expected).abs() < 1e-9, "{c:?}");
            // Closer than required from the start.
            assert_eq!(c.first_loss_server_nanos, NOW);
        }
    }
}

#[test]
fn the_lookahead_covers_a_finished_path_and_one_more_lap() {
    // A flies 3 m of waypoints in 6 s and then holds (1, 0), which B's 10 s circle
    // passes at t = 3 (A still 1.5 m away) and again at t = 13: after B's period, but
    // within A's settling time plus that period.
    let a = Trajectory::Waypoints {
        points: vec![[4.0, 0.0], [1.0, 0.0]],
        speed_mps: 0.5,
    };
    let b = circle(0.0, 0.0, 1.0, 10.0, -0.6 * std::f64::consts::PI);
    let settings = SeparationSettings::default();
    let found = two(&a, 0.0, &b, 0.0, &settings);
    assert_eq!(found.len(), 1);
    assert!((found[0].closest_in_secs - 13.0).abs() < 1e-4, "{found:?}");
    assert!(found[0].distance_m < 1e-6);
    // The configured limit caps the look-ahead: 12 s do not reach it.
    let short = SeparationSettings {
        lookahead_limit_secs: 12.0,
        ..settings
    };
    assert!(two(&a, 0.0, &b, 0.0, &short).is_empty());
}

/// The first stretch below `required` of `|a(t) − b(t)|` sampled every millisecond:
/// `(first_below, t_min, d_min)`.
fn dense_first_encounter(
    a: &Trajectory,
    b: &Trajectory,
    duration_secs: f64,
    required_m: f64,
) -> Option<(f64, f64, f64)> {
    let mut found: Option<(f64, f64, f64)> = None;
    let n = (duration_secs * 1000.0).round() as usize;
    for i in 0..=n {
        let t = i as f64 / 1000.0;
        let (pa, pb) = (a.sample(t), b.sample(t));
        let d = (pa[0] - pb[0]).hypot(pa[1] - pb[1]);
        if d < required_m {
            let f = found.get_or_insert((t, t, d));
            if d < f.2 {
                (f.1, f.2) = (t, d);
            }
        } else if found.is_some() {
            break;
        }
    }
    found
}

#[test]
fn circles_of_different_periods_are_checked_over_their_common_period() {
    // Periods 10 s and 15 s: the pair repeats every 30 s. With this phase the first
    // conflict is in A's second lap and B's second lap (≈ 19.5 s): a look-ahead of
    // either period alone misses it.
    let a = circle(0.0, 0.0, 1.0, 10.0, 0.0);
    let b = circle(1.9, 0.0, 1.0, 15.0, FRAC_PI_3);
    let settings = SeparationSettings::default();
    let (first, t_ref, d_ref) = dense_first_encounter(&a, &b, 30.0, 0.5).unwrap();
    assert!(
        first > 15.0,
        "the scenario needs its conflict after both periods"
    );
    let found = two(&a, 0.0, &b, 0.0, &settings);
    assert_eq!(found.len(), 1);
    let c = &found[0];
    assert!((c.closest_in_secs - t_ref).abs() < 2e-3, "{c:?} vs {t_ref}");
    assert!((c.distance_m - d_ref).abs() < 1e-5, "{c:?} vs {d_ref}");
    assert!((nanos_to_secs(c.first_loss_server_nanos - NOW) - first).abs() < 2e-3);
    for limit in [10.0, 15.0] {
        let short = SeparationSettings {
            lookahead_limit_secs: limit,
            ..settings
        };
        assert!(two(&a, 0.0, &b, 0.0, &short).is_empty());
    }
    // Same answer whichever of the two is the new one.
    let swapped = two(&b, 0.0, &a, 0.0, &settings);
    assert!((swapped[0].closest_in_secs - c.closest_in_secs).abs() < 1e-6);
    assert_eq!(swapped[0].new_at_m, c.other_at_m);
}

#[test]
fn hovers_and_far_paths_pass_and_the_uavs_own_old_assignment_is_ignored() {
    let settings = SeparationSettings::default();
    let new = circle(0.0, 0.0, 0.5, 10.0, FRAC_PI_2);
    let apart = Trajectory::Hover { x_m: 1.2, y_m: 0.0 };
    assert!(two(&new, 0.1, &apart, 0.05, &settings).is_empty());
    // 1.2 − 0.5 = 0.7 m apart at the closest: a conflict once margins need 0.75 m.
    let c = two(&new, 0.15, &apart, 0.1, &settings);
    assert!((c[0].distance_m - 0.7).abs() < 1e-9);
    // Its own current trajectory (the one being replaced) is no conflict.
    let own = [assigned("a", &new, NOW, 0.0)];
    assert!(conflicts(assigned("a", &new, NOW, 0.0), &own, &settings).is_empty());
    // The same trajectory for another UAV is a conflict all along.
    assert_eq!(two(&new, 0.0, &new, 0.0, &settings)[0].distance_m, 0.0);
}

#[test]
fn bad_input_is_refused_with_the_uav_and_the_reason() {
    let settings = SeparationSettings::default();
    let good = Trajectory::thesis_circle();
    let nan = Trajectory::Hover {
        x_m: f64::NAN,
        y_m: 0.0,
    };
    let err = check_assignment(
        &assigned("a", &good, NOW, 0.0),
        &[assigned("b", &nan, NOW, 0.0)],
        NOW,
        &settings,
    )
    .unwrap_err();
    assert!(
        matches!(&err, AssignmentError::Invalid(SeparationError::Trajectory { uav_id, .. }) if uav_id == "b"),
        "{err}"
    );
    let err = check_assignment(&assigned("a", &good, NOW, -0.1), &[], NOW, &settings).unwrap_err();
    assert!(
        matches!(&err, AssignmentError::Invalid(SeparationError::InvalidInput { uav_id, field: "margin_m", .. }) if uav_id == "a"),
        "{err}"
    );
    let bad_settings = SeparationSettings {
        lookahead_limit_secs: 0.0,
        ..settings
    };
    assert!(matches!(
        check_assignment(&assigned("a", &good, NOW, 0.0), &[], NOW, &bad_settings),
        Err(AssignmentError::Invalid(SeparationError::InvalidSetting {
            field: "lookahead_limit_secs",
            ..
        }))
    ));
}

#[test]
fn a_conflict_serialises_as_the_refusals_json_body() {
    let hover = Trajectory::Hover { x_m: 0.0, y_m: 0.0 };
    let line = Trajectory::Waypoints {
        points: vec![[-2.0, 0.3], [2.0, 0.3]],
        speed_mps: 0.5,
    };
    let err = check_assignment(
        &assigned("w", &line, NOW, 0.0),
        &[assigned("h", &hover, NOW, 0.0)],
        NOW,
        &SeparationSettings::default(),
    )
    .unwrap_err();
    let message = err.to_string();
    assert!(
        message.contains("`h`") && message.contains("0.300 m"),
        "{message}"
    );
    let AssignmentError::Conflicts(found) = err else {
        panic!("{err}");
    };
    let json = serde_json::to_value(&found[0]).unwrap();
    assert_eq!(json["other_uav_id"], "h");
    assert!((json["distance_m"].as_f64().unwrap() - 0.3).abs() < 1e-9);
    assert!((json["closest_in_secs"].as_f64().unwrap() - 4.0).abs() < 1e-4);
    assert_eq!(json["other_at_m"], serde_json::json!([0.0, 0.0]));
    let back: Conflict = serde_json::from_value(json).unwrap();
    assert_eq!(back, found[0]);
}
