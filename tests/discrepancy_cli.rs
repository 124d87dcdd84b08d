//! `cloudpilot discrepancy` with the real binary: a flight CSV with a hidden effect in,
//! the named effect saved as a model version, the figures written as SVG; and starting
//! from the saved model finds nothing more.

#![allow(clippy::unwrap_used)]

use std::process::Command;

use cloudpilot::model::State;
use cloudpilot::model::effects::ModelVersion;
use cloudpilot::physics::{EffectName, EffectSet};
use cloudpilot::sim::plant::{PlantSettings, excitation_commands, record_flight};

const BIN: &str = env!("CARGO_BIN_EXE_cloudpilot");

fn discrepancy(args: &[&str]) -> serde_json::Value {
    let out = Command::new(BIN)
        .arg("discrepancy")
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "cloudpilot discrepancy {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn run_reads_the_csv_writes_the_model_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let excitation = excitation_commands(4, 40.0, 0.6);
    let flight = record_flight(
        &PlantSettings::with_effects(EffectSet::realistic(EffectName::AxisCoupling)),
        &State::zeros(),
        &mut |t, x| excitation.command(t, x),
        40.0,
        100.0,
        4,
    )
    .unwrap();
    flight
        .write_csv(std::fs::File::create(p("flight.csv")).unwrap())
        .unwrap();
    let (csv, plots, saved) = (p("flight.csv"), p("plots"), p("model.json"));
    discrepancy(&[
        "--csv",
        &csv,
        "--json",
        "--plot",
        &plots,
        "--save-model",
        &saved,
    ]);
    let model: ModelVersion =
        serde_json::from_str(&std::fs::read_to_string(&saved).unwrap()).unwrap();
    assert_eq!(model.effects.len(), 1);
    assert_eq!(model.effects[0].name(), EffectName::AxisCoupling);
    for f in [
        "residual_axis_coupling.svg",
        "prediction_error.svg",
        "predicted_vs_measured_x.svg",
        "predicted_vs_measured_y.svg",
    ] {
        let svg = std::fs::read_to_string(dir.path().join("plots").join(f)).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("<circle") | svg.contains("<path"),
            "{f}"
        );
    }
    // Starting from the saved model finds nothing more.
    let again = discrepancy(&["--csv", &csv, "--model", &saved, "--json"]);
    assert!(
        again["effects"].as_array().unwrap().is_empty(),
        "{}",
        again["summary"]
    );
}
