//! cloudpilot's rerun output read by rerun itself: the `rerun` CLI of the pinned version
//! (shipped in the `rerun-sdk` Python package, installed by `.ci/run`) runs headless as
//! the gRPC server `--rerun connect:URL` streams to, and `rerun rrd verify` / `rrd print`
//! check the files `--rerun save:` and `cloudpilot export` write.

// The helpers below are test code too; clippy's allow-unwrap-in-tests covers only #[test] fns.
#![allow(clippy::unwrap_used)]
#![cfg(feature = "rerun")]

mod binary_support;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use binary_support::{BIN, Guard, run_ok as run};

const TOKEN: &str = "rerun-peer-operator-token";
const UAVS: [&str; 3] = ["uav-1", "uav-2", "uav-3"];
/// The version the SDK is pinned to (Cargo.toml); the CLI must be the same.
const RERUN_VERSION: &str = "0.36.3";

/// The `rerun` CLI, checked to be the pinned version.
fn rerun_cli() -> &'static str {
    let out = Command::new("rerun")
        .arg("--version")
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "the rerun CLI is needed ({e}): `pip install rerun-sdk=={RERUN_VERSION}` \
                 (.ci/run installs it)"
            )
        });
    let version = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        version.starts_with(&format!("rerun-cli {RERUN_VERSION} ")),
        "rerun CLI {version:?} is not {RERUN_VERSION}"
    );
    "rerun"
}

/// Rows per entity path, as `rerun rrd print` lists the file's chunks
/// (`Chunk(…) with N rows (…) - /uav/uav-1/position - data columns: […]`).
fn rows_per_entity(rrd: &Path) -> BTreeMap<String, usize> {
    let out = run(Command::new(rerun_cli()).args(["rrd", "print"]).arg(rrd));
    let mut rows = BTreeMap::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let Some(rest) = line.strip_prefix("Chunk(") else {
            continue;
        };
        let n: usize = rest
            .split(" with ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("unexpected line {line:?}"));
        let entity = rest
            .split(" - ")
            .nth(1)
            .unwrap_or_else(|| panic!("unexpected line {line:?}"));
        *rows.entry(entity.to_owned()).or_default() += n;
    }
    rows
}

fn assert_every_uav(rows: &BTreeMap<String, usize>, min_frames: usize) {
    for id in UAVS {
        for leaf in ["position", "horizon", "tracking_error_m", "desired_path"] {
            let entity = format!("/uav/{id}/{leaf}");
            assert!(
                rows.contains_key(&entity),
                "{entity} missing; rerun lists {:?}",
                rows.keys().collect::<Vec<_>>()
            );
        }
        let frames = rows[&format!("/uav/{id}/position")];
        assert!(frames >= min_frames, "{id}: {frames} frames");
    }
}

fn demo(dir: &Path, rerun_target: &str) {
    run(Command::new(BIN)
        .current_dir(dir)
        .args([
            "demo",
            "--uavs",
            "3",
            "--duration",
            "5",
            "--addr",
            "127.0.0.1:0",
        ])
        .args([
            "--token",
            TOKEN,
            "--db",
            "flights.db",
            "--rerun",
            rerun_target,
        ]));
}

/// `--rerun connect:URL` streams every UAV to a real rerun gRPC server, which saves what
/// it received (`rerun --port P --save F.rrd`, no viewer window).
#[test]
fn the_demo_streams_every_uav_to_a_real_rerun_server() {
    let dir = tempfile::tempdir().unwrap();
    // rerun does not say which port `--port 0` gave it, so the test picks one: below
    // Linux's ephemeral range (32768–60999), where no test's bind to port 0 beside this
    // one can be handed it between the check and rerun's own bind.
    let port = (20_000..32_000)
        .map(|p| p + (std::process::id() % 1_000) as u16)
        .step_by(1_000)
        .find(|p| std::net::TcpListener::bind(("0.0.0.0", *p)).is_ok())
        .expect("a free port below the ephemeral range");
    let received = dir.path().join("received.rrd");
    let log = std::fs::File::create(dir.path().join("rerun.log")).unwrap();
    let mut server = Guard(
        Command::new(rerun_cli())
            .args(["--port", &port.to_string(), "--save"])
            .arg(&received)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap(),
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "rerun did not listen on {port}");
        assert!(server.0.try_wait().unwrap().is_none(), "rerun exited");
        std::thread::sleep(Duration::from_millis(100));
    }
    demo(
        dir.path(),
        &format!("connect:rerun+http://127.0.0.1:{port}/proxy"),
    );
    // The demo flushed before it exited; give the server a moment to write, then stop it.
    std::thread::sleep(Duration::from_secs(1));
    // SAFETY: kill(2) on our own child's pid.
    unsafe {
        libc::kill(server.0.id() as i32, libc::SIGINT);
    }
    let _ = server.0.wait();
    // ~5 s of 20 Hz telemetry per UAV, less the start-up and what the slow link reorders.
    assert_every_uav(&rows_per_entity(&received), 40);
}

/// `--rerun save:` and `cloudpilot export` write files rerun's own verifier accepts, with
/// every UAV (the live file) and the exported flight's UAV (the export).
#[test]
fn files_from_save_and_export_pass_rerun_verify() {
    let dir = tempfile::tempdir().unwrap();
    let live = dir.path().join("live.rrd");
    demo(dir.path(), &format!("save:{}", live.display()));
    run(Command::new(rerun_cli()).args(["rrd", "verify"]).arg(&live));
    assert_every_uav(&rows_per_entity(&live), 40);

    let exported = dir.path().join("flight1.rrd");
    run(Command::new(BIN)
        .current_dir(dir.path())
        .args(["export", "--flight", "1", "--db", "flights.db", "--rrd"])
        .arg(&exported));
    run(Command::new(rerun_cli())
        .args(["rrd", "verify"])
        .arg(&exported));
    let rows = rows_per_entity(&exported);
    let uavs: Vec<&String> = rows.keys().filter(|k| k.ends_with("/position")).collect();
    assert_eq!(uavs.len(), 1, "one flight is one UAV: {uavs:?}");
    assert!(rows[uavs[0]] >= 40, "{} frames", rows[uavs[0]]);

    let refused = Command::new(BIN)
        .args([
            "export",
            "--flight",
            "1",
            "--db",
            "flights.db",
            "--rrd",
            "x.txt",
        ])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains(".rrd"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
}
