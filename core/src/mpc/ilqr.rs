//! [`MpcSolver`]: box-constrained iLQR (box-DDP, Tassa, Mansard & Todorov 2014).
//!
//! Each iteration linearises the model along the current trajectory (Gauss–Newton: no
//! second derivatives of the dynamics), runs a Riccati backward pass in which every
//! stage's input step is the solution of a 2-D box QP on `Q_uu`, `Q_u` (projected
//! Newton, `box_qp`), with feedback gains on the free input coordinates only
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
//! # Feedforward
//!
//! A model with a feedforward ([`Dynamics::feedforward`]: the state jumps by
//! `j(u_i) − j(u_{i−1})` where the command switches, then [`Dynamics::step`] holds
//! `u_i`) is not memoryless in `x`: `x_{i+1} = f(x_i + j(u_i) − j(u_{i−1}), u_i)`. In the
//! coordinates `z_i = x_i − j(u_{i−1})` it is again: `z_{i+1} = f(z_i + j(u_i), u_i) −
//! j(u_i)`, with `z_0 = x(k) − j(applied)` from the command in force at `x(k)`
//! ([`MpcProblem::applied`]). The solver iterates on `z` (linearisation, feedback
//! `K (z − z̄)`, value function) while the cost stays on the real states
//! `x_{i+1} = z_{i+1} + j(u_i)`: the cost of `x_{i+1}` depends on `u_i` directly through
//! `D_i = ∂j/∂u_i`, which adds `D_iᵀW e_{i+1}` to `Q_u`, `D_iᵀW B_i + B_iᵀW D_i +
//! D_iᵀW D_i` to `Q_uu` and `D_iᵀW A_i` to `Q_ux` (`W` the weight of `x_{i+1}`: `Q`, or
//! `P` at the end; `B_i = ∂z_{i+1}/∂u_i`). That is the exact Gauss–Newton problem of the
//! model with its jumps; without a feedforward `D = 0` and `z = x`, the plain solver.
//!
//! Internally the cost is `J/2` (so `l_xx = Q` without factors of 2); reported costs are `J`.
//! All buffers are allocated in [`MpcSolver::new`]; a solve allocates nothing except the
//! owned result of [`MpcSolver::solve`] ([`MpcSolver::solve_in_place`] avoids even that).

use nalgebra::{Matrix2, Matrix2x4, Vector2, Vector4};

use super::box_qp::{free_inverse, solve_box_qp};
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
    /// Current trajectory: `x[0] = x(k)`, ..., `x[H]`; inputs and Jacobians per stage
    /// (of `z` with a feedforward, see the module docs).
    x: Vec<State>,
    u: Vec<Input>,
    a: Vec<StateJacobian>,
    b: Vec<InputJacobian>,
    /// With a feedforward: `z_i = x_i − j(u_{i−1})` and `D_i = ∂j/∂u_i` (unused without).
    z: Vec<State>,
    d: Vec<InputJacobian>,
    /// Whether this solve's model has a feedforward.
    feedforward: bool,
    /// Candidate trajectory of the forward pass (swapped in when accepted).
    x_new: Vec<State>,
    u_new: Vec<Input>,
    a_new: Vec<StateJacobian>,
    b_new: Vec<InputJacobian>,
    z_new: Vec<State>,
    d_new: Vec<InputJacobian>,
    /// Feed-forward steps and feedback gains from the backward pass.
    k: Vec<Input>,
    gains: Vec<Matrix2x4<f64>>,
    /// `u(k+i|k−1)` (the shifted previous horizon) for the `S` term, `i = 0..H−2`.
    consistency: Vec<Input>,
    has_consistency: bool,
    /// The second-order half of the last successful backward pass, see [`RiccatiCache`].
    riccati: RiccatiCache,
}

