//! [`MpcSettings`]: the horizon, the cost weights of (4.1)–(4.3), the input bound and the
//! solver's iteration limits, with the thesis's values as defaults.

use serde::{Deserialize, Serialize};

use super::MpcError;

/// Everything that configures the MPC problem and its solver. Validated once, when a
/// [`super::MpcSolver`] is built ([`MpcSettings::validate`]).
///
/// All weights are diagonals of the matrices in (4.3), in the thesis's convention
/// `‖e‖²_W = eᵀ W e` (no factor ½). The default weights were chosen for the thesis's
/// 0.5 m / 10 s circle: position errors dominate (10 per m²), velocity errors are weighted
/// lightly (1 per (m/s)²) so that the velocity reference only shapes the approach, the
/// terminal weight is twice the stage weight to pull the end of the horizon onto the
/// path, `R` is small (0.1 per (m/s)²) because the circle itself needs |u| ≈ 0.31 m/s and
/// a large `R` would make the UAV cut inside the circle, and `S` (1 per (m/s)²) keeps
/// consecutive horizons close (§4.2) without freezing them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MpcSettings {
    /// Number of steps `H` in the horizon (inputs `u(k..k+H−1)`, states `x(k+1..k+H)`).
    /// Thesis: 20. Must be ≥ 1.
    pub horizon_steps: usize,
    /// Step of the horizon, seconds. Thesis: 0.1. Must equal the model's
    /// [`crate::model::Dynamics::dt_secs`] (checked at every solve).
    pub dt_secs: f64,
    /// Input bound per axis, m/s: `|u_x| ≤ u_max_mps[0]`, `|u_y| ≤ u_max_mps[1]`.
    /// Thesis: 0.6 on both axes. Must be finite and > 0.
    pub u_max_mps: [f64; 2],
    /// Diagonal of the stage state weight `Q` on `x(k+i) − x_d(k+i)`, `i = 1..H−1`,
    /// for `[x, y, vx, vy]`: 1/m² for positions, s²/m² for velocities. Must be ≥ 0.
    pub q_diag: [f64; 4],
    /// Diagonal of the terminal state weight `P` on `x(k+H) − x_d(k+H)`, same units as
    /// `q_diag`. Must be ≥ 0.
    pub p_diag: [f64; 4],
    /// Diagonal of the input weight `R` on `u(k+i|k)`, `i = 0..H−1`, s²/m². Must be > 0
    /// (it keeps every stage's input Hessian positive definite).
    pub r_diag: [f64; 2],
    /// Diagonal of the consistency weight `S` on `u(k+i|k) − u(k+i|k−1)`, `i = 0..H−2`,
    /// s²/m² (§4.2). Only active when a previous horizon is given. Must be ≥ 0.
    pub s_diag: [f64; 2],
    /// Most iterations (backward pass + line-searched forward pass) per solve; the solve
    /// ends with [`super::MpcStatus::MaxIterations`] after this many. Typical 2–5 warm,
    /// 5–20 cold. Must be ≥ 1.
    pub max_iterations: usize,
    /// Converged when the largest feed-forward step `|k_i|` (the per-stage box-QP
    /// solution) over the horizon is below this, m/s. Typical 1e-6. Must be ≥ 0.
    pub step_tolerance_mps: f64,
    /// Also converged when an accepted step lowers the cost by less than this fraction
    /// of the cost (relative, dimensionless). 0 disables it. Typical 1e-10. Must be ≥ 0.
    pub cost_tolerance_rel: f64,
    /// Backtracking factor of the line search on the step size α (dimensionless, in
    /// (0, 1)). Typical 0.5.
    pub line_search_shrink: f64,
    /// Most step sizes tried per forward pass (α = 1, shrink, shrink², ...). Must be ≥ 1.
    pub line_search_max_steps: usize,
    /// A step is accepted when the actual cost decrease is at least this fraction of the
    /// decrease the quadratic model predicts (Armijo ratio, dimensionless, in [0, 1)).
    /// Typical 1e-4.
    pub line_search_min_ratio: f64,
    /// Levenberg–Marquardt term μ added to the diagonal of `Q_uu` at the start of a
    /// solve, s²/m² (same units as `r_diag`). 0 means plain Gauss–Newton steps, which
    /// are exact on a linear model. Must be ≥ 0.
    pub regularization_init: f64,
    /// Smallest nonzero μ; decreasing below it sets μ to 0. Must be > 0.
    pub regularization_min: f64,
    /// Largest μ; exceeding it ends the solve with a failure status. Must be > `regularization_min`.
    pub regularization_max: f64,
    /// Factor μ is multiplied by after a failed backward or forward pass, and divided by
    /// after a successful one (dimensionless, > 1). Typical 10.
    pub regularization_factor: f64,
    /// Most projected-Newton iterations of each stage's 2-D box QP. Typical 20 (it
    /// needs at most 3 on a 2-D box: one per active-set change plus one).
    pub box_qp_max_iterations: usize,
}

