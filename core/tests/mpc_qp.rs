//! On the nominal (linear) model the MPC problem is a convex box-constrained QP. The
//! box-DDP solver must land on that QP's optimum as computed by an established
//! interior-point solver (Clarabel) on the condensed form, satisfy the box KKT
//! conditions, and honour the consistency term `S`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::model::{Dynamics, Input, State, rollout};
use cloudpilot_core::mpc::{
    CondensedQp, MpcProblem, MpcSettings, MpcSolver, MpcStatus, fill_reference,
};
use cloudpilot_core::trajectory::Trajectory;
use nalgebra::DVector;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Solves the condensed QP with Clarabel at tight tolerances; returns `U`.
fn clarabel_optimum(qp: &CondensedQp) -> DVector<f64> {
    let c = qp.conic_form();
    let n = c.n;
    let p = CscMatrix::new(n, n, c.p.colptr, c.p.rowval, c.p.nzval);
    let a = CscMatrix::new(2 * n, n, c.a.colptr, c.a.rowval, c.a.nzval);
    let b = c.b;
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .max_iter(200)
        .build()
        .expect("valid Clarabel settings");
    let cones = [SupportedConeT::NonnegativeConeT(2 * n)];
    let mut solver = DefaultSolver::new(&p, qp.gradient.as_slice(), &a, &b, &cones, settings)
        .expect("consistent QP dimensions");
    solver.solve();
    assert_eq!(solver.solution.status, SolverStatus::Solved);
    DVector::from_vec(solver.solution.x.clone())
}

fn tight_settings() -> MpcSettings {
    MpcSettings {
        step_tolerance_mps: 1e-9,
        cost_tolerance_rel: 0.0,
        max_iterations: 200,
        ..MpcSettings::default()
    }
}

fn model() -> NominalModel {
    NominalModel::new(NominalParams::default(), 0.1).expect("default parameters are valid")
}

/// Cases: (x0, trajectory time, previous horizon or not).
fn cases() -> Vec<(State, f64, Option<Vec<Input>>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut out = vec![
        // On the circle at t = 0: bounds inactive.
        (State::new(0.5, 0.0, 0.0, 0.314), 0.0, None),
        // Far off the circle at rest: bounds active on the first steps.
        (State::new(2.0, -1.5, 0.0, 0.0), 0.0, None),
        // Moving fast the wrong way.
        (State::new(0.0, 0.8, 0.6, 0.5), 3.0, None),
    ];
    for _ in 0..6 {
        let x0 = State::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-0.6..0.6),
            rng.random_range(-0.6..0.6),
        );
        let prev: Vec<Input> = (0..20)
            .map(|_| Input::new(rng.random_range(-0.6..0.6), rng.random_range(-0.6..0.6)))
            .collect();
        out.push((x0, rng.random_range(0.0..10.0), Some(prev)));
    }
    out
}

fn at_bound_count(u: &DVector<f64>, upper: &DVector<f64>) -> usize {
    u.iter()
        .zip(upper.iter())
        .filter(|(v, hi)| (v.abs() - **hi).abs() < 1e-7)
        .count()
}

#[test]
fn condensed_objective_equals_the_cost_definition() {
    // Independent check of the condensing: roll the model out and sum (4.3) term by term.
    let model = model();
    let settings = MpcSettings::default();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for (x0, t, prev) in cases() {
        let mut reference = vec![State::zeros(); 20];
        fill_reference(&Trajectory::thesis_circle(), t, 0.1, &mut reference);
        let mut problem = MpcProblem::new(x0, &reference);
        if let Some(p) = prev.as_deref() {
            problem = problem.with_previous(p);
        }
        let qp = CondensedQp::build(&model, &settings, &problem).unwrap();
        let u: Vec<Input> = (0..20)
            .map(|_| Input::new(rng.random_range(-0.6..0.6), rng.random_range(-0.6..0.6)))
            .collect();
        let xs = rollout(&model, &x0, &u);
        let quad = |e: &[f64], w: &[f64]| e.iter().zip(w).map(|(e, w)| w * e * e).sum::<f64>();
        let mut j = 0.0;
        for i in 1..20 {
            let e = xs[i - 1] - reference[i - 1];
            j += quad(e.as_slice(), &settings.q_diag);
        }
        let e = xs[19] - reference[19];
        j += quad(e.as_slice(), &settings.p_diag);
        for ui in &u {
            j += quad(ui.as_slice(), &settings.r_diag);
        }
        if let Some(p) = prev.as_deref() {
            for i in 0..19 {
                let d = u[i] - p[i + 1];
                j += quad(d.as_slice(), &settings.s_diag);
            }
        }
        let condensed = qp.objective(&CondensedQp::stack(&u));
        assert!(
            (condensed - j).abs() < 1e-10 * j.max(1.0),
            "{condensed} vs {j}"
        );
    }
}

