//! The server-side Session state machine on hand-made message sequences.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::sync::Arc;

use cloudpilot_core::Nanos;
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::ncs::CompensationMode;
use cloudpilot_core::ncs::messages::*;
use cloudpilot_core::ncs::planner::FeedbackPlanner;
use cloudpilot_core::ncs::session::{Session, SessionSettings};
use cloudpilot_core::trajectory::Trajectory;

const MS: Nanos = 1_000_000;
const OFFSET: Nanos = -777 * MS; // server − uav

fn session(mode: CompensationMode) -> Session {
    session_with(SessionSettings {
        compensation: mode,
        ..SessionSettings::default()
    })
}

fn session_with(settings: SessionSettings) -> Session {
    let p = NominalParams::default();
    let mut s = Session::new(
        "u",
        settings,
        p,
        Arc::new(NominalModel::new(p, 0.1).unwrap()),
        Box::new(FeedbackPlanner::default()),
        Trajectory::thesis_circle(),
        0,
    )
    .unwrap();
    let hello = UavToServer::Hello {
        uav_id: "u".into(),
        protocol_version: PROTOCOL_VERSION,
        inner_loop_hz: 100.0,
        telemetry_hz: 20.0,
    };
    assert!(matches!(
        s.on_message(hello, 0).to_uav.as_slice(),
        [ServerToUav::Welcome { .. }]
    ));
    s
}

/// Telemetry sampled at server time `t_server` exactly on the trajectory.
fn on_track(seq: u64, t_server: Nanos) -> UavToServer {
    let x = Trajectory::thesis_circle().sample(t_server as f64 / 1e9);
    UavToServer::Telemetry(Telemetry {
        seq,
        stamp_uav_nanos: t_server - OFFSET,
        state: state_to_wire(&x),
        command: [x[2], x[3]],
        applied: None,
        failsafe: FailsafeStatus::Off,
        failsafe_reason: None,
        clock_offset_nanos: Some(OFFSET),
        clock_rtt_nanos: Some(900 * MS),
    })
}

#[test]
fn clock_sync_requests_are_stamped_even_before_hello() {
    let p = NominalParams::default();
    let mut s = Session::new(
        "u",
        SessionSettings::default(),
        p,
        Arc::new(NominalModel::new(p, 0.1).unwrap()),
        Box::new(FeedbackPlanner::default()),
        Trajectory::thesis_circle(),
        0,
    )
    .unwrap();
    let out = s.on_message(
        UavToServer::ClockSyncRequest {
            seq: 4,
            t0_uav_nanos: 17,
        },
        99,
    );
    assert_eq!(
        out.to_uav,
        vec![ServerToUav::ClockSyncReply {
            seq: 4,
            t0_uav_nanos: 17,
            t1_server_nanos: 99,
            t2_server_nanos: 99
        }]
    );
}

#[test]
fn horizons_carry_stamp_step_length_and_mode() {
    let mut s = session(CompensationMode::Exact);
    assert!(
        s.on_tick(100 * MS).to_uav.is_empty(),
        "no horizon before telemetry"
    );
    assert!(
        s.on_message(on_track(0, 500 * MS), 1_000 * MS)
            .to_uav
            .is_empty()
    );
    let Some(ServerToUav::Horizon(h)) = s.on_tick(1_000 * MS).to_uav.pop() else {
        panic!("no horizon")
    };
    assert_eq!(
        (h.seq, h.stamp_server_nanos, h.dt_secs),
        (0, 1_000 * MS, 0.1)
    );
    assert_eq!((h.inputs.len(), h.predicted.len()), (20, 20));
    assert!(h.compensate_uplink);
    let Some(ServerToUav::Horizon(h2)) = s.on_tick(1_100 * MS).to_uav.pop() else {
        panic!("no horizon")
    };
    assert_eq!(h2.seq, 1);
    // Case (a): the UAV is told not to compensate.
    s.set_compensation(CompensationMode::None);
    let Some(ServerToUav::Horizon(h3)) = s.on_tick(1_200 * MS).to_uav.pop() else {
        panic!("no horizon")
    };
    assert!(!h3.compensate_uplink);
    // Telemetry older than max_extrapolation_secs (2 s): no more horizons.
    assert!(s.on_tick(2_600 * MS).to_uav.is_empty());
}