impl Default for MpcSettings {
    fn default() -> Self {
        Self {
            horizon_steps: 20,
            dt_secs: 0.1,
            u_max_mps: [0.6, 0.6],
            q_diag: [10.0, 10.0, 1.0, 1.0],
            p_diag: [20.0, 20.0, 2.0, 2.0],
            r_diag: [0.1, 0.1],
            s_diag: [1.0, 1.0],
            max_iterations: 50,
            step_tolerance_mps: 1e-6,
            cost_tolerance_rel: 1e-10,
            line_search_shrink: 0.5,
            line_search_max_steps: 12,
            line_search_min_ratio: 1e-4,
            regularization_init: 0.0,
            regularization_min: 1e-8,
            regularization_max: 1e10,
            regularization_factor: 10.0,
            box_qp_max_iterations: 20,
        }
    }
}

fn invalid(field: &'static str, value: f64, reason: &'static str) -> MpcError {
    MpcError::InvalidSettings {
        field,
        value,
        reason,
    }
}

fn check(field: &'static str, value: f64, ok: bool, reason: &'static str) -> Result<(), MpcError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(invalid(field, value, reason))
    }
}

impl MpcSettings {
    /// Checks every field against the rule in its documentation.
    pub fn validate(&self) -> Result<(), MpcError> {
        let h = self.horizon_steps as f64;
        check("horizon_steps", h, self.horizon_steps >= 1, "must be ≥ 1")?;
        check("dt_secs", self.dt_secs, self.dt_secs > 0.0, "must be > 0")?;
        for v in self.u_max_mps {
            check("u_max_mps", v, v > 0.0, "must be finite and > 0")?;
        }
        for v in self.q_diag {
            check("q_diag", v, v >= 0.0, "must be finite and ≥ 0")?;
        }
        for v in self.p_diag {
            check("p_diag", v, v >= 0.0, "must be finite and ≥ 0")?;
        }
        for v in self.r_diag {
            check("r_diag", v, v > 0.0, "must be finite and > 0")?;
        }
        for v in self.s_diag {
            check("s_diag", v, v >= 0.0, "must be finite and ≥ 0")?;
        }
        let it = self.max_iterations as f64;
        check(
            "max_iterations",
            it,
            self.max_iterations >= 1,
            "must be ≥ 1",
        )?;
        let st = self.step_tolerance_mps;
        check("step_tolerance_mps", st, st >= 0.0, "must be ≥ 0")?;
        let ct = self.cost_tolerance_rel;
        check("cost_tolerance_rel", ct, ct >= 0.0, "must be ≥ 0")?;
        let sh = self.line_search_shrink;
        check(
            "line_search_shrink",
            sh,
            sh > 0.0 && sh < 1.0,
            "must be in (0, 1)",
        )?;
        let ls = self.line_search_max_steps as f64;
        check(
            "line_search_max_steps",
            ls,
            self.line_search_max_steps >= 1,
            "must be ≥ 1",
        )?;
        let mr = self.line_search_min_ratio;
        check(
            "line_search_min_ratio",
            mr,
            (0.0..1.0).contains(&mr),
            "must be in [0, 1)",
        )?;
        let ri = self.regularization_init;
        check("regularization_init", ri, ri >= 0.0, "must be ≥ 0")?;
        let rmin = self.regularization_min;
        check("regularization_min", rmin, rmin > 0.0, "must be > 0")?;
        let rmax = self.regularization_max;
        check(
            "regularization_max",
            rmax,
            rmax > rmin,
            "must be > regularization_min",
        )?;
        let rf = self.regularization_factor;
        check("regularization_factor", rf, rf > 1.0, "must be > 1")?;
        let bq = self.box_qp_max_iterations as f64;
        check(
            "box_qp_max_iterations",
            bq,
            self.box_qp_max_iterations >= 1,
            "must be ≥ 1",
        )?;
        Ok(())
    }
}
