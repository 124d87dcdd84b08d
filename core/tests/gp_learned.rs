//! The learned model `f_n + g`, training-data construction, L-BFGS, and the end-to-end
//! learner on a locally simulated flight with hidden quadratic drag.

use std::sync::Arc;

use cloudpilot_core::flight::{UniformSeries, resample_zoh};
use cloudpilot_core::model::evaluate::{
    OpenLoopSettings, one_step_velocity_rmse, prediction_metrics,
};
use cloudpilot_core::model::gp::hyperopt::{
    HyperoptSettings, LbfgsSettings, LbfgsStatus, initial_hyperparameters, minimise,
    optimise_hyperparameters,
};
use cloudpilot_core::model::gp::kernel::Hyperparameters;
use cloudpilot_core::model::gp::residual::{ResidualGp, gp_input};
use cloudpilot_core::model::gp::sparse::{SparseGp, log_marginal_likelihood};
use cloudpilot_core::model::gp::training::{
    ResidualGpSettings, TrainingData, TrainingWindow, fit_residual_gp,
};
use cloudpilot_core::model::gp::{GpInput, SparseMethod};
use cloudpilot_core::model::learned::{LearnedModel, LearnedModelSpec};
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::model::{Dynamics, Input, State};
use cloudpilot_core::physics::{EffectName, EffectSet};
use cloudpilot_core::sim::plant::{PlantSettings, record_excitation_flight};
use nalgebra::DVector;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn small_gp() -> ResidualGp {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let xs: Vec<GpInput> = (0..30)
        .map(|_| GpInput::from_fn(|_, _| rng.random_range(-0.6..0.6)))
        .collect();
    let outputs = std::array::from_fn(|i| {
        let ys: Vec<f64> = xs
            .iter()
            .map(|x| 0.05 * (x[i] * 3.0).sin() + 0.02 * x[(i + 1) % 4])
            .collect();
        let h = Hyperparameters {
            signal_variance: 0.01,
            length_scales: [0.5, 0.6, 0.7, 0.8],
            noise_variance: 1e-4,
        };
        SparseGp::fit(&xs, &ys, &xs[..10], h, SparseMethod::Vfe)
            .expect("fixed, valid hyperparameters on finite data")
    });
    ResidualGp::new(outputs)
}

#[test]
fn learned_step_is_nominal_plus_gp_mean_and_jacobians_match_central_differences() {
    let nominal = NominalModel::new(NominalParams::default(), 0.1).unwrap();
    let gp = small_gp();
    let model = LearnedModel::new(Arc::new(nominal), Some(gp.clone()));
    assert_eq!(model.name(), "nominal+gp");
    let x = State::new(0.3, -0.2, 0.25, -0.1);
    let u = Input::new(0.4, 0.2);
    let expected = nominal.step(&x, &u) + gp.mean(&gp_input(&x, &u));
    assert!((model.step(&x, &u) - expected).amax() < 1e-15);
    let lin = model.linearize(&x, &u);
    assert_eq!(lin.next, model.step(&x, &u));
    let h = 1e-6;
    for j in 0..4 {
        let mut e = State::zeros();
        e[j] = h;
        let col = (model.step(&(x + e), &u) - model.step(&(x - e), &u)) / (2.0 * h);
        assert!((col - lin.a.column(j)).amax() < 1e-8, "A col {j}");
    }
    for j in 0..2 {
        let mut e = Input::zeros();
        e[j] = h;
        let col = (model.step(&x, &(u + e)) - model.step(&x, &(u - e))) / (2.0 * h);
        assert!((col - lin.b.column(j)).amax() < 1e-8, "B col {j}");
    }
    // The GP contributes: A differs from the nominal A in the velocity columns.
    assert!((lin.a - nominal.a()).amax() > 1e-4);
}

#[test]
fn learned_model_without_gp_is_the_base_and_spec_round_trips() {
    let nominal = NominalModel::new(NominalParams::default(), 0.1).unwrap();
    let plain = LearnedModel::new(Arc::new(nominal), None);
    let x = State::new(0.1, 0.2, 0.3, 0.4);
    let u = Input::new(-0.2, 0.1);
    assert_eq!(plain.step(&x, &u), nominal.step(&x, &u));
    assert_eq!(plain.name(), "nominal");
    let spec = LearnedModelSpec {
        nominal: NominalParams::default(),
        effects: EffectSet::none(),
        dt_secs: 0.1,
        gp: Some(small_gp()),
    };
    let back: LearnedModelSpec =
        serde_json::from_str(&serde_json::to_string(&spec).unwrap()).unwrap();
    let (a, b) = (spec.build().unwrap(), back.build().unwrap());
    assert!((a.step(&x, &u) - b.step(&x, &u)).amax() < 1e-12);
    // A file from before effects existed has none.
    let mut old: serde_json::Value = serde_json::to_value(&spec).unwrap();
    old.as_object_mut().unwrap().remove("effects");
    let back: LearnedModelSpec = serde_json::from_value(old).unwrap();
    assert!(back.effects.is_empty());
}

