//! The discrepancy workflow's model version carried through, with the real binary: a
//! flight recorded with a hidden effect → `discrepancy --save-model` names it and writes
//! the model version → `learn --model` fits the GP on top of it (the base already
//! explains most of the gap) → `demo --model` flies its sessions on it.

#![allow(clippy::unwrap_used)]

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_cloudpilot");

fn run(args: &[&str]) -> String {
    let out = Command::new(BIN).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "cloudpilot {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn a_discrepancy_model_version_feeds_learn_and_the_live_sessions() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let (csv, model, db) = (p("drag.csv"), p("model.json"), p("demo.db"));
    run(&[
        "record",
        "--out",
        &csv,
        "--effects",
        "linear_drag=0.4",
        "--duration",
        "90",
    ]);
    let report: serde_json::Value = serde_json::from_str(&run(&[
        "discrepancy",
        "--csv",
        &csv,
        "--json",
        "--save-model",
        &model,
    ]))
    .unwrap();
    assert_eq!(report["effects"][0]["name"], "linear_drag", "{report}");

    // learn on the nominal model and on the model version, same flight.
    let plain: serde_json::Value =
        serde_json::from_str(&run(&["learn", "--csv", &csv, "--json"])).unwrap();
    let based: serde_json::Value = serde_json::from_str(&run(&[
        "learn",
        "--csv",
        &csv,
        "--model",
        &model,
        "--json",
        "--save",
        &p("learned.json"),
    ]))
    .unwrap();
    let base_gap = based["nominal"]["pos_rmse_2s"].as_f64().unwrap();
    let nominal_gap = plain["nominal"]["pos_rmse_2s"].as_f64().unwrap();
    // The named effect already closes most of the gap; the GP on top does no harm.
    assert!(
        base_gap < 0.3 * nominal_gap,
        "base {base_gap} vs nominal {nominal_gap}"
    );
    assert!(
        based["gp"]["pos_rmse_2s"].as_f64().unwrap() <= 1.1 * base_gap,
        "{based}"
    );
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("learned.json")).unwrap()).unwrap();
    assert_eq!(saved["effects"][0]["name"], "linear_drag");

    // A demo flown on the model version records it as the flight's model.
    run(&[
        "demo",
        "--uavs",
        "1",
        "--duration",
        "4",
        "--addr",
        "127.0.0.1:0",
        "--db",
        &db,
        "--token",
        "model-test-operator-token",
        "--model",
        &model,
    ]);
    let flights = tokio::runtime::Runtime::new().unwrap().block_on(async {
        let store = cloudpilot::store::Store::open(&db).await.unwrap();
        let f = store.list_flights().await.unwrap();
        store.close().await;
        f
    });
    assert_eq!(flights.len(), 1);
    assert_eq!(flights[0].model, "nominal+linear_drag");

    // Not a model version: a clear error, nothing started.
    std::fs::write(p("bad.json"), r#"{"kind": "something else"}"#).unwrap();
    let out = Command::new(BIN)
        .args(["learn", "--csv", &csv, "--model", &p("bad.json")])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("model version"));
}
