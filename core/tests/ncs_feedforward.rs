//! The live MPC flies a model version's feedforward: a UAV whose velocity loop hides a
//! setpoint feedforward (β = 0.6 on both axes: 60 % of each command change reaches the
//! velocity at once), flown in virtual time through the networked session (the thesis's
//! N(0.5, 0.1) s links, exact compensation), tracks measurably better when the session
//! flies the model the discrepancy workflow fits on a flight of the same UAV than with
//! the nominal model. The fitted model plans with the jumps (`mpc::ilqr`, feedforward)
//! from the command in force, and the downlink compensator rolls the telemetry forward
//! through them.

#![allow(clippy::unwrap_used)]

mod discrepancy_support;

use std::sync::Arc;

use cloudpilot_core::discrepancy::{DiscrepancySettings, analyse};
use cloudpilot_core::model::Dynamics;
use cloudpilot_core::model::effects::{EffectsModel, ModelVersion};
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::physics::{Effect, EffectName, EffectSet};
use discrepancy_support::{closed_loop_xy_rmse, plant_flight};

const BETA: f64 = 0.6;

fn hidden() -> EffectSet {
    EffectSet::new([Effect::Feedforward {
        beta_x: BETA,
        beta_y: BETA,
    }])
    .unwrap()
}

#[test]
fn a_fitted_feedforward_tracks_better_than_the_nominal_model() {
    let p = NominalParams::default();
    // The model the workflow names on a 60 s flight of this UAV (what --save-model writes).
    let start = ModelVersion::new(p, EffectSet::none(), "nominal");
    let report = analyse(
        &plant_flight(&hidden(), 11, 60.0),
        &start,
        &DiscrepancySettings::default(),
    )
    .unwrap();
    let Some(Effect::Feedforward { beta_x, beta_y }) = report.effects.get(EffectName::Feedforward)
    else {
        panic!("feedforward not named: {:?}", report.effects);
    };
    eprintln!("fitted: {:?}", report.effects);
    assert!(
        (beta_x - BETA).abs() < 0.1 * BETA && (beta_y - BETA).abs() < 0.1 * BETA,
        "beta {beta_x} {beta_y}"
    );
    let nominal: Arc<dyn Dynamics> = Arc::new(NominalModel::new(p, 0.1).unwrap());
    let fitted: Arc<dyn Dynamics> =
        Arc::new(EffectsModel::new(p, report.effects.to_vec(), 0.1).unwrap());
    for seed in [1, 2, 3] {
        let without = closed_loop_xy_rmse(hidden(), Arc::clone(&nominal), seed);
        let with = closed_loop_xy_rmse(hidden(), Arc::clone(&fitted), seed);
        eprintln!("seed {seed}: XY RMSE nominal {without:.4} m, fitted feedforward {with:.4} m");
        assert!(
            with < 0.8 * without,
            "seed {seed}: fitted feedforward {with:.4} m vs nominal {without:.4} m"
        );
    }
}
