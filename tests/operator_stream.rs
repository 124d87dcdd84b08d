//! The operator stream's subscriptions (docs/operator-stream.md), over real
//! WebSockets: a subscribed listener gets the fleet summary, the selected UAVs' status,
//! samples and horizons, and every event, but no other UAV's full-rate messages; an
//! unsubscribed one still gets everything; a bad `subscribe` is refused and changes
//! nothing.

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

mod service_support;

use std::sync::Arc;

use cloudpilot::service::ServiceConfig;
use service_support::stub::StubFactory;
use service_support::*;

const TOKEN_A: &str = "token-a-0123456789";
const TOKEN_B: &str = "token-b-0123456789";

async fn server_with_two_uavs() -> Server {
    let s = Server::start(
        ServiceConfig {
            web_dir: None,
            tick_period_secs: 0.02,
            ..ServiceConfig::default()
        },
        Arc::new(StubFactory),
    )
    .await;
    s.state.register_uav("a", TOKEN_A).await.unwrap();
    s.state.register_uav("b", TOKEN_B).await.unwrap();
    s
}

/// Connects a UAV and sends it one state, after which its stub session logs a sample
/// and a horizon every tick.
async fn fly(s: &Server, id: &str, token: &str, x_m: f64) -> Ws {
    let mut uav = ws_connect(&s.ws_url(&format!("/ws/uav/{id}")), Some(token))
        .await
        .unwrap();
    let state = serde_json::json!({ "type": "state", "state": [x_m, 0.0, 0.0, 0.0] });
    send_text(&mut uav, &state.to_string()).await;
    assert_eq!(next_json(&mut uav).await["type"], "ack");
    uav
}

fn is_full_rate(m: &serde_json::Value) -> bool {
    m["type"] == "sample" || m["type"] == "horizon"
}

