//! The solver on a nonlinear model: a first-order velocity loop with quadratic drag,
//! written here against the `Dynamics` trait. On the circle scenario, started off the
//! circle so that bounds are active, it must converge from cold and warm starts, to the
//! same optimum, satisfy the KKT conditions of the nonlinear problem (by finite
//! differences of the true cost), and warm starts must need fewer iterations.

use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::model::{Dynamics, Input, Linearization, State, rollout};
use cloudpilot_core::mpc::{MpcProblem, MpcSettings, MpcSolver, MpcStatus, fill_reference};
use cloudpilot_core::trajectory::Trajectory;
use nalgebra::{Matrix4, Matrix4x2};

/// `v' = (u − v)/τ − c·|v|·v` per axis, explicit Euler at `dt`; `p' = v`.
struct QuadraticDrag {
    tau_secs: f64,
    drag_per_m: f64,
    dt_secs: f64,
}

impl Dynamics for QuadraticDrag {
    fn dt_secs(&self) -> f64 {
        self.dt_secs
    }

    fn step(&self, x: &State, u: &Input) -> State {
        self.linearize(x, u).next
    }

    fn linearize(&self, x: &State, u: &Input) -> Linearization {
        let (dt, tau, c) = (self.dt_secs, self.tau_secs, self.drag_per_m);
        let mut next = *x;
        let mut a = Matrix4::identity();
        let mut b = Matrix4x2::zeros();
        for j in 0..2 {
            let v = x[2 + j];
            next[j] = x[j] + dt * v;
            next[2 + j] = v + dt * ((u[j] - v) / tau - c * v.abs() * v);
            a[(j, 2 + j)] = dt;
            a[(2 + j, 2 + j)] = 1.0 + dt * (-1.0 / tau - 2.0 * c * v.abs());
            b[(2 + j, j)] = dt / tau;
        }
        Linearization { next, a, b }
    }

    fn name(&self) -> String {
        "test-quadratic-drag".into()
    }
}

fn drag_model() -> QuadraticDrag {
    QuadraticDrag {
        tau_secs: 0.3,
        drag_per_m: 1.5,
        dt_secs: 0.1,
    }
}

/// `J(U)` by definition (4.3) from a rollout, for the finite-difference KKT check.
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

#[test]
fn test_model_jacobians_match_finite_differences() {
    let m = drag_model();
    let x = State::new(0.1, -0.2, 0.4, -0.3);
    let u = Input::new(0.2, -0.5);
    let lin = m.linearize(&x, &u);
    let h = 1e-6;
    for j in 0..4 {
        let mut e = State::zeros();
        e[j] = h;
        let col = (m.step(&(x + e), &u) - m.step(&(x - e), &u)) / (2.0 * h);
        assert!((col - lin.a.column(j)).amax() < 1e-7);
    }
    for j in 0..2 {
        let mut e = Input::zeros();
        e[j] = h;
        let col = (m.step(&x, &(u + e)) - m.step(&x, &(u - e))) / (2.0 * h);
        assert!((col - lin.b.column(j)).amax() < 1e-7);
    }
}

/// Closed loop on the circle (the model itself is the plant), solving every step both
/// warm (shifted previous horizon) and cold (zeros, same problem including `S`).
/// Returns (warm iteration total, cold iteration total, steps with active bounds).
fn closed_loop_warm_vs_cold(model: &dyn Dynamics, steps: usize) -> (usize, usize, usize) {
    let settings = MpcSettings {
        step_tolerance_mps: 1e-7,
        cost_tolerance_rel: 0.0,
        max_iterations: 100,
        ..MpcSettings::default()
    };
    let mut warm = MpcSolver::new(settings.clone()).expect("valid settings");
    let mut cold = MpcSolver::new(settings.clone()).expect("valid settings");
    let traj = Trajectory::thesis_circle();
    let mut x = State::new(1.5, -1.0, 0.0, 0.0);
    let mut reference = vec![State::zeros(); 20];
    let zeros = vec![Input::zeros(); 20];
    let mut prev: Option<Vec<Input>> = None;
    let (mut warm_total, mut cold_total, mut active_steps) = (0, 0, 0);
    for step in 0..steps {
        let t = step as f64 * 0.1;
        fill_reference(&traj, t, 0.1, &mut reference);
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
        // KKT of the nonlinear problem, by central differences of the true cost.
        if step % 10 == 0 {
            let h = 1e-6;
            let mut u = w.inputs.clone();
            for i in 0..20 {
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
        if w.inputs.iter().any(|u| u.amax() >= 0.6 - 1e-9) {
            active_steps += 1;
        }
        warm_total += w.iterations;
        cold_total += c.iterations;
        x = model.step(&x, &w.inputs[0]);
        prev = Some(w.inputs);
    }
    (warm_total, cold_total, active_steps)
}

#[test]
fn quadratic_drag_converges_cold_and_warm_and_warm_needs_fewer_iterations() {
    let (warm, cold, active) = closed_loop_warm_vs_cold(&drag_model(), 60);
    assert!(
        active >= 5,
        "the scenario must activate the bounds ({active} steps)"
    );
    assert!(warm < cold, "warm {warm} iterations vs cold {cold}");
}

#[test]
fn nominal_closed_loop_warm_needs_fewer_iterations_and_reaches_the_circle() {
    let model = NominalModel::new(NominalParams::default(), 0.1).unwrap();
    let (warm, cold, active) = closed_loop_warm_vs_cold(&model, 30);
    assert!(active >= 3);
    assert!(warm < cold, "warm {warm} iterations vs cold {cold}");

    // With the default settings, the closed loop reaches the circle and tracks it.
    let mut solver = MpcSolver::new(MpcSettings::default()).unwrap();
    let traj = Trajectory::thesis_circle();
    let mut x = State::new(1.5, -1.0, 0.0, 0.0);
    let mut reference = vec![State::zeros(); 20];
    let mut prev: Option<Vec<Input>> = None;
    let mut worst_late_error: f64 = 0.0;
    for step in 0..200 {
        let t = step as f64 * 0.1;
        fill_reference(&traj, t, 0.1, &mut reference);
        let mut problem = MpcProblem::new(x, &reference);
        if let Some(p) = prev.as_deref() {
            problem = problem.with_previous(p);
        }
        let sol = solver.solve(&model, &problem).unwrap();
        assert!(sol.inputs.iter().all(|u| u.amax() <= 0.6));
        x = model.step(&x, &sol.inputs[0]);
        if step >= 100 {
            let d = traj.sample(t + 0.1);
            worst_late_error = worst_late_error.max(((x - d).fixed_rows::<2>(0)).norm());
        }
        prev = Some(sol.inputs);
    }
    // The input weight R makes the tracking slightly lag; a few cm is the design.
    assert!(
        worst_late_error < 0.05,
        "tracking error {worst_late_error} m"
    );
}
