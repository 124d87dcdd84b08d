//! A session's fault never takes down another, and the operator sees faults: a
//! panicking session (in a message or a tick) is replaced and reported while another
//! UAV flies on; a locked database raises a log-writer fault; an idle session stops
//! ticking until its UAV returns. Stub sessions (these tests are about the service).

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use std::sync::Arc;
use std::time::Duration;

use cloudpilot::service::ServiceConfig;
use cloudpilot::store::WriterSettings;
use futures_util::StreamExt;
use service_support::stub::StubFactory;
use service_support::*;
use sqlx::Connection;

fn config() -> ServiceConfig {
    ServiceConfig::default()
}

const STATE: &str = r#"{"type":"state","state":[0.5,0.0,0.0,0.0]}"#;

async fn metrics(s: &Server) -> serde_json::Value {
    http(s.addr, "GET", "/api/metrics", Some(OPERATOR), None)
        .await
        .json()
}

/// Reads until the socket ends (Close, error or end of stream); the text frames read.
async fn read_to_end(ws: &mut Ws) -> Vec<String> {
    let mut texts = Vec::new();
    let ended = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            match ws.next().await {
                Some(Ok(tokio_tungstenite::tungstenite::Message::Text(t))) => {
                    texts.push(t.to_string())
                }
                Some(Ok(tokio_tungstenite::tungstenite::Message::Close(_)))
                | Some(Err(_))
                | None => return,
                Some(Ok(_)) => {}
            }
        }
    })
    .await;
    assert!(ended.is_ok(), "the socket stayed open: {texts:?}");
    texts
}

