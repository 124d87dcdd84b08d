//! The live MPC flies a model version's input delay: a UAV whose plant hides a 0.15 s
//! input delay, flown in virtual time through the networked session (the thesis's
//! N(0.5, 0.1) s links, exact compensation), tracks measurably better when the session's
//! model names the delay than with the nominal model alone. The session plans from the
//! state the first planned input will meet, `d` after it acts.

#![allow(clippy::unwrap_used)]

use std::sync::Arc;

use cloudpilot_core::model::Dynamics;
use cloudpilot_core::model::effects::EffectsModel;
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::ncs::CompensationMode;
use cloudpilot_core::physics::{Effect, EffectSet};
use cloudpilot_core::sim::experiment::thesis::ThesisSettings;
use cloudpilot_core::sim::experiment::{FlightSpec, fly};
use cloudpilot_core::sim::plant::PlantSettings;

const DELAY_SECS: f64 = 0.15;

fn xy_rmse(model: Arc<dyn Dynamics>, seed: u64) -> f64 {
    let plant = PlantSettings::with_effects(
        EffectSet::new([Effect::InputDelay {
            delay_secs: DELAY_SECS,
        }])
        .unwrap(),
    );
    let spec = FlightSpec::thesis(CompensationMode::Exact, plant, seed);
    let planner = ThesisSettings::default().planner().unwrap();
    fly(&spec, NominalParams::default(), model, planner)
        .unwrap()
        .rmse
        .xy_rmse
}

#[test]
fn a_named_input_delay_tracks_better_than_the_nominal_model() {
    let p = NominalParams::default();
    let nominal: Arc<dyn Dynamics> = Arc::new(NominalModel::new(p, 0.1).unwrap());
    let named: Arc<dyn Dynamics> = Arc::new(
        EffectsModel::new(
            p,
            vec![Effect::InputDelay {
                delay_secs: DELAY_SECS,
            }],
            0.1,
        )
        .unwrap(),
    );
    assert_eq!(named.input_delay_secs(), DELAY_SECS);
    for seed in [1, 2, 3] {
        let without = xy_rmse(Arc::clone(&nominal), seed);
        let with = xy_rmse(Arc::clone(&named), seed);
        eprintln!("seed {seed}: XY RMSE nominal {without:.4} m, named delay {with:.4} m");
        assert!(
            with < 0.8 * without,
            "seed {seed}: named delay {with:.4} m vs nominal {without:.4} m"
        );
    }
}