#[test]
fn ilqr_matches_clarabel_on_the_nominal_qp_including_active_bounds() {
    let model = model();
    let settings = tight_settings();
    let mut solver = MpcSolver::new(settings.clone()).unwrap();
    let mut cases_with_active_bounds = 0;
    for (x0, t, prev) in cases() {
        let mut reference = vec![State::zeros(); 20];
        fill_reference(&Trajectory::thesis_circle(), t, 0.1, &mut reference);
        let mut problem = MpcProblem::new(x0, &reference);
        if let Some(p) = prev.as_deref() {
            problem = problem.with_previous(p);
        }
        let qp = CondensedQp::build(&model, &settings, &problem).unwrap();
        let u_ref = clarabel_optimum(&qp);
        let j_ref = qp.objective(&u_ref);

        let sol = solver.solve(&model, &problem).unwrap();
        assert_eq!(sol.status, MpcStatus::Converged, "x0 = {x0}");
        let u = CondensedQp::stack(&sol.inputs);
        let j = qp.objective(&u);
        assert!(
            (j - j_ref).abs() <= 1e-6 * j_ref.abs(),
            "objective {j} vs Clarabel {j_ref}"
        );
        // The solver's own cost is the same J.
        assert!((sol.cost - j).abs() <= 1e-9 * j.abs());
        let input_err = (&u - &u_ref).amax();
        assert!(
            input_err <= 1e-5,
            "inputs differ by {input_err} (x0 = {x0})"
        );
        // Predicted states are the model's rollout of the inputs.
        let xs = rollout(&model, &x0, &sol.inputs);
        for (a, b) in xs.iter().zip(&sol.states) {
            assert!((a - b).amax() < 1e-12);
        }
        if at_bound_count(&u_ref, &qp.upper) > 0 {
            cases_with_active_bounds += 1;
        }
    }
    // The claim "including active bounds" must be exercised, not assumed.
    assert!(cases_with_active_bounds >= 4, "{cases_with_active_bounds}");
}

#[test]
fn ilqr_solution_satisfies_the_box_kkt_conditions() {
    let model = model();
    let settings = tight_settings();
    let mut solver = MpcSolver::new(settings.clone()).unwrap();
    let mut active_seen = 0;
    for (x0, t, prev) in cases() {
        let mut reference = vec![State::zeros(); 20];
        fill_reference(&Trajectory::thesis_circle(), t, 0.1, &mut reference);
        let mut problem = MpcProblem::new(x0, &reference);
        if let Some(p) = prev.as_deref() {
            problem = problem.with_previous(p);
        }
        let qp = CondensedQp::build(&model, &settings, &problem).unwrap();
        let sol = solver.solve(&model, &problem).unwrap();
        let u = CondensedQp::stack(&sol.inputs);
        let grad = qp.objective_gradient(&u);
        let scale = qp.gradient.amax().max(1.0);
        for j in 0..u.len() {
            let hi = qp.upper[j];
            assert!(u[j].abs() <= hi + 1e-15, "outside the box");
            if (u[j] - hi).abs() < 1e-9 {
                // At the upper bound the objective must not decrease by moving inward.
                assert!(grad[j] <= 1e-7 * scale, "upper bound, grad {}", grad[j]);
                active_seen += 1;
            } else if (u[j] + hi).abs() < 1e-9 {
                assert!(grad[j] >= -1e-7 * scale, "lower bound, grad {}", grad[j]);
                active_seen += 1;
            } else {
                assert!(
                    grad[j].abs() <= 1e-7 * scale,
                    "free input, grad {}",
                    grad[j]
                );
            }
        }
        assert!(qp.kkt_violation(&u, 1e-9) <= 1e-7 * scale);
    }
    assert!(
        active_seen >= 10,
        "only {active_seen} active bounds across the cases"
    );
}

