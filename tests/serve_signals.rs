//! `cloudpilot serve` stops in order on SIGTERM (what a service manager sends), through
//! the real binary: it exits 0, every UAV socket gets a 1001 Close, every flight has its
//! end time, and the samples queued in the log writer at the signal are in the file.
//! Its log lines are JSON with `--log-format json`.

#![cfg(unix)]
#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use cloudpilot::store::Store;
use cloudpilot::uav::sim::{SimUavSettings, run_sim_uav};
use futures_util::StreamExt;
use service_support::{unix_ms_now, ws_connect};
use tokio_tungstenite::tungstenite::Message;
use tokio_util::sync::CancellationToken;

const BIN: &str = env!("CARGO_BIN_EXE_cloudpilot");
const TOKEN: &str = "sigterm-test-operator-token";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_ends_every_flight_closes_uavs_with_1001_and_loses_no_queued_sample() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("flights.db");
    let log_path = dir.path().join("serve.log");
    let web = concat!(env!("CARGO_MANIFEST_DIR"), "/web");
    let mut child = Command::new(BIN)
        .args(["serve", "--addr", "127.0.0.1:0", "--token", TOKEN])
        .arg("--db")
        .arg(&db)
        .args(["--web", web, "--log-format", "json"])
        .args([
            "--register",
            "sim:token-sim-0123456789",
            "--register",
            "raw:token-raw-0123456789",
        ])
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log_path).unwrap())
        .spawn()
        .unwrap();
    let pid = child.id();
    let stdout = child.stdout.take().unwrap();
    let addr = tokio::task::spawn_blocking(move || {
        let mut lines = BufReader::new(stdout).lines();
        loop {
            let line = lines.next().expect("serve is running").unwrap();
            if let Some(rest) = line.strip_prefix("serving on http://") {
                // Keep reading stdout so the child never blocks on a full pipe.
                std::thread::spawn(move || for _ in lines {});
                return rest.to_owned();
            }
        }
    })
    .await
    .unwrap();

    let cancel = CancellationToken::new();
    let sim = tokio::spawn(run_sim_uav(
        SimUavSettings {
            server_url: format!("ws://{addr}"),
            uav_id: "sim".into(),
            token: "token-sim-0123456789".into(),
            ..SimUavSettings::default()
        },
        cancel.clone(),
    ));
    // A second UAV whose socket this test reads itself, to see the Close frame.
    let mut raw = ws_connect(
        &format!("ws://{addr}/ws/uav/raw"),
        Some("token-raw-0123456789"),
    )
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_secs(4)).await;

    let signal_unix_ms = unix_ms_now();
    let kill = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap();
    assert!(kill.success());

    let close_code = tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            match raw.next().await {
                Some(Ok(Message::Close(frame))) => return frame.map(|f| u16::from(f.code)),
                Some(Ok(_)) => continue,
                other => panic!("the socket ended without a Close frame: {other:?}"),
            }
        }
    })
    .await
    .expect("no Close frame within 20 s");
    assert_eq!(close_code, Some(1001));

    let status = tokio::task::spawn_blocking(move || child.wait())
        .await
        .unwrap()
        .unwrap();
    let exit_unix_ms = unix_ms_now();
    cancel.cancel();
    let report = sim.await.unwrap().unwrap();
    assert!(report.horizons_received > 20, "{report:?}");
    let log = std::fs::read_to_string(&log_path).unwrap();
    assert_eq!(status.code(), Some(0), "serve's log:\n{log}");

    // Every log line is a JSON object; the signal is among them.
    let lines: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    assert!(
        lines
            .iter()
            .any(|l| l["level"] == "INFO" && l["fields"]["message"] == "SIGTERM: stopping"),
        "{log}"
    );

    let store = Store::open(&db).await.unwrap();
    let flights = store.list_flights().await.unwrap();
    assert_eq!(flights.len(), 2, "{flights:?}");
    for f in &flights {
        let ended = f.ended_at_unix_ms.expect("every flight has its end time");
        assert!(
            (signal_unix_ms..=exit_unix_ms).contains(&ended),
            "flight {} ended at {ended}, signal {signal_unix_ms}, exit {exit_unix_ms}",
            f.id
        );
    }
    let flight = flights.iter().find(|f| f.uav_id == "sim").unwrap();
    let samples = store.samples(flight.id, None, None).await.unwrap();
    assert!(samples.len() > 20, "{} samples", samples.len());
    let last_unix_ms = flight.started_at_unix_ms as f64 + samples.last().unwrap().t_secs * 1000.0;
    // The simulated UAV sends telemetry at 20 Hz and each one is logged: the last
    // sample in the file is at most a few telemetry periods (50 ms each, plus the
    // loopback) before the signal, so nothing queued at the signal was lost.
    let gap_ms = signal_unix_ms as f64 - last_unix_ms;
    assert!(
        gap_ms < 150.0,
        "the last sample is {gap_ms:.0} ms before the signal"
    );
}
