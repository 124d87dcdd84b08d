//! The service's edge against a real server on 127.0.0.1:0: token and id hygiene,
//! JSON answers to every refused request, what of `web/` is served, and the replay
//! speed's bounds. Each test's doc says which old behaviour it catches.

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

mod service_support;

use std::sync::Arc;

use cloudpilot::service::ServiceConfig;
use cloudpilot::service::limits::EdgeLimits;
use service_support::stub::StubFactory;
use service_support::*;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

const TOKEN_A: &str = "token-a-0123456789";

async fn server_with(config: ServiceConfig) -> Server {
    let s = Server::start(config, Arc::new(StubFactory)).await;
    s.state.register_uav("a", TOKEN_A).await.unwrap();
    s
}

async fn server() -> Server {
    server_with(ServiceConfig::default()).await
}

/// A raw HTTP/1.1 request (`Connection: close`) with these extra header lines.
async fn raw(addr: std::net::SocketAddr, head: &str, body: &[u8]) -> Answer {
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!("{head}Host: {addr}\r\nConnection: close\r\n\r\n");
    stream.write_all(req.as_bytes()).await.unwrap();
    // The server may answer (413) before it read the whole body.
    let _ = stream.write_all(body).await;
    let mut out = Vec::new();
    let _ = stream.read_to_end(&mut out).await;
    let text = String::from_utf8_lossy(&out).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    Answer {
        status: head.split(' ').nth(1).unwrap().parse().unwrap(),
        headers: head.to_owned(),
        body: body.to_owned(),
    }
}

fn assert_json_error(a: &Answer, status: u16, code: &str) {
    assert_eq!(a.status, status, "{a:?}");
    assert!(
        a.headers
            .to_ascii_lowercase()
            .contains("content-type: application/json"),
        "{a:?}"
    );
    assert_eq!(a.json()["error"], code, "{a:?}");
}