#[tokio::test]
async fn a_subscribed_listener_gets_the_summary_and_only_its_uavs_samples() {
    let s = server_with_two_uavs().await;
    let mut firehose = ws_connect(&s.ws_url("/ws/operator"), Some(OPERATOR))
        .await
        .unwrap();
    let mut selected = ws_connect(&s.ws_url("/ws/operator"), Some(OPERATOR))
        .await
        .unwrap();
    send_text(&mut selected, r#"{"type":"subscribe","uavs":["b"]}"#).await;
    let answer = next_of_type(&mut selected, "subscribed").await;
    assert_eq!(answer["uavs"], serde_json::json!(["b"]));
    assert_eq!(answer["summary_period_secs"], 1.0);
    let summary = next_json(&mut selected).await;
    assert_eq!(summary["type"], "summary", "{summary}");
    assert_eq!(summary["geofence_half_width_m"], 5.0);
    assert_eq!(
        summary["columns"],
        serde_json::json!([
            "id",
            "x_m",
            "y_m",
            "connected",
            "failsafe",
            "tracking_rmse_m",
            "alarms"
        ])
    );
    let ids: Vec<&str> = summary["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r[0].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["a", "b"]);
    // Nobody flies yet: both are flagged link down (bit 2).
    for row in summary["rows"].as_array().unwrap() {
        assert_eq!(row[3], false, "{row}");
        assert_eq!(row[6].as_u64().unwrap() & 2, 2, "{row}");
    }
    let status = next_json(&mut selected).await;
    assert_eq!(status["type"], "status", "{status}");
    assert_eq!(status["uavs"].as_array().unwrap().len(), 1);
    assert_eq!(status["uavs"][0]["id"], "b");

    let mut summary_only = ws_connect(&s.ws_url("/ws/operator?stream=summary"), Some(OPERATOR))
        .await
        .unwrap();
    let first = next_json(&mut summary_only).await;
    assert_eq!(first["type"], "subscribed", "{first}");
    assert_eq!(first["uavs"], serde_json::json!([]));

    let _a = fly(&s, "a", TOKEN_A, 1.0).await;
    let _b = fly(&s, "b", TOKEN_B, 2.0).await;

    // The unsubscribed listener gets both UAVs' samples.
    let mut seen = std::collections::BTreeSet::new();
    while seen.len() < 2 {
        let m = next_of_type(&mut firehose, "sample").await;
        seen.insert(m["uav_id"].as_str().unwrap().to_owned());
    }

    // The selected listener: b's samples and horizons, never a's, and b's link event.
    let (mut samples, mut horizons, mut b_linked) = (0, 0, false);
    while samples < 20 || horizons < 20 || !b_linked {
        let m = next_json(&mut selected).await;
        if is_full_rate(&m) {
            assert_eq!(
                m["uav_id"], "b",
                "a's full-rate messages were not selected: {m}"
            );
            if m["type"] == "sample" {
                samples += 1;
            } else {
                horizons += 1;
            }
        }
        if m["type"] == "event" && m["uav_id"] == "b" && m["event"]["kind"] == "link" {
            b_linked = true;
        }
    }

    // The summary-only listener: events of both, a summary showing both flying with
    // their positions, and no sample or horizon at all.
    let mut linked = std::collections::BTreeSet::new();
    loop {
        let m = next_json(&mut summary_only).await;
        assert!(!is_full_rate(&m), "nothing was selected: {m}");
        if m["type"] == "event" && m["event"]["kind"] == "link" {
            linked.insert(m["uav_id"].as_str().unwrap().to_owned());
        }
        if m["type"] == "summary" {
            let rows = m["rows"].as_array().unwrap();
            let flying = |i: usize, x: f64| {
                rows[i][3] == true && rows[i][1].as_f64() == Some(x) && rows[i][6] == 0
            };
            if flying(0, 1.0) && flying(1, 2.0) {
                break;
            }
        }
    }
    assert_eq!(linked.len(), 2, "{linked:?}");
}

#[tokio::test]
async fn a_bad_subscribe_is_refused_and_the_subscription_stays() {
    let s = server_with_two_uavs().await;
    let mut listener = ws_connect(&s.ws_url("/ws/operator"), Some(OPERATOR))
        .await
        .unwrap();
    send_text(&mut listener, r#"{"type":"subscribe","uavs":["a"]}"#).await;
    next_of_type(&mut listener, "subscribed").await;
    for (bad, code) in [
        (
            r#"{"type":"subscribe","summary_period_secs":0}"#,
            "bad_subscribe",
        ),
        (
            r#"{"type":"subscribe","uavs":["no/such"]}"#,
            "bad_subscribe",
        ),
        (r#"{"type":"command","command":"land"}"#, "bad_message"),
        ("not json", "bad_message"),
    ] {
        send_text(&mut listener, bad).await;
        let answer = next_of_type(&mut listener, "error").await;
        assert_eq!(answer["code"], code, "{bad}: {answer}");
        assert!(!answer["message"].as_str().unwrap().is_empty());
    }
    let _a = fly(&s, "a", TOKEN_A, 0.5).await;
    let _b = fly(&s, "b", TOKEN_B, -0.5).await;
    let mut samples = 0;
    while samples < 10 {
        let m = next_json(&mut listener).await;
        if is_full_rate(&m) {
            assert_eq!(m["uav_id"], "a", "{m}");
            samples += 1;
        }
    }
    // Re-subscribing switches to the new selection.
    send_text(
        &mut listener,
        r#"{"type":"subscribe","uavs":["b"],"summary_period_secs":0.5}"#,
    )
    .await;
    let answer = next_of_type(&mut listener, "subscribed").await;
    assert_eq!(answer["summary_period_secs"], 0.5);
    // From the answer on, only b's: a's still queued for this listener are left out.
    let mut from_b = 0;
    while from_b < 20 {
        let m = next_json(&mut listener).await;
        if is_full_rate(&m) {
            assert_eq!(m["uav_id"], "b", "{m}");
            from_b += 1;
        }
    }
}

#[tokio::test]
async fn an_unknown_stream_is_a_400() {
    let s = server_with_two_uavs().await;
    assert_eq!(
        ws_connect(&s.ws_url("/ws/operator?stream=everything"), Some(OPERATOR))
            .await
            .err(),
        Some(400)
    );
}
