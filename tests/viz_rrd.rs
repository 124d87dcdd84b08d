//! Writes an `.rrd` through `RerunSink` (as `--rerun save:PATH.rrd` does), then decodes
//! the file with rerun's own decoder and checks what is in it; and a stored flight
//! exported (`GET /api/flights/{id}/export.rrd`, `cloudpilot export`) against the flight
//! log's own rows.

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]
#![cfg(feature = "rerun")]

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;
use std::path::PathBuf;

mod binary_support;

use cloudpilot::viz::{self, DesiredPath, RerunTarget, UavFrame, VizError};
use re_log_encoding::DecoderApp;
use re_sdk::log::{Chunk, LogMsg};

const UAVS: [&str; 3] = ["uav1", "uav2", "uav3"];
const FRAMES_PER_UAV: usize = 42;
const DT_SECS: f64 = 0.1;
const LEAVES: [&str; 9] = [
    "desired_path",
    "flown_path",
    "position",
    "reference",
    "horizon",
    "tau_u_secs",
    "tau_d_secs",
    "tracking_error_m",
    "failsafe",
];

fn rrd_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name)
}

/// The frame UAV `u` sends at step `k`: a circle of radius 1 + u, with τd known only on
/// even steps (so its row count differs from the frame count) and failsafe at the end.
fn frame(u: usize, k: usize) -> UavFrame {
    let t_secs = k as f64 * DT_SECS;
    let r = 1.0 + u as f64;
    let (s, c) = (t_secs * 0.5).sin_cos();
    UavFrame {
        uav_id: UAVS[u].to_owned(),
        t_secs,
        desired_xy: [r * c, r * s],
        position_xy: [r * c + 0.05, r * s],
        horizon_xy: (0..20)
            .map(|i| {
                let (s, c) = ((t_secs + 0.1 * f64::from(i)) * 0.5).sin_cos();
                [r * c, r * s]
            })
            .collect(),
        tau_u_secs: Some(0.05 * (u + 1) as f64),
        tau_d_secs: k.is_multiple_of(2).then_some(0.02),
        tracking_error_m: 0.05 + 0.001 * k as f64,
        failsafe: k + 2 >= FRAMES_PER_UAV,
    }
}

/// Rows per entity path over the whole file, and the `flight_time` values (nanoseconds)
/// of each path's rows.
struct Decoded {
    rows: BTreeMap<String, usize>,
    times_nanos: BTreeMap<String, Vec<i64>>,
    tracking_error_values: BTreeMap<String, Vec<f64>>,
}

fn decode(path: &PathBuf) -> Decoded {
    let file = std::fs::File::open(path).expect("the sink wrote the file");
    decode_from(BufReader::new(file))
}

fn decode_from(reader: impl std::io::BufRead) -> Decoded {
    let mut rows = BTreeMap::new();
    let mut times_nanos: BTreeMap<String, Vec<i64>> = BTreeMap::new();
    let mut tracking_error_values: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let timeline = re_sdk::TimelineName::from(viz::TIMELINE);
    let scalars = re_sdk_types::archetypes::Scalars::descriptor_scalars().component;
    for msg in DecoderApp::decode_lazy(reader) {
        let msg = msg.expect("the file decodes");
        let LogMsg::ArrowMsg(_, arrow_msg) = msg else {
            continue;
        };
        let chunk = Chunk::from_arrow_msg(&arrow_msg).expect("an arrow message is a chunk");
        let entity = chunk.entity_path().to_string();
        if !entity.starts_with("/uav/") {
            continue; // rerun's own properties
        }
        *rows.entry(entity.clone()).or_default() += chunk.num_rows();
        if let Some(col) = chunk.timelines().get(&timeline) {
            times_nanos
                .entry(entity.clone())
                .or_default()
                .extend_from_slice(col.times_raw());
        }
        if entity.ends_with("/tracking_error_m") {
            for row in chunk.iter_component::<re_sdk_types::components::Scalar>(scalars) {
                tracking_error_values
                    .entry(entity.clone())
                    .or_default()
                    .extend(row.iter().map(|s| s.0.0));
            }
        }
    }
    Decoded {
        rows,
        times_nanos,
        tracking_error_values,
    }
}

