//! Adversarial and glitched time values against the Session and UavClient state
//! machines: wrapping stamps, future stamps, a stale link, poison across a reconnect.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::sync::Arc;

use cloudpilot_core::Nanos;
use cloudpilot_core::model::State;
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::ncs::CompensationMode;
use cloudpilot_core::ncs::downlink::{
    DownlinkCompensator, DownlinkSample, DownlinkSettings, MAX_GRID_CUTS,
};
use cloudpilot_core::ncs::messages::*;
use cloudpilot_core::ncs::planner::FeedbackPlanner;
use cloudpilot_core::ncs::session::{Session, SessionSettings};
use cloudpilot_core::ncs::session_events::{Implausibility, SessionEvent};
use cloudpilot_core::ncs::uav_client::{UavClient, UavClientSettings};
use cloudpilot_core::ncs::uplink::HorizonOutcome;
use cloudpilot_core::trajectory::Trajectory;

const MS: Nanos = 1_000_000;
const SEC: Nanos = 1_000_000_000;
const OFFSET: Nanos = -777 * MS; // server − uav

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
    hello(&mut s, 0);
    s
}

fn session() -> Session {
    session_with(SessionSettings::default())
}

fn hello(s: &mut Session, now: Nanos) {
    let hello = UavToServer::Hello {
        uav_id: "u".into(),
        protocol_version: PROTOCOL_VERSION,
        inner_loop_hz: 100.0,
        telemetry_hz: 20.0,
    };
    assert!(matches!(
        s.on_message(hello, now).to_uav.as_slice(),
        [ServerToUav::Welcome { .. }]
    ));
}

/// Telemetry sampled at server time `t_server` at `x`, the UAV's clock `OFFSET` behind.
fn telemetry_at(seq: u64, t_server: Nanos, x: [f64; 4]) -> Telemetry {
    Telemetry {
        seq,
        stamp_uav_nanos: t_server - OFFSET,
        state: x,
        command: [0.0, 0.0],
        applied: None,
        failsafe: FailsafeStatus::Off,
        failsafe_reason: None,
        clock_offset_nanos: Some(OFFSET),
        clock_rtt_nanos: Some(100 * MS),
    }
}

fn on_track(seq: u64, t_server: Nanos) -> Telemetry {
    let x = Trajectory::thesis_circle().sample(t_server as f64 / 1e9);
    telemetry_at(seq, t_server, state_to_wire(&x))
}

fn send(s: &mut Session, t: Telemetry, now: Nanos) -> Option<ErrorCode> {
    s.on_message(UavToServer::Telemetry(t), now)
        .to_uav
        .iter()
        .find_map(|m| match m {
            ServerToUav::Error { code, .. } => Some(*code),
            _ => None,
        })
}

/// A normal flight for `secs`: telemetry every 50 ms read 100 ms after its stamp,
/// a tick every 100 ms. Returns the next telemetry seq.
fn fly(s: &mut Session, from: Nanos, secs: i64, mut seq: u64) -> u64 {
    let mut t = from;
    while t < from + secs * SEC {
        assert_eq!(send(s, on_track(seq, t), t + 100 * MS), None);
        seq += 1;
        if (t / (50 * MS)) % 2 == 0 {
            let _ = s.on_tick(t + 100 * MS);
        }
        t += 50 * MS;
    }
    seq
}

