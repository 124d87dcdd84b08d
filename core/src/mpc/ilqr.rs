//! [`MpcSolver`]: box-constrained iLQR (box-DDP, Tassa, Mansard & Todorov 2014).
//!
//! Each iteration linearises the model along the current trajectory (Gauss–Newton: no
//! second derivatives of the dynamics), runs a Riccati backward pass in which every
//! stage's input step is the solution of a 2-D box QP on `Q_uu`, `Q_u` (projected
//! Newton, [`super::box_qp`]), with feedback gains on the free input coordinates only
//! (clamped coordinates get zero gain, so the forward pass does not push them off the
//! bound), and then a backtracking line search on the forward pass
//! `u = clamp(ū + α k + K (x − x̄))`. A Levenberg–Marquardt term μ on `Q_uu` grows
//! after failed passes and shrinks after good ones.
//!
//! At a fixed point every `k_i = 0`, i.e. every stage's box QP is solved by zero, which
//! with zero gains on clamped coordinates makes `Q_u` the exact gradient `∂J/∂u_i`: the
//! KKT conditions of the box-constrained problem. On a linear model the problem is a
//! convex QP and the fixed point is its optimum.
//!
//! Internally the cost is `J/2` (so `l_xx = Q` without factors of 2); reported costs are `J`.
//! All buffers are allocated in [`MpcSolver::new`]; a solve allocates nothing except the
//! owned result of [`MpcSolver::solve`] ([`MpcSolver::solve_in_place`] avoids even that).

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2, Vector4};

use super::box_qp::{solve_box_qp, solve_free};
use super::problem::validate_problem;
use super::{MpcError, MpcProblem, MpcSettings, MpcSolution, MpcStatus};
use crate::model::{Dynamics, Input, InputJacobian, State, StateJacobian};

/// What a solve reports besides the horizons (read those with [`MpcSolver::inputs`] and
/// [`MpcSolver::states`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveSummary {
    /// How the solve ended.
    pub status: MpcStatus,
    /// `J` at the returned inputs (without the constant stage-0 state term).
    pub cost: f64,
    /// Backward passes run.
    pub iterations: usize,
    /// The Levenberg–Marquardt term μ at the end (0 on a well-behaved problem).
    pub regularization: f64,
}

/// The box-DDP MPC solver with its workspace. Build one per session and reuse it for
/// every solve: nothing is allocated after [`MpcSolver::new`].
#[derive(Debug, Clone)]
pub struct MpcSolver {
    settings: MpcSettings,
    q: Vector4<f64>,
    p: Vector4<f64>,
    r: Vector2<f64>,
    s: Vector2<f64>,
    u_max: Vector2<f64>,
    /// Current trajectory: `x[0] = x(k)`, ..., `x[H]`; inputs and Jacobians per stage.
    x: Vec<State>,
    u: Vec<Input>,
    a: Vec<StateJacobian>,
    b: Vec<InputJacobian>,
    /// Candidate trajectory of the forward pass (swapped in when accepted).
    x_new: Vec<State>,
    u_new: Vec<Input>,
    a_new: Vec<StateJacobian>,
    b_new: Vec<InputJacobian>,
    /// Feed-forward steps and feedback gains from the backward pass.
    k: Vec<Input>,
    gains: Vec<Matrix2x4<f64>>,
    /// `u(k+i|k−1)` (the shifted previous horizon) for the `S` term, `i = 0..H−2`.
    consistency: Vec<Input>,
    has_consistency: bool,
}

impl MpcSolver {
    /// Validates `settings` and allocates the workspace for its horizon.
    pub fn new(settings: MpcSettings) -> Result<Self, MpcError> {
        settings.validate()?;
        let h = settings.horizon_steps;
        Ok(Self {
            q: Vector4::from(settings.q_diag),
            p: Vector4::from(settings.p_diag),
            r: Vector2::from(settings.r_diag),
            s: Vector2::from(settings.s_diag),
            u_max: Vector2::from(settings.u_max_mps),
            x: vec![State::zeros(); h + 1],
            u: vec![Input::zeros(); h],
            a: vec![StateJacobian::zeros(); h],
            b: vec![InputJacobian::zeros(); h],
            x_new: vec![State::zeros(); h + 1],
            u_new: vec![Input::zeros(); h],
            a_new: vec![StateJacobian::zeros(); h],
            b_new: vec![InputJacobian::zeros(); h],
            k: vec![Input::zeros(); h],
            gains: vec![Matrix2x4::zeros(); h],
            consistency: vec![Input::zeros(); h],
            has_consistency: false,
            settings,
        })
    }

