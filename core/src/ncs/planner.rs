//! What the session plans with: a small trait the MPC implements, so the networked
//! control does not depend on one solver, plus [`FeedbackPlanner`], a closed-form
//! tracker used by tests and as a fallback, and [`MpcPlanner`], the box-DDP MPC.

use serde::{Deserialize, Serialize};

use crate::model::{Dynamics, Input, State, switch_command};

/// One planning problem at MPC step `k`.
#[derive(Clone, Copy)]
pub struct PlanRequest<'a> {
    /// `x̂(k)`, the (compensated) initial state.
    pub x0: State,
    /// `x_d(k+i)`, i = 0..=H (so `H = reference.len() − 1`).
    pub reference: &'a [State],
    /// The model to plan with (nominal or learned). Its `dt_secs` is the MPC step.
    pub model: &'a dyn Dynamics,
    /// The command in force at `x0`, which the first planned input replaces (a model
    /// with a feedforward jumps by the difference).
    pub applied: Input,
}

/// How a plan came out. A numerical outcome, not an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanStatus {
    /// Solved to tolerance.
    Solved,
    /// Usable but not converged (iteration limit, line search stalled).
    Approximate,
    /// No usable plan; the session does not send it.
    Failed,
}

/// A plan: `U(k)` and `X(k)` as in (2.2).
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// `u(k+i|k)`, i = 0..H−1.
    pub inputs: Vec<Input>,
    /// `x(k+i|k)`, i = 1..=H (may be empty).
    pub predicted: Vec<State>,
    /// Outcome.
    pub status: PlanStatus,
}

/// A path planner the session can drive. The MPC implements it; so does
/// [`FeedbackPlanner`].
pub trait Planner: Send {
    /// Plans from `request.x0` to follow `request.reference`.
    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan;

    /// Short name for logs and the API.
    fn name(&self) -> String;

    /// Forget any warm start (e.g. after a trajectory change).
    fn reset(&mut self) {}
}

/// `u(k+i) = clamp(v_d(k+i+1) + gain·(p_d(k+i+1) − p(k+i)), ±u_max)`, rolled out with
/// the model. Not optimal, not consistent across steps the way the MPC's `S` term makes
/// it, but closed-form and good enough to fly the networked loop in tests.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FeedbackPlanner {
    /// Position gain, 1/s. Default 1.5.
    pub gain_per_sec: f64,
    /// Input bound per axis, m/s. Default 0.6 (the thesis's u_max).
    pub u_max_mps: f64,
}

impl Default for FeedbackPlanner {
    fn default() -> Self {
        Self {
            gain_per_sec: 1.5,
            u_max_mps: 0.6,
        }
    }
}

impl Planner for FeedbackPlanner {
    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan {
        let h = request.reference.len().saturating_sub(1);
        let mut x = request.x0;
        let mut applied = request.applied;
        let mut inputs = Vec::with_capacity(h);
        let mut predicted = Vec::with_capacity(h);
        for i in 0..h {
            let r = request.reference[i + 1];
            let u = Input::new(
                (r[2] + self.gain_per_sec * (r[0] - x[0])).clamp(-self.u_max_mps, self.u_max_mps),
                (r[3] + self.gain_per_sec * (r[1] - x[1])).clamp(-self.u_max_mps, self.u_max_mps),
            );
            x = switch_command(request.model, &x, &applied, &u);
            x = request.model.step(&x, &u);
            applied = u;
            inputs.push(u);
            predicted.push(x);
        }
        let status = if h > 0 && x.iter().all(|v| v.is_finite()) {
            PlanStatus::Solved
        } else {
            PlanStatus::Failed
        };
        Plan {
            inputs,
            predicted,
            status,
        }
    }

    fn name(&self) -> String {
        "feedback".to_string()
    }
}

/// The box-DDP MPC ([`crate::mpc::MpcSolver`]) as a [`Planner`]: keeps `U(k−1)` for the
/// consistency term `S` and the warm start. The session's `horizon_len` must equal the
/// solver's `horizon_steps` (a mismatch makes every plan [`PlanStatus::Failed`]).
#[derive(Debug, Clone)]
pub struct MpcPlanner {
    solver: crate::mpc::MpcSolver,
    previous: Option<Vec<Input>>,
}

impl MpcPlanner {
    /// A planner over a new solver with `settings`.
    pub fn new(settings: crate::mpc::MpcSettings) -> Result<Self, crate::mpc::MpcError> {
        Ok(Self {
            solver: crate::mpc::MpcSolver::new(settings)?,
            previous: None,
        })
    }
}

impl Planner for MpcPlanner {
    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan {
        use crate::mpc::{MpcProblem, MpcStatus};
        // The solver wants x_d(k+1..=k+H); the request carries x_d(k..=k+H).
        let reference = request.reference.get(1..).unwrap_or(&[]);
        let mut problem = MpcProblem::new(request.x0, reference).with_applied(request.applied);
        if let Some(prev) = &self.previous {
            problem = problem.with_previous(prev);
        }
        match self.solver.solve(request.model, &problem) {
            Ok(sol) => {
                let status = match sol.status {
                    MpcStatus::Converged => PlanStatus::Solved,
                    MpcStatus::MaxIterations | MpcStatus::LineSearchFailed => {
                        PlanStatus::Approximate
                    }
                    MpcStatus::NumericalError => PlanStatus::Failed,
                };
                self.previous = (status != PlanStatus::Failed).then(|| sol.inputs.clone());
                Plan {
                    inputs: sol.inputs,
                    predicted: sol.states,
                    status,
                }
            }
            Err(_) => {
                self.previous = None;
                Plan {
                    inputs: Vec::new(),
                    predicted: Vec::new(),
                    status: PlanStatus::Failed,
                }
            }
        }
    }

    fn name(&self) -> String {
        "mpc".to_string()
    }

    fn reset(&mut self) {
        self.previous = None;
    }
}
