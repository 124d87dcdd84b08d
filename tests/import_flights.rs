//! Real logs in: a flight of the truth plant (hidden linear drag) written as a PX4 ULog
//! by pyulog's writer (NED, a landed start, a hole in the position estimates that splits
//! it into two stretches), then
//! - `discrepancy --ulog` and `learn --ulog` give the same numbers as `--csv` on the CSV
//!   of the same stretch, exported by the service after `POST /api/flights/import`;
//! - `import --ulog --db` stores both stretches with their sources and durations, and
//!   the stored flight is analysed by `discrepancy --flight`;
//! - over REST: the flight list shows the stretches with their durations and sources,
//!   replay streams every sample, a CSV with a gap is imported with a warning, and a
//!   garbage, truncated, untyped or oversized upload is a clear 4xx that stores nothing.
//!
//! pyulog must be installed (`.ci/run` installs it), as for the core's ULog tests.

#![allow(clippy::unwrap_used)]

mod service_support;

use std::path::{Path, PathBuf};
use std::process::Command;

use cloudpilot::service::ServiceConfig;
use cloudpilot::sim::plant::{PlantSettings, record_excitation_flight};
use cloudpilot::store::Store;
use serde_json::{Value, json};
use service_support::*;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

const BIN: &str = env!("CARGO_BIN_EXE_cloudpilot");
/// Log time of the recording's t = 0, µs.
const T0_US: u64 = 2_000_000;
const PERIOD_US: u64 = 20_000;
/// The vehicle is landed for the first second.
const LANDED_UNTIL_US: u64 = 1_000_000;
/// No position estimates in [35 s, 36 s): the flight splits there.
const HOLE_US: (u64, u64) = (35_000_000, 36_000_000);
const DURATION_US: u64 = 60_000_000;

const LPOS_FORMAT: &str = "vehicle_local_position:uint64_t timestamp;float x;float y;float z;float vx;float vy;float vz;bool xy_valid;bool v_xy_valid;uint8_t[6] _padding0;";
const SP_FORMAT: &str = "vehicle_local_position_setpoint:uint64_t timestamp;float x;float y;float z;float vx;float vy;float vz;";
const LAND_FORMAT: &str =
    "vehicle_land_detected:uint64_t timestamp;bool landed;uint8_t[7] _padding0;";

fn bits(x: f64) -> u32 {
    (x as f32).to_bits()
}

/// The truth plant's flight as a ULog spec for `pyulog_write.py`: the project's
/// (x east, y north) written as NED (x north, y east), the command as the velocity
/// setpoint published with each estimate.
fn plant_log_spec() -> Value {
    let plant = PlantSettings::with_effects("linear_drag=0.4".parse().unwrap());
    let flight =
        record_excitation_flight(&plant, DURATION_US as f64 * 1e-6, 50.0, 10.0, 0.6, 7).unwrap();
    let nan = f32::NAN.to_bits();
    let (mut est, mut sp) = (Vec::new(), Vec::new());
    for (k, s) in flight.samples.iter().enumerate() {
        let rel = k as u64 * PERIOD_US;
        let t = T0_US + rel;
        if !(HOLE_US.0..HOLE_US.1).contains(&rel) {
            let [x, y, vx, vy] = [s.state[0], s.state[1], s.state[2], s.state[3]];
            est.push(json!([
                t,
                bits(y),
                bits(x),
                bits(-2.0),
                bits(vy),
                bits(vx),
                bits(0.0),
                1,
                1
            ]));
        }
        sp.push(json!([
            t,
            nan,
            nan,
            nan,
            bits(s.input[1]),
            bits(s.input[0]),
            bits(0.0)
        ]));
    }
    let land: Vec<Value> = (0..=DURATION_US / 500_000)
        .map(|m| json!([T0_US + m * 500_000, u8::from(m * 500_000 < LANDED_UNTIL_US)]))
        .collect();
    json!({
        "start_timestamp": 1_000_000,
        "formats": [LPOS_FORMAT, SP_FORMAT, LAND_FORMAT],
        "info": [["char[3]", "sys_name", "PX4"]],
        "topics": [
            {"name": "vehicle_local_position", "multi_id": 0, "msg_id": 0,
             "fields": ["timestamp", "x", "y", "z", "vx", "vy", "vz", "xy_valid", "v_xy_valid"], "rows": est},
            {"name": "vehicle_local_position_setpoint", "multi_id": 0, "msg_id": 1,
             "fields": ["timestamp", "x", "y", "z", "vx", "vy", "vz"], "rows": sp},
            {"name": "vehicle_land_detected", "multi_id": 0, "msg_id": 2,
             "fields": ["timestamp", "landed"], "rows": land},
        ],
    })
}