/// Old code: another UAV's token, a 1-character or a space-holding token were all
/// accepted (201), and `identify` let the first match win.
#[tokio::test]
async fn registration_refuses_reused_short_and_unprintable_tokens() {
    let s = server().await;
    let register = |body: String| {
        let addr = s.addr;
        async move { http(addr, "POST", "/api/uavs", Some(OPERATOR), Some(&body)).await }
    };
    // (The operator's own token is refused too: `auth`'s unit tests; this server's
    // operator token is shorter than a UAV token may be.)
    let duplicate = register(format!(r#"{{"id":"c","token":"{TOKEN_A}"}}"#)).await;
    assert_json_error(&duplicate, 409, "conflict");
    assert!(
        duplicate.json()["message"]
            .as_str()
            .unwrap()
            .contains("unique")
    );
    for bad in ["x", "has a space 0123456789", "tab\\tin-the-token-0123"] {
        let a = register(format!(r#"{{"id":"c","token":"{bad}"}}"#)).await;
        assert_json_error(&a, 400, "bad_request");
    }
    // None of them registered `c`; `a` still connects with its own token.
    let c = http(s.addr, "GET", "/api/uavs/c", Some(OPERATOR), None).await;
    assert_eq!(c.status, 404);
    assert!(
        ws_connect(&s.ws_url("/ws/uav/a"), Some(TOKEN_A))
            .await
            .is_ok()
    );
    let ok = register(r#"{"id":"c","token":"token-c-0123456789"}"#.into()).await;
    assert_eq!(ok.status, 201, "{ok:?}");
    s.stop().await;
}

/// Old code: `.`, `..`, `-` and `a.b` were ids (201).
#[tokio::test]
async fn uav_ids_follow_the_documented_pattern() {
    let s = server().await;
    for (n, id) in [".", "..", "-", "a.b", "-a", "_a", "a b", &"x".repeat(65)]
        .iter()
        .enumerate()
    {
        let body = format!(r#"{{"id":"{id}","token":"token-{n}-0123456789"}}"#);
        let a = http(s.addr, "POST", "/api/uavs", Some(OPERATOR), Some(&body)).await;
        assert_json_error(&a, 400, "bad_request");
    }
    for (n, id) in ["uav-1", "A_2", "9", &"y".repeat(64)].iter().enumerate() {
        let body = format!(r#"{{"id":"{id}","token":"token-ok{n}-0123456789"}}"#);
        let a = http(s.addr, "POST", "/api/uavs", Some(OPERATOR), Some(&body)).await;
        assert_eq!(a.status, 201, "{id}: {a:?}");
    }
    s.stop().await;
}

/// Old code: with an `Upgrade: websocket` header, `?token=` opened REST (200).
#[tokio::test]
async fn rest_never_reads_the_token_from_the_url() {
    let s = server().await;
    let a = raw(
        s.addr,
        &format!("GET /api/uavs?token={OPERATOR} HTTP/1.1\r\nUpgrade: websocket\r\n"),
        b"",
    )
    .await;
    assert_json_error(&a, 401, "unauthorized");
    // The browser's WebSocket path still works with the query token.
    assert!(
        ws_connect(&s.ws_url(&format!("/ws/operator?token={OPERATOR}")), None)
            .await
            .is_ok()
    );
    s.stop().await;
}

/// Old code: axum's rejections answered `text/plain` (bad path, bad query, no
/// content type), and a body over the limit was answered 400 as a JSON syntax error.
#[tokio::test]
async fn refused_requests_answer_the_json_error_body() {
    let s = server_with(ServiceConfig {
        web_dir: None,
        edge: EdgeLimits {
            max_body_bytes: 4096,
            ..EdgeLimits::default()
        },
        ..ServiceConfig::default()
    })
    .await;
    let bad_path = http(s.addr, "GET", "/api/flights/abc", Some(OPERATOR), None).await;
    assert_json_error(&bad_path, 400, "bad_request");
    let bad_query = http(
        s.addr,
        "GET",
        "/api/flights/1/samples?from=abc",
        Some(OPERATOR),
        None,
    )
    .await;
    assert_json_error(&bad_query, 400, "bad_request");
    let body = r#"{"kind":"hover","x_m":0,"y_m":0}"#;
    let no_type = raw(
        s.addr,
        &format!(
            "PUT /api/uavs/a/trajectory HTTP/1.1\r\nAuthorization: Bearer {OPERATOR}\r\nContent-Length: {}\r\n",
            body.len()
        ),
        body.as_bytes(),
    )
    .await;
    assert_json_error(&no_type, 415, "unsupported_media_type");
    let points = vec!["[0.1,0.1]"; 2000].join(",");
    let big = format!(r#"{{"kind":"waypoints","points":[{points}],"speed_mps":0.5}}"#);
    let too_big = http(
        s.addr,
        "PUT",
        "/api/uavs/a/trajectory",
        Some(OPERATOR),
        Some(&big),
    )
    .await;
    assert_json_error(&too_big, 413, "payload_too_large");
    let big_discrepancy = http(
        s.addr,
        "POST",
        "/api/flights/1/discrepancy",
        Some(OPERATOR),
        Some(&big),
    )
    .await;
    assert_json_error(&big_discrepancy, 413, "payload_too_large");
    // Under the limit, the same route works.
    let ok = http(
        s.addr,
        "PUT",
        "/api/uavs/a/trajectory",
        Some(OPERATOR),
        Some(body),
    )
    .await;
    assert_eq!(ok.status, 204, "{ok:?}");
    let unknown_page = http(s.addr, "GET", "/nothing-here", None, None).await;
    assert_json_error(&unknown_page, 404, "not_found");
    s.stop().await;
}

/// Old code: the whole folder was served (`/package.json`, `/tests/...` were 200).
#[tokio::test]
async fn only_the_dashboards_own_files_are_served() {
    let web = tempfile::tempdir().unwrap();
    let root = web.path();
    std::fs::write(root.join("index.html"), "<h1>dashboard</h1>").unwrap();
    for dir in ["js", "css", "assets", "tests", "node_modules/x"] {
        std::fs::create_dir_all(root.join(dir)).unwrap();
    }
    std::fs::write(root.join("js/app.js"), "export {}").unwrap();
    std::fs::write(root.join("css/style.css"), "body{}").unwrap();
    std::fs::write(root.join("assets/logo.svg"), "<svg/>").unwrap();
    std::fs::write(root.join("tests/secret.test.mjs"), "secret").unwrap();
    std::fs::write(root.join("node_modules/x/index.js"), "secret").unwrap();
    std::fs::write(root.join("package.json"), "{}").unwrap();
    std::fs::write(root.join("README.md"), "secret").unwrap();
    let s = server_with(ServiceConfig {
        web_dir: Some(root.to_owned()),
        ..ServiceConfig::default()
    })
    .await;
    for (path, body) in [
        ("/", "<h1>dashboard</h1>"),
        ("/index.html", "<h1>dashboard</h1>"),
        ("/js/app.js", "export {}"),
        ("/css/style.css", "body{}"),
        ("/assets/logo.svg", "<svg/>"),
    ] {
        let a = http(s.addr, "GET", path, None, None).await;
        assert_eq!((a.status, a.body.as_str()), (200, body), "{path}");
    }
    for path in [
        "/package.json",
        "/README.md",
        "/tests/secret.test.mjs",
        "/node_modules/x/index.js",
        "/js/../package.json",
        "/js/%2e%2e/package.json",
    ] {
        let a = http(s.addr, "GET", path, None, None).await;
        assert_eq!(a.status, 404, "{path}: {a:?}");
        assert!(!a.body.contains("secret"), "{path}");
    }
    s.stop().await;
}

/// Old code: `speed=1e-30` passed validation and the replay panicked in
/// `Duration::from_secs_f64`; 0, negative and NaN were 422.
#[tokio::test]
async fn replay_speed_out_of_range_is_a_clear_400() {
    let s = server().await;
    for speed in ["1e-30", "0", "-1", "NaN", "inf", "1e300", "abc", "0.001"] {
        let a = http(
            s.addr,
            "GET",
            &format!("/ws/replay/1?speed={speed}"),
            Some(OPERATOR),
            None,
        )
        .await;
        assert_json_error(&a, 400, "bad_request");
        if speed != "abc" {
            assert!(
                a.json()["message"].as_str().unwrap().contains("speed"),
                "{a:?}"
            );
        }
    }
    // In range: validation passes and the next question is whether the flight exists.
    let fine = http(
        s.addr,
        "GET",
        "/ws/replay/1?speed=0.5",
        Some(OPERATOR),
        None,
    )
    .await;
    assert_json_error(&fine, 404, "not_found");
    s.stop().await;
}

/// Old code: the real (MPC) session's factory answered a binary frame with
/// `malformed`, and a frame over the transport limit dropped TCP with no close frame.
#[tokio::test]
async fn binary_frames_and_oversized_frames_get_their_own_answers() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let s = Server::start(
        ServiceConfig {
            web_dir: None,
            max_frame_bytes: 8192,
            ..ServiceConfig::default()
        },
        mpc_factory(None),
    )
    .await;
    s.state.register_uav("a", TOKEN_A).await.unwrap();
    let mut ws = ws_connect(&s.ws_url("/ws/uav/a"), Some(TOKEN_A))
        .await
        .unwrap();
    ws.send(Message::Binary(vec![1u8, 2, 3].into()))
        .await
        .unwrap();
    let e = next_of_type(&mut ws, "error").await;
    assert_eq!(e["code"], "binary_frame", "{e}");
    let huge = format!(r#"{{"pad":"{}"}}"#, "x".repeat(20_000));
    let _ = ws.send(Message::Text(huge.into())).await;
    let code = loop {
        match tokio::time::timeout(std::time::Duration::from_secs(10), ws.next())
            .await
            .expect("no close within 10 s")
        {
            Some(Ok(Message::Close(c))) => break c.map(|c| u16::from(c.code)),
            None | Some(Err(_)) => break None,
            Some(Ok(_)) => {}
        }
    };
    assert_eq!(code, Some(1009));
    s.stop().await;
}

/// Old code: unknown fields were ignored, so a typo flew a different trajectory or
/// command than meant (204).
#[tokio::test]
async fn unknown_fields_in_bodies_are_refused() {
    let s = server().await;
    for (path, method, body) in [
        (
            "/api/uavs/a/trajectory",
            "PUT",
            r#"{"kind":"circle","center_x_m":0,"center_y_m":0,"radius_m":0.5,"period_secs":10,"clockwise":true}"#,
        ),
        (
            "/api/uavs/a/trajectory",
            "PUT",
            r#"{"kind":"hover","x_m":0,"y_m":0,"z_m":1}"#,
        ),
        (
            "/api/uavs/a/command",
            "POST",
            r#"{"command":"hover","now":true}"#,
        ),
        (
            "/api/uavs/a/command",
            "POST",
            r#"{"command":"gp_learning","enabled":true,"rate":2}"#,
        ),
        (
            "/api/uavs",
            "POST",
            r#"{"id":"c","tokn":"token-c-0123456789"}"#,
        ),
    ] {
        let a = http(s.addr, method, path, Some(OPERATOR), Some(body)).await;
        assert_json_error(&a, 422, "unprocessable");
        assert!(
            a.json()["message"]
                .as_str()
                .unwrap()
                .contains("unknown field"),
            "{a:?}"
        );
    }
    s.stop().await;
}
