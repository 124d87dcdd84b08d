//! The limits at the service's edge, over real sockets on loopback: each holds, and a
//! legitimate UAV or operator inside it is unaffected. A second client address is
//! 127.0.0.2 (Linux routes all of 127/8 to loopback). On the old server none of these
//! limits existed: every connection was accepted, a silent connection stayed open for
//! ever, and wrong tokens were answered 401 without end.

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

mod service_support;

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::time::Duration;

use cloudpilot::service::ServiceConfig;
use cloudpilot::service::limits::EdgeLimits;
use futures_util::{SinkExt, StreamExt};
use service_support::stub::StubFactory;
use service_support::*;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpSocket, TcpStream};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

const TOKEN_A: &str = "token-a-0123456789";
const OTHER_IP: [u8; 4] = [127, 0, 0, 2];
/// A liveness guard: a test that waits longer has failed (not a timing assertion).
const GUARD: Duration = Duration::from_secs(10);

async fn server(edge: EdgeLimits) -> Server {
    let s = Server::start(
        ServiceConfig {
            web_dir: None,
            edge,
            ..ServiceConfig::default()
        },
        Arc::new(StubFactory),
    )
    .await;
    s.state.register_uav("a", TOKEN_A).await.unwrap();
    s
}

async fn connect_from(ip: [u8; 4], addr: SocketAddr) -> TcpStream {
    let socket = TcpSocket::new_v4().unwrap();
    socket.bind(SocketAddr::new(IpAddr::from(ip), 0)).unwrap();
    socket.connect(addr).await.unwrap()
}

/// One request on an open stream, read to the end: (status, head, body).
async fn request_on(mut stream: TcpStream, path: &str, token: Option<&str>) -> Answer {
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    let req = format!("GET {path} HTTP/1.1\r\nHost: x\r\n{auth}Connection: close\r\n\r\n");
    let _ = stream.write_all(req.as_bytes()).await;
    let mut out = Vec::new();
    tokio::time::timeout(GUARD, stream.read_to_end(&mut out))
        .await
        .expect("no answer")
        .unwrap();
    let text = String::from_utf8_lossy(&out).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap();
    Answer {
        status: head.split(' ').nth(1).unwrap().parse().unwrap(),
        headers: head.to_owned(),
        body: body.to_owned(),
    }
}

async fn get_from(ip: [u8; 4], addr: SocketAddr, path: &str, token: Option<&str>) -> Answer {
    request_on(connect_from(ip, addr).await, path, token).await
}

async fn ws_from(ip: [u8; 4], url: &str, token: &str) -> Result<Ws, u16> {
    let addr: SocketAddr = url
        .trim_start_matches("ws://")
        .split('/')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let stream = connect_from(ip, addr).await;
    let mut req = url.into_client_request().unwrap();
    req.headers_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    match tokio_tungstenite::client_async(req, tokio_tungstenite::MaybeTlsStream::Plain(stream))
        .await
    {
        Ok((ws, _)) => Ok(ws),
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => Err(resp.status().as_u16()),
        Err(e) => panic!("websocket connect failed: {e}"),
    }
}

/// The close frame's code, skipping other frames.
async fn close_code(ws: &mut Ws) -> Option<u16> {
    loop {
        let frame = tokio::time::timeout(GUARD, ws.next())
            .await
            .expect("the server kept the socket open");
        match frame {
            Some(Ok(Message::Close(c))) => return c.map(|c| c.code.into()),
            None | Some(Err(_)) => return None,
            Some(Ok(_)) => {}
        }
    }
}