/// Writes the plant's flight as `dir/plant.ulg` with pyulog's writer.
fn write_plant_ulog(dir: &Path) -> PathBuf {
    let spec = dir.join("plant.spec.json");
    std::fs::write(&spec, plant_log_spec().to_string()).unwrap();
    let ulg = dir.join("plant.ulg");
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("core/tests/fixtures/ulog/pyulog_write.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(&spec)
        .arg(&ulg)
        .output()
        .expect("python3 runs pyulog's writer");
    assert!(
        out.status.success(),
        "pyulog_write.py failed (is pyulog installed? `pip install pyulog==1.3.0`, as .ci/run does):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    ulg
}

fn run(args: &[&str]) -> Value {
    let out = Command::new(BIN).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "cloudpilot {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// One upload: `content_type` and `body`, or only a declared `Content-Length`.
async fn upload(
    s: &Server,
    path: &str,
    content_type: Option<&str>,
    body: &[u8],
    declared_len: Option<usize>,
) -> Answer {
    let mut stream = TcpStream::connect(s.addr).await.unwrap();
    let mut head = format!(
        "POST {path} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\nAuthorization: Bearer {OPERATOR}\r\nContent-Length: {}\r\n",
        s.addr,
        declared_len.unwrap_or(body.len())
    );
    if let Some(ct) = content_type {
        head.push_str(&format!("Content-Type: {ct}\r\n"));
    }
    head.push_str("\r\n");
    stream.write_all(head.as_bytes()).await.unwrap();
    stream.write_all(body).await.unwrap();
    let mut raw = Vec::new();
    stream.read_to_end(&mut raw).await.unwrap();
    let text = String::from_utf8(raw).unwrap();
    let (head, body) = text.split_once("\r\n\r\n").unwrap();
    Answer {
        status: head.split(' ').nth(1).unwrap().parse().unwrap(),
        headers: head.to_owned(),
        body: body.to_owned(),
    }
}

async fn get(s: &Server, path: &str) -> Answer {
    http(s.addr, "GET", path, Some(OPERATOR), None).await
}

/// A refused upload: name, Content-Type, body, declared length, status, what the
/// message must say.
type BadUpload<'a> = (
    &'a str,
    Option<&'a str>,
    Vec<u8>,
    Option<usize>,
    u16,
    &'a str,
);

/// The numbers the discrepancy report is judged by.
fn discrepancy_numbers(r: &Value) -> Value {
    json!([
        r["effects"],
        r["gap_before"],
        r["gap_after"],
        r["noise_floor"],
        r["verdict"]
    ])
}

/// The numbers of `learn --json` (not the fit time).
fn learn_numbers(r: &Value) -> Value {
    json!([r["nominal"], r["gp"], r["hyperparameters"]])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_px4_log_is_imported_analysed_and_replayed() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let ulg = write_plant_ulog(dir.path());
    let ulg_s = ulg.to_string_lossy().into_owned();
    let log_bytes = std::fs::read(&ulg).unwrap();

    // The two stretches: airborne from 1 s to the hole, and from the hole to the end.
    let want_secs = [
        (HOLE_US.0 - PERIOD_US - LANDED_UNTIL_US) as f64 * 1e-6,
        (DURATION_US - PERIOD_US - HOLE_US.1) as f64 * 1e-6,
    ];

    let s = Server::start(ServiceConfig::default(), mpc_factory(None)).await;
    let a = upload(
        &s,
        "/api/flights/import?name=plant.ulg",
        Some("application/octet-stream"),
        &log_bytes,
        None,
    )
    .await;
    assert_eq!(a.status, 201, "{}", a.body);
    let answer = a.json();
    let imported = answer["flights"].as_array().unwrap();
    assert_eq!(imported.len(), 2, "{answer}");
    let ids: Vec<i64> = imported
        .iter()
        .map(|f| f["flight_id"].as_i64().unwrap())
        .collect();

    // The flight list shows both with their durations and where they came from.
    let list = get(&s, "/api/flights").await.json();
    for (k, &id) in ids.iter().enumerate() {
        let f = list
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["id"] == id)
            .unwrap();
        let src = &f["source"];
        assert_eq!(src["kind"], "ulog");
        assert_eq!(src["file"], "plant.ulg");
        assert_eq!(src["stretch"], k + 1);
        assert_eq!(src["stretches"], 2);
        assert_eq!(
            src["label"],
            format!("imported: plant.ulg stretch {} of 2", k + 1)
        );
        assert_eq!(f["model"], "imported");
        let secs = src["duration_secs"].as_f64().unwrap();
        assert!((secs - want_secs[k]).abs() < 1e-9, "stretch {k}: {secs} s");
        let span_ms =
            f["ended_at_unix_ms"].as_i64().unwrap() - f["started_at_unix_ms"].as_i64().unwrap();
        assert_eq!(span_ms, (want_secs[k] * 1e3).round() as i64);
        assert_eq!(f["sample_count"], (want_secs[k] / 0.02).round() as i64 + 1);
        // The plant flies at up to 0.6 m/s with drag: real data, whatever its speed.
        assert!(src["max_speed_mps"].as_f64().unwrap() > 0.2);
    }

    // Replay streams every stored sample of the first stretch.
    let mut replay = ws_connect(
        &s.ws_url(&format!(
            "/ws/replay/{}?speed=1000&token={OPERATOR}",
            ids[0]
        )),
        None,
    )
    .await
    .unwrap();
    let mut replayed = 0;
    loop {
        let m = next_json(&mut replay).await;
        match m["type"].as_str() {
            Some("sample") => replayed += 1,
            Some("replay_end") => break,
            Some("horizon") | Some("event") => {}
            other => panic!("unexpected replay message {other:?}"),
        }
    }
    assert_eq!(replayed, (want_secs[0] / 0.02).round() as usize + 1);

    // The exported CSV of each stretch gives the same numbers as --ulog on that stretch.
    for (k, &id) in ids.iter().enumerate() {
        let csv = get(&s, &format!("/api/flights/{id}/export.csv")).await;
        assert_eq!(csv.status, 200);
        let csv_path = p(&format!("stretch{}.csv", k + 1));
        std::fs::write(&csv_path, &csv.body).unwrap();
        let stretch = (k + 1).to_string();
        let by_log = run(&[
            "discrepancy",
            "--ulog",
            &ulg_s,
            "--stretch",
            &stretch,
            "--json",
        ]);
        let by_csv = run(&["discrepancy", "--csv", &csv_path, "--json"]);
        assert!(by_log["gap_before"].as_f64().unwrap() > 0.0, "{by_log}");
        assert_eq!(
            discrepancy_numbers(&by_log),
            discrepancy_numbers(&by_csv),
            "stretch {k}"
        );
        assert_eq!(by_log["input"]["source"]["stretch"], k + 1);
        if k == 0 {
            // The hidden drag is found in the log as it is in the CSV.
            assert_eq!(
                by_log["effects"][0]["name"], "linear_drag",
                "{}",
                by_log["summary"]
            );
            let learn_log = run(&["learn", "--ulog", &ulg_s, "--json"]);
            let learn_csv = run(&["learn", "--csv", &csv_path, "--json"]);
            assert!(
                learn_log["gp"]["pos_rmse_2s"].as_f64().unwrap() > 0.0,
                "{learn_log}"
            );
            assert_eq!(learn_numbers(&learn_log), learn_numbers(&learn_csv));
            assert_eq!(
                learn_log["input"]["source"]["stretch"], 1,
                "the longest by default"
            );
        }
    }
    let no_such = Command::new(BIN)
        .args(["discrepancy", "--ulog", &ulg_s, "--stretch", "3"])
        .output()
        .unwrap();
    assert!(!no_such.status.success());
    let msg = String::from_utf8_lossy(&no_such.stderr);
    assert!(msg.contains("has 2 stretches"), "{msg}");

    // A CSV with a gap is imported whole, with a warning about its pieces.
    let mut gapped = String::from("t,x,y,vx,vy,ux,uy\n");
    for k in (0..400).filter(|k| !(150..190).contains(k)) {
        let t = k as f64 * 0.05;
        gapped.push_str(&format!("{t},{},0,1.5,0,1.5,0\n", 1.5 * t));
    }
    let a = upload(
        &s,
        "/api/flights/import?name=dir/gapped.csv",
        Some("text/csv"),
        gapped.as_bytes(),
        None,
    )
    .await;
    assert_eq!(a.status, 201, "{}", a.body);
    let f = &a.json()["flights"][0];
    assert_eq!(f["source"]["file"], "gapped.csv");
    assert_eq!(f["source"]["label"], "imported: gapped.csv");
    let w = f["source"]["warnings"][0].as_str().unwrap();
    assert!(w.contains("2 pieces") && w.contains("2.05 s"), "{w}");
    let id = f["flight_id"].as_i64().unwrap();
    let stored = get(&s, &format!("/api/flights/{id}/samples")).await.json();
    assert_eq!(stored.as_array().unwrap().len(), 360);

    // Bad uploads: a clear 4xx, and nothing stored.
    let before = get(&s, "/api/flights")
        .await
        .json()
        .as_array()
        .unwrap()
        .len();
    let cases: [BadUpload; 6] = [
        (
            "garbage",
            Some("application/octet-stream"),
            b"not a log at all, just text".to_vec(),
            None,
            422,
            "not a readable ULog",
        ),
        (
            "truncated",
            Some("application/octet-stream"),
            log_bytes[..log_bytes.len() / 40].to_vec(),
            None,
            422,
            "no airborne, velocity-controlled stretch",
        ),
        (
            "csv garbage",
            Some("text/csv"),
            b"t,x,y\n1,2,3\n".to_vec(),
            None,
            422,
            "not a readable flight CSV",
        ),
        (
            "untyped",
            None,
            log_bytes[..100].to_vec(),
            None,
            400,
            "Content-Type",
        ),
        ("empty", Some("text/csv"), Vec::new(), None, 400, "empty"),
        (
            "oversized",
            Some("application/octet-stream"),
            Vec::new(),
            Some(64 * 1024 * 1024 + 1),
            413,
            "import limit",
        ),
    ];
    for (name, ct, body, declared, status, says) in cases {
        let a = upload(&s, "/api/flights/import", ct, &body, declared).await;
        assert_eq!(a.status, status, "{name}: {}", a.body);
        let b = a.json();
        assert!(b["message"].as_str().unwrap().contains(says), "{name}: {b}");
    }
    let after = get(&s, "/api/flights")
        .await
        .json()
        .as_array()
        .unwrap()
        .len();
    assert_eq!(after, before, "a refused upload stores nothing");
    let unauthorized = http(s.addr, "POST", "/api/flights/import", None, Some("{}")).await;
    assert_eq!(unauthorized.status, 401);
    s.stop().await;

    // The CLI import stores the same stretches; the stored one is analysed like the log.
    let db = p("cli.db");
    let stored = run(&["import", "--ulog", &ulg_s, "--db", &db, "--json"]);
    assert_eq!(stored.as_array().unwrap().len(), 2);
    let store = Store::open(&db).await.unwrap();
    let flights = store.list_flights().await.unwrap();
    assert_eq!(flights.len(), 2);
    for f in &flights {
        let src = f.source.as_ref().unwrap();
        let k = src.stretch.unwrap() - 1;
        assert!((src.duration_secs - want_secs[k]).abs() < 1e-9);
        assert_eq!(
            src.setpoint_topic.as_deref(),
            Some("vehicle_local_position_setpoint")
        );
    }
    store.close().await;
    let first = stored[0]["flight_id"].as_i64().unwrap().to_string();
    let by_db = run(&["discrepancy", "--flight", &first, "--db", &db, "--json"]);
    assert_eq!(
        by_db["effects"][0]["name"], "linear_drag",
        "{}",
        by_db["summary"]
    );
}

/// `discrepancy --csv` and `learn --csv` on a fast flight (commands up to 1.5 m/s, past
/// the MPC's 0.6 m/s) with a 2 s hole and jittered sampling: not refused; the longest
/// piece is resampled onto the log's rate and both say so on stderr and in the JSON's `input`.
#[test]
fn a_fast_csv_with_a_gap_and_jitter_is_resampled_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let plant = PlantSettings::with_effects("linear_drag=0.4".parse().unwrap());
    let mut flight = record_excitation_flight(&plant, 60.0, 50.0, 10.0, 1.5, 3).unwrap();
    let fastest = flight
        .samples
        .iter()
        .map(|s| s.state[2].hypot(s.state[3]))
        .fold(0.0, f64::max);
    assert!(fastest > 0.6, "{fastest} m/s");
    // A hole from 10 s to 12 s; every other sample 4 ms late after it.
    flight.samples.retain(|s| !(10.0..12.0).contains(&s.t_secs));
    for (k, s) in flight.samples.iter_mut().enumerate() {
        if s.t_secs > 12.0 && k % 2 == 1 {
            s.t_secs += 0.004;
        }
    }
    let csv = dir.path().join("jumpy.csv");
    flight
        .write_csv(std::fs::File::create(&csv).unwrap())
        .unwrap();
    let csv = csv.to_string_lossy().into_owned();
    for cmd in ["discrepancy", "learn"] {
        let out = Command::new(BIN)
            .args([cmd, "--csv", &csv, "--json"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{cmd}: {stderr}");
        assert!(
            stderr.contains("warning: the flight has 2 pieces")
                && stderr.contains("warning: non-uniform sampling"),
            "{cmd}: {stderr}"
        );
        let r: Value = serde_json::from_slice(&out.stdout).unwrap();
        let piece = &r["input"]["piece"];
        assert_eq!(piece["pieces"], 2, "{cmd}");
        assert_eq!(piece["resampled"], true, "{cmd}");
        let dt = piece["dt_secs"].as_f64().unwrap();
        // The mean step is off the rate by at most the jitter over the sample count.
        assert!(
            (dt - 0.02).abs() < 0.004 / 2000.0,
            "{cmd}: {dt} s, not the 50 Hz rate"
        );
        assert!(
            piece["from_secs"].as_f64().unwrap() >= 12.0,
            "{cmd}: the longer piece"
        );
        assert_eq!(piece["warnings"].as_array().unwrap().len(), 2, "{cmd}");
    }
}
