//! The solver on the learned model (nominal + sparse GP residual, M = 50), fitted on a
//! short simulated flight of the truth plant with `quadratic_drag` hidden. On the circle
//! scenario, started off the circle so that bounds are active, closed on the learned
//! model itself, it must converge from cold and warm starts to the same optimum, satisfy
//! the KKT conditions of the box-constrained problem (by central differences of the true
//! cost (4.3) on the learned model's rollout), and warm starts must need fewer iterations
//! in total (counts, not times).

use std::sync::Arc;

use cloudpilot_core::model::gp::training::{ResidualGpSettings, TrainingData, fit_residual_gp};
use cloudpilot_core::model::learned::LearnedModel;
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::model::{Dynamics, Input, State, rollout};
use cloudpilot_core::mpc::{MpcProblem, MpcSettings, MpcSolver, MpcStatus, fill_reference};
use cloudpilot_core::physics::{EffectName, EffectSet};
use cloudpilot_core::sim::plant::{PlantSettings, record_excitation_flight};
use cloudpilot_core::trajectory::Trajectory;

/// Fits the residual GP (M = 50) on a 90 s flight of the truth plant with only
/// `quadratic_drag` hidden, recorded at 100 Hz, the commands changing at the 10 Hz
/// control rate and held in between (the models' zero-order hold over 0.1 s).
fn learned_drag_model() -> LearnedModel {
    let plant = PlantSettings::with_effects(EffectSet::realistic(EffectName::QuadraticDrag));
    let flight = record_excitation_flight(&plant, 90.0, 100.0, 10.0, 0.6, 3)
        .expect("valid plant settings and recording parameters");
    let nominal = NominalModel::new(NominalParams::default(), 0.1).expect("default params");
    let data = TrainingData::from_flight(&flight, &nominal).expect("a regular 100 Hz recording");
    let settings = ResidualGpSettings {
        inducing: 50,
        ..ResidualGpSettings::default()
    };
    let fit = fit_residual_gp(&data, &settings).expect("enough finite data");
    LearnedModel::new(Arc::new(nominal), Some(fit.gp))
}

/// `J(U)` by definition (4.3) from a rollout of `model`, for the finite-difference KKT
/// check (independent of the solver's own cost bookkeeping).
fn cost(
    model: &dyn Dynamics,
    s: &MpcSettings,
    x0: &State,
    reference: &[State],
    prev: Option<&[Input]>,
    u: &[Input],
) -> f64 {
    let xs = rollout(model, x0, u);
    let h = u.len();
    let quad = |e: &[f64], w: &[f64]| e.iter().zip(w).map(|(e, w)| w * e * e).sum::<f64>();
    let mut j = 0.0;
    for i in 1..h {
        j += quad((xs[i - 1] - reference[i - 1]).as_slice(), &s.q_diag);
    }
    j += quad((xs[h - 1] - reference[h - 1]).as_slice(), &s.p_diag);
    for ui in u {
        j += quad(ui.as_slice(), &s.r_diag);
    }
    if let Some(p) = prev {
        for i in 0..h - 1 {
            j += quad((u[i] - p[i + 1]).as_slice(), &s.s_diag);
        }
    }
    j
}

/// Counts from the closed loop of [`closed_loop_warm_vs_cold`].
struct LoopCounts {
    warm_iterations: usize,
    cold_iterations: usize,
    steps_with_active_bounds: usize,
    kkt_checks: usize,
}

