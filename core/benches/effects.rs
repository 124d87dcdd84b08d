//! Criterion benches of the effects model (nominal + every library effect at its
//! realistic magnitude): one step and one linearisation at the MPC's 0.1 s step (the
//! calls an MPC makes when a model version flies), and a 2 s rollout along a 100 Hz
//! input log with the input delay (the discrepancy fitter's inner loop).
//!
//! `cargo bench -p cloudpilot-core --bench effects`

use std::hint::black_box;

use cloudpilot_core::model::effects::EffectsModel;
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::model::{Dynamics, Input, State};
use cloudpilot_core::physics::EffectSet;
use criterion::{Criterion, criterion_group, criterion_main};

fn effects_model(c: &mut Criterion) {
    let mpc = EffectsModel::new(NominalParams::default(), EffectSet::all_realistic(), 0.1)
        .expect("realistic effects are valid");
    let x = State::new(0.1, -0.2, 0.35, -0.3);
    // Inside the saturation limit, so every effect's Jacobian is exercised.
    let u = Input::new(0.25, -0.2);
    c.bench_function("effects_model/step_0.1s", |b| {
        b.iter(|| mpc.step(black_box(&x), black_box(&u)))
    });
    c.bench_function("effects_model/linearize_0.1s", |b| {
        b.iter(|| mpc.linearize(black_box(&x), black_box(&u)))
    });
    let log = EffectsModel::new(NominalParams::default(), EffectSet::all_realistic(), 0.01)
        .expect("realistic effects are valid");
    let inputs: Vec<Input> = (0..400)
        .map(|k| {
            let t = k as f64 * 0.01;
            Input::new(0.5 * (1.3 * t).sin(), 0.4 * (0.7 * t).cos())
        })
        .collect();
    c.bench_function("effects_model/simulate_logged_2s_at_100hz", |b| {
        b.iter(|| log.simulate_logged(black_box(&x), black_box(&inputs), 100, 200))
    });
}

criterion_group!(benches, effects_model);
criterion_main!(benches);
