//! The UAV-side state machine's lifecycle and schedules.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use cloudpilot_core::Nanos;
use cloudpilot_core::model::State;
use cloudpilot_core::ncs::messages::*;
use cloudpilot_core::ncs::uav_client::{UavClient, UavClientSettings};

const MS: Nanos = 1_000_000;

fn kinds(msgs: &[UavToServer]) -> Vec<&'static str> {
    msgs.iter()
        .map(|m| match m {
            UavToServer::Hello { .. } => "hello",
            UavToServer::ClockSyncRequest { .. } => "sync",
            UavToServer::Telemetry(_) => "telemetry",
        })
        .collect()
}

#[test]
fn hello_is_retried_until_welcome_then_sync_and_telemetry_start() {
    let mut c = UavClient::new(UavClientSettings::default()).unwrap();
    let x = State::zeros();
    assert_eq!(kinds(&c.connect(0)), ["hello"]);
    let mut sent = Vec::new();
    for k in 1..=150 {
        sent.extend(c.on_tick(k * 10 * MS, &x).outgoing);
    }
    // Only hello retries (at 1 s) before the welcome; nothing else leaks out.
    assert_eq!(kinds(&sent), ["hello"]);
    c.on_message(
        ServerToUav::Welcome {
            uav_id: "uav-1".into(),
            protocol_version: PROTOCOL_VERSION,
            mpc_dt_secs: 0.1,
            server_nanos: 0,
        },
        1_500 * MS,
    );
    let mut sent = Vec::new();
    for k in 151..=250 {
        sent.extend(c.on_tick(k * 10 * MS, &x).outgoing);
    }
    let k = kinds(&sent);
    // 1 s of telemetry at 20 Hz; sync requests in the 50 ms burst (no replies come).
    assert_eq!(k.iter().filter(|s| **s == "telemetry").count(), 20);
    assert_eq!(k.iter().filter(|s| **s == "sync").count(), 20);
    // Telemetry before sync: no offset, failsafe with the reason.
    let UavToServer::Telemetry(t) = sent
        .iter()
        .find(|m| matches!(m, UavToServer::Telemetry(_)))
        .unwrap()
    else {
        unreachable!()
    };
    assert_eq!(t.clock_offset_nanos, None);
    assert_eq!(t.failsafe, FailsafeStatus::Hold);
    assert_eq!(t.failsafe_reason, Some(FailsafeReason::NoHorizon));
}

#[test]
fn synced_client_flies_a_horizon_and_reports_which_step() {
    let mut c = UavClient::new(UavClientSettings::default()).unwrap();
    let x = State::zeros();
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
    // Server clock = UAV clock + 2 s; symmetric 30 ms each way.
    let offset = 2_000 * MS;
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
    assert_eq!(c.clock().offset_nanos_at(now), Some(offset));
    // A horizon stamped 250 ms ago (server time) arrives now: step 2 applies.
    let stamp = now + offset - 250 * MS;
    let h = Horizon {
        seq: 9,
        stamp_server_nanos: stamp,
        dt_secs: 0.1,
        inputs: (0..20).map(|i| [0.01 * i as f64, 0.0]).collect(),
        predicted: Vec::new(),
        compensate_uplink: true,
    };
    c.on_text(&to_json(&ServerToUav::Horizon(h)), now).unwrap();
    let tick = c.on_tick(now + 10 * MS, &x);
    let a = tick.uplink.applied.unwrap();
    assert_eq!((a.horizon_seq, a.index), (9, 2));
    assert!((tick.uplink.command[0] - 0.02).abs() < 1e-12);
    // A malformed frame is refused without disturbing anything.
    assert_eq!(
        c.on_text("{\"type\":\"horizon\"", now).unwrap_err().code(),
        ErrorCode::Malformed
    );
    assert_eq!(
        c.on_tick(now + 60 * MS, &x).uplink.applied.unwrap().index,
        3
    );
}