#[test]
fn clamping_the_unconstrained_solution_is_not_the_optimum() {
    // Guards the claim that bounds are handled properly: with active bounds, the
    // unconstrained optimum clamped into the box is worse than the box-DDP solution.
    let model = model();
    let settings = tight_settings();
    let x0 = State::new(2.0, -1.5, 0.0, 0.0);
    let mut reference = vec![State::zeros(); 20];
    fill_reference(&Trajectory::thesis_circle(), 0.0, 0.1, &mut reference);
    let problem = MpcProblem::new(x0, &reference);
    let qp = CondensedQp::build(&model, &settings, &problem).unwrap();
    let unconstrained = qp
        .hessian
        .clone()
        .cholesky()
        .unwrap()
        .solve(&(-&qp.gradient));
    let clamped = unconstrained.zip_map(&qp.upper, |v, hi| v.clamp(-hi, hi));
    let mut solver = MpcSolver::new(settings).unwrap();
    let sol = solver.solve(&model, &problem).unwrap();
    let j = qp.objective(&CondensedQp::stack(&sol.inputs));
    assert!(j < qp.objective(&clamped) * (1.0 - 1e-3));
}

#[test]
fn large_s_makes_the_horizon_stick_to_the_previous_one() {
    let model = model();
    let x0 = State::new(0.7, -0.2, 0.1, 0.2);
    let mut reference = vec![State::zeros(); 20];
    fill_reference(&Trajectory::thesis_circle(), 1.0, 0.1, &mut reference);
    // A deliberately poor previous horizon: constant (−0.3, 0.4).
    let prev = vec![Input::new(-0.3, 0.4); 20];
    let problem = MpcProblem::new(x0, &reference).with_previous(&prev);

    let sticky = MpcSettings {
        s_diag: [1e6, 1e6],
        ..tight_settings()
    };
    let sol = MpcSolver::new(sticky)
        .unwrap()
        .solve(&model, &problem)
        .unwrap();
    assert_eq!(sol.status, MpcStatus::Converged);
    for i in 0..19 {
        assert!(
            (sol.inputs[i] - prev[i + 1]).amax() < 1e-3,
            "u({i}) = {} drifts from the previous {}",
            sol.inputs[i],
            prev[i + 1]
        );
    }

    let free = MpcSettings {
        s_diag: [0.0, 0.0],
        ..tight_settings()
    };
    let sol_free = MpcSolver::new(free)
        .unwrap()
        .solve(&model, &problem)
        .unwrap();
    let max_dev = (0..19)
        .map(|i| (sol_free.inputs[i] - prev[i + 1]).amax())
        .fold(0.0, f64::max);
    assert!(
        max_dev > 0.1,
        "without S the solution should move away ({max_dev})"
    );

    // In between, the deviation from the previous horizon shrinks monotonically with S.
    let mut last = f64::INFINITY;
    for s in [0.1, 1.0, 10.0, 100.0] {
        let settings = MpcSettings {
            s_diag: [s, s],
            ..tight_settings()
        };
        let sol = MpcSolver::new(settings)
            .unwrap()
            .solve(&model, &problem)
            .unwrap();
        let dev: f64 = (0..19)
            .map(|i| (sol.inputs[i] - prev[i + 1]).norm_squared())
            .sum();
        assert!(dev < last, "S = {s}: {dev} !< {last}");
        last = dev;
    }
}

#[test]
fn a_warm_start_at_the_optimum_converges_in_one_backward_pass() {
    let model = model();
    let settings = tight_settings();
    let mut solver = MpcSolver::new(settings).unwrap();
    let x0 = State::new(1.0, 1.0, 0.0, 0.0);
    let mut reference = vec![State::zeros(); 20];
    fill_reference(&Trajectory::thesis_circle(), 2.0, 0.1, &mut reference);
    let problem = MpcProblem::new(x0, &reference);
    let first = solver.solve(&model, &problem).unwrap();
    let again = solver
        .solve(&model, &problem.with_initial_guess(&first.inputs))
        .unwrap();
    assert_eq!(again.status, MpcStatus::Converged);
    assert_eq!(again.iterations, 1);
    assert_eq!(again.inputs, first.inputs);
    assert!(model.dt_secs() == 0.1);
}