#[test]
fn the_estimate_is_rolled_forward_by_tau_d_only_when_compensating() {
    // On the circle, a sample 0.5 s old: uncompensated the estimate is the old state;
    // compensated (the UAV following the trajectory's own velocity, which is the command
    // reported) it moves on by ~0.5 s of arc.
    let sample_t = 500 * MS;
    let now = 1_000 * MS;
    let truth_now = Trajectory::thesis_circle().sample(1.0);
    let mut none = session(CompensationMode::None);
    let _ = none.on_message(on_track(0, sample_t), now);
    none.on_tick(now).to_uav.pop().unwrap();
    let e_none = none.last_estimate().unwrap();
    assert!((e_none.age_secs - 0.5).abs() < 1e-9);
    let old = Trajectory::thesis_circle().sample(0.5);
    assert!((e_none.state - old).norm() < 1e-12);
    let mut thesis = session(CompensationMode::Thesis);
    let _ = thesis.on_message(on_track(0, sample_t), now);
    thesis.on_tick(now).to_uav.pop().unwrap();
    let e = thesis.last_estimate().unwrap().state;
    // No horizon sent yet: the reported command (= the current velocity) is held for
    // 0.5 s, so the closed form is a straight line at that velocity.
    let expected = old + cloudpilot_core::model::State::new(0.5 * old[2], 0.5 * old[3], 0.0, 0.0);
    assert!((e - expected).norm() < 1e-9, "{e} vs {expected}");
    let dist_now = ((e[0] - truth_now[0]).powi(2) + (e[1] - truth_now[1]).powi(2)).sqrt();
    let dist_old = ((old[0] - truth_now[0]).powi(2) + (old[1] - truth_now[1]).powi(2)).sqrt();
    assert!(dist_now < 0.2 * dist_old, "{dist_now} vs {dist_old}");
    let stats = thesis.stats();
    assert!((stats.tau_d_secs.unwrap() - 0.5).abs() < 1e-9);
    assert_eq!(stats.clock_offset_nanos, Some(OFFSET));
}

#[test]
fn tracking_rmse_places_uav_stamps_on_the_server_clock() {
    let mut s = session(CompensationMode::Exact);
    for k in 0..50 {
        let _ = s.on_message(
            on_track(k, k as Nanos * 50 * MS),
            k as Nanos * 50 * MS + 400 * MS,
        );
    }
    let st = s.stats();
    assert!(st.tracking_rmse_xy_m.unwrap() < 1e-12, "{st:?}");
    assert_eq!(st.telemetry_received, 50);
}

#[test]
fn a_swapped_model_must_keep_the_step() {
    let mut s = session(CompensationMode::Exact);
    let other = Arc::new(NominalModel::new(NominalParams::default(), 0.05).unwrap());
    assert!(s.set_model(other).is_err());
    let same = Arc::new(
        NominalModel::new(
            NominalParams {
                tau_x_secs: 0.4,
                tau_y_secs: 0.4,
            },
            0.1,
        )
        .unwrap(),
    );
    assert!(s.set_model(same).is_ok());
}

#[test]
fn split_ticks_match_on_tick_and_late_jobs_are_dropped() {
    use cloudpilot_core::ncs::planner::Planner;
    let mut a = session(CompensationMode::Exact);
    let mut b = session(CompensationMode::Exact);
    for s in [&mut a, &mut b] {
        let _ = s.on_message(on_track(0, 500 * MS), 1_000 * MS);
    }
    let ha = a.on_tick(1_000 * MS).to_uav.pop().unwrap();
    let job = b.prepare_plan(1_000 * MS).unwrap();
    let mut own = FeedbackPlanner::default();
    let plan = job.solve(&mut own);
    assert_eq!(b.finish_plan(&job, plan).to_uav.pop(), Some(ha));
    // A job prepared earlier but finished after a newer horizon went out is dropped.
    let old = b.prepare_plan(1_050 * MS).unwrap();
    let newer = b.prepare_plan(1_100 * MS).unwrap();
    let p_newer = newer.solve(&mut own);
    assert!(b.finish_plan(&newer, p_newer).to_uav.pop().is_some());
    let p_old = old.solve(&mut own);
    assert!(b.finish_plan(&old, p_old).to_uav.pop().is_none());
    let _ = own.name();
}

