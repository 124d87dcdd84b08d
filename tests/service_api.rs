//! REST, auth and the UAV socket's error handling, against a real server on
//! 127.0.0.1:0 (stub control sessions: these tests are about the service).

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

mod service_support;

use std::sync::Arc;

use cloudpilot::service::ServiceConfig;
use cloudpilot::trajectory::TrajectoryLimits;
use futures_util::{SinkExt, StreamExt};
use service_support::stub::StubFactory;
use service_support::*;
use tokio_tungstenite::tungstenite::Message;

async fn server_with(config: ServiceConfig) -> Server {
    let s = Server::start(config, Arc::new(StubFactory)).await;
    s.state
        .register_uav("a", "token-a-0123456789")
        .await
        .unwrap();
    s.state
        .register_uav("b", "token-b-0123456789")
        .await
        .unwrap();
    s
}

async fn server() -> Server {
    server_with(ServiceConfig::default()).await
}

#[tokio::test]
async fn rest_refuses_missing_bad_and_uav_tokens() {
    let s = server().await;
    let none = http(s.addr, "GET", "/api/uavs", None, None).await;
    assert_eq!(none.status, 401);
    assert_eq!(none.json()["error"], "unauthorized");
    assert!(none.json()["message"].as_str().unwrap().contains("Bearer"));

    let bad = http(s.addr, "GET", "/api/uavs", Some("nope"), None).await;
    assert_eq!(bad.status, 401);
    assert_eq!(bad.json()["message"], "invalid token");

    let uav = http(
        s.addr,
        "GET",
        "/api/flights",
        Some("token-a-0123456789"),
        None,
    )
    .await;
    assert_eq!(uav.status, 403);
    assert_eq!(uav.json()["error"], "forbidden");

    // `?token=` is for browser WebSockets only, not for plain REST calls.
    let query = http(
        s.addr,
        "GET",
        &format!("/api/uavs?token={OPERATOR}"),
        None,
        None,
    )
    .await;
    assert_eq!(query.status, 401);

    let ok = http(s.addr, "GET", "/api/uavs", Some(OPERATOR), None).await;
    assert_eq!(ok.status, 200);
    let ids: Vec<String> = ok
        .json()
        .as_array()
        .unwrap()
        .iter()
        .map(|u| u["id"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(ids, ["a", "b"]);
    s.stop().await;
}

#[tokio::test]
async fn uav_socket_accepts_only_that_uavs_token() {
    let s = server().await;
    let url = s.ws_url("/ws/uav/a");
    assert_eq!(ws_connect(&url, None).await.err(), Some(401));
    assert_eq!(ws_connect(&url, Some("garbage")).await.err(), Some(401));
    assert_eq!(
        ws_connect(&url, Some("token-b-0123456789")).await.err(),
        Some(403)
    );
    assert_eq!(ws_connect(&url, Some(OPERATOR)).await.err(), Some(403));
    // An unregistered id with a real UAV's token: that UAV may not act as it.
    assert_eq!(
        ws_connect(&s.ws_url("/ws/uav/zz"), Some("token-a-0123456789"))
            .await
            .err(),
        Some(403)
    );
    let mut ws = ws_connect(&url, Some("token-a-0123456789")).await.unwrap();
    send_text(&mut ws, r#"{"type":"state","state":[0,0,0,0]}"#).await;
    assert_eq!(next_json(&mut ws).await["type"], "ack");
    // Browsers pass the token in the query.
    let by_query = ws_connect(&s.ws_url("/ws/uav/b?token=token-b-0123456789"), None).await;
    assert!(by_query.is_ok());
    assert_eq!(
        ws_connect(&s.ws_url("/ws/operator"), None).await.err(),
        Some(401)
    );
    assert_eq!(
        ws_connect(&s.ws_url("/ws/operator"), Some("token-a-0123456789"))
            .await
            .err(),
        Some(403)
    );
    assert!(
        ws_connect(&s.ws_url(&format!("/ws/operator?token={OPERATOR}")), None)
            .await
            .is_ok()
    );
    s.stop().await;
}

#[tokio::test]
async fn trajectories_are_validated_with_the_reason() {
    let s = server_with(ServiceConfig {
        web_dir: None,
        limits: TrajectoryLimits {
            geofence_half_width_m: 2.0,
            max_speed_mps: 0.6,
        },
        ..ServiceConfig::default()
    })
    .await;
    let put = |body: &'static str| {
        let addr = s.addr;
        async move {
            http(
                addr,
                "PUT",
                "/api/uavs/a/trajectory",
                Some(OPERATOR),
                Some(body),
            )
            .await
        }
    };
    let fast =
        put(r#"{"kind":"circle","center_x_m":0,"center_y_m":0,"radius_m":1.5,"period_secs":5}"#)
            .await;
    assert_eq!(fast.status, 422);
    assert_eq!(fast.json()["error"], "unprocessable");
    assert!(
        fast.json()["message"]
            .as_str()
            .unwrap()
            .contains("above the limit of 0.6 m/s"),
        "{}",
        fast.body
    );

    // Inside the default 5 m fence, outside this server's configured 2 m one.
    let outside =
        put(r#"{"kind":"circle","center_x_m":1.8,"center_y_m":0,"radius_m":0.5,"period_secs":10}"#)
            .await;
    assert_eq!(outside.status, 422);
    assert!(
        outside.json()["message"]
            .as_str()
            .unwrap()
            .contains("geofence (|x|, |y| ≤ 2 m)"),
        "{}",
        outside.body
    );

    let bad_period = put(
        r#"{"kind":"lemniscate","center_x_m":0,"center_y_m":0,"half_width_m":0.5,"period_secs":0}"#,
    )
    .await;
    assert_eq!(bad_period.status, 422);
    assert!(
        bad_period.json()["message"]
            .as_str()
            .unwrap()
            .contains("period_secs")
    );

    // JSON has no NaN: a non-number where a number belongs is refused as data.
    let nan = put(r#"{"kind":"hover","x_m":"NaN","y_m":0}"#).await;
    assert_eq!(nan.status, 422);
    let not_json = put("{kind: hover").await;
    assert_eq!(not_json.status, 400);
    assert_eq!(not_json.json()["error"], "bad_request");

    let ok =
        put(r#"{"kind":"circle","center_x_m":0.5,"center_y_m":0,"radius_m":0.5,"period_secs":10}"#)
            .await;
    assert_eq!(ok.status, 204, "{}", ok.body);
    let a = http(s.addr, "GET", "/api/uavs/a", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(a["session"]["trajectory"]["kind"], "circle");
    assert_eq!(a["session"]["trajectory"]["center_x_m"], 0.5);

    let missing = http(
        s.addr,
        "PUT",
        "/api/uavs/nobody/trajectory",
        Some(OPERATOR),
        Some(r#"{"kind":"hover","x_m":0,"y_m":0}"#),
    )
    .await;
    assert_eq!(missing.status, 404);
    s.stop().await;
}

#[tokio::test]
async fn commands_reach_the_session() {
    let s = server().await;
    let post = |body: &'static str| {
        let addr = s.addr;
        async move {
            http(
                addr,
                "POST",
                "/api/uavs/b/command",
                Some(OPERATOR),
                Some(body),
            )
            .await
        }
    };
    assert_eq!(
        post(r#"{"command":"gp_learning","enabled":true}"#)
            .await
            .status,
        204
    );
    assert_eq!(
        post(r#"{"command":"compensation","mode":"none"}"#)
            .await
            .status,
        204
    );
    let b = http(s.addr, "GET", "/api/uavs/b", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(b["session"]["gp_learning"], true);
    assert_eq!(b["session"]["compensation"], "none");
    let unknown = post(r#"{"command":"barrel_roll"}"#).await;
    assert_eq!(unknown.status, 422);
    assert!(
        unknown.json()["message"]
            .as_str()
            .unwrap()
            .contains("barrel_roll")
    );
    s.stop().await;
}

#[tokio::test]
async fn registering_a_uav_returns_a_working_token() {
    let s = server().await;
    let reg = http(
        s.addr,
        "POST",
        "/api/uavs",
        Some(OPERATOR),
        Some(r#"{"id":"c"}"#),
    )
    .await;
    assert_eq!(reg.status, 201);
    let token = reg.json()["token"].as_str().unwrap().to_owned();
    assert_eq!(token.len(), 48);
    assert!(
        ws_connect(&s.ws_url("/ws/uav/c"), Some(&token))
            .await
            .is_ok()
    );
    assert_eq!(
        ws_connect(&s.ws_url("/ws/uav/a"), Some(&token)).await.err(),
        Some(403)
    );
    let bad = http(
        s.addr,
        "POST",
        "/api/uavs",
        Some(OPERATOR),
        Some(r#"{"id":"a/b"}"#),
    )
    .await;
    assert_eq!(bad.status, 400);
    s.stop().await;
}

#[tokio::test]
async fn openapi_document_and_static_files_are_served() {
    let web = tempfile::tempdir().unwrap();
    std::fs::write(web.path().join("index.html"), "<h1>dashboard</h1>").unwrap();
    let s = server_with(ServiceConfig {
        web_dir: Some(web.path().to_owned()),
        ..ServiceConfig::default()
    })
    .await;
    let doc = http(s.addr, "GET", "/api/openapi.json", None, None).await;
    assert_eq!(doc.status, 200);
    let doc = doc.json();
    for path in [
        "/api/uavs",
        "/api/uavs/{id}/trajectory",
        "/api/uavs/{id}/command",
        "/api/flights/{id}/samples",
        "/api/flights/{id}/export.csv",
    ] {
        assert!(doc["paths"][path].is_object(), "missing {path}");
    }
    assert!(doc["components"]["schemas"]["UavStatus"].is_object());
    let index = http(s.addr, "GET", "/", None, None).await;
    assert_eq!(index.status, 200);
    assert_eq!(index.body, "<h1>dashboard</h1>");
    let api_404 = http(s.addr, "GET", "/api/nothing", Some(OPERATOR), None).await;
    assert_eq!(api_404.status, 404);
    assert_eq!(api_404.json()["error"], "not_found");
    s.stop().await;
}

#[tokio::test]
async fn bad_uav_messages_get_an_error_and_the_session_survives() {
    let s = server_with(ServiceConfig {
        web_dir: None,
        max_message_bytes: 1024,
        max_frame_bytes: 8192,
        ..ServiceConfig::default()
    })
    .await;
    let url = s.ws_url("/ws/uav/a");
    let mut ws = ws_connect(&url, Some("token-a-0123456789")).await.unwrap();

    send_text(&mut ws, "this is not json").await;
    let e = next_json(&mut ws).await;
    assert_eq!(
        (e["type"].as_str(), e["code"].as_str()),
        (Some("error"), Some("malformed"))
    );

    // NaN is not JSON; an overflowing literal is not a finite number.
    send_text(&mut ws, r#"{"type":"state","state":[NaN,0,0,0]}"#).await;
    assert_eq!(next_json(&mut ws).await["code"], "malformed");
    send_text(&mut ws, r#"{"type":"state","state":[1e999,0,0,0]}"#).await;
    assert_eq!(next_json(&mut ws).await["type"], "error");

    let big = format!(r#"{{"type":"state","pad":"{}"}}"#, "x".repeat(2000));
    send_text(&mut ws, &big).await;
    let e = next_json(&mut ws).await;
    assert_eq!(e["code"], "too_large");
    assert!(
        e["message"]
            .as_str()
            .unwrap()
            .contains("limit of 1024 bytes")
    );

    ws.send(Message::Binary(vec![1u8, 2, 3].into()))
        .await
        .unwrap();
    assert_eq!(next_json(&mut ws).await["code"], "binary_frame");

    // Same connection, still served.
    send_text(&mut ws, r#"{"type":"state","state":[1,2,0,0]}"#).await;
    let ack = next_json(&mut ws).await;
    assert_eq!(
        (ack["type"].as_str(), ack["seq"].as_i64()),
        (Some("ack"), Some(1))
    );

    // Past the transport limit the connection is closed, but the session is not:
    // a reconnect continues it (the ack count goes on from 1).
    let huge = format!(r#"{{"pad":"{}"}}"#, "x".repeat(20_000));
    let _ = ws.send(Message::Text(huge.into())).await;
    loop {
        match ws.next().await {
            None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
            Some(Ok(_)) => {}
        }
    }
    let mut ws = ws_connect(&url, Some("token-a-0123456789")).await.unwrap();
    send_text(&mut ws, r#"{"type":"state","state":[1,2,0,0]}"#).await;
    assert_eq!(next_json(&mut ws).await["seq"], 2);
    let a = http(s.addr, "GET", "/api/uavs/a", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(
        a["session"]["state"],
        serde_json::json!([1.0, 2.0, 0.0, 0.0])
    );
    s.stop().await;
}