#[test]
fn a_min_stamp_then_an_applied_horizon_is_refused_and_the_session_keeps_flying() {
    let mut s = session();
    let seq = fly(&mut s, 0, 2, 0);
    let h = s.last_horizon().unwrap().clone();
    let now = 2_100 * MS;
    // The attack: a stamp that wraps `now − stamp`, then one that reports the sent
    // horizon as applied (so exact mode has a τu measurement and builds its grid).
    let mut bad = on_track(seq, 0);
    bad.stamp_uav_nanos = i64::MIN;
    assert_eq!(
        send(&mut s, bad.clone(), now),
        Some(ErrorCode::StampOutOfRange)
    );
    bad.clock_offset_nanos = Some(i64::MIN);
    assert_eq!(
        send(&mut s, bad.clone(), now),
        Some(ErrorCode::StampOutOfRange)
    );
    bad.clock_offset_nanos = Some(-1);
    assert_eq!(
        send(&mut s, bad.clone(), now),
        Some(ErrorCode::StampOutOfRange)
    );
    let mut applied = on_track(seq + 1, 2_000 * MS);
    applied.applied = Some(AppliedInput {
        horizon_seq: h.seq,
        index: 0,
        fraction: 0.5,
        active_since_uav_nanos: i64::MIN,
    });
    assert_eq!(
        send(&mut s, applied.clone(), now),
        Some(ErrorCode::StampOutOfRange)
    );
    applied.applied = Some(AppliedInput {
        horizon_seq: h.seq,
        index: 0,
        fraction: 0.5,
        active_since_uav_nanos: h.stamp_server_nanos - OFFSET + 100 * MS,
    });
    assert_eq!(send(&mut s, applied, now), None);
    let out = s.on_tick(now);
    assert!(out.horizon().is_some(), "the session keeps flying");
    let e = s.last_estimate().unwrap();
    assert!(e.state.iter().all(|v| v.is_finite()) && e.age_secs.abs() < 1.0);
    let stats = s.stats();
    assert_eq!(stats.stamps_out_of_range, 4);
    assert!(
        stats.tau_d_secs.unwrap().abs() < 1.0,
        "{:?}",
        stats.tau_d_secs
    );
}

#[test]
fn the_exact_schedule_is_bounded_whatever_the_span() {
    // The compensator on its own, handed a sample from the start of time: the
    // estimate refuses to extrapolate, and the schedule itself stays bounded.
    let p = NominalParams::default();
    let model = NominalModel::new(p, 0.1).unwrap();
    let mut d = DownlinkCompensator::new(DownlinkSettings::default(), p);
    let now = 5 * SEC;
    let h = Horizon {
        seq: 0,
        stamp_server_nanos: now - SEC,
        dt_secs: 0.1,
        inputs: vec![[0.1, 0.0]; 20],
        predicted: Vec::new(),
        compensate_uplink: true,
    };
    d.record_sent(h);
    let sample = DownlinkSample {
        stamp_server_nanos: i64::MIN,
        state: State::zeros(),
        command: Default::default(),
        applied: Some(AppliedInput {
            horizon_seq: 0,
            index: 0,
            fraction: 0.0,
            active_since_uav_nanos: 0,
        }),
        active_since_server_nanos: Some(now - SEC + 100 * MS),
    };
    d.on_sample(sample, now);
    assert!(d.tau_u_secs().is_some());
    assert!(
        d.estimate(CompensationMode::Exact, &model, now).is_none(),
        "no extrapolation over the age of the universe"
    );
    for mode in CompensationMode::ALL {
        let segments = d.input_schedule(mode, &sample, now);
        assert!(
            segments.len() <= MAX_GRID_CUTS + 25,
            "{mode:?}: {}",
            segments.len()
        );
        // The pieces tile [from, to) in order.
        for w in segments.windows(2) {
            assert_eq!(w[0].end_server_nanos, w[1].start_server_nanos);
        }
    }
}

#[test]
fn a_stamp_an_hour_ahead_is_refused_and_real_telemetry_stays_the_newest() {
    for ahead in [3_600 * SEC, 1_000_000 * SEC, 10 * SEC] {
        let mut s = session();
        let seq = fly(&mut s, 0, 2, 0);
        let now = 2_100 * MS;
        let glitch = on_track(seq, 2_000 * MS + ahead);
        assert_eq!(send(&mut s, glitch, now), Some(ErrorCode::StampOutOfRange));
        // Real telemetry goes on being the newest: the estimate starts from it.
        let next = fly(&mut s, 2_000 * MS, 1, seq + 1);
        let latest = s.downlink().latest().unwrap().stamp_server_nanos;
        assert_eq!(latest, 2_950 * MS, "ahead {ahead}");
        let stats = s.stats();
        assert_eq!(stats.stamps_out_of_range, 1);
        assert!(stats.tau_d_secs.unwrap() > 0.0, "τd {:?}", stats.tau_d_secs);
        assert!(next > seq);
    }
}