/// What a backward pass computed per stage that depends only on the Jacobians, the
/// regularisation, the free sets and the second-order part `V_xx` of the value
/// function (not on the states, inputs or reference). A stage whose `A`, `B`, `μ` and
/// free set are bit for bit those of the last pass, below stages that were all reused
/// too, would recompute exactly these numbers, so the `O(n³)` Riccati algebra is
/// skipped and only the first-order terms (`Q_u`, `k`, `V_x`) are formed. On a model
/// with constant Jacobians (the nominal model) most stages of a warm-started solve are
/// reused, also across solves; on the GP model the Jacobians move and nothing is.
#[derive(Debug, Clone)]
struct RiccatiCache {
    /// The entries are from a completed pass (a failed pass invalidates them).
    valid: bool,
    mu: f64,
    has_consistency: bool,
    feedforward: bool,
    a: Vec<StateJacobian>,
    b: Vec<InputJacobian>,
    d: Vec<InputJacobian>,
    free: Vec<[bool; 2]>,
    q_uu: Vec<Matrix2<f64>>,
    q_ux: Vec<Matrix2x4<f64>>,
    gain: Vec<Matrix2x4<f64>>,
    /// `v_xx_in[i]`: the `V_xx` stage `i` started from (the output of stage `i + 1`).
    v_xx_in: Vec<Sym4>,
}

impl RiccatiCache {
    fn new(h: usize) -> Self {
        Self {
            valid: false,
            mu: 0.0,
            has_consistency: false,
            feedforward: false,
            a: vec![StateJacobian::zeros(); h],
            b: vec![InputJacobian::zeros(); h],
            d: vec![InputJacobian::zeros(); h],
            free: vec![[false; 2]; h],
            q_uu: vec![Matrix2::zeros(); h],
            q_ux: vec![Matrix2x4::zeros(); h],
            gain: vec![Matrix2x4::zeros(); h],
            v_xx_in: vec![[[0.0; 4]; 4]; h],
        }
    }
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
            z: vec![State::zeros(); h + 1],
            d: vec![InputJacobian::zeros(); h],
            feedforward: false,
            x_new: vec![State::zeros(); h + 1],
            u_new: vec![Input::zeros(); h],
            a_new: vec![StateJacobian::zeros(); h],
            b_new: vec![InputJacobian::zeros(); h],
            z_new: vec![State::zeros(); h + 1],
            d_new: vec![InputJacobian::zeros(); h],
            k: vec![Input::zeros(); h],
            gains: vec![Matrix2x4::zeros(); h],
            consistency: vec![Input::zeros(); h],
            has_consistency: false,
            riccati: RiccatiCache::new(h),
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

    /// The iterations proper, from the prepared initial inputs. On x86-64 CPUs with
    /// AVX2 the same code runs compiled for AVX2 (16 three-operand 256-bit registers
    /// instead of SSE2's two-operand 128-bit ones: far fewer moves and shuffles in the
    /// 4×4 algebra). No fused multiply-adds are introduced, so both builds do exactly the
    /// same IEEE operations and return bit-identical results.
    fn iterate(&mut self, model: &dyn Dynamics, problem: &MpcProblem<'_>) -> SolveSummary {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { self.iterate_avx2(model, problem) };
        }
        self.iterate_impl(model, problem)
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn iterate_avx2(
        &mut self,
        model: &dyn Dynamics,
        problem: &MpcProblem<'_>,
    ) -> SolveSummary {
        self.iterate_impl(model, problem)
    }