#[test]
fn state_machines_can_move_between_threads() {
    fn assert_send<T: Send>() {}
    assert_send::<Session>();
    assert_send::<cloudpilot_core::ncs::uav_client::UavClient>();
    assert_send::<cloudpilot_core::ncs::session::PlanJob>();
}

#[test]
fn the_mpc_plugs_in_as_a_planner() {
    use cloudpilot_core::mpc::MpcSettings;
    use cloudpilot_core::ncs::planner::{MpcPlanner, PlanStatus};
    let mut s = session(CompensationMode::Exact);
    s.set_planner(Box::new(MpcPlanner::new(MpcSettings::default()).unwrap()));
    let _ = s.on_message(on_track(0, 500 * MS), 1_000 * MS);
    let Some(ServerToUav::Horizon(h)) = s.on_tick(1_000 * MS).to_uav.pop() else {
        panic!("no horizon")
    };
    assert_eq!(h.inputs.len(), 20);
    assert!(
        h.inputs
            .iter()
            .all(|u| u[0].abs() <= 0.6 + 1e-9 && u[1].abs() <= 0.6 + 1e-9)
    );
    assert_ne!(s.stats().last_plan_status, Some(PlanStatus::Failed));
    assert_eq!(s.stats().planner, "mpc");
}

#[test]
fn each_newest_telemetry_is_logged_once_with_the_input_applied_until_the_next() {
    use cloudpilot_core::ncs::session_events::{LogSample, SessionEvent};
    // Without a jitter window: each newest sample is logged as soon as its successor
    // arrives (`ncs_adversarial` covers the window).
    let mut s = session_with(SessionSettings {
        compensation: CompensationMode::Exact,
        jitter_window_secs: 0.0,
        ..SessionSettings::default()
    });
    // Samples at 500, 550 and 600 ms (server clock), each read 400 ms later. The UAV
    // switches command between the first two: 30 % into a 100 ms step at 550 ms, so
    // the new command started at 520 ms — 20 ms of the old one, 30 ms of the new.
    let telemetry = |seq: u64, t_ms: Nanos, command: [f64; 2], fraction: f64| {
        let UavToServer::Telemetry(mut t) = on_track(seq, t_ms * MS) else {
            unreachable!()
        };
        t.command = command;
        t.applied = Some(AppliedInput {
            horizon_seq: 0,
            index: 0,
            fraction,
            active_since_uav_nanos: 0,
        });
        t
    };
    let samples = |events: &[SessionEvent]| -> Vec<LogSample> {
        events
            .iter()
            .filter_map(|e| match e {
                SessionEvent::Sample(s) => Some(*s),
                _ => None,
            })
            .collect()
    };
    let first = telemetry(0, 500, [0.2, -0.1], 0.5);
    let second = telemetry(1, 550, [0.4, 0.3], 0.3);
    let third = telemetry(2, 600, [0.4, 0.3], 0.8);
    let out = s.on_message(UavToServer::Telemetry(first.clone()), 900 * MS);
    assert!(samples(&out.events).is_empty(), "waits for its successor");
    let out = s.on_message(UavToServer::Telemetry(second.clone()), 950 * MS);
    let logged = samples(&out.events);
    assert_eq!(logged.len(), 1);
    let l = logged[0];
    assert_eq!(l.stamp_server_nanos, 500 * MS);
    assert_eq!(l.stamp_uav_nanos, first.stamp_uav_nanos);
    assert_eq!(l.state, first.state);
    let want = [0.4 * 0.2 + 0.6 * 0.4, 0.4 * -0.1 + 0.6 * 0.3];
    assert!(
        (l.input[0] - want[0]).abs() < 1e-12 && (l.input[1] - want[1]).abs() < 1e-12,
        "{:?} vs {want:?}",
        l.input
    );
    let d = Trajectory::thesis_circle().sample(0.5);
    assert_eq!(l.desired, [d[0], d[1]]);
    assert!((l.tau_d_secs.unwrap() - 0.4).abs() < 1e-9);
    // A duplicate and a reordered older sample are not logged.
    let dup = s.on_message(UavToServer::Telemetry(second.clone()), 960 * MS);
    assert!(samples(&dup.events).is_empty());
    let old = telemetry(3, 525, [9.0, 9.0], 0.1);
    let old = s.on_message(UavToServer::Telemetry(old), 970 * MS);
    assert!(samples(&old.events).is_empty());
    let out = s.on_message(UavToServer::Telemetry(third.clone()), 1_000 * MS);
    let logged = samples(&out.events);
    assert_eq!(logged.len(), 1);
    assert_eq!(logged[0].stamp_server_nanos, 550 * MS);
    assert_eq!(
        logged[0].input,
        [0.4, 0.3],
        "an unchanged command is logged as is"
    );
    // The link drops: the last sample is logged with the command it reported.
    let out = s.on_disconnect();
    let logged = samples(&out.events);
    assert_eq!(logged.len(), 1);
    assert_eq!(
        (logged[0].stamp_server_nanos, logged[0].input),
        (600 * MS, third.command)
    );
    assert!(samples(&s.on_disconnect().events).is_empty());
    assert_eq!(s.stats().telemetry_received, 5);
}

