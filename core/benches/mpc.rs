//! Criterion benches of the MPC solver on the standard scenario (circle r = 0.5 m,
//! T = 10 s, from rest at (1.5, −1.0) m so bounds are active early): the problems of a
//! recorded closed-loop flight on the nominal model are re-solved in turn, warm-started
//! from the horizon the flight had solved one step earlier, and cold from zeros. The GP
//! entry does the same on the learned model (nominal + sparse GP residual, M = 50),
//! fitted before timing on a 120 s simulated flight with `quadratic_drag` hidden, its
//! flight closed on the learned model.
//!
//! `cargo bench -p cloudpilot-core --bench mpc`

use std::hint::black_box;
use std::sync::Arc;

use cloudpilot_core::model::gp::training::{ResidualGpSettings, TrainingData, fit_residual_gp};
use cloudpilot_core::model::learned::LearnedModel;
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::model::{Dynamics, Input, State};
use cloudpilot_core::mpc::{MpcProblem, MpcSettings, MpcSolver, fill_reference};
use cloudpilot_core::physics::{EffectName, EffectSet};
use cloudpilot_core::sim::plant::{PlantSettings, record_excitation_flight};
use cloudpilot_core::trajectory::Trajectory;
use criterion::{Criterion, criterion_group, criterion_main};

/// One step of the recorded flight: `x(k)`, the reference, and `U(k−1)`.
struct Step {
    x0: State,
    reference: Vec<State>,
    previous: Option<Vec<Input>>,
}

fn record_flight(model: &dyn Dynamics, settings: &MpcSettings) -> Vec<Step> {
    let mut solver = MpcSolver::new(settings.clone()).expect("default settings are valid");
    let traj = Trajectory::thesis_circle();
    let mut x = State::new(1.5, -1.0, 0.0, 0.0);
    let mut prev: Option<Vec<Input>> = None;
    let mut steps = Vec::new();
    for k in 0..100 {
        let mut reference = vec![State::zeros(); settings.horizon_steps];
        fill_reference(
            &traj,
            k as f64 * settings.dt_secs,
            settings.dt_secs,
            &mut reference,
        );
        let mut problem = MpcProblem::new(x, &reference);
        if let Some(p) = prev.as_deref() {
            problem = problem.with_previous(p);
        }
        solver
            .solve_in_place(model, &problem)
            .expect("valid problem");
        let inputs = solver.inputs().to_vec();
        x = model.step(&x, &inputs[0]);
        steps.push(Step {
            x0: problem.x0,
            reference,
            previous: prev.take(),
        });
        prev = Some(inputs);
    }
    steps
}

fn bench_nominal(c: &mut Criterion) {
    let settings = MpcSettings::default();
    let model = NominalModel::new(NominalParams::default(), settings.dt_secs)
        .expect("default parameters are valid");
    let flight = record_flight(&model, &settings);
    let mut solver = MpcSolver::new(settings.clone()).expect("default settings are valid");
    let zeros = vec![Input::zeros(); settings.horizon_steps];

    let mut i = 0;
    c.bench_function("nominal warm-started solve (circle flight)", |b| {
        b.iter(|| {
            let step = &flight[i % flight.len()];
            i += 1;
            let mut problem = MpcProblem::new(step.x0, &step.reference);
            if let Some(p) = step.previous.as_deref() {
                problem = problem.with_previous(p);
            }
            black_box(solver.solve_in_place(&model, black_box(&problem)))
        })
    });
    let mut i = 0;
    c.bench_function("nominal cold solve (circle flight)", |b| {
        b.iter(|| {
            let step = &flight[i % flight.len()];
            i += 1;
            let mut problem = MpcProblem::new(step.x0, &step.reference).with_initial_guess(&zeros);
            if let Some(p) = step.previous.as_deref() {
                problem = problem.with_previous(p);
            }
            black_box(solver.solve_in_place(&model, black_box(&problem)))
        })
    });
}

/// The residual GP (M = 50) fitted on a 120 s truth-plant flight with `quadratic_drag`
/// hidden, commands held at the 10 Hz control rate (the models' zero-order hold).
fn learned_model(nominal: NominalModel) -> LearnedModel {
    let plant = PlantSettings::with_effects(EffectSet::realistic(EffectName::QuadraticDrag));
    let flight = record_excitation_flight(&plant, 120.0, 100.0, 10.0, 0.6, 3)
        .expect("valid plant settings and recording parameters");
    let data = TrainingData::from_flight(&flight, &nominal).expect("a regular 100 Hz recording");
    let settings = ResidualGpSettings {
        inducing: 50,
        ..ResidualGpSettings::default()
    };
    let fit = fit_residual_gp(&data, &settings).expect("enough finite data");
    LearnedModel::new(Arc::new(nominal), Some(fit.gp))
}

fn bench_gp(c: &mut Criterion) {
    let settings = MpcSettings::default();
    let nominal = NominalModel::new(NominalParams::default(), settings.dt_secs)
        .expect("default parameters are valid");
    let model = learned_model(nominal);
    let flight = record_flight(&model, &settings);
    let mut solver = MpcSolver::new(settings.clone()).expect("default settings are valid");

    let mut i = 0;
    c.bench_function("gp (M=50) warm-started solve (circle flight)", |b| {
        b.iter(|| {
            let step = &flight[i % flight.len()];
            i += 1;
            let mut problem = MpcProblem::new(step.x0, &step.reference);
            if let Some(p) = step.previous.as_deref() {
                problem = problem.with_previous(p);
            }
            black_box(solver.solve_in_place(&model, black_box(&problem)))
        })
    });
}

criterion_group!(benches, bench_nominal, bench_gp);
criterion_main!(benches);
