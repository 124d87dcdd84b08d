//! The effects model against the truth plant: with the same effects and a noise-free
//! measurement, `EffectsModel::simulate_logged` reproduces a recorded plant flight. Both
//! run the effect library's right-hand side; the plant integrates it in 2 ms RK4 pieces
//! split at the delayed command switches (its delay line), the model in 10 ms sub-steps
//! along the log (its logged delay), so this checks the two delay paths against each
//! other. The physics itself is checked against closed forms in `plant_effects.rs`.

mod discrepancy_support;

use cloudpilot_core::model::Dynamics;
use cloudpilot_core::model::effects::EffectsModel;
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::physics::EffectSet;
use cloudpilot_core::sim::plant::MocapSettings;
use discrepancy_support::*;

#[test]
fn effects_model_reproduces_the_plant_with_every_effect_on() {
    let truth = EffectSet::all_realistic();
    let flight = plant_flight_with(&truth, 3, 20.0, MocapSettings::exact());
    let model = EffectsModel::new(NominalParams::default(), truth, flight.dt_secs()).unwrap();
    let states = flight.states();
    // 2 s open-loop windows from the true state, as the workflow runs them.
    let mut worst: f64 = 0.0;
    for k0 in (0..states.len() - 201).step_by(50) {
        let sim = model.simulate_logged(&states[k0], flight.inputs(), k0, 200);
        for (j, s) in sim.iter().enumerate() {
            worst = worst.max((s - states[k0 + 1 + j]).amax());
        }
    }
    assert!(worst < 1e-6, "worst state error {worst}");
    // And from the very start (the plant sees a zero command before the first one).
    let sim = model.simulate_logged(&states[0], flight.inputs(), 0, 100);
    assert!((sim[99] - states[100]).amax() < 1e-6);
}