/// Closed loop on the circle (the learned model is the plant), solving every step both
/// warm (shifted previous horizon) and cold (zeros, same problem including `S`).
fn closed_loop_warm_vs_cold(model: &dyn Dynamics, steps: usize) -> LoopCounts {
    let settings = MpcSettings {
        step_tolerance_mps: 1e-7,
        cost_tolerance_rel: 0.0,
        max_iterations: 100,
        ..MpcSettings::default()
    };
    let h_steps = settings.horizon_steps;
    let mut warm = MpcSolver::new(settings.clone()).expect("valid settings");
    let mut cold = MpcSolver::new(settings.clone()).expect("valid settings");
    let traj = Trajectory::thesis_circle();
    let mut x = State::new(1.5, -1.0, 0.0, 0.0);
    let mut reference = vec![State::zeros(); h_steps];
    let zeros = vec![Input::zeros(); h_steps];
    let mut prev: Option<Vec<Input>> = None;
    let mut counts = LoopCounts {
        warm_iterations: 0,
        cold_iterations: 0,
        steps_with_active_bounds: 0,
        kkt_checks: 0,
    };
    for step in 0..steps {
        let t = step as f64 * settings.dt_secs;
        fill_reference(&traj, t, settings.dt_secs, &mut reference);
        let mut problem = MpcProblem::new(x, &reference);
        if let Some(p) = prev.as_deref() {
            problem = problem.with_previous(p);
        }
        let w = warm.solve(model, &problem).expect("valid problem");
        let c = cold
            .solve(model, &problem.with_initial_guess(&zeros))
            .expect("valid problem");
        assert_eq!(w.status, MpcStatus::Converged, "warm, step {step}");
        assert_eq!(c.status, MpcStatus::Converged, "cold, step {step}");
        // Same optimum from both starts.
        assert!(
            (w.cost - c.cost).abs() <= 1e-7 * w.cost.max(1e-3),
            "step {step}: warm {} vs cold {}",
            w.cost,
            c.cost
        );
        for (a, b) in w.inputs.iter().zip(&c.inputs) {
            assert!((a - b).amax() < 1e-4, "step {step}: {a} vs {b}");
        }
        // The reported cost is the true cost of the reported inputs.
        let j = cost(model, &settings, &x, &reference, prev.as_deref(), &w.inputs);
        assert!(
            (j - w.cost).abs() <= 1e-9 * j.max(1e-3),
            "step {step}: {j} vs {}",
            w.cost
        );
        let active = w.inputs.iter().any(|u| {
            u.iter()
                .zip(&settings.u_max_mps)
                .any(|(v, m)| v.abs() >= m - 1e-9)
        });
        // KKT of the box-constrained problem, by central differences of the true cost:
        // zero gradient on free inputs, gradient pointing out of the box at active ones.
        if step % 5 == 0 || (active && step < 15) {
            counts.kkt_checks += 1;
            let h = 1e-6;
            let mut u = w.inputs.clone();
            for i in 0..h_steps {
                for axis in 0..2 {
                    let orig = u[i][axis];
                    u[i][axis] = orig + h;
                    let jp = cost(model, &settings, &x, &reference, prev.as_deref(), &u);
                    u[i][axis] = orig - h;
                    let jm = cost(model, &settings, &x, &reference, prev.as_deref(), &u);
                    u[i][axis] = orig;
                    let g = (jp - jm) / (2.0 * h);
                    let hi = settings.u_max_mps[axis];
                    if orig >= hi - 1e-9 {
                        assert!(g <= 1e-5, "step {step} u{i}[{axis}] at upper, g = {g}");
                    } else if orig <= -hi + 1e-9 {
                        assert!(g >= -1e-5, "step {step} u{i}[{axis}] at lower, g = {g}");
                    } else {
                        assert!(g.abs() <= 1e-5, "step {step} u{i}[{axis}] free, g = {g}");
                    }
                }
            }
        }
        if active {
            counts.steps_with_active_bounds += 1;
        }
        counts.warm_iterations += w.iterations;
        counts.cold_iterations += c.iterations;
        x = model.step(&x, &w.inputs[0]);
        prev = Some(w.inputs);
    }
    counts
}

#[test]
fn gp_model_converges_cold_and_warm_satisfies_kkt_and_warm_needs_fewer_iterations() {
    let model = learned_drag_model();
    // The fitted GP must actually change the dynamics, or this test would only repeat
    // the nominal one: at 0.5 m/s the hidden drag is a visible residual.
    let nominal = model.base().clone();
    let x = State::new(0.0, 0.0, 0.5, -0.5);
    let u = Input::new(0.5, -0.5);
    let residual = model.step(&x, &u) - nominal.step(&x, &u);
    assert!(
        residual.fixed_rows::<2>(2).amax() > 1e-3,
        "GP residual at 0.5 m/s: {residual}"
    );

    let counts = closed_loop_warm_vs_cold(&model, 40);
    println!(
        "warm {} vs cold {} iterations, {} steps with active bounds, {} KKT checks",
        counts.warm_iterations,
        counts.cold_iterations,
        counts.steps_with_active_bounds,
        counts.kkt_checks
    );
    assert!(
        counts.steps_with_active_bounds >= 5,
        "the scenario must activate the bounds ({} steps)",
        counts.steps_with_active_bounds
    );
    assert!(
        counts.warm_iterations < counts.cold_iterations,
        "warm {} iterations vs cold {}",
        counts.warm_iterations,
        counts.cold_iterations
    );
}