#[test]
fn rrd_written_by_the_sink_holds_every_uavs_entities() {
    let path = rrd_path("viz_rrd_three_uavs.rrd");
    let target: RerunTarget = format!("save:{}", path.display())
        .parse()
        .expect("a valid target");
    let sink = viz::open(Some(&target)).expect("the file can be created");

    for (u, id) in UAVS.iter().enumerate() {
        let r = 1.0 + u as f64;
        sink.desired_path(DesiredPath {
            uav_id: (*id).to_owned(),
            t_secs: 0.0,
            points: (0..=64)
                .map(|i| {
                    let a = std::f64::consts::TAU * f64::from(i) / 64.0;
                    [r * a.cos(), r * a.sin()]
                })
                .collect(),
        });
    }
    // Interleaved as the service produces them: every UAV at each tick.
    for k in 0..FRAMES_PER_UAV {
        for u in 0..UAVS.len() {
            sink.frame(frame(u, k));
        }
    }
    sink.shutdown().expect("the file is flushed and closed");
    assert_eq!(
        sink.dropped_messages(),
        0,
        "the default queue holds 129 messages"
    );

    let decoded = decode(&path);
    for id in UAVS {
        for leaf in LEAVES {
            let entity = format!("/uav/{id}/{leaf}");
            assert!(
                decoded.rows.get(&entity).copied().unwrap_or(0) > 0,
                "{entity} missing; found {:?}",
                decoded.rows.keys().collect::<Vec<_>>()
            );
        }
    }

    let rows = |entity: &str| decoded.rows.get(entity).copied().unwrap_or(0);
    // One scalar row per frame sent; τd only where it was known.
    for id in UAVS {
        assert_eq!(rows(&format!("/uav/{id}/tracking_error_m")), FRAMES_PER_UAV);
        assert_eq!(rows(&format!("/uav/{id}/tau_u_secs")), FRAMES_PER_UAV);
        assert_eq!(
            rows(&format!("/uav/{id}/tau_d_secs")),
            FRAMES_PER_UAV.div_ceil(2)
        );
        assert_eq!(rows(&format!("/uav/{id}/position")), FRAMES_PER_UAV);
        assert_eq!(rows(&format!("/uav/{id}/desired_path")), 1);
        // Every 5th frame (default), plus the tail logged at shutdown: 42 = 8 * 5 + 2.
        assert_eq!(rows(&format!("/uav/{id}/flown_path")), 8 + 1);
    }

    // The rows sit on the flight_time timeline at the frames' times.
    let expected_nanos: BTreeSet<i64> = (0..FRAMES_PER_UAV)
        .map(|k| (k as f64 * DT_SECS * 1e9).round() as i64)
        .collect();
    let got_nanos: BTreeSet<i64> = decoded.times_nanos["/uav/uav2/tracking_error_m"]
        .iter()
        .copied()
        .collect();
    assert_eq!(got_nanos, expected_nanos);

    // And they carry the values sent, in time order.
    let mut got_values = decoded.tracking_error_values["/uav/uav3/tracking_error_m"].clone();
    got_values.sort_by(f64::total_cmp);
    let expected_values: Vec<f64> = (0..FRAMES_PER_UAV)
        .map(|k| frame(2, k).tracking_error_m)
        .collect();
    assert_eq!(got_values, expected_values);
}

#[test]
fn save_into_a_missing_directory_is_an_open_error() {
    let path = rrd_path("no/such/dir/x.rrd");
    let target = RerunTarget::Save(path);
    match viz::open(Some(&target)) {
        Err(VizError::Open { target, .. }) => assert!(target.starts_with("save:")),
        Err(other) => panic!("expected an open error, got {other}"),
        Ok(_) => panic!("opening a file in a missing directory succeeded"),
    }
}

#[test]
fn no_target_means_no_viz() {
    let sink = viz::open(None).expect("NoViz always opens");
    sink.frame(frame(0, 0));
    assert_eq!(sink.dropped_messages(), 0);
    sink.shutdown().expect("nothing to flush");
}

#[test]
fn connect_to_an_absent_viewer_neither_blocks_logging_nor_hangs_shutdown() {
    // A port nobody listens on: the discard port, below the ephemeral range, so no test
    // running beside this one can be handed it by a bind to port 0 (a port taken from
    // bind(0) and released can be, and then the sink talks to that test's server).
    let port = 9;
    assert!(
        std::net::TcpStream::connect(("127.0.0.1", port)).is_err(),
        "something listens on 127.0.0.1:{port}"
    );
    let target: RerunTarget = format!("connect:rerun+http://127.0.0.1:{port}/proxy")
        .parse()
        .expect("a valid target");
    let sink = viz::open(Some(&target)).expect("connecting is lazy");
    for k in 0..10 {
        sink.frame(frame(0, k));
    }
    // rerun gives up connecting after its connect timeout (5 s in 0.36) and says so.
    match sink.shutdown() {
        Err(VizError::Flush(_)) => {}
        other => panic!("expected a flush error for an absent viewer, got {other:?}"),
    }
}

