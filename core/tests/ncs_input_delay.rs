//! The live MPC flies a model version's input delay: a UAV whose plant hides a 0.15 s
//! input delay, flown in virtual time through the networked session (the thesis's
//! N(0.5, 0.1) s links, exact compensation), tracks measurably better when the session's
//! model names the delay than with the nominal model alone. The session plans from the
//! state the first planned input will meet, `d` after it acts.

#![allow(clippy::unwrap_used)]

mod discrepancy_support;

use std::sync::Arc;

use discrepancy_support::closed_loop_xy_rmse;

use cloudpilot_core::model::Dynamics;
use cloudpilot_core::model::effects::EffectsModel;
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::physics::{Effect, EffectSet};

const DELAY_SECS: f64 = 0.15;

fn hidden() -> EffectSet {
    EffectSet::new([Effect::InputDelay {
        delay_secs: DELAY_SECS,
    }])
    .unwrap()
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
        let without = closed_loop_xy_rmse(hidden(), Arc::clone(&nominal), seed);
        let with = closed_loop_xy_rmse(hidden(), Arc::clone(&named), seed);
        eprintln!("seed {seed}: XY RMSE nominal {without:.4} m, named delay {with:.4} m");
        assert!(
            with < 0.8 * without,
            "seed {seed}: named delay {with:.4} m vs nominal {without:.4} m"
        );
    }
}
