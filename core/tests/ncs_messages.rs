//! The wire protocol: JSON shape, round trips, and typed refusals of bad messages.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::ncs::messages::*;
use cloudpilot_core::ncs::planner::FeedbackPlanner;
use cloudpilot_core::ncs::session::{Session, SessionSettings};
use cloudpilot_core::trajectory::Trajectory;
use std::sync::Arc;

fn telemetry() -> Telemetry {
    Telemetry {
        seq: 7,
        stamp_uav_nanos: 1_500_000_000,
        state: [0.1, -0.2, 0.3, 0.0],
        command: [0.2, 0.1],
        applied: Some(AppliedInput {
            horizon_seq: 3,
            index: 4,
            fraction: 0.25,
            active_since_uav_nanos: 1_400_000_000,
        }),
        failsafe: FailsafeStatus::Off,
        failsafe_reason: None,
        clock_offset_nanos: Some(-12_000),
        clock_rtt_nanos: Some(40_000_000),
    }
}

fn horizon() -> Horizon {
    Horizon {
        seq: 3,
        stamp_server_nanos: 900_000_000,
        dt_secs: 0.1,
        inputs: vec![[0.1, 0.2]; 20],
        predicted: vec![[0.0, 0.0, 0.1, 0.2]; 20],
        compensate_uplink: true,
    }
}

#[test]
fn every_message_round_trips_through_json() {
    let limits = MessageLimits::default();
    let up = [
        UavToServer::Hello {
            uav_id: "uav-1".into(),
            protocol_version: PROTOCOL_VERSION,
            inner_loop_hz: 100.0,
            telemetry_hz: 20.0,
        },
        UavToServer::ClockSyncRequest {
            seq: 1,
            t0_uav_nanos: -5,
        },
        UavToServer::Telemetry(telemetry()),
    ];
    for m in up {
        assert_eq!(parse_uav_message(&to_json(&m), &limits).unwrap(), m);
    }
    let down = [
        ServerToUav::Welcome {
            uav_id: "uav-1".into(),
            protocol_version: PROTOCOL_VERSION,
            mpc_dt_secs: 0.1,
            server_nanos: 42,
        },
        ServerToUav::ClockSyncReply {
            seq: 1,
            t0_uav_nanos: -5,
            t1_server_nanos: 10,
            t2_server_nanos: 11,
        },
        ServerToUav::Horizon(horizon()),
        ServerToUav::Command {
            command: UavCommand::Land,
        },
        ServerToUav::Error {
            code: ErrorCode::InvalidNumber,
            message: "x".into(),
        },
    ];
    for m in down {
        assert_eq!(parse_server_message(&to_json(&m), &limits).unwrap(), m);
    }
}

#[test]
fn json_shape_is_the_documented_one() {
    let v: serde_json::Value =
        serde_json::from_str(&to_json(&UavToServer::Telemetry(telemetry()))).unwrap();
    assert_eq!(v["type"], "telemetry");
    assert_eq!(v["stamp_uav_nanos"], 1_500_000_000i64);
    assert_eq!(v["applied"]["horizon_seq"], 3);
    assert_eq!(v["failsafe"], "off");
    let v: serde_json::Value =
        serde_json::from_str(&to_json(&ServerToUav::Horizon(horizon()))).unwrap();
    assert_eq!(v["type"], "horizon");
    assert_eq!(v["inputs"].as_array().unwrap().len(), 20);
    let v: serde_json::Value = serde_json::from_str(&to_json(&ServerToUav::Error {
        code: ErrorCode::UnsupportedVersion,
        message: String::new(),
    }))
    .unwrap();
    assert_eq!(v["code"], "unsupported_version");
    // `compensate_uplink` and `predicted` may be omitted by other clients.
    let h = parse_server_message(
        r#"{"type":"horizon","seq":1,"stamp_server_nanos":5,"dt_secs":0.1,"inputs":[[0.1,0.0]]}"#,
        &MessageLimits::default(),
    )
    .unwrap();
    let ServerToUav::Horizon(h) = h else {
        panic!("not a horizon")
    };
    assert!(h.compensate_uplink && h.predicted.is_empty());
}

