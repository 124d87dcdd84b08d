//! A full disk under a running `cloudpilot serve`, through the real binary: the
//! process may write only a little past the flight log's size at start (its file-size
//! limit, `RLIMIT_FSIZE`, is what a full disk looks like to SQLite: a short write). The
//! log writer's failure is a `log_write_failed` fault on the operator stream and in
//! `/api/metrics`, the UAV keeps getting horizons, the server stops cleanly, and the
//! rows written before the disk filled are intact.

#![cfg(unix)]
#![allow(clippy::unwrap_used)] // test code unwraps

mod service_support;

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::Duration;

use cloudpilot::store::Store;
use cloudpilot::uav::sim::{SimUavSettings, run_sim_uav};
use service_support::{http, next_json, ws_connect};
use tokio_util::sync::CancellationToken;

const BIN: &str = env!("CARGO_BIN_EXE_cloudpilot");
const TOKEN: &str = "disk-full-operator-token";
const UAV_TOKEN: &str = "token-sim-0123456789";
/// What the process may write past the database's size at start: the registration,
/// the flight's row and a few of the writer's batches in the WAL.
const HEADROOM_BYTES: u64 = 160 * 1024;

async fn horizons_sent(addr: SocketAddr) -> u64 {
    let status = http(addr, "GET", "/api/uavs/sim", Some(TOKEN), None).await;
    assert_eq!(status.status, 200, "{}", status.body);
    status.json()["session"]["horizons_sent"].as_u64().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_is_a_fault_the_uav_flies_on_and_the_log_stays_intact() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("flights.db");
    // The database with its migrations applied; closing it checkpoints the WAL away.
    let store = Store::open(&db).await.unwrap();
    store.close().await;
    let limit = std::fs::metadata(&db).unwrap().len() + HEADROOM_BYTES;

    let mut command = Command::new(BIN);
    command
        .args(["serve", "--addr", "127.0.0.1:0", "--token", TOKEN])
        .arg("--db")
        .arg(&db)
        .args(["--register", &format!("sim:{UAV_TOKEN}")])
        .stdout(Stdio::piped())
        // No log file: the limit applies to every file the process writes.
        .stderr(Stdio::null());
    // SAFETY: only async-signal-safe calls between fork and exec. An ignored SIGXFSZ
    // stays ignored across exec, so an over-limit write fails (as on a full disk)
    // instead of killing the process.
    unsafe {
        command.pre_exec(move || {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let rlimit = libc::rlimit {
                rlim_cur: limit as libc::rlim_t,
                rlim_max: limit as libc::rlim_t,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &rlimit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut child = command.spawn().unwrap();
    let pid = child.id();
    let stdout = child.stdout.take().unwrap();
    let addr: SocketAddr = tokio::task::spawn_blocking(move || {
        let mut lines = BufReader::new(stdout).lines();
        loop {
            let line = lines.next().expect("serve is running").unwrap();
            if let Some(rest) = line.strip_prefix("serving on http://") {
                std::thread::spawn(move || for _ in lines {});
                return rest.trim_end_matches('/').parse().unwrap();
            }
        }
    })
    .await
    .unwrap();

    let mut operator = ws_connect(&format!("ws://{addr}/ws/operator"), Some(TOKEN))
        .await
        .unwrap();
    let cancel = CancellationToken::new();
    let sim = tokio::spawn(run_sim_uav(
        SimUavSettings {
            server_url: format!("ws://{addr}"),
            uav_id: "sim".into(),
            token: UAV_TOKEN.into(),
            ..SimUavSettings::default()
        },
        cancel.clone(),
    ));

    let fault = tokio::time::timeout(Duration::from_secs(60), async {
        loop {
            let msg = next_json(&mut operator).await;
            if msg["type"] == "fault" {
                return msg;
            }
        }
    })
    .await
    .expect("no fault within 60 s of a full disk");
    assert_eq!(fault["fault"]["kind"], "log_write_failed", "{fault}");
    let metrics = http(addr, "GET", "/api/metrics", Some(TOKEN), None)
        .await
        .json();
    assert!(metrics["log_failed"].as_u64().unwrap() > 0, "{metrics}");

    // The session flies on: horizons keep going out at the control rate.
    let before = horizons_sent(addr).await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let after = horizons_sent(addr).await;
    assert!(after - before >= 10, "{before} -> {after} horizons in 2 s");

    cancel.cancel();
    let report = sim.await.unwrap().unwrap();
    assert!(report.horizons_received > 0, "{report:?}");
    // SAFETY: signalling the child this test started.
    assert_eq!(unsafe { libc::kill(pid as libc::pid_t, libc::SIGTERM) }, 0);
    let stopped = tokio::task::spawn_blocking(move || child.wait())
        .await
        .unwrap()
        .unwrap();
    assert!(stopped.code().is_some(), "serve was killed: {stopped:?}");

    // What was written before the disk filled is intact and readable.
    let store = Store::open(&db).await.unwrap();
    let flights = store.list_flights().await.unwrap();
    assert_eq!(flights.len(), 1, "{flights:?}");
    let samples = store.samples(flights[0].id, None, None).await.unwrap();
    assert!(!samples.is_empty());
    let url = format!("sqlite://{}", db.display());
    let mut check = <sqlx::SqliteConnection as sqlx::Connection>::connect(&url)
        .await
        .unwrap();
    let (integrity,): (String,) = sqlx::query_as("PRAGMA integrity_check")
        .fetch_one(&mut check)
        .await
        .unwrap();
    assert_eq!(integrity, "ok");
}
