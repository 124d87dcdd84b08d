//! The model-discrepancy workflow on stored flights: a simulated UAV with a hidden
//! effect flies through the real service (MPC, real WebSockets, a real SQLite file);
//! `POST /api/flights/{id}/discrepancy` and `cloudpilot discrepancy --flight ID --db
//! PATH` then see only what the service logged. Runs in real time (~40 s).

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use cloudpilot::service::ServiceConfig;
use cloudpilot::sim::network::LinkSettings;
use cloudpilot::sim::plant::PlantSettings;
use cloudpilot::store::{NewFlight, Sample};
use cloudpilot::trajectory::Trajectory;
use cloudpilot::uav::sim::{SimUavSettings, run_sim_uav};
use service_support::*;
use tokio_util::sync::CancellationToken;

const BIN: &str = env!("CARGO_BIN_EXE_cloudpilot");

async fn post(s: &Server, path: &str, body: Option<&str>) -> Answer {
    http(s.addr, "POST", path, Some(OPERATOR), body).await
}

fn effect_names(report: &serde_json::Value) -> Vec<String> {
    report["effects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap().to_owned())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stored_flight_names_its_hidden_effect_over_rest_and_the_cli() {
    let s = Server::start(ServiceConfig::default(), mpc_factory(None)).await;
    s.state
        .register_uav("windy", "token-windy-0123456789")
        .await
        .unwrap();
    // A lemniscate: speed and direction vary, so the effects are told apart.
    let path = Trajectory::Lemniscate {
        center_x_m: 0.0,
        center_y_m: 0.0,
        half_width_m: 0.8,
        period_secs: 12.0,
    };
    s.state.assign_trajectory("windy", path).await.unwrap();
    let cancel = CancellationToken::new();
    let uav = tokio::spawn(run_sim_uav(
        SimUavSettings {
            server_url: format!("ws://{}", s.addr),
            uav_id: "windy".into(),
            token: "token-windy-0123456789".into(),
            uplink: LinkSettings::normal(0.05, 0.01),
            downlink: LinkSettings::normal(0.05, 0.01),
            plant: PlantSettings::with_effects("constant_wind=0.12:-0.08".parse().unwrap()),
            seed: 7,
            ..SimUavSettings::default()
        },
        cancel.clone(),
    ));
    tokio::time::sleep(std::time::Duration::from_secs(40)).await;
    cancel.cancel();
    uav.await.unwrap().unwrap();
    s.state.log().flush().await.unwrap();
    let flight_id = s.state.uav_status("windy").unwrap().flight_id.unwrap();

    // No body: start from the nominal model.
    let answer = post(&s, &format!("/api/flights/{flight_id}/discrepancy"), None).await;
    assert_eq!(answer.status, 200, "{}", answer.body);
    let report = answer.json();
    assert_eq!(report["flight_id"], flight_id);
    let analysed = &report["analysed"];
    assert!(
        (analysed["dt_secs"].as_f64().unwrap() - 0.05).abs() < 0.002,
        "{analysed}"
    );
    assert!(analysed["to_secs"].as_f64().unwrap() - analysed["from_secs"].as_f64().unwrap() > 35.0);
    let names = effect_names(&report);
    assert!(
        names.contains(&"constant_wind".to_owned()),
        "named {names:?}"
    );
    let wind = report["effects"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["name"] == "constant_wind")
        .unwrap();
    let (ax, ay) = (
        wind["params"]["ax_mps2"].as_f64().unwrap(),
        wind["params"]["ay_mps2"].as_f64().unwrap(),
    );
    eprintln!("effects {}", report["effects"]);
    eprintln!(
        "summary {}; gap {} → {} m",
        report["summary"], report["gap_before"], report["gap_after"]
    );
    // Through the live pipeline (closed loop, 20 Hz telemetry over a jittery link)
    // the fits land within 25 %; on plant flights the core tests hold them to 15 %.
    assert!((ax - 0.12).abs() < 0.25 * 0.12, "ax {ax}");
    assert!((ay + 0.08).abs() < 0.25 * 0.08, "ay {ay}");
    let (before, after) = (
        report["gap_before"].as_f64().unwrap(),
        report["gap_after"].as_f64().unwrap(),
    );
    assert!(after < 0.4 * before, "gap {before} → {after}");
    assert_eq!(
        report["model"]["kind"],
        "cloudpilot.model.nominal+effects.v1"
    );

    // Bad requests get clear errors and change nothing.
    let bad = post(
        &s,
        &format!("/api/flights/{flight_id}/discrepancy"),
        Some("{not json"),
    )
    .await;
    assert_eq!(bad.status, 400, "{}", bad.body);
    let bad = post(
        &s,
        &format!("/api/flights/{flight_id}/discrepancy"),
        Some(r#"{"tau_x_secs": -1}"#),
    )
    .await;
    assert_eq!(bad.status, 422, "{}", bad.body);
    assert!(bad.body.contains("tau_x_secs"), "{}", bad.body);
    let unknown = post(&s, "/api/flights/999999/discrepancy", None).await;
    assert_eq!(unknown.status, 404, "{}", unknown.body);
    let unauthenticated = http(
        s.addr,
        "POST",
        &format!("/api/flights/{flight_id}/discrepancy"),
        None,
        None,
    )
    .await;
    assert_eq!(unauthenticated.status, 401);
    // A flight too short to analyse: 422 saying why.
    let short = s
        .state
        .store()
        .create_flight(&NewFlight {
            uav_id: "windy".into(),
            started_at_unix_ms: 0,
            model: "nominal".into(),
            settings: serde_json::json!({}),
        })
        .await
        .unwrap();
    for k in 0..10 {
        s.state
            .log()
            .log(cloudpilot::store::LogRecord::Sample(Sample {
                flight_id: short,
                t_secs: k as f64 * 0.05,
                x: 0.0,
                y: 0.0,
                vx: 0.0,
                vy: 0.0,
                ux: 0.0,
                uy: 0.0,
                tau_u_secs: None,
                tau_d_secs: None,
                desired_x: 0.0,
                desired_y: 0.0,
            }));
    }
    s.state.log().flush().await.unwrap();
    let too_short = post(&s, &format!("/api/flights/{short}/discrepancy"), None).await;
    assert_eq!(too_short.status, 422, "{}", too_short.body);
    assert!(too_short.body.contains("samples"), "{}", too_short.body);
    // The session's flight was not touched by any of this.
    let again = post(&s, &format!("/api/flights/{flight_id}/discrepancy"), None).await;
    assert_eq!(effect_names(&again.json()), names);

    // The CLI on the same database gives the same answer.
    let (store, _dir, db) = s.stop().await;
    store.close().await;
    let out = std::process::Command::new(BIN)
        .args(["discrepancy", "--flight", &flight_id.to_string(), "--db"])
        .arg(&db)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cli: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(effect_names(&cli), names);
    assert_eq!(cli["gap_before"], report["gap_before"]);
    assert_eq!(cli["gap_after"], report["gap_after"]);
    let missing = std::process::Command::new(BIN)
        .args([
            "discrepancy",
            "--flight",
            "1",
            "--db",
            "/nonexistent/flights.db",
        ])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no flight log"));
}