#[tokio::test]
async fn connection_caps_hold_per_address_and_in_total() {
    let s = server(EdgeLimits {
        max_connections: 4,
        max_connections_per_ip: 2,
        ..EdgeLimits::default()
    })
    .await;
    let held = [
        connect_from([127, 0, 0, 1], s.addr).await,
        connect_from([127, 0, 0, 1], s.addr).await,
    ];
    // A third from the same address: 503 with the JSON error, then closed.
    let third = get_from([127, 0, 0, 1], s.addr, "/api/uavs", Some(OPERATOR)).await;
    assert_eq!(third.status, 503, "{third:?}");
    assert_eq!(third.json()["error"], "unavailable");
    assert!(
        third
            .headers
            .to_ascii_lowercase()
            .contains("retry-after: 1")
    );
    // Another address is unaffected.
    let other = get_from(OTHER_IP, s.addr, "/api/uavs", Some(OPERATOR)).await;
    assert_eq!(other.status, 200, "{other:?}");
    // Fill the total: 2 held + 2 more from the other address; the next is refused.
    let more = [
        connect_from(OTHER_IP, s.addr).await,
        connect_from(OTHER_IP, s.addr).await,
    ];
    let over = get_from([127, 0, 0, 3], s.addr, "/api/uavs", Some(OPERATOR)).await;
    assert_eq!(over.status, 503);
    assert!(
        over.json()["message"]
            .as_str()
            .unwrap()
            .contains("maximum of 4")
    );
    // Closed connections give their places back.
    drop(held);
    drop(more);
    let mut status = 0;
    for _ in 0..100 {
        status = get_from([127, 0, 0, 1], s.addr, "/api/uavs", Some(OPERATOR))
            .await
            .status;
        if status == 200 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(status, 200);
    s.stop().await;
}

#[tokio::test]
async fn a_connection_that_sends_no_headers_is_closed() {
    let s = server(EdgeLimits {
        header_timeout: Duration::from_millis(300),
        ..EdgeLimits::default()
    })
    .await;
    // Half a request head, then silence (slowloris): the server closes the connection.
    let mut slow = TcpStream::connect(s.addr).await.unwrap();
    slow.write_all(b"GET /api/uavs HTTP/1.1\r\nHost: x\r\n")
        .await
        .unwrap();
    let mut out = Vec::new();
    let read = tokio::time::timeout(GUARD, slow.read_to_end(&mut out)).await;
    assert!(
        read.is_ok(),
        "the server kept a header-less connection open"
    );
    // Nothing at all, too.
    let mut silent = TcpStream::connect(s.addr).await.unwrap();
    let read = tokio::time::timeout(GUARD, silent.read_to_end(&mut out)).await;
    assert!(read.is_ok(), "the server kept a silent connection open");
    // A client that sends its request promptly is served.
    let ok = get_from([127, 0, 0, 1], s.addr, "/api/uavs", Some(OPERATOR)).await;
    assert_eq!(ok.status, 200);
    s.stop().await;
}

#[tokio::test]
async fn a_uav_socket_without_hello_is_closed_and_one_with_hello_stays() {
    let s = server(EdgeLimits {
        hello_timeout: Duration::from_millis(300),
        uav_idle_timeout: Duration::from_secs(30),
        ..EdgeLimits::default()
    })
    .await;
    let url = s.ws_url("/ws/uav/a");
    let mut mute = ws_connect(&url, Some(TOKEN_A)).await.unwrap();
    assert_eq!(close_code(&mut mute).await, Some(1008));

    let mut uav = ws_connect(&url, Some(TOKEN_A)).await.unwrap();
    send_text(
        &mut uav,
        r#"{"type":"hello","uav_id":"a","protocol_version":1}"#,
    )
    .await;
    // Past the hello timeout the socket still carries messages.
    tokio::time::sleep(Duration::from_millis(600)).await;
    send_text(&mut uav, r#"{"type":"state","state":[1,2,0,0]}"#).await;
    assert_eq!(next_of_type(&mut uav, "ack").await["seq"], 1);
    s.stop().await;
}

#[tokio::test]
async fn an_idle_uav_socket_is_closed_and_the_session_survives() {
    let s = server(EdgeLimits {
        uav_idle_timeout: Duration::from_millis(400),
        ..EdgeLimits::default()
    })
    .await;
    let url = s.ws_url("/ws/uav/a");
    // A UAV that keeps sending (every 100 ms, for 4 idle timeouts) is never closed.
    let mut uav = ws_connect(&url, Some(TOKEN_A)).await.unwrap();
    send_text(&mut uav, r#"{"type":"hello"}"#).await;
    for n in 1..=16 {
        send_text(&mut uav, r#"{"type":"state","state":[1,2,0,0]}"#).await;
        assert_eq!(next_of_type(&mut uav, "ack").await["seq"], n);
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // Then silence: closed with 1000 and a reason.
    assert_eq!(close_code(&mut uav).await, Some(1000));
    // The session is the same one: a reconnect continues its ack count.
    let mut again = ws_connect(&url, Some(TOKEN_A)).await.unwrap();
    send_text(&mut again, r#"{"type":"state","state":[1,2,0,0]}"#).await;
    assert_eq!(next_of_type(&mut again, "ack").await["seq"], 17);
    s.stop().await;
}

#[tokio::test]
async fn sockets_per_uav_are_capped() {
    let s = server(EdgeLimits {
        max_sockets_per_uav: 1,
        ..EdgeLimits::default()
    })
    .await;
    s.state
        .register_uav("b", "token-b-0123456789")
        .await
        .unwrap();
    let url = s.ws_url("/ws/uav/a");
    let mut first = ws_connect(&url, Some(TOKEN_A)).await.unwrap();
    assert_eq!(ws_connect(&url, Some(TOKEN_A)).await.err(), Some(429));
    // Another UAV is unaffected.
    assert!(
        ws_connect(&s.ws_url("/ws/uav/b"), Some("token-b-0123456789"))
            .await
            .is_ok()
    );
    // Once the first closes, the UAV connects again.
    first.close(None).await.unwrap();
    let mut again = Err(0);
    for _ in 0..100 {
        again = ws_connect(&url, Some(TOKEN_A)).await;
        if again.is_ok() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut again = again.unwrap();
    send_text(&mut again, r#"{"type":"state","state":[1,2,0,0]}"#).await;
    assert_eq!(next_of_type(&mut again, "ack").await["type"], "ack");
    s.stop().await;
}

#[tokio::test]
async fn wrong_tokens_lock_out_their_address_only() {
    let s = server(EdgeLimits {
        auth_failures: 5,
        auth_lockout: Duration::from_secs(60),
        ..EdgeLimits::default()
    })
    .await;
    let here = [127, 0, 0, 1];
    // Wrong tokens on REST and on the UAV socket both count.
    for n in 0..4 {
        let a = get_from(here, s.addr, "/api/uavs", Some(&format!("wrong-{n}"))).await;
        assert_eq!(a.status, 401);
    }
    assert_eq!(
        ws_from(here, &s.ws_url("/ws/uav/a"), "wrong-ws-token")
            .await
            .err(),
        Some(401)
    );
    // Locked out: 429 with Retry-After, even with the right token.
    let locked = get_from(here, s.addr, "/api/uavs", Some(OPERATOR)).await;
    assert_eq!(locked.status, 429, "{locked:?}");
    assert_eq!(locked.json()["error"], "too_many_requests");
    let retry: u64 = locked
        .headers
        .lines()
        .find_map(|l| {
            l.to_ascii_lowercase()
                .strip_prefix("retry-after: ")
                .map(str::to_owned)
        })
        .expect("no Retry-After")
        .trim()
        .parse()
        .unwrap();
    assert!((1..=60).contains(&retry), "{retry}");
    assert_eq!(
        ws_from(here, &s.ws_url("/ws/uav/a"), TOKEN_A).await.err(),
        Some(429)
    );
    // The operator and the UAV from another address are unaffected.
    let other = get_from(OTHER_IP, s.addr, "/api/uavs", Some(OPERATOR)).await;
    assert_eq!(other.status, 200);
    let mut uav = ws_from(OTHER_IP, &s.ws_url("/ws/uav/a"), TOKEN_A)
        .await
        .unwrap();
    send_text(&mut uav, r#"{"type":"state","state":[1,2,0,0]}"#).await;
    assert_eq!(next_of_type(&mut uav, "ack").await["seq"], 1);
    // Requests without a token are not failures of a guess: they do not lock out.
    for _ in 0..10 {
        let a = get_from([127, 0, 0, 4], s.addr, "/api/uavs", None).await;
        assert_eq!(a.status, 401);
    }
    let fine = get_from([127, 0, 0, 4], s.addr, "/api/uavs", Some(OPERATOR)).await;
    assert_eq!(fine.status, 200);
    uav.close(None).await.unwrap();
    s.stop().await;
}

#[tokio::test]
async fn frames_over_the_inbound_budget_are_dropped_counted_reported_and_abuse_is_closed() {
    let s = server(EdgeLimits {
        uav_inbound_rate_hz: 50.0,
        uav_inbound_burst: 20,
        uav_inbound_abuse_drops: 100,
        // Wide, so however slowly this machine sends, the drops fall in one window.
        uav_inbound_abuse_window: Duration::from_secs(600),
        ..EdgeLimits::default()
    })
    .await;
    let url = s.ws_url("/ws/uav/a");
    let mut uav = ws_connect(&url, Some(TOKEN_A)).await.unwrap();
    send_text(&mut uav, r#"{"type":"hello"}"#).await;
    // A flood: far more frames than 20 + 50/s admit, as fast as they go out.
    let state = r#"{"type":"state","state":[1,2,0,0]}"#;
    let flood_started = std::time::Instant::now();
    for _ in 0..3000 {
        if uav.send(Message::Text(state.into())).await.is_err() {
            break;
        }
    }
    // The 101st dropped frame closes the socket (admitted frames were handed to the
    // session; their answers may be cut off by the close).
    let close = loop {
        let frame = tokio::time::timeout(GUARD, uav.next())
            .await
            .expect("the server kept the flooding socket open");
        match frame {
            Some(Ok(Message::Close(c))) => break c.unwrap(),
            Some(Ok(_)) => {}
            None | Some(Err(_)) => panic!("closed without a close frame"),
        }
    };
    assert_eq!(u16::from(close.code), 1008);
    assert!(close.reason.contains("budget"), "{}", close.reason);

    let m = http(s.addr, "GET", "/api/metrics", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(m["inbound_dropped"], 101, "{m}");
    // The session logged the drops as events, at most one a second plus the closing
    // one, adding up to every dropped frame.
    s.state.log().flush().await.unwrap();
    let flight_id = s
        .state
        .fleet_status()
        .into_iter()
        .find(|u| u.id == "a")
        .and_then(|u| u.flight_id)
        .unwrap();
    let events: Vec<_> = s
        .state
        .store()
        .events(flight_id)
        .await
        .unwrap()
        .into_iter()
        .filter(|e| e.kind == "inbound_dropped")
        .collect();
    let total: u64 = events
        .iter()
        .map(|e| e.detail["dropped"].as_u64().unwrap())
        .sum();
    assert_eq!(total, 101, "{events:?}");
    assert_eq!(events.last().unwrap().detail["closed"], true);
    let bound = 2 + flood_started.elapsed().as_secs() as usize;
    assert!(events.len() <= bound, "{events:?}");

    // For the window after the close, the UAV's new sockets are refused (429 with
    // Retry-After), before any work for its session.
    assert_eq!(ws_connect(&url, Some(TOKEN_A)).await.err(), Some(429));
    let m = http(s.addr, "GET", "/api/metrics", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(m["inbound_dropped"], 101, "{m}");
    s.stop().await;
}

#[tokio::test]
async fn a_uav_at_100_hz_is_never_dropped_by_the_default_budget() {
    let s = server(EdgeLimits::default()).await;
    let url = s.ws_url("/ws/uav/a");
    let mut uav = ws_connect(&url, Some(TOKEN_A)).await.unwrap();
    send_text(&mut uav, r#"{"type":"hello"}"#).await;
    // 3 s of 100 Hz telemetry (a slow machine sends them later, in bunches: the burst
    // takes those).
    let mut every = tokio::time::interval(Duration::from_millis(10));
    for _ in 0..300 {
        every.tick().await;
        send_text(&mut uav, r#"{"type":"state","state":[1,2,0,0]}"#).await;
    }
    let mut last = 0;
    while last < 300 {
        last = next_of_type(&mut uav, "ack").await["seq"].as_u64().unwrap();
    }
    let m = http(s.addr, "GET", "/api/metrics", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(m["inbound_dropped"], 0, "{m}");
    s.stop().await;
}
