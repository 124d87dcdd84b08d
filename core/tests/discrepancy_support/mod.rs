//! Measured flights for the discrepancy tests, recorded from the truth plant
//! (`sim::plant`) with hidden effects under the plant's excitation generator, measured by
//! its mocap + Kalman filter. The workflow only ever sees the resulting `UniformSeries`.
#![allow(dead_code)]

use std::sync::Arc;

use cloudpilot_core::flight::UniformSeries;
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::model::{Dynamics, State};
use cloudpilot_core::ncs::CompensationMode;
use cloudpilot_core::physics::{Effect, EffectName, EffectSet};
use cloudpilot_core::sim::experiment::thesis::ThesisSettings;
use cloudpilot_core::sim::experiment::{FlightSpec, fly};
use cloudpilot_core::sim::plant::{
    MocapSettings, PlantSettings, excitation_commands, record_flight,
};

/// XY tracking RMSE, m, of the thesis's networked flight (N(0.5, 0.1) s links, exact
/// compensation, the MPC) of a UAV whose plant hides `effects`, its session planning on
/// `model`: how the live MPC flies a model version.
pub fn closed_loop_xy_rmse(effects: EffectSet, model: Arc<dyn Dynamics>, seed: u64) -> f64 {
    let plant = PlantSettings::with_effects(effects);
    let spec = FlightSpec::thesis(CompensationMode::Exact, plant, seed);
    let planner = ThesisSettings::default()
        .planner()
        .expect("the thesis's MPC settings are valid");
    fly(&spec, NominalParams::default(), model, planner)
        .expect("the flight runs")
        .rmse
        .xy_rmse
}

/// Sample rate of the recorded flights, Hz (the mocap rate).
pub const RATE_HZ: f64 = 100.0;

/// A flight of `duration_secs` of the plant with `effects`, default mocap (IMU-aided
/// Kalman filter, σ = 1 mm), default closed-loop excitation up to ±0.6 m/s.
pub fn plant_flight(effects: &EffectSet, seed: u64, duration_secs: f64) -> UniformSeries {
    plant_flight_with(effects, seed, duration_secs, MocapSettings::default())
}

/// As [`plant_flight`] with a chosen measurement.
pub fn plant_flight_with(
    effects: &EffectSet,
    seed: u64,
    duration_secs: f64,
    mocap: MocapSettings,
) -> UniformSeries {
    let settings = PlantSettings {
        mocap,
        ..PlantSettings::with_effects(*effects)
    };
    let excitation = excitation_commands(seed, duration_secs, 0.6);
    let flight = record_flight(
        &settings,
        &State::zeros(),
        &mut |t, x| excitation.command(t, x),
        duration_secs,
        RATE_HZ,
        seed.wrapping_add(1000),
    )
    .expect("valid plant settings");
    UniformSeries::from_flight(&flight).expect("recorded flights are uniform")
}

/// `name` at `k` times its realistic magnitude (`EffectSet::realistic`).
pub fn realistic(name: EffectName, k: f64) -> EffectSet {
    EffectSet::realistic(name).scaled(k, &NominalParams::default())
}

/// Largest parameter error of `fitted` relative to `truth` (same effect kind), with the
/// largest |truth parameter| of the effect as the scale (so a wind of (0.08, −0.05) is
/// judged on 0.08).
pub fn param_error(truth: &Effect, fitted: &Effect) -> f64 {
    let t = truth.params();
    let f = fitted.params();
    let scale = t.iter().map(|v| v.abs()).fold(0.0, f64::max);
    t.iter()
        .zip(&f)
        .map(|(a, b)| (a - b).abs() / scale)
        .fold(0.0, f64::max)
}

/// Names of the effects that are on, sorted.
pub fn names(effects: &[Effect]) -> Vec<EffectName> {
    let mut n: Vec<EffectName> = effects.iter().map(Effect::name).collect();
    n.sort();
    n
}
