//! Experiment-1-style flights in the virtual-time harness: Session + UavClient + truth
//! plant through N(0.5, 0.1) s links, a drifting UAV clock, JSON on the wire.
//! (Planner: the closed-form feedback planner, so the harness is tested without the MPC.)

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::sync::Arc;

use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::ncs::CompensationMode;
use cloudpilot_core::ncs::messages::FailsafeStatus;
use cloudpilot_core::ncs::planner::FeedbackPlanner;
use cloudpilot_core::sim::experiment::*;
use cloudpilot_core::sim::plant::PlantSettings;

fn case(c: Exp1Case, mode: CompensationMode, seed: u64) -> FlightResult {
    let p = NominalParams::default();
    exp1_case(
        c,
        mode,
        PlantSettings::default(),
        seed,
        p,
        Arc::new(NominalModel::new(p, 0.1).unwrap()),
        Box::new(FeedbackPlanner::default()),
    )
    .unwrap()
}

#[test]
fn compensation_cuts_tracking_error_in_the_harness() {
    let a = case(Exp1Case::A, CompensationMode::None, 1);
    let thesis = case(Exp1Case::B, CompensationMode::Thesis, 1);
    let exact = case(Exp1Case::B, CompensationMode::Exact, 1);
    eprintln!(
        "a {:?}\nb thesis {:?}\nb exact {:?}",
        a.rmse, thesis.rmse, exact.rmse
    );
    eprintln!(
        "stats exact: τu {:?} τd {:?} offset {:?} ns",
        exact.session.tau_u_secs, exact.session.tau_d_secs, exact.session.clock_offset_nanos
    );
    assert!(exact.rmse.xy_rmse < 0.5 * a.rmse.xy_rmse);
    assert!(thesis.rmse.xy_rmse < 0.5 * a.rmse.xy_rmse);
    // The session's own RMSE (from telemetry, over its 60 s window = the whole flight)
    // agrees with the truth's over the same span.
    let s = exact.session.tracking_rmse_xy_m.unwrap();
    let truth = rmse(&exact.samples, 0.0).xy_rmse;
    assert!(
        (s - truth).abs() < 0.1 * truth,
        "session {s} vs true {truth}"
    );
    assert_eq!(exact.uav_parse_errors, 0);
    assert_eq!(exact.session.messages_refused, 0);
    // The UAV's log is a valid, uniformly sampled flight CSV.
    let csv = exact.to_flight().to_csv_string().unwrap();
    let back = cloudpilot_core::flight::Flight::read_csv(csv.as_bytes()).unwrap();
    assert_eq!(back.samples.len(), exact.samples.len());
    assert!((back.sample_period_secs().unwrap() - 0.01).abs() < 1e-9);
    // After start-up the UAV flies horizons, never the failsafe.
    assert!(
        exact
            .samples
            .iter()
            .filter(|s| s.t_secs > 5.0)
            .all(|s| s.failsafe == FailsafeStatus::Off)
    );
}

#[test]
fn exp2_separation_error_is_smaller_with_compensation() {
    let p = NominalParams::default();
    let model = || -> Arc<dyn cloudpilot_core::model::Dynamics> {
        Arc::new(NominalModel::new(p, 0.1).unwrap())
    };
    let planner = || -> Box<dyn cloudpilot_core::ncs::planner::Planner> {
        Box::new(FeedbackPlanner::default())
    };
    let without = exp2(
        CompensationMode::None,
        PlantSettings::default(),
        1,
        p,
        &model,
        &planner,
    )
    .unwrap();
    let with = exp2(
        CompensationMode::Exact,
        PlantSettings::default(),
        1,
        p,
        &model,
        &planner,
    )
    .unwrap();
    eprintln!("exp2 without {without:?}\nexp2 with {with:?}");
    assert!(with.separation_rmse <= 0.5 * without.separation_rmse);
}

#[test]
fn the_jitter_buffer_logs_near_all_telemetry_on_the_reordering_link() {
    // The thesis's N(0.5, 0.1) s downlink reorders about half of the 20 Hz telemetry.
    // Logging only the newest by stamp loses those; the 0.5 s jitter window keeps them.
    let p = NominalParams::default();
    let run = |jitter_window_secs: f64| {
        let mut spec = FlightSpec::thesis(CompensationMode::Exact, PlantSettings::default(), 3);
        spec.duration_secs = 30.0;
        spec.session.jitter_window_secs = jitter_window_secs;
        fly(
            &spec,
            p,
            Arc::new(NominalModel::new(p, 0.1).unwrap()),
            Box::new(FeedbackPlanner::default()),
        )
        .unwrap()
        .session
    };
    let before = run(0.0);
    let after = run(0.5);
    let share = |s: &cloudpilot_core::ncs::session::SessionStats| {
        s.samples_logged as f64 / s.telemetry_received as f64
    };
    eprintln!(
        "logged without window {}/{} ({:.3}), with 0.5 s {}/{} ({:.3}); late {}",
        before.samples_logged,
        before.telemetry_received,
        share(&before),
        after.samples_logged,
        after.telemetry_received,
        share(&after),
        after.telemetry_late,
    );
    assert!(share(&before) < 0.8, "the link does reorder");
    assert!(share(&after) > 0.97, "near all are logged");
    assert_eq!(after.telemetry_received, before.telemetry_received);
}
