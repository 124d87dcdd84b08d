//! What a UAV flies is what the log, the export and the replay show: a UAV (stub
//! session) streams states over a real WebSocket; the operator stream, the stored
//! samples, the CSV export and the replay must all agree.

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

mod service_support;

use std::sync::Arc;

use cloudpilot::service::ServiceConfig;
use cloudpilot::store::Store;
use service_support::stub::StubFactory;
use service_support::*;

#[tokio::test]
async fn stored_flight_matches_what_was_flown_in_samples_export_and_replay() {
    let s = Server::start(
        ServiceConfig {
            web_dir: None,
            tick_period_secs: 0.02,
            ..ServiceConfig::default()
        },
        Arc::new(StubFactory),
    )
    .await;
    s.state
        .register_uav("a", "token-a-0123456789")
        .await
        .unwrap();
    let mut operator = ws_connect(&s.ws_url("/ws/operator"), Some(OPERATOR))
        .await
        .unwrap();
    let first = next_json(&mut operator).await;
    assert_eq!(first["type"], "fleet");
    assert_eq!(first["uavs"][0]["id"], "a");

    let put = http(
        s.addr,
        "PUT",
        "/api/uavs/a/trajectory",
        Some(OPERATOR),
        Some(r#"{"kind":"hover","x_m":1.5,"y_m":-0.5}"#),
    )
    .await;
    assert_eq!(put.status, 204);

    let mut uav = ws_connect(&s.ws_url("/ws/uav/a"), Some("token-a-0123456789"))
        .await
        .unwrap();
    // Fly through 5 states; wait for the operator stream to show each one.
    let mut streamed = Vec::new();
    for k in 0..5 {
        let state = [0.1 * k as f64, -0.2 * k as f64, 0.01, 0.02];
        send_text(
            &mut uav,
            &serde_json::json!({ "type": "state", "state": state }).to_string(),
        )
        .await;
        assert_eq!(next_json(&mut uav).await["type"], "ack");
        loop {
            let m = next_of_type(&mut operator, "sample").await;
            assert_eq!(m["uav_id"], "a");
            let got = [
                m["sample"]["x"].as_f64().unwrap(),
                m["sample"]["y"].as_f64().unwrap(),
            ];
            assert_eq!(
                [
                    m["sample"]["desired_x"].as_f64(),
                    m["sample"]["desired_y"].as_f64()
                ],
                [Some(1.5), Some(-0.5)]
            );
            streamed.push(m["sample"].clone());
            if got == [state[0], state[1]] {
                break;
            }
        }
    }
    s.state.log().flush().await.unwrap();

    let flights = http(s.addr, "GET", "/api/flights", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(flights.as_array().unwrap().len(), 1);
    let id = flights[0]["id"].as_i64().unwrap();
    assert_eq!(flights[0]["uav_id"], "a");
    assert_eq!(flights[0]["model"], "stub");

    let stored = http(
        s.addr,
        "GET",
        &format!("/api/flights/{id}/samples"),
        Some(OPERATOR),
        None,
    )
    .await
    .json();
    let stored = stored.as_array().unwrap().clone();
    // Everything streamed was stored, in the same order (more ticks may follow).
    assert!(stored.len() >= streamed.len());
    assert_eq!(&stored[..streamed.len()], &streamed[..]);
    let times: Vec<f64> = stored
        .iter()
        .map(|v| v["t_secs"].as_f64().unwrap())
        .collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));

    // A window holds exactly the samples inside it.
    let (from, to) = (times[1], times[3]);
    let window = http(
        s.addr,
        "GET",
        &format!("/api/flights/{id}/samples?from={from}&to={to}"),
        Some(OPERATOR),
        None,
    )
    .await
    .json();
    let inside: Vec<_> = stored
        .iter()
        .filter(|v| (from..=to).contains(&v["t_secs"].as_f64().unwrap()))
        .cloned()
        .collect();
    assert_eq!(window.as_array().unwrap(), &inside);

    let csv = http(
        s.addr,
        "GET",
        &format!("/api/flights/{id}/export.csv"),
        Some(OPERATOR),
        None,
    )
    .await;
    assert_eq!(csv.status, 200);
    assert!(
        csv.headers
            .to_ascii_lowercase()
            .contains("content-type: text/csv")
    );
    let mut lines = csv.body.lines();
    assert_eq!(lines.next(), Some("t,x,y,vx,vy,ux,uy"));
    for (line, v) in lines.zip(stored.iter()) {
        let row: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let want: Vec<f64> = ["t_secs", "x", "y", "vx", "vy", "ux", "uy"]
            .iter()
            .map(|k| v[k].as_f64().unwrap())
            .collect();
        assert_eq!(row, want);
    }

    // Stop the UAV's flying so the stored flight is fixed, then replay it.
    drop(uav);
    s.state.log().flush().await.unwrap();
    let stored = http(
        s.addr,
        "GET",
        &format!("/api/flights/{id}/samples"),
        Some(OPERATOR),
        None,
    )
    .await
    .json();
    let stored = stored.as_array().unwrap().clone();
    let mut replay = ws_connect(
        &s.ws_url(&format!("/ws/replay/{id}?speed=1000&token={OPERATOR}")),
        None,
    )
    .await
    .unwrap();
    let mut replayed = Vec::new();
    loop {
        let m = next_json(&mut replay).await;
        match m["type"].as_str() {
            Some("sample") => {
                assert_eq!(m["uav_id"], "a");
                replayed.push(m["sample"].clone());
            }
            Some("replay_end") => {
                assert_eq!(m["flight_id"], id);
                break;
            }
            Some("horizon") | Some("event") => {}
            other => panic!("unexpected replay message {other:?}"),
        }
    }
    // Samples logged after the flush above (the session ticks on) are not in
    // `stored`; compare the common prefix, which must be the whole of `stored`.
    assert!(replayed.len() >= stored.len());
    assert_eq!(&replayed[..stored.len()], &stored[..]);

    let bad_speed = ws_connect(
        &s.ws_url(&format!("/ws/replay/{id}?speed=0")),
        Some(OPERATOR),
    )
    .await;
    // A speed out of range is a bad query (400), like one that is not a number.
    assert_eq!(bad_speed.err(), Some(400));
    let missing = ws_connect(&s.ws_url("/ws/replay/9999"), Some(OPERATOR)).await;
    assert_eq!(missing.err(), Some(404));

    // Shutdown ends the flight; a restarted server lists it.
    let (_store, _dir, db_path) = s.stop().await;
    let reopened = Store::open(&db_path).await.unwrap();
    let flights = reopened.list_flights().await.unwrap();
    assert_eq!(flights.len(), 1);
    assert!(flights[0].ended_at_unix_ms.is_some());
    assert!(flights[0].sample_count as usize >= replayed.len());
}