#[test]
fn a_spec_with_effects_builds_on_the_effects_model() {
    use cloudpilot_core::model::effects::EffectsModel;
    use cloudpilot_core::physics::Effect;
    let effects = vec![Effect::LinearDrag { c_per_sec: 0.4 }];
    let spec = LearnedModelSpec {
        nominal: NominalParams::default(),
        effects: EffectSet::new(effects.clone()).unwrap(),
        dt_secs: 0.1,
        gp: None,
    };
    let built = spec.build().unwrap();
    let reference = EffectsModel::new(NominalParams::default(), effects, 0.1).unwrap();
    let x = State::new(0.1, 0.2, 0.3, 0.4);
    let u = Input::new(-0.2, 0.1);
    assert_eq!(built.step(&x, &u), reference.step(&x, &u));
    assert_eq!(built.name(), "nominal+linear_drag");
    let back: LearnedModelSpec =
        serde_json::from_str(&serde_json::to_string(&spec).unwrap()).unwrap();
    assert_eq!(back, spec);
}

#[test]
fn resampling_interpolates_states_and_averages_inputs_over_each_step() {
    // 100 Hz samples of a linear-in-time state; u changes at t = 0.15 s.
    let samples: Vec<(f64, State, Input)> = (0..=50)
        .map(|i| {
            let t = i as f64 * 0.01;
            let u = if t < 0.15 - 1e-12 {
                Input::new(0.1, 0.0)
            } else {
                Input::new(0.5, -0.5)
            };
            (t, State::new(t, 2.0 * t, 1.0, -1.0), u)
        })
        .collect();
    let series = resample_zoh(&samples, 0.1).unwrap();
    assert_eq!(series.len(), 6);
    for (k, x) in series.states().iter().enumerate() {
        let t = k as f64 * 0.1;
        assert!((x - State::new(t, 2.0 * t, 1.0, -1.0)).amax() < 1e-12);
    }
    // [0.1, 0.2) holds u = (0.1, 0) for 0.05 s and (0.5, −0.5) for 0.05 s: the model
    // step sees their time-weighted mean, what a zero-order hold over the step applied.
    assert!((series.inputs()[1] - Input::new(0.3, -0.25)).amax() < 1e-12);
    assert!((series.inputs()[2] - Input::new(0.5, -0.5)).amax() < 1e-12); // t = 0.2
    // Off-grid (irregular 30 ms) samples are interpolated too.
    let irregular: Vec<(f64, State, Input)> = (0..20)
        .map(|i| {
            let t = i as f64 * 0.03;
            (t, State::new(3.0 * t, 0.0, 0.0, 0.0), Input::zeros())
        })
        .collect();
    let s2 = resample_zoh(&irregular, 0.1).unwrap();
    assert!((s2.states()[5][0] - 1.5).abs() < 1e-12);
    assert!(
        resample_zoh(
            &[
                (0.0, State::zeros(), Input::zeros()),
                (0.0, State::zeros(), Input::zeros())
            ],
            0.1
        )
        .is_err()
    );
}

#[test]
fn residual_targets_vanish_on_data_from_the_nominal_model_itself() {
    let nominal = NominalModel::new(NominalParams::default(), 0.1).unwrap();
    let mut x = State::zeros();
    let mut states = Vec::new();
    let mut inputs = Vec::new();
    for k in 0..50 {
        let u = Input::new((k as f64 * 0.2).sin() * 0.5, (k as f64 * 0.13).cos() * 0.5);
        states.push(x);
        inputs.push(u);
        x = nominal.step(&x, &u);
    }
    let series = UniformSeries::new(0.1, states, inputs).unwrap();
    let data = TrainingData::from_series(&series, &nominal).unwrap();
    assert_eq!(data.len(), 49);
    assert!(data.targets.iter().all(|z| z.amax() < 1e-14));
    assert_eq!(
        data.inputs[3],
        gp_input(&series.states()[3], &series.inputs()[3])
    );
    assert_eq!(one_step_velocity_rmse(&nominal, &series), Some(0.0));
    let wrong_dt = NominalModel::new(NominalParams::default(), 0.05).unwrap();
    assert!(TrainingData::from_series(&series, &wrong_dt).is_err());
}

#[test]
fn training_window_keeps_the_most_recent_pairs() {
    let nominal = NominalModel::new(NominalParams::default(), 0.1).unwrap();
    let mut w = TrainingWindow::new(3).unwrap();
    for k in 0..5 {
        let x = State::new(0.0, 0.0, k as f64, 0.0);
        let u = Input::zeros();
        w.push_transition(&nominal, &x, &u, &x);
    }
    let d = w.to_data();
    assert_eq!(d.len(), 3);
    assert_eq!(d.inputs[0][0], 2.0);
    assert_eq!(d.inputs[2][0], 4.0);
    assert!(TrainingWindow::new(0).is_err());
}