#[test]
fn a_quiet_uav_has_its_held_telemetry_logged_a_jitter_window_after_it_arrived() {
    use cloudpilot_core::ncs::session_events::SessionEvent;
    let window_ms = 500;
    let mut s = session_with(SessionSettings {
        compensation: CompensationMode::Exact,
        jitter_window_secs: window_ms as f64 / 1e3,
        ..SessionSettings::default()
    });
    let logged = |events: &[SessionEvent]| -> Vec<Nanos> {
        events
            .iter()
            .filter_map(|e| match e {
                SessionEvent::Sample(l) => Some(l.stamp_server_nanos / MS),
                _ => None,
            })
            .collect()
    };
    // Stamps 500, 600, 550 ms (the last overtaken), read at 900, 950, 1000 ms; then the
    // UAV goes quiet but stays connected.
    let mut seen = Vec::new();
    for (seq, stamp_ms, read_ms) in [(0, 500, 900), (1, 600, 950), (2, 550, 1_000)] {
        let out = s.on_message(on_track(seq, stamp_ms * MS), read_ms * MS);
        seen.extend(logged(&out.events));
    }
    assert!(seen.is_empty(), "all held for the window: {seen:?}");
    let mut at = Vec::new();
    for tick_ms in (1_000..=2_000).step_by(100) {
        for stamp in logged(&s.on_tick(tick_ms * MS).events) {
            at.push((stamp, tick_ms));
        }
    }
    // In stamp order, the overtaken one included, each logged by the tick one window
    // after the newest arrival; none waits for a disconnect.
    assert_eq!(
        at.iter().map(|(stamp, _)| *stamp).collect::<Vec<_>>(),
        [500, 550, 600]
    );
    assert!(
        at.iter().all(|(_, tick)| *tick <= 1_000 + window_ms),
        "{at:?}"
    );
    assert_eq!(s.stats().samples_logged, 3);
    // Telemetry resuming after the quiet spell is taken as before; nothing is left
    // over for the disconnect but it.
    let out = s.on_message(on_track(3, 2_500 * MS), 2_600 * MS);
    assert!(logged(&out.events).is_empty());
    assert_eq!(s.stats().telemetry_late, 0);
    assert_eq!(logged(&s.on_disconnect().events), [2_500]);
    assert_eq!(s.stats().samples_logged, 4);
}