#[test]
fn the_window_is_configurable_and_its_edges_are_inclusive() {
    let limits = MessageLimits {
        max_stamp_ahead_secs: 2.0,
        max_stamp_behind_secs: 3.0,
        ..MessageLimits::default()
    };
    let now = 10 * SEC;
    assert!(limits.check_stamp("s", Some(now + 2 * SEC), now).is_ok());
    assert!(limits.check_stamp("s", Some(now - 3 * SEC), now).is_ok());
    let e = limits
        .check_stamp("s", Some(now + 2 * SEC + 1), now)
        .unwrap_err();
    assert_eq!(e.code(), ErrorCode::StampOutOfRange);
    assert!(e.to_string().contains("`s`"), "{e}");
    assert!(
        limits
            .check_stamp("s", Some(now - 3 * SEC - 1), now)
            .is_err()
    );
    assert!(limits.check_stamp("s", None, now).is_err());
    assert!(limits.check_stamp("s", Some(i64::MAX), i64::MIN).is_err());
    assert!(limits.check_stamp("s", Some(i64::MIN), i64::MAX).is_err());
    // The wire name of the new code.
    assert_eq!(
        to_json(&ErrorCode::StampOutOfRange),
        "\"stamp_out_of_range\""
    );
}

/// A window wide enough to let a future stamp in, so the rules behind the window are
/// tested on their own.
fn wide_open() -> SessionSettings {
    SessionSettings {
        limits: MessageLimits {
            max_stamp_ahead_secs: 1e7,
            ..MessageLimits::default()
        },
        ..SessionSettings::default()
    }
}

#[test]
fn a_session_stale_by_its_own_clock_stops_sending_horizons_whatever_the_stamps_say() {
    let mut s = session_with(wide_open());
    let seq = fly(&mut s, 0, 2, 0);
    // A stamp an hour ahead gets in (the window is open wide here) ...
    assert_eq!(send(&mut s, on_track(seq, 3_600 * SEC), 2_000 * MS), None);
    // ... then the link goes silent. By the stamps the newest sample is from the
    // future, but no telemetry arrived for more than 2 s of server time.
    assert!(s.on_tick(3_900 * MS).horizon().is_some());
    assert!(s.on_tick(4_100 * MS).horizon().is_none());
    assert!(s.on_tick(10_000 * MS).horizon().is_none());
    // Fresh telemetry makes it fresh again.
    assert_eq!(
        send(&mut s, on_track(seq + 1, 3_600 * SEC + 1), 10_100 * MS),
        None
    );
    assert!(s.on_tick(10_200 * MS).horizon().is_some());
}

#[test]
fn a_reconnect_does_not_carry_a_poisoned_sample() {
    let mut s = session_with(wide_open());
    let seq = fly(&mut s, 0, 2, 0);
    assert_eq!(send(&mut s, on_track(seq, 3_600 * SEC), 2_000 * MS), None);
    let _ = s.on_disconnect();
    hello(&mut s, 3_000 * MS);
    // The fresh connection's telemetry is the newest on its own merits.
    let _ = fly(&mut s, 3_000 * MS, 1, 0);
    let latest = s.downlink().latest().unwrap().stamp_server_nanos;
    assert_eq!(latest, 3_950 * MS);
    let out = s.on_tick(4_100 * MS);
    assert!(out.horizon().is_some());
    let logged = out
        .events
        .iter()
        .chain(s.on_disconnect().events.iter())
        .filter(|e| matches!(e, SessionEvent::Sample(_)))
        .count();
    assert!(logged >= 1);
}

fn welcomed_client() -> UavClient {
    let mut c = UavClient::new(UavClientSettings::default()).unwrap();
    c.connect(0);
    c.on_message(
        ServerToUav::Welcome {
            uav_id: "uav-1".into(),
            protocol_version: PROTOCOL_VERSION,
            mpc_dt_secs: 0.1,
            server_nanos: 0,
        },
        0,
    );
    c
}

fn synced_client(offset: Nanos) -> (UavClient, Nanos) {
    let mut c = welcomed_client();
    let now = sync(&mut c, offset);
    (c, now)
}

