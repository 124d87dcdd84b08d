//! The alarm list through the real service, over real WebSockets and REST: a simulated
//! UAV (the core's session and UAV client, a real socket) is commanded to land, which
//! it reports as a failsafe; the failsafe is an alarm in `GET /api/alarms` and on the
//! operator stream; an acknowledgement by REST reaches a second operator client; the
//! resume clears it; its raise, acknowledgement and clearing are events of the UAV's
//! flight; a lost link is an alarm too. Unknown ids are 404, a UAV's token cannot
//! acknowledge.

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use std::time::Duration;

use cloudpilot::service::ServiceConfig;
use cloudpilot::uav::sim::{SimUavSettings, run_sim_uav};
use serde_json::{Value, json};
use service_support::*;
use tokio_util::sync::CancellationToken;

const UAV_TOKEN: &str = "token-a-0123456789";

async fn get(s: &Server, path: &str, token: Option<&str>) -> Answer {
    http(s.addr, "GET", path, token, None).await
}

async fn post(s: &Server, path: &str, token: Option<&str>, body: Option<&str>) -> Answer {
    http(s.addr, "POST", path, token, body).await
}

/// Polls `f` every 100 ms until it gives `Some` (a liveness guard of 30 s, not a
/// timing assertion).
async fn eventually<T, F: std::future::Future<Output = Option<T>>>(
    what: &str,
    mut f: impl FnMut() -> F,
) -> T {
    for _ in 0..300 {
        if let Some(v) = f().await {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("timed out waiting for {what}");
}

/// The alarms of `GET /api/alarms` (with `query`).
async fn alarms(s: &Server, query: &str) -> Vec<Value> {
    let answer = get(s, &format!("/api/alarms{query}"), Some(OPERATOR)).await;
    assert_eq!(answer.status, 200, "{answer:?}");
    answer.json()["alarms"].as_array().unwrap().clone()
}

/// The next `alarm` message about alarm `id` with change `change` leaving it in
/// `state` (the alarm of a condition that cleared unacknowledged is raised again with
/// the same id, so the start-up's hold before the first horizon may come first).
async fn alarm_change(ws: &mut Ws, id: u64, change: &str, state: &str) -> Value {
    loop {
        let m = next_of_type(ws, "alarm").await;
        if m["alarm"]["id"] == id && m["change"] == change && m["alarm"]["state"] == state {
            return m;
        }
    }
}

#[tokio::test]
async fn a_failsafe_is_raised_acknowledged_cleared_streamed_and_logged() {
    let s = Server::start(ServiceConfig::default(), feedback_factory()).await;
    s.state.register_uav("a", UAV_TOKEN).await.unwrap();
    // Two operators: one subscribed (summaries, events and alarms only), one firehose.
    let mut first = ws_connect(&s.ws_url("/ws/operator?stream=summary"), Some(OPERATOR))
        .await
        .unwrap();
    let mut second = ws_connect(&s.ws_url("/ws/operator"), Some(OPERATOR))
        .await
        .unwrap();
    let cancel = CancellationToken::new();
    let uav = tokio::spawn(run_sim_uav(
        SimUavSettings {
            server_url: format!("ws://{}", s.addr),
            uav_id: "a".into(),
            token: UAV_TOKEN.into(),
            ..SimUavSettings::default()
        },
        cancel.clone(),
    ));
    // Flying on the server's horizons: connected, synced, no failsafe.
    let flight_id = eventually("the UAV to fly", || async {
        let u = get(&s, "/api/uavs/a", Some(OPERATOR)).await.json();
        let flying = u["connected"] == true
            && !u["session"]["clock_offset_secs"].is_null()
            && u["session"]["failsafe"].is_null();
        flying.then(|| u["flight_id"].as_i64().unwrap())
    })
    .await;
    // Whatever the start-up left (a failsafe before the first horizon) is not up now.
    assert!(
        alarms(&s, "?state=up").await.is_empty(),
        "{:?}",
        alarms(&s, "").await
    );

    // The forced failsafe: the operator commands a landing, the UAV reports it.
    let land = post(
        &s,
        "/api/uavs/a/command",
        Some(OPERATOR),
        Some(r#"{"command":"land"}"#),
    )
    .await;
    assert_eq!(land.status, 204, "{land:?}");
    let up = eventually("the failsafe alarm", || async {
        alarms(&s, "?state=up_unacked")
            .await
            .into_iter()
            .find(|a| a["kind"] == "failsafe" && a["uavs"] == json!(["a"]))
    })
    .await;
    assert!(up["detail"].as_str().unwrap().contains("landing"), "{up}");
    assert!(up["acknowledged_at_unix_ms"].is_null() && up["cleared_at_unix_ms"].is_null());
    let id = up["id"].as_u64().unwrap();
    // Newest first: it heads the unfiltered list.
    assert_eq!(alarms(&s, "").await[0]["id"], id);
    let streamed = loop {
        let m = alarm_change(&mut first, id, "raised", "up_unacked").await;
        if m["alarm"]["count"] == up["count"] {
            break m;
        }
    };
    assert_eq!(streamed["alarm"]["kind"], "failsafe");
    assert_eq!(streamed["alarm"]["detail"], up["detail"]);

    // Acknowledged by REST: the second operator client sees it.
    let acked = post(&s, &format!("/api/alarms/{id}/ack"), Some(OPERATOR), None).await;
    assert_eq!(acked.status, 200, "{acked:?}");
    let acked = acked.json();
    assert_eq!(acked["state"], "up_acked");
    assert_eq!(acked["acknowledged_by"], "operator@127.0.0.1");
    let seen = alarm_change(&mut second, id, "acknowledged", "up_acked").await;
    assert_eq!(seen["alarm"]["state"], "up_acked");
    assert_eq!(seen["alarm"]["acknowledged_by"], "operator@127.0.0.1");
    // Idempotent: the same alarm, the same acknowledgement.
    let again = post(&s, &format!("/api/alarms/{id}/ack"), Some(OPERATOR), None).await;
    assert_eq!(again.status, 200);
    assert_eq!(again.json(), acked);
    // Who may not, and what is not there.
    let unknown = post(&s, "/api/alarms/999999/ack", Some(OPERATOR), None).await;
    assert_eq!(unknown.status, 404, "{unknown:?}");
    assert_eq!(unknown.json()["error"], "not_found");
    let by_uav = post(&s, &format!("/api/alarms/{id}/ack"), Some(UAV_TOKEN), None).await;
    assert!(matches!(by_uav.status, 401 | 403), "{by_uav:?}");
    assert_eq!(
        get(&s, "/api/alarms", Some(UAV_TOKEN)).await.status,
        403,
        "a UAV token reads no alarms"
    );
    assert_eq!(
        post(&s, &format!("/api/alarms/{id}/ack"), None, None)
            .await
            .status,
        401
    );
    let bad = get(&s, "/api/alarms?state=sideways", Some(OPERATOR)).await;
    assert_eq!(bad.status, 400, "{bad:?}");

    // The condition ends: the alarm clears, acknowledged, so it is closed.
    let resume = post(
        &s,
        "/api/uavs/a/command",
        Some(OPERATOR),
        Some(r#"{"command":"resume"}"#),
    )
    .await;
    assert_eq!(resume.status, 204, "{resume:?}");
    let cleared = alarm_change(&mut first, id, "cleared", "cleared_acked").await;
    assert_eq!(cleared["alarm"]["acknowledged_by"], "operator@127.0.0.1");
    let listed = alarms(&s, "?state=cleared").await;
    let closed = listed.iter().find(|a| a["id"] == id).unwrap();
    assert!(
        closed["cleared_at_unix_ms"].as_i64().unwrap()
            >= closed["raised_at_unix_ms"].as_i64().unwrap()
    );
    assert!(alarms(&s, "?state=up").await.iter().all(|a| a["id"] != id));

    // The UAV goes away: its link is an alarm, up and unacknowledged.
    cancel.cancel();
    uav.await.unwrap().unwrap();
    let lost = eventually("the link-lost alarm", || async {
        alarms(&s, "?state=up_unacked")
            .await
            .into_iter()
            .find(|a| a["kind"] == "link_lost" && a["uavs"] == json!(["a"]))
    })
    .await;
    let counts = get(&s, "/api/alarms", Some(OPERATOR)).await.json()["counts"].clone();
    assert!(counts["up_unacked"].as_u64().unwrap() >= 1, "{counts}");

    // The flight log: the failsafe alarm's raise, acknowledgement and clearing, and the
    // lost link's raise, as `alarm` events of the UAV's flight.
    let changes = eventually("the alarm events in the flight log", || async {
        let events = get(
            &s,
            &format!("/api/flights/{flight_id}/events"),
            Some(OPERATOR),
        )
        .await
        .json();
        let of = |alarm: &Value| -> Vec<String> {
            events
                .as_array()
                .unwrap()
                .iter()
                .filter(|e| e["kind"] == "alarm" && e["detail"]["alarm"]["id"] == alarm["id"])
                .map(|e| e["detail"]["change"].as_str().unwrap().to_owned())
                .collect()
        };
        let (failsafe, link) = (of(&up), of(&lost));
        (failsafe.ends_with(&["raised".into(), "acknowledged".into(), "cleared".into()])
            && link == ["raised"])
        .then_some(failsafe)
    })
    .await;
    assert!(!changes.is_empty());
    let missing = get(&s, "/api/flights/999999/events", Some(OPERATOR)).await;
    assert_eq!(missing.status, 404);
    s.stop().await;
}