#[test]
fn failsafe_changes_and_horizons_sent_are_events() {
    use cloudpilot_core::ncs::session_events::SessionEvent;
    let mut s = session(CompensationMode::Exact);
    let with_failsafe = |seq: u64, t_ms: Nanos, f: FailsafeStatus, r: Option<FailsafeReason>| {
        let UavToServer::Telemetry(mut t) = on_track(seq, t_ms * MS) else {
            unreachable!()
        };
        t.failsafe = f;
        t.failsafe_reason = r;
        UavToServer::Telemetry(t)
    };
    let failsafes = |events: &[SessionEvent]| -> Vec<(Nanos, FailsafeStatus)> {
        events
            .iter()
            .filter_map(|e| match e {
                SessionEvent::Failsafe {
                    stamp_server_nanos,
                    status,
                    ..
                } => Some((*stamp_server_nanos, *status)),
                _ => None,
            })
            .collect()
    };
    let hold = Some(FailsafeReason::NoHorizon);
    let out = s.on_message(with_failsafe(0, 100, FailsafeStatus::Hold, hold), 200 * MS);
    assert_eq!(failsafes(&out.events), [(100 * MS, FailsafeStatus::Hold)]);
    let out = s.on_message(with_failsafe(1, 150, FailsafeStatus::Hold, hold), 250 * MS);
    assert!(failsafes(&out.events).is_empty(), "unchanged");
    let out = s.on_message(with_failsafe(2, 200, FailsafeStatus::Off, None), 300 * MS);
    assert_eq!(failsafes(&out.events), [(200 * MS, FailsafeStatus::Off)]);
    let out = s.on_tick(300 * MS);
    let Some(ServerToUav::Horizon(sent)) = out.to_uav.first() else {
        panic!("no horizon")
    };
    assert_eq!(out.events, [SessionEvent::HorizonSent(sent.clone())]);
    assert_eq!(out.horizon(), Some(sent));
}

#[test]
fn downlink_settings_out_of_range_are_refused_with_the_field_named() {
    use cloudpilot_core::ncs::downlink::{DownlinkSettings, InvalidDownlinkSetting};
    use cloudpilot_core::ncs::session::SessionError;
    let build = |downlink: DownlinkSettings| {
        let p = NominalParams::default();
        Session::new(
            "u",
            SessionSettings {
                downlink,
                ..SessionSettings::default()
            },
            p,
            Arc::new(NominalModel::new(p, 0.1).unwrap()),
            Box::new(FeedbackPlanner::default()),
            Trajectory::thesis_circle(),
            0,
        )
        .map(|_| ())
    };
    assert_eq!(build(DownlinkSettings::default()), Ok(()));
    let d = DownlinkSettings::default();
    let cases = [
        (
            "history_secs",
            DownlinkSettings {
                history_secs: f64::NAN,
                ..d
            },
        ),
        (
            "history_secs",
            DownlinkSettings {
                history_secs: -1.0,
                ..d
            },
        ),
        (
            "history_secs",
            DownlinkSettings {
                history_secs: 1e12,
                ..d
            },
        ),
        (
            "max_extrapolation_secs",
            DownlinkSettings {
                max_extrapolation_secs: 0.0,
                ..d
            },
        ),
        (
            "max_extrapolation_secs",
            DownlinkSettings {
                max_extrapolation_secs: f64::INFINITY,
                ..d
            },
        ),
        (
            "exact_resolution_secs",
            DownlinkSettings {
                exact_resolution_secs: 0.0,
                ..d
            },
        ),
        (
            "exact_resolution_secs",
            DownlinkSettings {
                exact_resolution_secs: -0.01,
                ..d
            },
        ),
        (
            "initial_tau_u_secs",
            DownlinkSettings {
                initial_tau_u_secs: -0.1,
                ..d
            },
        ),
        (
            "initial_tau_u_secs",
            DownlinkSettings {
                initial_tau_u_secs: f64::NAN,
                ..d
            },
        ),
        (
            "initial_tau_u_secs",
            DownlinkSettings {
                initial_tau_u_secs: 1e9,
                ..d
            },
        ),
        (
            "delay_window",
            DownlinkSettings {
                delay_window: 0,
                ..d
            },
        ),
        (
            "delay_window",
            DownlinkSettings {
                delay_window: usize::MAX,
                ..d
            },
        ),
    ];
    for (field, bad) in cases {
        let Err(SessionError::Downlink(InvalidDownlinkSetting { field: got, reason })) = build(bad)
        else {
            panic!("{bad:?} was accepted");
        };
        assert_eq!(got, field, "{bad:?}");
        let text = SessionError::from(InvalidDownlinkSetting { field: got, reason }).to_string();
        assert!(text.contains(field) && text.contains("must be"), "{text}");
    }
    // The edges of the ranges are accepted.
    let edges = DownlinkSettings {
        history_secs: 3600.0,
        max_extrapolation_secs: 60.0,
        exact_resolution_secs: 1e-6,
        initial_tau_u_secs: 0.0,
        delay_window: 4096,
    };
    assert_eq!(build(edges), Ok(()));
}