/// Runs clock sync over a symmetric 30 ms link until the client has an estimate;
/// returns the UAV time then.
fn sync(c: &mut UavClient, offset: Nanos) -> Nanos {
    let x = State::zeros();
    let mut now = 0;
    while c.clock().estimate().is_none() {
        now += 10 * MS;
        for m in c.on_tick(now, &x).outgoing {
            if let UavToServer::ClockSyncRequest { seq, t0_uav_nanos } = m {
                let t1 = t0_uav_nanos + offset + 30 * MS;
                let reply = ServerToUav::ClockSyncReply {
                    seq,
                    t0_uav_nanos,
                    t1_server_nanos: t1,
                    t2_server_nanos: t1,
                };
                c.on_text(&to_json(&reply), t0_uav_nanos + 60 * MS).unwrap();
            }
        }
    }
    now
}

fn horizon(seq: u64, stamp: Nanos) -> ServerToUav {
    ServerToUav::Horizon(Horizon {
        seq,
        stamp_server_nanos: stamp,
        dt_secs: 0.1,
        inputs: vec![[0.1 * (seq as f64 + 1.0), 0.0]; 20],
        predicted: Vec::new(),
        compensate_uplink: true,
    })
}

#[test]
fn a_future_horizon_does_not_freeze_the_uplink() {
    let offset = 2 * SEC;
    let (mut c, now) = synced_client(offset);
    let x = State::zeros();
    for ahead in [3_600 * SEC, 10 * SEC] {
        c.on_text(&to_json(&horizon(1, now + offset + ahead)), now)
            .unwrap();
        assert_eq!(c.last_horizon_outcome(), Some(HorizonOutcome::OutOfRange));
    }
    // The real horizon that follows is flown.
    c.on_text(&to_json(&horizon(2, now + offset - 100 * MS)), now)
        .unwrap();
    assert_eq!(c.last_horizon_outcome(), Some(HorizonOutcome::Accepted));
    let tick = c.on_tick(now + 10 * MS, &x);
    assert_eq!(tick.uplink.applied.unwrap().horizon_seq, 2);
    assert_eq!(c.horizons_out_of_range(), 2);
}

#[test]
fn a_future_horizon_taken_before_sync_is_dropped_once_the_clock_says_so() {
    let mut c = welcomed_client();
    // Before sync nothing can be judged: the horizon is kept (and not flown).
    c.on_message(horizon(1, 3_600 * SEC), 0);
    assert_eq!(c.last_horizon_outcome(), Some(HorizonOutcome::Accepted));
    let offset = 2 * SEC;
    let x = State::zeros();
    let now = sync(&mut c, offset);
    let _ = c.on_tick(now + 10 * MS, &x);
    assert!(c.uplink().active_horizon().is_none());
    c.on_message(horizon(2, now + offset), now + 20 * MS);
    assert_eq!(c.last_horizon_outcome(), Some(HorizonOutcome::Accepted));
    let tick = c.on_tick(now + 30 * MS, &x);
    assert_eq!(tick.uplink.applied.unwrap().horizon_seq, 2);
}

#[test]
fn without_uplink_compensation_the_log_switches_the_command_at_the_arrival() {
    // The UAV holds inputs[0] of a horizon that arrived at 520 ms (UAV clock mapped to
    // the server's), 220 ms after its stamp: between the samples at 500 and 550 ms the
    // old command ran 20 ms and the new one 30 ms.
    let mut s = session_with(SessionSettings {
        compensation: CompensationMode::None,
        ..SessionSettings::default()
    });
    let mut a = telemetry_at(0, 500 * MS, [0.0; 4]);
    a.command = [0.2, 0.0];
    let mut b = telemetry_at(1, 550 * MS, [0.0; 4]);
    b.command = [0.4, 0.0];
    b.applied = Some(AppliedInput {
        horizon_seq: 0,
        index: 0,
        fraction: 1.0,
        active_since_uav_nanos: 520 * MS - OFFSET,
    });
    let c = telemetry_at(2, 600 * MS, [0.0; 4]);
    let mut logged = Vec::new();
    for (t, now) in [(a, 900), (b, 950), (c, 1_000)] {
        assert_eq!(send_events(&mut s, t, now * MS, &mut logged), None);
    }
    logged.extend(samples(&s.on_disconnect().events));
    let first = logged
        .iter()
        .find(|l| l.stamp_server_nanos == 500 * MS)
        .unwrap();
    assert!(
        (first.input[0] - (0.4 * 0.2 + 0.6 * 0.4)).abs() < 1e-12,
        "{:?}",
        first.input
    );
}