#[test]
fn lbfgs_finds_the_rosenbrock_minimum() {
    let f = |x: &DVector<f64>| {
        let (a, b) = (x[0], x[1]);
        let v = (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2);
        let g = DVector::from_vec(vec![
            -2.0 * (1.0 - a) - 400.0 * a * (b - a * a),
            200.0 * (b - a * a),
        ]);
        Some((v, g))
    };
    let settings = LbfgsSettings {
        max_iters: 500,
        grad_tol: 1e-10,
        f_rel_tol: 0.0,
        ..LbfgsSettings::default()
    };
    let r = minimise(f, DVector::from_vec(vec![-1.2, 1.0]), &settings);
    assert_eq!(r.status, LbfgsStatus::Converged);
    assert!(
        (r.x[0] - 1.0).abs() < 1e-6 && (r.x[1] - 1.0).abs() < 1e-6,
        "{}",
        r.x
    );
    let bad = minimise(|_| None, DVector::from_vec(vec![0.0]), &settings);
    assert_eq!(bad.status, LbfgsStatus::InitialPointInvalid);
}

#[test]
fn evidence_maximisation_raises_the_likelihood_to_a_stationary_point() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let xs: Vec<GpInput> = (0..200)
        .map(|_| GpInput::from_fn(|_, _| rng.random_range(-0.6..0.6)))
        .collect();
    let ys: Vec<f64> = xs
        .iter()
        .map(|x| 0.1 * (4.0 * x[0]).sin() + 0.005 * rng.random_range(-1.0..1.0))
        .collect();
    let us: Vec<GpInput> = xs.iter().step_by(10).copied().collect();
    for method in [SparseMethod::Fitc, SparseMethod::Vfe] {
        let init = initial_hyperparameters(&xs, &ys);
        let lml0 = log_marginal_likelihood(&xs, &ys, &us, &init, method).unwrap();
        let settings = HyperoptSettings::default();
        let out =
            optimise_hyperparameters(&xs, &ys, &us, &init, method, &settings, &mut rng).unwrap();
        let lml1 = log_marginal_likelihood(&xs, &ys, &us, &out.hyper, method).unwrap();
        assert!(lml1 > lml0 + 10.0, "{method}: {lml0} -> {lml1}");
        assert!((out.log_marginal_likelihood - lml1).abs() < 1e-9 * lml1.abs());
        // The irrelevant inputs (vy, ux, uy) get longer length scales than vx.
        let l = out.hyper.length_scales;
        assert!(l[0] < l[1] && l[0] < l[2] && l[0] < l[3], "{method}: {l:?}");
    }
}

/// A 300 s flight of the truth plant (`sim::plant`) with only `quadratic_drag` hidden at
/// its realistic magnitude, excited over the whole ±0.6 m/s range, recorded at 100 Hz.
fn drag_flight(seed: u64) -> Vec<(f64, State, Input)> {
    let settings = PlantSettings::with_effects(EffectSet::realistic(EffectName::QuadraticDrag));
    // Commands change at the 10 Hz control rate and are held in between, as a flight
    // under the MPC (and the model's zero-order hold) has them.
    record_excitation_flight(&settings, 300.0, 100.0, 10.0, 0.6, seed)
        .expect("valid plant settings and recording parameters")
        .points()
        .collect()
}

#[test]
fn learning_hidden_quadratic_drag_halves_the_held_out_open_loop_error() {
    let nominal = NominalModel::new(NominalParams::default(), 0.1).unwrap();
    let series = resample_zoh(&drag_flight(7), 0.1).unwrap();
    let (train, test) = series.split_at_fraction(0.7);
    let data = TrainingData::from_series(&train, &nominal).unwrap();
    let ol = OpenLoopSettings::default();
    let before = prediction_metrics(&nominal, &test, &ol).unwrap();
    for method in [SparseMethod::Vfe, SparseMethod::Fitc] {
        // The settings `cloudpilot learn` uses.
        let settings = ResidualGpSettings {
            method,
            ..ResidualGpSettings::default()
        };
        let fit = fit_residual_gp(&data, &settings).unwrap();
        let learned = LearnedModel::new(Arc::new(nominal), Some(fit.gp));
        let after = prediction_metrics(&learned, &test, &ol).unwrap();
        println!("{method}: nominal {before:?} -> learned {after:?}");
        assert!(
            after.pos_rmse_2s <= 0.5 * before.pos_rmse_2s,
            "{method}: {before:?} -> {after:?}"
        );
        assert!(
            after.vel_rmse < before.vel_rmse,
            "{method}: {before:?} -> {after:?}"
        );
    }
}