/// The main job with `--rerun save:PATH.rrd`: the demo's three UAVs, read back from the
/// file the real binary wrote.
#[test]
fn rrd_written_by_the_demo_holds_every_uavs_entities() {
    let path = rrd_path("viz_rrd_demo.rrd");
    let _ = std::fs::remove_file(&path);
    let db = rrd_path("viz_rrd_demo.db");
    let _ = std::fs::remove_file(&db);
    binary_support::run_ok(
        std::process::Command::new(env!("CARGO_BIN_EXE_cloudpilot"))
            .args([
                "demo",
                "--uavs",
                "3",
                "--duration",
                "8",
                "--addr",
                "127.0.0.1:0",
                "--token",
                "viz-test-operator-token",
            ])
            .arg("--db")
            .arg(&db)
            .arg("--rerun")
            .arg(format!("save:{}", path.display())),
    );
    let decoded = decode(&path);
    for id in ["uav-1", "uav-2", "uav-3"] {
        for leaf in LEAVES {
            let entity = format!("/uav/{id}/{leaf}");
            assert!(
                decoded.rows.get(&entity).copied().unwrap_or(0) > 0,
                "{entity} missing; found {:?}",
                decoded.rows.keys().collect::<Vec<_>>()
            );
        }
        // ~8 s of 20 Hz telemetry, less what reordering drops on the slow link.
        let frames = decoded.rows[&format!("/uav/{id}/tracking_error_m")];
        assert!(frames > 60, "{id}: {frames} frames");
        // The demo's UAV hovers at its start point until its link is up, then gets its
        // trajectory: two assignments, two desired paths.
        assert_eq!(decoded.rows[&format!("/uav/{id}/desired_path")], 2);
    }
}

/// A flight the demo flew, read back from its database three ways: the flight log's rows
/// (the reference), `GET /api/flights/{id}/export.rrd` of `cloudpilot serve` on that
/// database, and `cloudpilot export`. Both exports hold one frame per stored sample on the
/// flight's own time axis, with the stored values.
#[test]
fn a_stored_flight_exports_by_rest_and_by_the_cli_with_every_sample() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("flights.db");
    let token = "export-test-operator-token";
    binary_support::run_ok(
        std::process::Command::new(binary_support::BIN)
            .args([
                "demo",
                "--uavs",
                "2",
                "--duration",
                "5",
                "--addr",
                "127.0.0.1:0",
            ])
            .args(["--token", token])
            .arg("--db")
            .arg(&db),
    );

    let runtime = tokio::runtime::Runtime::new().unwrap();
    let (flight, samples) = runtime.block_on(async {
        let store = cloudpilot::store::Store::open(&db).await.unwrap();
        let flights = store.list_flights().await.unwrap();
        let flight = flights.into_iter().find(|f| f.uav_id == "uav-2").unwrap();
        let samples = store.samples(flight.id, None, None).await.unwrap();
        store.close().await;
        (flight, samples)
    });
    assert!(samples.len() > 40, "{} samples", samples.len());

    let (_serve, addr) = binary_support::start(
        dir.path(),
        &[
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--token",
            token,
            "--db",
            "flights.db",
        ],
        "serving on http://",
    );
    let path = format!("/api/flights/{}/export.rrd", flight.id);
    let auth = format!("Bearer {token}");
    assert_eq!(binary_support::get(&addr, &path, &[]).status, 401);
    assert_eq!(
        binary_support::get(
            &addr,
            "/api/flights/999999/export.rrd",
            &[("Authorization", &auth)]
        )
        .status,
        404
    );
    let answer = binary_support::get(&addr, &path, &[("Authorization", &auth)]);
    assert_eq!(answer.status, 200);
    assert_eq!(
        answer.header("content-type"),
        Some("application/octet-stream")
    );
    let by_rest = decode_from(answer.body.as_slice());

    let rrd = dir.path().join("flight.rrd");
    binary_support::run_ok(
        std::process::Command::new(binary_support::BIN)
            .args(["export", "--flight", &flight.id.to_string(), "--db"])
            .arg(&db)
            .arg("--rrd")
            .arg(&rrd),
    );
    let by_cli = decode(&rrd);

    let expected_nanos: Vec<i64> = samples
        .iter()
        .map(|s| (s.t_secs * 1e9).round() as i64)
        .collect();
    let mut expected_errors: Vec<f64> = samples
        .iter()
        .map(|s| (s.x - s.desired_x).hypot(s.y - s.desired_y))
        .collect();
    expected_errors.sort_by(f64::total_cmp);
    for decoded in [&by_rest, &by_cli] {
        let e = "/uav/uav-2/tracking_error_m";
        assert_eq!(decoded.rows[e], samples.len());
        assert_eq!(decoded.rows["/uav/uav-2/position"], samples.len());
        assert_eq!(decoded.rows["/uav/uav-2/desired_path"], 1);
        assert!(decoded.rows["/uav/uav-2/horizon"] == samples.len());
        assert!(
            decoded.rows.keys().all(|k| k.starts_with("/uav/uav-2/")),
            "only the flight's UAV: {:?}",
            decoded.rows.keys().collect::<Vec<_>>()
        );
        let mut nanos = decoded.times_nanos[e].clone();
        nanos.sort_unstable();
        // rerun stores durations in whole nanoseconds.
        for (got, want) in nanos.iter().zip(&expected_nanos) {
            assert!((got - want).abs() <= 1, "time {got} ns, stored {want} ns");
        }
        let mut errors = decoded.tracking_error_values[e].clone();
        errors.sort_by(f64::total_cmp);
        assert_eq!(errors, expected_errors);
    }
}