fn samples(events: &[SessionEvent]) -> Vec<cloudpilot_core::ncs::session_events::LogSample> {
    events
        .iter()
        .filter_map(|e| match e {
            SessionEvent::Sample(s) => Some(*s),
            _ => None,
        })
        .collect()
}

fn send_events(
    s: &mut Session,
    t: Telemetry,
    now: Nanos,
    logged: &mut Vec<cloudpilot_core::ncs::session_events::LogSample>,
) -> Option<ErrorCode> {
    let out = s.on_message(UavToServer::Telemetry(t), now);
    logged.extend(samples(&out.events));
    out.to_uav.iter().find_map(|m| match m {
        ServerToUav::Error { code, .. } => Some(*code),
        _ => None,
    })
}

#[test]
fn reordered_telemetry_is_logged_in_stamp_order_and_the_estimate_uses_the_newest() {
    let mut s = session();
    let mut logged = Vec::new();
    // Stamps every 50 ms; pairs swapped on the link (each read 0.5 s ± 25 ms later).
    let order = [
        0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15, 18, 17, 19,
    ];
    for (k, i) in order.iter().enumerate() {
        let t = on_track(*i as u64, *i as Nanos * 50 * MS);
        let now = k as Nanos * 50 * MS + 500 * MS;
        assert_eq!(send_events(&mut s, t, now, &mut logged), None);
        let newest = order[..=k].iter().max().unwrap();
        assert_eq!(
            s.downlink().latest().unwrap().stamp_server_nanos,
            *newest as Nanos * 50 * MS
        );
    }
    logged.extend(samples(&s.on_disconnect().events));
    let stamps: Vec<Nanos> = logged.iter().map(|l| l.stamp_server_nanos / MS).collect();
    assert_eq!(stamps, (0..20).map(|i| i * 50).collect::<Vec<_>>());
    assert_eq!(s.stats().samples_logged, 20);
    assert_eq!(s.stats().telemetry_late, 0);
}

#[test]
fn physically_implausible_telemetry_is_flagged_and_not_used() {
    let mut s = session();
    let seq = fly(&mut s, 0, 2, 0);
    let now = 2_100 * MS;
    let latest = s.downlink().latest().unwrap().stamp_server_nanos;
    let implausible = |out: &cloudpilot_core::ncs::session_events::SessionOutput| {
        out.events.iter().find_map(|e| match e {
            SessionEvent::Implausible { reason, .. } => Some(*reason),
            _ => None,
        })
    };
    // 100 m away 50 ms after the last sample: 2 km/s.
    let mut jump = on_track(seq, 2_000 * MS);
    jump.state[0] += 100.0;
    let out = s.on_message(UavToServer::Telemetry(jump), now);
    let Some(Implausibility::PositionJump { speed_mps, .. }) = implausible(&out) else {
        panic!("{out:?}")
    };
    assert!(speed_mps > 1_000.0, "{speed_mps}");
    assert_eq!(s.downlink().latest().unwrap().stamp_server_nanos, latest);
    // The sample after the wild one jumps back: also flagged; then flight goes on.
    let out = s.on_message(UavToServer::Telemetry(on_track(seq + 1, 2_050 * MS)), now);
    assert!(implausible(&out).is_some());
    let out = s.on_message(UavToServer::Telemetry(on_track(seq + 2, 2_100 * MS)), now);
    assert!(implausible(&out).is_none());
    assert_eq!(
        s.downlink().latest().unwrap().stamp_server_nanos,
        2_100 * MS
    );
    // A reported 60 m/s (inside the message bounds, beyond any multirotor).
    let mut fast = on_track(seq + 3, 2_150 * MS);
    fast.state[2] = 60.0;
    let out = s.on_message(UavToServer::Telemetry(fast), 2_200 * MS);
    assert!(matches!(
        implausible(&out),
        Some(Implausibility::ReportedSpeed { .. })
    ));
    assert_eq!(s.stats().telemetry_implausible, 3);
    // A realistic fast sample (10 m/s) is fine.
    let mut ok = on_track(seq + 4, 2_200 * MS);
    ok.state[2] = 10.0;
    let out = s.on_message(UavToServer::Telemetry(ok), 2_250 * MS);
    assert!(implausible(&out).is_none());
}