    /// The settings this solver was built with.
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }

    /// `U(k)` of the last solve (`H` inputs).
    pub fn inputs(&self) -> &[Input] {
        &self.u
    }

    /// `X(k) = x(k+1|k), ..., x(k+H|k)` of the last solve.
    pub fn states(&self) -> &[State] {
        &self.x[1..]
    }

    /// Solves `problem` on `model` and returns an owned [`MpcSolution`] (allocates the
    /// two output vectors). Errors only for invalid problem data.
    pub fn solve(
        &mut self,
        model: &dyn Dynamics,
        problem: &MpcProblem<'_>,
    ) -> Result<MpcSolution, MpcError> {
        let summary = self.solve_in_place(model, problem)?;
        Ok(MpcSolution {
            status: summary.status,
            inputs: self.u.clone(),
            states: self.x[1..].to_vec(),
            cost: summary.cost,
            iterations: summary.iterations,
        })
    }

    /// Solves `problem` on `model`, leaving the horizons in the workspace
    /// ([`MpcSolver::inputs`], [`MpcSolver::states`]). Allocates nothing.
    pub fn solve_in_place(
        &mut self,
        model: &dyn Dynamics,
        problem: &MpcProblem<'_>,
    ) -> Result<SolveSummary, MpcError> {
        let horizon = self.settings.horizon_steps;
        validate_problem(problem, horizon)?;
        let model_dt_secs = model.dt_secs();
        if (model_dt_secs - self.settings.dt_secs).abs() > 1e-9 * self.settings.dt_secs {
            return Err(MpcError::StepMismatch {
                model_dt_secs,
                settings_dt_secs: self.settings.dt_secs,
            });
        }
        self.prepare(problem);
        Ok(self.iterate(model, problem))
    }

    /// Sets the consistency targets and the initial inputs.
    fn prepare(&mut self, problem: &MpcProblem<'_>) {
        let horizon = self.settings.horizon_steps;
        self.has_consistency = false;
        if let Some(prev) = problem.previous {
            // u(k+i|k−1) = U(k−1)[i+1]; the last slot is unused (the S sum ends at H−2).
            super::shift_horizon(prev, 1, &mut self.consistency);
            self.has_consistency = horizon >= 2;
        }
        match (problem.initial_guess, problem.previous) {
            (Some(guess), _) => self.u.copy_from_slice(guess),
            (None, Some(prev)) => super::shift_horizon(prev, 1, &mut self.u),
            (None, None) => self.u.fill(Input::zeros()),
        }
        for u in &mut self.u {
            *u = clamp_box(u, &self.u_max);
        }
        self.k.fill(Input::zeros());
        self.gains.fill(Matrix2x4::zeros());
    }

    /// The iterations proper, from the prepared initial inputs.
    fn iterate(&mut self, model: &dyn Dynamics, problem: &MpcProblem<'_>) -> SolveSummary {
        let settings = &self.settings;
        let (max_iterations, step_tol, cost_tol) = (
            settings.max_iterations,
            settings.step_tolerance_mps,
            settings.cost_tolerance_rel,
        );
        let (shrink, max_steps, min_ratio) = (
            settings.line_search_shrink,
            settings.line_search_max_steps,
            settings.line_search_min_ratio,
        );
        let mut mu = settings.regularization_init;

        // Initial rollout: the open-loop inputs, no feedback.
        self.x[0] = problem.x0;
        let Some(mut cost) = self.rollout_initial(model, problem.reference) else {
            return SolveSummary {
                status: MpcStatus::NumericalError,
                cost: f64::NAN,
                iterations: 0,
                regularization: mu,
            };
        };

        let mut status = MpcStatus::MaxIterations;
        let mut iterations = 0;
        'outer: while iterations < max_iterations {
            iterations += 1;
            let (dv1, dv2, step_max) = loop {
                match self.backward_pass(problem.reference, mu) {
                    Some(v) => break v,
                    None => {
                        mu = self.increase(mu);
                        if mu > self.settings.regularization_max {
                            status = MpcStatus::NumericalError;
                            break 'outer;
                        }
                    }
                }
            };
            if step_max < step_tol {
                status = MpcStatus::Converged;
                break;
            }
            // Forward pass with backtracking on α.
            let mut alpha = 1.0;
            let mut accepted = None;
            for _ in 0..max_steps {
                let expected = -(alpha * dv1 + alpha * alpha * dv2);
                if let Some(new_cost) = self.forward_pass(model, problem.reference, alpha) {
                    let decrease = cost - new_cost;
                    if decrease > 0.0 && (expected <= 0.0 || decrease >= min_ratio * expected) {
                        accepted = Some(new_cost);
                        break;
                    }
                }
                alpha *= shrink;
            }
            match accepted {
                Some(new_cost) => {
                    std::mem::swap(&mut self.x, &mut self.x_new);
                    std::mem::swap(&mut self.u, &mut self.u_new);
                    std::mem::swap(&mut self.a, &mut self.a_new);
                    std::mem::swap(&mut self.b, &mut self.b_new);
                    let decrease = cost - new_cost;
                    cost = new_cost;
                    mu = self.decrease(mu);
                    if decrease < cost_tol * cost.abs() {
                        status = MpcStatus::Converged;
                        break;
                    }
                }
                None => {
                    // A step that the quadratic model says gains less than round-off
                    // cannot be resolved in double precision: the current point is as
                    // good as this arithmetic can certify.
                    if -(dv1 + dv2) <= 1e-13 * (1.0 + cost.abs()) {
                        status = MpcStatus::Converged;
                        break;
                    }
                    mu = self.increase(mu);
                    if mu > self.settings.regularization_max {
                        status = MpcStatus::LineSearchFailed;
                        break;
                    }
                }
            }
        }
        SolveSummary {
            status,
            // Internally J/2.
            cost: 2.0 * cost,
            iterations,
            regularization: mu,
        }
    }

    fn increase(&self, mu: f64) -> f64 {
        (mu * self.settings.regularization_factor).max(self.settings.regularization_min)
    }

    fn decrease(&self, mu: f64) -> f64 {
        let mu = mu / self.settings.regularization_factor;
        if mu < self.settings.regularization_min {
            0.0
        } else {
            mu
        }
    }

    /// Half the stage cost at stage `i` (state term only for `i ≥ 1`).
    fn stage_cost(&self, i: usize, x: &State, u: &Input, reference: &[State]) -> f64 {
        let mut c = 0.5 * u.dot(&self.r.component_mul(u));
        if i >= 1 {
            let e = x - reference[i - 1];
            c += 0.5 * e.dot(&self.q.component_mul(&e));
        }
        if self.has_consistency && i + 1 < self.settings.horizon_steps {
            let d = u - self.consistency[i];
            c += 0.5 * d.dot(&self.s.component_mul(&d));
        }
        c
    }

    fn terminal_cost(&self, x: &State, reference: &[State]) -> f64 {
        let e = x - reference[self.settings.horizon_steps - 1];
        0.5 * e.dot(&self.p.component_mul(&e))
    }

    /// Rolls the initial inputs out (linearising on the way); `None` if the model
    /// returns non-finite numbers.
    fn rollout_initial(&mut self, model: &dyn Dynamics, reference: &[State]) -> Option<f64> {
        let horizon = self.settings.horizon_steps;
        let mut cost = 0.0;
        for i in 0..horizon {
            let lin = model.linearize(&self.x[i], &self.u[i]);
            cost += self.stage_cost(i, &self.x[i], &self.u[i], reference);
            self.x[i + 1] = lin.next;
            self.a[i] = lin.a;
            self.b[i] = lin.b;
        }
        cost += self.terminal_cost(&self.x[horizon], reference);
        let finite = cost.is_finite()
            && self.a.iter().all(|a| a.iter().all(|v| v.is_finite()))
            && self.b.iter().all(|b| b.iter().all(|v| v.is_finite()));
        finite.then_some(cost)
    }

    /// The forward pass at step size `alpha` into the candidate buffers; returns its
    /// (half) cost, `None` if it is not finite.
    fn forward_pass(
        &mut self,
        model: &dyn Dynamics,
        reference: &[State],
        alpha: f64,
    ) -> Option<f64> {
        let horizon = self.settings.horizon_steps;
        self.x_new[0] = self.x[0];
        let mut cost = 0.0;
        for i in 0..horizon {
            let dx = self.x_new[i] - self.x[i];
            let u = self.u[i] + self.k[i] * alpha + self.gains[i] * dx;
            let u = clamp_box(&u, &self.u_max);
            let lin = model.linearize(&self.x_new[i], &u);
            cost += self.stage_cost(i, &self.x_new[i], &u, reference);
            self.u_new[i] = u;
            self.x_new[i + 1] = lin.next;
            self.a_new[i] = lin.a;
            self.b_new[i] = lin.b;
        }
        cost += self.terminal_cost(&self.x_new[horizon], reference);
        // A NaN anywhere in the states or Jacobians reaches the cost or is caught here.
        let finite = cost.is_finite()
            && self.a_new.iter().all(|a| a.iter().all(|v| v.is_finite()))
            && self.b_new.iter().all(|b| b.iter().all(|v| v.is_finite()));
        finite.then_some(cost)
    }

    /// The Riccati backward pass with per-stage box QPs at regularisation `mu`.
    /// Returns `(ΔV₁, ΔV₂, max |k_i|)` with the expected decrease of a step α being
    /// `−(α ΔV₁ + α² ΔV₂)`, or `None` if some `Q_uu + μI` is not positive definite on
    /// its free subspace.
    fn backward_pass(&mut self, reference: &[State], mu: f64) -> Option<(f64, f64, f64)> {
        let horizon = self.settings.horizon_steps;
        let e_terminal = self.x[horizon] - reference[horizon - 1];
        let mut v_x: Vector4<f64> = self.p.component_mul(&e_terminal);
        let mut v_xx: Matrix4<f64> = Matrix4::from_diagonal(&self.p);
        let (mut dv1, mut dv2, mut step_max) = (0.0, 0.0, 0.0f64);
        for i in (0..horizon).rev() {
            let a = &self.a[i];
            let b = &self.b[i];
            let u = &self.u[i];

            let mut l_u = self.r.component_mul(u);
            let mut l_uu = self.r;
            if self.has_consistency && i + 1 < horizon {
                l_u += self.s.component_mul(&(u - self.consistency[i]));
                l_uu += self.s;
            }
            let vb = v_xx * b;
            let q_u = l_u + b.tr_mul(&v_x);
            let q_uu = Matrix2::from_diagonal(&l_uu) + b.tr_mul(&vb);
            let q_ux = vb.tr_mul(a);

            let mut q_uu_reg = q_uu;
            q_uu_reg[(0, 0)] += mu;
            q_uu_reg[(1, 1)] += mu;
            let lower = -self.u_max - u;
            let upper = self.u_max - u;
            let sol = solve_box_qp(
                &q_uu_reg,
                &q_u,
                &lower,
                &upper,
                &self.k[i],
                self.settings.box_qp_max_iterations,
            )?;
            let k = sol.delta;
            // Feedback on the free coordinates: K_f = −(Q_uu,ff)⁻¹ Q_ux,f, column by column.
            let mut gain = Matrix2x4::zeros();
            for c in 0..4 {
                let col = solve_free(&q_uu_reg, sol.free, &q_ux.column(c).into_owned())?;
                gain[(0, c)] = -col[0];
                gain[(1, c)] = -col[1];
            }
            self.k[i] = k;
            self.gains[i] = gain;
            step_max = step_max.max(k.amax());
            dv1 += k.dot(&q_u);
            dv2 += 0.5 * k.dot(&(q_uu * k));

            if i == 0 {
                // V at x(k) is never needed: x(k) is fixed.
                break;
            }
            let e = self.x[i] - reference[i - 1];
            let q_x = self.q.component_mul(&e) + a.tr_mul(&v_x);
            let q_xx = Matrix4::from_diagonal(&self.q) + a.tr_mul(&(v_xx * a));
            // V_x = Q_x + Kᵀ Q_uu k + Kᵀ Q_u + Q_uxᵀ k;  V_xx = Q_xx + Kᵀ Q_uu K + Kᵀ Q_ux + Q_uxᵀ K.
            let quu_k = q_uu * k;
            v_x = q_x + gain.tr_mul(&(quu_k + q_u)) + q_ux.tr_mul(&k);
            let cross = gain.tr_mul(&q_ux);
            v_xx = q_xx + gain.tr_mul(&(q_uu * gain)) + cross + cross.transpose();
            v_xx = (v_xx + v_xx.transpose()) * 0.5;
        }
        Some((dv1, dv2, step_max))
    }
}

fn clamp_box(u: &Input, u_max: &Vector2<f64>) -> Input {
    Input::new(
        u[0].clamp(-u_max[0], u_max[0]),
        u[1].clamp(-u_max[1], u_max[1]),
    )
}
