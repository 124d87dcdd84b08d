//! The main job end to end, through the real binary: `cloudpilot demo --uavs 3
//! --duration S` flies three simulated UAVs over real WebSockets, exits 0, and leaves a
//! SQLite flight log with three ended flights and their samples, which a restarted
//! `cloudpilot serve` lists over REST.

// The helpers below are test code too; clippy's allow-unwrap-in-tests covers only #[test] fns.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_cloudpilot");
const TOKEN: &str = "demo-test-operator-token";

/// Kills the child if the test fails before it exits.
struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn get(addr: &str, path: &str) -> (u16, String) {
    let mut stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {TOKEN}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut raw = String::new();
    stream.read_to_string(&mut raw).unwrap();
    let (head, body) = raw.split_once("\r\n\r\n").unwrap();
    let status = head.split(' ').nth(1).unwrap().parse().unwrap();
    let body = if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        let mut out = String::new();
        let mut rest = body;
        while let Some((size, tail)) = rest.split_once("\r\n") {
            let n = usize::from_str_radix(size.trim(), 16).unwrap();
            if n == 0 {
                break;
            }
            out.push_str(&tail[..n]);
            rest = &tail[n + 2..];
        }
        out
    } else {
        body.to_owned()
    };
    (status, body)
}

#[test]
fn demo_flies_three_uavs_exits_zero_and_a_restarted_serve_lists_their_flights() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("demo.db");
    let web = concat!(env!("CARGO_MANIFEST_DIR"), "/web");

    let demo = Command::new(BIN)
        .args([
            "demo",
            "--uavs",
            "3",
            "--duration",
            "12",
            "--addr",
            "127.0.0.1:0",
            "--token",
            TOKEN,
        ])
        .arg("--db")
        .arg(&db)
        .args(["--web", web])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&demo.stdout);
    assert!(
        demo.status.success(),
        "demo failed: {stdout}\n{}",
        String::from_utf8_lossy(&demo.stderr)
    );
    let url = stdout
        .lines()
        .find_map(|l| l.strip_prefix("dashboard: "))
        .expect("prints the URL");
    assert!(
        url.starts_with("http://127.0.0.1:") && url.ends_with(&format!("/?token={TOKEN}")),
        "{url}"
    );

    let serve = Command::new(BIN)
        .args(["serve", "--addr", "127.0.0.1:0", "--token", TOKEN])
        .arg("--db")
        .arg(&db)
        .args(["--web", web])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut serve = Guard(serve);
    let mut lines = BufReader::new(serve.0.stdout.take().unwrap()).lines();
    let deadline = Instant::now() + Duration::from_secs(30);
    let addr = loop {
        assert!(Instant::now() < deadline, "serve did not print its address");
        let line = lines.next().expect("serve is running").unwrap();
        if let Some(rest) = line.strip_prefix("serving on http://") {
            break rest.to_owned();
        }
    };

    let (status, body) = get(&addr, "/api/flights");
    assert_eq!(status, 200, "{body}");
    let flights: Vec<serde_json::Value> = serde_json::from_str(&body).unwrap();
    let mut uavs: Vec<&str> = flights
        .iter()
        .map(|f| f["uav_id"].as_str().unwrap())
        .collect();
    uavs.sort();
    assert_eq!(uavs, ["uav-1", "uav-2", "uav-3"], "{body}");
    for flight in &flights {
        assert!(
            flight["ended_at_unix_ms"].is_i64(),
            "the demo ended every flight: {flight}"
        );
        let id = flight["id"].as_i64().unwrap();
        let (status, samples) = get(&addr, &format!("/api/flights/{id}/samples"));
        assert_eq!(status, 200);
        let samples: Vec<serde_json::Value> = serde_json::from_str(&samples).unwrap();
        // 10 Hz for ~12 s, minus the connection and clock-sync start-up.
        assert!(
            samples.len() >= 50,
            "flight {id}: {} samples",
            samples.len()
        );
    }
}

/// The operator token follows the UAV tokens' rules (16–256 printable ASCII characters
/// without spaces): `serve` refuses a weak one at start, says why, and serves nothing.
#[test]
fn serve_refuses_an_operator_token_that_breaks_the_token_rules_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("refused.db");
    for (token, why) in [
        ("t", "16-256 characters (got 1)"),
        ("short-token-15c", "16-256 characters (got 15)"),
        (
            "operator token with spaces",
            "printable ASCII without spaces",
        ),
        (&"x".repeat(257), "16-256 characters (got 257)"),
    ] {
        let out = Command::new(BIN)
            .args(["serve", "--addr", "127.0.0.1:0", "--token", token])
            .arg("--db")
            .arg(&db)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{token:?} was accepted");
        assert!(
            stderr.contains("operator token") && stderr.contains(why),
            "{token:?}: {stderr}"
        );
        assert!(!String::from_utf8_lossy(&out.stdout).contains("serving on"));
    }
    // The same through the environment variable.
    let out = Command::new(BIN)
        .args(["serve", "--addr", "127.0.0.1:0"])
        .arg("--db")
        .arg(&db)
        .env("CLOUDPILOT_TOKEN", "weak")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("16-256 characters (got 4)"));
}