#[tokio::test]
async fn a_panicking_session_is_replaced_and_reported_while_another_flies_on() {
    let s = Server::start(config(), Arc::new(StubFactory)).await;
    s.state
        .register_uav("a", "token-a-0123456789")
        .await
        .unwrap();
    s.state
        .register_uav("b", "token-b-0123456789")
        .await
        .unwrap();
    let circle = r#"{"kind":"circle","center_x_m":0.0,"center_y_m":0.0,"radius_m":0.5,"period_secs":10.0,"phase_rad":0.0}"#;
    let put = http(
        s.addr,
        "PUT",
        "/api/uavs/a/trajectory",
        Some(OPERATOR),
        Some(circle),
    )
    .await;
    assert_eq!(put.status, 204);
    let mut operator = ws_connect(&s.ws_url("/ws/operator"), Some(OPERATOR))
        .await
        .unwrap();
    let mut a = ws_connect(&s.ws_url("/ws/uav/a"), Some("token-a-0123456789"))
        .await
        .unwrap();
    let mut b = ws_connect(&s.ws_url("/ws/uav/b"), Some("token-b-0123456789"))
        .await
        .unwrap();
    send_text(&mut a, STATE).await;
    assert_eq!(next_of_type(&mut a, "ack").await["seq"], 1);
    send_text(&mut b, STATE).await;
    assert_eq!(next_of_type(&mut b, "ack").await["seq"], 1);

    // A panic while handling a message: the UAV gets the protocol's error, then its
    // connection ends.
    send_text(&mut a, r#"{"type":"panic"}"#).await;
    let texts = read_to_end(&mut a).await;
    let last: serde_json::Value = serde_json::from_str(texts.last().unwrap()).unwrap();
    assert_eq!(last["type"], "error", "{texts:?}");
    assert_eq!(last["code"], "internal", "{texts:?}");

    // The other UAV's session never noticed.
    send_text(&mut b, STATE).await;
    assert_eq!(next_of_type(&mut b, "ack").await["seq"], 2);

    let fault = next_of_type(&mut operator, "fault").await;
    assert_eq!(fault["fault"]["kind"], "session_panicked", "{fault}");
    assert_eq!(fault["fault"]["uav_id"], "a", "{fault}");
    let m = metrics(&s).await;
    assert_eq!(m["faults"], 1, "{m}");
    assert_eq!(m["recent_faults"][0]["kind"], "session_panicked", "{m}");

    // The UAV reconnects to a fresh session that flies the same trajectory.
    let mut a = ws_connect(&s.ws_url("/ws/uav/a"), Some("token-a-0123456789"))
        .await
        .unwrap();
    send_text(&mut a, STATE).await;
    assert_eq!(next_of_type(&mut a, "ack").await["seq"], 1);
    let status = http(s.addr, "GET", "/api/uavs/a", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(
        status["session"]["trajectory"],
        serde_json::from_str::<serde_json::Value>(circle).unwrap()
    );

    // A panic inside a control tick (on the blocking pool) is contained the same way.
    send_text(&mut a, r#"{"type":"panic","in":"tick"}"#).await;
    let texts = read_to_end(&mut a).await;
    assert!(
        texts.iter().any(|t| t.contains(r#""code":"internal""#)),
        "{texts:?}"
    );
    send_text(&mut b, STATE).await;
    assert_eq!(next_of_type(&mut b, "ack").await["seq"], 3);
    let m = metrics(&s).await;
    assert_eq!(m["faults"], 2, "{m}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_locked_database_raises_a_log_writer_fault_on_the_operator_stream() {
    let dir = tempfile::tempdir().unwrap();
    let db_path = dir.path().join("flights.db");
    let s = Server::start_custom(
        dir,
        db_path,
        config(),
        Arc::new(StubFactory),
        Arc::new(cloudpilot::viz::NoViz),
        // No retry: a batch the lock refuses (after SQLite's busy timeout) fails.
        WriterSettings {
            retry_secs: 0.0,
            ..WriterSettings::default()
        },
    )
    .await;
    s.state
        .register_uav("a", "token-a-0123456789")
        .await
        .unwrap();
    let mut operator = ws_connect(&s.ws_url("/ws/operator"), Some(OPERATOR))
        .await
        .unwrap();
    let mut a = ws_connect(&s.ws_url("/ws/uav/a"), Some("token-a-0123456789"))
        .await
        .unwrap();
    send_text(&mut a, STATE).await;
    next_of_type(&mut a, "ack").await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    s.state.log().flush().await.unwrap();
    assert_eq!(metrics(&s).await["faults"], 0);

    let url = format!("sqlite://{}", s.db_path.display());
    let mut other = sqlx::SqliteConnection::connect(&url).await.unwrap();
    sqlx::query("BEGIN EXCLUSIVE")
        .execute(&mut other)
        .await
        .unwrap();
    let fault = tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            let msg = next_json(&mut operator).await;
            if msg["type"] == "fault" {
                return msg;
            }
        }
    })
    .await
    .expect("no fault within 20 s");
    assert_eq!(fault["fault"]["kind"], "log_write_failed", "{fault}");
    let detail = fault["fault"]["detail"].as_str().unwrap();
    assert!(detail.contains("locked"), "{detail}");
    sqlx::query("COMMIT").execute(&mut other).await.unwrap();
    other.close().await.unwrap();
    let m = metrics(&s).await;
    assert!(m["log_failed"].as_u64().unwrap() > 0, "{m}");
    assert_eq!(m["recent_faults"][0]["kind"], "log_write_failed", "{m}");
    // The writer works again once the lock is gone.
    let written = m["log_written"].as_u64().unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    s.state.log().flush().await.unwrap();
    assert!(metrics(&s).await["log_written"].as_u64().unwrap() > written);
    s.stop().await;
}

#[tokio::test]
async fn an_idle_session_stops_ticking_until_its_uav_returns() {
    let s = Server::start(
        ServiceConfig {
            idle_after_secs: 1.0,
            ..config()
        },
        Arc::new(StubFactory),
    )
    .await;
    s.state
        .register_uav("a", "token-a-0123456789")
        .await
        .unwrap();
    let ticks = |m: serde_json::Value| m["ticks"].as_u64().unwrap();
    // Before the first connection nothing ticks.
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(ticks(metrics(&s).await), 0);

    let mut a = ws_connect(&s.ws_url("/ws/uav/a"), Some("token-a-0123456789"))
        .await
        .unwrap();
    send_text(&mut a, STATE).await;
    next_of_type(&mut a, "ack").await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    a.close(None).await.unwrap();
    drop(a);
    // Ticks go on for the idle window, then stop.
    tokio::time::sleep(Duration::from_millis(2000)).await;
    let stopped = ticks(metrics(&s).await);
    assert!(stopped > 10, "{stopped} ticks");
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(ticks(metrics(&s).await), stopped);

    // The UAV returns: the tick resumes.
    let mut a = ws_connect(&s.ws_url("/ws/uav/a"), Some("token-a-0123456789"))
        .await
        .unwrap();
    send_text(&mut a, STATE).await;
    next_of_type(&mut a, "ack").await;
    tokio::time::sleep(Duration::from_millis(1000)).await;
    assert!(ticks(metrics(&s).await) > stopped + 5);
    s.stop().await;
}