    #[inline(always)]
    fn iterate_impl(&mut self, model: &dyn Dynamics, problem: &MpcProblem<'_>) -> SolveSummary {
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
        let applied = problem.applied.unwrap_or_else(Input::zeros);
        self.feedforward = false;
        if let Some((j, _)) = model.feedforward(&applied) {
            self.feedforward = true;
            self.z[0] = problem.x0 - j;
        }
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
                    if self.feedforward {
                        std::mem::swap(&mut self.z, &mut self.z_new);
                        std::mem::swap(&mut self.d, &mut self.d_new);
                    }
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

    #[inline(always)]
    fn increase(&self, mu: f64) -> f64 {
        (mu * self.settings.regularization_factor).max(self.settings.regularization_min)
    }

    #[inline(always)]
    fn decrease(&self, mu: f64) -> f64 {
        let mu = mu / self.settings.regularization_factor;
        if mu < self.settings.regularization_min {
            0.0
        } else {
            mu
        }
    }

    /// Half the stage cost at stage `i` (state term only for `i ≥ 1`).
    #[inline(always)]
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

    #[inline(always)]
    fn terminal_cost(&self, x: &State, reference: &[State]) -> f64 {
        let e = x - reference[self.settings.horizon_steps - 1];
        0.5 * e.dot(&self.p.component_mul(&e))
    }

    /// Rolls the initial inputs out (linearising on the way); `None` if the model
    /// returns non-finite numbers.
    #[inline(always)]
    fn rollout_initial(&mut self, model: &dyn Dynamics, reference: &[State]) -> Option<f64> {
        if self.feedforward {
            return self.rollout_initial_feedforward(model, reference);
        }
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
        finite_cost(cost, &self.a, &self.b)
    }

    /// [`Self::rollout_initial`] for a model with a feedforward, from `z[0]`. Kept out
    /// of line so the plain solver's inlined loop stays as small as it was.
    #[inline(never)]
    fn rollout_initial_feedforward(
        &mut self,
        model: &dyn Dynamics,
        reference: &[State],
    ) -> Option<f64> {
        let horizon = self.settings.horizon_steps;
        let mut cost = 0.0;
        for i in 0..horizon {
            cost += self.stage_cost(i, &self.x[i], &self.u[i], reference);
            let s = feedforward_stage(model, &self.z[i], &self.u[i]);
            (self.x[i + 1], self.z[i + 1]) = (s.0, s.1);
            (self.a[i], self.b[i], self.d[i]) = (s.2, s.3, s.4);
        }
        cost += self.terminal_cost(&self.x[horizon], reference);
        finite_cost(cost, &self.a, &self.b)
    }

    /// The forward pass at step size `alpha` into the candidate buffers; returns its
    /// (half) cost, `None` if it is not finite.
    #[inline(always)]
    fn forward_pass(
        &mut self,
        model: &dyn Dynamics,
        reference: &[State],
        alpha: f64,
    ) -> Option<f64> {
        if self.feedforward {
            return self.forward_pass_feedforward(model, reference, alpha);
        }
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
        finite_cost(cost, &self.a_new, &self.b_new)
    }

    /// [`Self::forward_pass`] for a model with a feedforward: the feedback acts on `z`,
    /// the state the jumped model is memoryless in. Out of line, as
    /// [`Self::rollout_initial_feedforward`].
    #[inline(never)]
    fn forward_pass_feedforward(
        &mut self,
        model: &dyn Dynamics,
        reference: &[State],
        alpha: f64,
    ) -> Option<f64> {
        let horizon = self.settings.horizon_steps;
        self.x_new[0] = self.x[0];
        self.z_new[0] = self.z[0];
        let mut cost = 0.0;
        for i in 0..horizon {
            let dz = self.z_new[i] - self.z[i];
            let u = self.u[i] + self.k[i] * alpha + self.gains[i] * dz;
            let u = clamp_box(&u, &self.u_max);
            cost += self.stage_cost(i, &self.x_new[i], &u, reference);
            self.u_new[i] = u;
            let s = feedforward_stage(model, &self.z_new[i], &u);
            (self.x_new[i + 1], self.z_new[i + 1]) = (s.0, s.1);
            (self.a_new[i], self.b_new[i], self.d_new[i]) = (s.2, s.3, s.4);
        }
        cost += self.terminal_cost(&self.x_new[horizon], reference);
        finite_cost(cost, &self.a_new, &self.b_new)
    }

    /// The Riccati backward pass with per-stage box QPs at regularisation `mu`.
    /// Returns `(ΔV₁, ΔV₂, max |k_i|)` with the expected decrease of a step α being
    /// `−(α ΔV₁ + α² ΔV₂)`, or `None` if some `Q_uu + μI` is not positive definite on
    /// its free subspace.
    #[inline(always)]
    fn backward_pass(&mut self, reference: &[State], mu: f64) -> Option<(f64, f64, f64)> {
        let horizon = self.settings.horizon_steps;
        let e_terminal = self.x[horizon] - reference[horizon - 1];
        let mut v_x: [f64; 4] = std::array::from_fn(|r| self.p[r] * e_terminal[r]);
        let mut v_xx: Sym4 = std::array::from_fn(|c| {
            let mut col = [0.0; 4];
            col[c] = self.p[c];
            col
        });
        let (mut dv1, mut dv2, mut step_max) = (0.0, 0.0, 0.0f64);
        let ff = self.feedforward;
        let cache_ok = self.riccati.valid
            && self.riccati.mu == mu
            && self.riccati.has_consistency == self.has_consistency
            && self.riccati.feedforward == ff;
        self.riccati.valid = false;
        // True while every stage after the current one was reused: then `v_xx` is the
        // cached input of the current stage too.
        let mut chain = cache_ok;
        for i in (0..horizon).rev() {
            // Column-major copies: a[c][r] = A(r, c), b[j][r] = B(r, j).
            let a: [[f64; 4]; 4] = self.a[i].data.0;
            let b: [[f64; 4]; 2] = self.b[i].data.0;
            let u = &self.u[i];
            let same_jacobians = chain
                && self.a[i] == self.riccati.a[i]
                && self.b[i] == self.riccati.b[i]
                && (!ff || self.d[i] == self.riccati.d[i]);
            // With a feedforward, `W D_i` (`W` the weight of x_{i+1}); see the module docs.
            let wd = ff.then(|| {
                let w = if i + 1 < horizon { &self.q } else { &self.p };
                InputJacobian::from_fn(|r, c| w[r] * self.d[i][(r, c)])
            });

            let mut l_u = self.r.component_mul(u);
            let mut l_uu = self.r;
            if self.has_consistency && i + 1 < horizon {
                l_u += self.s.component_mul(&(u - self.consistency[i]));
                l_uu += self.s;
            }
            let mut q_u = l_u + Vector2::new(dot4(&b[0], &v_x), dot4(&b[1], &v_x));
            if let Some(wd) = &wd {
                q_u += wd.tr_mul(&(self.x[i + 1] - reference[i]));
            }
            let (q_uu, q_ux) = if same_jacobians {
                (self.riccati.q_uu[i], self.riccati.q_ux[i])
            } else {
                // V_xx B (V_xx symmetric), then Q_uu = l_uu + Bᵀ V_xx B, Q_ux = (V_xx B)ᵀ A.
                let vb: [[f64; 4]; 2] = std::array::from_fn(|j| mul_sym_vec(&v_xx, &b[j]));
                let q_uu_01 = dot4(&b[0], &vb[1]);
                let mut q_uu = Matrix2::new(
                    l_uu[0] + dot4(&b[0], &vb[0]),
                    q_uu_01,
                    q_uu_01,
                    l_uu[1] + dot4(&b[1], &vb[1]),
                );
                let mut q_ux = Matrix2x4::from_fn(|j, c| dot4(&vb[j], &a[c]));
                if let Some(wd) = &wd {
                    let cross = wd.tr_mul(&self.b[i]);
                    q_uu += cross + cross.transpose() + wd.tr_mul(&self.d[i]);
                    q_ux += wd.tr_mul(&self.a[i]);
                }
                self.riccati.a[i] = self.a[i];
                self.riccati.b[i] = self.b[i];
                if ff {
                    self.riccati.d[i] = self.d[i];
                }
                self.riccati.q_uu[i] = q_uu;
                self.riccati.q_ux[i] = q_ux;
                self.riccati.v_xx_in[i] = v_xx;
                (q_uu, q_ux)
            };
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
            // Feedback on the free coordinates: K_f = −(Q_uu,ff)⁻¹ Q_ux,f (zero rows for
            // the clamped ones).
            let reuse = same_jacobians && sol.free == self.riccati.free[i];
            let gain: Matrix2x4<f64> = if reuse {
                self.riccati.gain[i]
            } else {
                let gain = -(free_inverse(&q_uu_reg, sol.free)? * q_ux);
                self.riccati.free[i] = sol.free;
                self.riccati.gain[i] = gain;
                gain
            };
            self.k[i] = k;
            self.gains[i] = gain;
            step_max = step_max.max(k.amax());
            let quu_k = q_uu * k;
            dv1 += k.dot(&q_u);
            dv2 += 0.5 * k.dot(&quu_k);

            if i == 0 {
                // V at x(k) is never needed: x(k) is fixed.
                break;
            }
            let e = self.x[i] - reference[i - 1];
            // V_x = Q_x + Kᵀ (Q_uu k + Q_u) + Q_uxᵀ k,  Q_x = Q e + Aᵀ V_x.
            let t = quu_k + q_u;
            let v_x_next: [f64; 4] = std::array::from_fn(|c| {
                self.q[c] * e[c]
                    + dot4(&a[c], &v_x)
                    + gain[(0, c)] * t[0]
                    + gain[(1, c)] * t[1]
                    + q_ux[(0, c)] * k[0]
                    + q_ux[(1, c)] * k[1]
            });
            v_x = v_x_next;
            if reuse {
                // Stage i's output is the cached input of stage i − 1.
                v_xx = self.riccati.v_xx_in[i - 1];
                continue;
            }
            chain = false;
            // V_xx = Q_xx + Kᵀ Q_uu K + Kᵀ Q_ux + Q_uxᵀ K with Q_xx = Q + Aᵀ V_xx A, as
            // Q_xx + Kᵀ (Q_uu K + Q_ux) + Q_uxᵀ K; every term is symmetric, so only the
            // upper triangle is computed and mirrored.
            let va: [[f64; 4]; 4] = std::array::from_fn(|c| mul_sym_vec(&v_xx, &a[c]));
            let m2 = q_uu * gain + q_ux;
            let mut next: Sym4 = [[0.0; 4]; 4];
            for c in 0..4 {
                for r in 0..=c {
                    let v = dot4(&a[r], &va[c])
                        + gain[(0, r)] * m2[(0, c)]
                        + gain[(1, r)] * m2[(1, c)]
                        + q_ux[(0, r)] * gain[(0, c)]
                        + q_ux[(1, r)] * gain[(1, c)];
                    next[c][r] = v;
                    next[r][c] = v;
                }
                next[c][c] += self.q[c];
            }
            v_xx = next;
        }
        self.riccati.valid = true;
        self.riccati.mu = mu;
        self.riccati.has_consistency = self.has_consistency;
        self.riccati.feedforward = ff;
        Some((dv1, dv2, step_max))
    }
}

/// One stage of a model with a feedforward from `z_i` under `u_i` (module docs):
/// `(x_{i+1}, z_{i+1}, A_i, B_i = ∂z_{i+1}/∂u_i, D_i = ∂j/∂u_i)`. A model that reports no
/// feedforward at `u` is stepped as it is.
#[inline(always)]
fn feedforward_stage(
    model: &dyn Dynamics,
    z: &State,
    u: &Input,
) -> (State, State, StateJacobian, InputJacobian, InputJacobian) {
    match model.feedforward(u) {
        Some((j, dj)) => {
            let lin = model.linearize(&(z + j), u);
            // x_{i+1} = f(z + j(u), u): ∂x_{i+1}/∂u = A D + B_f, and z_{i+1} = x_{i+1} − j(u).
            let b_x = lin.b + lin.a * dj;
            (lin.next, lin.next - j, lin.a, b_x - dj, dj)
        }
        None => {
            let lin = model.linearize(z, u);
            (lin.next, lin.next, lin.a, lin.b, InputJacobian::zeros())
        }
    }
}

/// A symmetric 4×4 matrix as columns (`m[c][r]`, equal to `m[r][c]`).
type Sym4 = [[f64; 4]; 4];

/// `cost` if it and every Jacobian along the trajectory are finite, else `None`: a NaN
/// anywhere in the states or Jacobians reaches the cost or is caught here.
#[inline(always)]
fn finite_cost(cost: f64, a: &[StateJacobian], b: &[InputJacobian]) -> Option<f64> {
    let finite = cost.is_finite()
        && a.iter().all(|a| a.iter().all(|v| v.is_finite()))
        && b.iter().all(|b| b.iter().all(|v| v.is_finite()));
    finite.then_some(cost)
}

#[inline(always)]
fn dot4(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    (a[0] * b[0] + a[1] * b[1]) + (a[2] * b[2] + a[3] * b[3])
}

/// `M v` for symmetric `M`: `(M v)_r = Σ_k M[k][r] v_k`, accumulated column by column.
#[inline(always)]
fn mul_sym_vec(m: &Sym4, v: &[f64; 4]) -> [f64; 4] {
    let mut out = [0.0; 4];
    for (col, vk) in m.iter().zip(v) {
        for r in 0..4 {
            out[r] += col[r] * vk;
        }
    }
    out
}

#[inline(always)]
fn clamp_box(u: &Input, u_max: &Vector2<f64>) -> Input {
    Input::new(
        u[0].clamp(-u_max[0], u_max[0]),
        u[1].clamp(-u_max[1], u_max[1]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::effects::EffectsModel;
    use crate::model::nominal::{NominalModel, NominalParams};
    use crate::model::switch_command;
    use crate::physics::Effect;

    /// The AVX2 build of the iterations does the same IEEE operations as the baseline
    /// build (no fused multiply-adds), so both return the same bits.
    #[test]
    fn avx2_and_baseline_iterations_agree_bit_for_bit() {
        let settings = MpcSettings::default();
        let model = NominalModel::new(NominalParams::default(), settings.dt_secs).unwrap();
        let reference: Vec<State> = (1..=settings.horizon_steps)
            .map(|i| {
                let t = i as f64 * 0.1;
                State::new(0.5 * t.cos(), 0.5 * t.sin(), -0.5 * t.sin(), 0.5 * t.cos())
            })
            .collect();
        let previous = vec![Input::new(0.3, -0.2); settings.horizon_steps];
        let problem =
            MpcProblem::new(State::new(1.5, -1.0, 0.0, 0.0), &reference).with_previous(&previous);
        let mut baseline = MpcSolver::new(settings.clone()).unwrap();
        baseline.prepare(&problem);
        let s_base = baseline.iterate_impl(&model, &problem);
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            let mut avx = MpcSolver::new(settings).unwrap();
            avx.prepare(&problem);
            // SAFETY: AVX2 was just detected.
            let s_avx = unsafe { avx.iterate_avx2(&model, &problem) };
            assert_eq!(s_base, s_avx);
            assert_eq!(baseline.inputs(), avx.inputs());
            assert_eq!(baseline.states(), avx.states());
        }
        assert_eq!(s_base.status, MpcStatus::Converged);
        // Bounds are active at this start.
        assert!(baseline.inputs().iter().any(|u| u.amax() >= 0.6 - 1e-12));
    }

    /// Reusing the Riccati algebra of earlier passes (and earlier solves) is exact: a
    /// solver carried through a closed loop returns the same bits as a fresh solver
    /// per step.
    #[test]
    fn riccati_reuse_is_bit_for_bit_a_fresh_solve() {
        let settings = MpcSettings::default();
        let model = NominalModel::new(NominalParams::default(), settings.dt_secs).unwrap();
        let mut carried = MpcSolver::new(settings.clone()).unwrap();
        let mut x = State::new(1.5, -1.0, 0.0, 0.0);
        let mut prev: Option<Vec<Input>> = None;
        let mut reused_stages = 0;
        for k in 0..40 {
            let reference: Vec<State> = (1..=settings.horizon_steps)
                .map(|i| {
                    let t = (k + i) as f64 * 0.1 * 0.6;
                    State::new(0.5 * t.cos(), 0.5 * t.sin(), -0.3 * t.sin(), 0.3 * t.cos())
                })
                .collect();
            let mut problem = MpcProblem::new(x, &reference);
            if let Some(p) = prev.as_deref() {
                problem = problem.with_previous(p);
            }
            let before = carried.riccati.valid;
            let a = carried.solve(&model, &problem).unwrap();
            reused_stages += usize::from(before);
            let b = MpcSolver::new(settings.clone())
                .unwrap()
                .solve(&model, &problem)
                .unwrap();
            assert_eq!(a, b, "step {k}");
            x = model.step(&x, &a.inputs[0]);
            prev = Some(a.inputs);
        }
        assert!(reused_stages > 0);
    }

    /// `J` of the module docs for `inputs` on `model` with its feedforward jumps, by a
    /// rollout that shares nothing with the solver: switch, then step, per stage.
    fn jumped_cost(
        model: &dyn Dynamics,
        settings: &MpcSettings,
        problem: &MpcProblem<'_>,
        inputs: &[Input],
    ) -> (f64, Vec<State>) {
        let h = settings.horizon_steps;
        let w = |d: &[f64], e: &[f64]| d.iter().zip(e).map(|(w, e)| w * e * e).sum::<f64>();
        let (mut x, mut applied, mut j, mut states) = (
            problem.x0,
            problem.applied.unwrap_or_else(Input::zeros),
            0.0,
            Vec::new(),
        );
        for (i, u) in inputs.iter().enumerate() {
            x = model.step(&switch_command(model, &x, &applied, u), u);
            applied = *u;
            states.push(x);
            let e = x - problem.reference[i];
            let weights = if i + 1 < h {
                &settings.q_diag
            } else {
                &settings.p_diag
            };
            j += w(weights, e.as_slice()) + w(&settings.r_diag, u.as_slice());
            if let Some(prev) = problem.previous
                && i + 1 < h
            {
                j += w(&settings.s_diag, (u - prev[i + 1]).as_slice());
            }
        }
        (j, states)
    }

    /// With a feedforward the solver optimises the model with its jumps: its states are
    /// those of an independent jumped rollout, its cost is that rollout's, the projected
    /// gradient of that cost (central differences) vanishes at its solution, and the
    /// plain plan (the same model flown as if β = 0) costs more on it.
    #[test]
    fn a_feedforward_model_is_solved_with_its_jumps() {
        let settings = MpcSettings::default();
        let p = NominalParams::default();
        let drag = Effect::QuadraticDrag { c_per_m: 0.5 };
        let ff = Effect::Feedforward {
            beta_x: 0.6,
            beta_y: 0.4,
        };
        let model = EffectsModel::new(p, vec![drag, ff], settings.dt_secs).unwrap();
        let plain = EffectsModel::new(p, vec![drag], settings.dt_secs).unwrap();
        let reference: Vec<State> = (1..=settings.horizon_steps)
            .map(|i| {
                let t = i as f64 * 0.1 * 0.6;
                State::new(0.5 * t.cos(), 0.5 * t.sin(), -0.3 * t.sin(), 0.3 * t.cos())
            })
            .collect();
        let previous = vec![Input::new(0.3, -0.2); settings.horizon_steps];
        let problem = MpcProblem::new(State::new(0.9, -0.3, 0.1, 0.2), &reference)
            .with_previous(&previous)
            .with_applied(Input::new(0.3, -0.2));
        let sol = MpcSolver::new(settings.clone())
            .unwrap()
            .solve(&model, &problem)
            .unwrap();
        assert_eq!(sol.status, MpcStatus::Converged);
        let (j, states) = jumped_cost(&model, &settings, &problem, &sol.inputs);
        assert!((sol.cost - j).abs() < 1e-9 * j, "{} vs {j}", sol.cost);
        for (a, b) in sol.states.iter().zip(&states) {
            assert!((a - b).amax() < 1e-12);
        }
        let h = 1e-6;
        for i in 0..settings.horizon_steps {
            for c in 0..2 {
                let mut up = sol.inputs.clone();
                let mut down = sol.inputs.clone();
                up[i][c] += h;
                down[i][c] -= h;
                let g = (jumped_cost(&model, &settings, &problem, &up).0
                    - jumped_cost(&model, &settings, &problem, &down).0)
                    / (2.0 * h);
                let u = sol.inputs[i][c];
                let bound = settings.u_max_mps[c];
                let ok = if u >= bound - 1e-9 {
                    g <= 1e-5
                } else if u <= -bound + 1e-9 {
                    g >= -1e-5
                } else {
                    g.abs() <= 1e-5
                };
                assert!(ok, "stage {i} axis {c}: u {u}, dJ/du {g}");
            }
        }
        let naive = MpcSolver::new(settings.clone())
            .unwrap()
            .solve(&plain, &problem)
            .unwrap();
        // Strictly worse: the solution is the optimum of the jumped cost (the start's
        // position error, which no plan removes at once, makes most of both costs).
        let j_naive = jumped_cost(&model, &settings, &problem, &naive.inputs).0;
        assert!(j < j_naive - 1e-3, "{j} vs {j_naive}");
    }
}