#[test]
fn bad_messages_get_the_right_error_code() {
    let limits = MessageLimits::default();
    let code = |text: &str| parse_uav_message(text, &limits).unwrap_err().code();
    // JSON has no NaN: a NaN sent by a sloppy client is a syntax error.
    assert_eq!(
        code(r#"{"type":"clock_sync_request","seq":NaN,"t0_uav_nanos":1}"#),
        ErrorCode::Malformed
    );
    assert_eq!(code("not json"), ErrorCode::Malformed);
    assert_eq!(code(r#"{"type":"launch_missiles"}"#), ErrorCode::Malformed);
    // Serialised NaN becomes null, which is refused too.
    let mut t = telemetry();
    t.state[2] = f64::NAN;
    assert_eq!(
        code(&to_json(&UavToServer::Telemetry(t.clone()))),
        ErrorCode::Malformed
    );
    // Finite but absurd: refused by validation.
    t.state[2] = 1e300;
    assert_eq!(
        code(&to_json(&UavToServer::Telemetry(t.clone()))),
        ErrorCode::InvalidNumber
    );
    t.state[2] = 0.0;
    t.applied.as_mut().unwrap().fraction = 3.0;
    assert_eq!(
        code(&to_json(&UavToServer::Telemetry(t))),
        ErrorCode::InvalidField
    );
    assert_eq!(
        code(&" ".repeat(limits.max_message_bytes + 1)),
        ErrorCode::TooLarge
    );
    let hello = UavToServer::Hello {
        uav_id: "a".into(),
        protocol_version: 99,
        inner_loop_hz: 100.0,
        telemetry_hz: 20.0,
    };
    assert_eq!(code(&to_json(&hello)), ErrorCode::UnsupportedVersion);

    let mut h = horizon();
    h.inputs.clear();
    assert_eq!(
        h.validate(&limits).unwrap_err().code(),
        ErrorCode::InvalidField
    );
    let mut h = horizon();
    h.inputs = vec![[0.0, 0.0]; limits.max_horizon_len + 1];
    assert_eq!(
        h.validate(&limits).unwrap_err().code(),
        ErrorCode::InvalidField
    );
    let mut h = horizon();
    h.dt_secs = 0.0;
    assert_eq!(
        h.validate(&limits).unwrap_err().code(),
        ErrorCode::InvalidField
    );
    let mut h = horizon();
    h.inputs[3][1] = f64::INFINITY;
    assert_eq!(
        h.validate(&limits).unwrap_err().code(),
        ErrorCode::InvalidNumber
    );
}

#[test]
fn session_answers_bad_messages_with_errors_and_stays_alive() {
    let model = Arc::new(NominalModel::new(NominalParams::default(), 0.1).unwrap());
    let mut s = Session::new(
        "uav-1",
        SessionSettings::default(),
        NominalParams::default(),
        model,
        Box::new(FeedbackPlanner::default()),
        Trajectory::thesis_circle(),
        0,
    )
    .unwrap();
    let err_code = |out: Vec<ServerToUav>| match out.as_slice() {
        [ServerToUav::Error { code, .. }] => *code,
        other => panic!("expected one error, got {other:?}"),
    };
    // Telemetry before hello.
    let mut t = telemetry();
    t.clock_offset_nanos = Some(0);
    let t_json = to_json(&UavToServer::Telemetry(t.clone()));
    assert_eq!(
        err_code(s.on_text(&t_json, 1).to_uav),
        ErrorCode::UnexpectedMessage
    );
    // Wrong id.
    let hello = |id: &str| {
        to_json(&UavToServer::Hello {
            uav_id: id.into(),
            protocol_version: PROTOCOL_VERSION,
            inner_loop_hz: 100.0,
            telemetry_hz: 20.0,
        })
    };
    assert_eq!(
        err_code(s.on_text(&hello("uav-2"), 2).to_uav),
        ErrorCode::Forbidden
    );
    assert!(matches!(
        s.on_text(&hello("uav-1"), 3).to_uav.as_slice(),
        [ServerToUav::Welcome { .. }]
    ));
    assert_eq!(err_code(s.on_text("{", 4).to_uav), ErrorCode::Malformed);
    assert_eq!(
        err_code(s.on_text(&"x".repeat(1 << 20), 5).to_uav),
        ErrorCode::TooLarge
    );
    let mut bad = t.clone();
    bad.command = [1e200, 0.0];
    assert_eq!(
        err_code(s.on_text(&to_json(&UavToServer::Telemetry(bad)), 6).to_uav),
        ErrorCode::InvalidNumber
    );
    // Still alive: good telemetry is taken and a horizon comes out.
    assert!(s.on_text(&t_json, 1_600_000_000).to_uav.is_empty());
    assert!(matches!(
        s.on_tick(1_600_000_000).to_uav.pop(),
        Some(ServerToUav::Horizon(_))
    ));
    let stats = s.stats();
    assert_eq!(stats.messages_refused, 5);
    assert_eq!(stats.telemetry_received, 1);
}
