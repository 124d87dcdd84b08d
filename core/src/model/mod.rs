//! Dynamics models of the UAV's horizontal motion.
//!
//! State `x = [x, y, vx, vy]` (m, m/s, inertial frame), input `u = [ux, uy]`, the
//! desired velocity handed to the UAV's velocity controller (m/s). Every model is a
//! discrete map at a fixed step `dt_secs` and implements [`Dynamics`], so the MPC, the
//! delay compensators and the experiments work with any of them.

pub mod adoption;
pub mod effects;
pub mod evaluate;
pub mod gp;
pub mod learn;
pub mod learned;
pub mod nominal;

pub use crate::vehicle::{Input, InputJacobian, State, StateJacobian};

/// One discrete step of a model together with its Jacobians at the linearisation point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linearization {
    /// `f(x, u)`.
    pub next: State,
    /// `∂f/∂x` at `(x, u)`.
    pub a: StateJacobian,
    /// `∂f/∂u` at `(x, u)`.
    pub b: InputJacobian,
}

/// A discrete-time model `x(k+1) = f(x(k), u(k))` with step [`Dynamics::dt_secs`].
///
/// Implemented by the nominal model, the effects model (nominal + named effects) and the
/// learned model (any of them + GP residual). Object safe, so sessions can hold an
/// `Arc<dyn Dynamics>` and swap it.
pub trait Dynamics: Send + Sync {
    /// The step the map advances, in seconds.
    fn dt_secs(&self) -> f64;

    /// `f(x, u)`.
    fn step(&self, x: &State, u: &Input) -> State;

    /// `f(x, u)` with its Jacobians. Implementations must return the same `next` as
    /// [`Dynamics::step`].
    fn linearize(&self, x: &State, u: &Input) -> Linearization;

    /// Short human-readable name ("nominal", "nominal+gp", ...), for logs and the API.
    fn name(&self) -> String;

    /// The input delay the model predicts through, s: the command applied at `t` acts
    /// on the dynamics from `t + input_delay_secs()`. [`Dynamics::step`] does not apply
    /// it (a memoryless map cannot); a live session plans from the state the delay
    /// carries it to over the inputs already in flight (`ncs::downlink`). 0 by default.
    fn input_delay_secs(&self) -> f64 {
        0.0
    }

    /// The model's feedforward, for a command `u` held: `j(u)`, the offset of the state
    /// that the command carries at once, and `∂j/∂u`. Where the applied command switches
    /// from `u` to `u'` the state jumps by `j(u') − j(u)` before the step (a setpoint
    /// feedforward, `feedforward` in the effect library). [`Dynamics::step`] does not
    /// apply it (a memoryless map cannot); the MPC plans with it
    /// ([`crate::mpc::MpcProblem::applied`]) and [`switch_command`] applies it. `None`
    /// (the default) for a model without one.
    fn feedforward(&self, u: &Input) -> Option<(State, InputJacobian)> {
        let _ = u;
        None
    }

    /// Rolls the model for `steps` steps from `x0` at sample `start` of a logged input
    /// sequence (`inputs[k]` held over `[k·dt, (k+1)·dt)`), returning
    /// `x(start+1)..=x(start+steps)`, shorter if the log ends first. A model with an
    /// input delay reads the delayed commands from the log; the default, for models
    /// without one, steps with `inputs[k]`.
    fn simulate_logged(
        &self,
        x0: &State,
        inputs: &[Input],
        start: usize,
        steps: usize,
    ) -> Vec<State> {
        step_through(self, x0, &inputs[logged_steps(inputs.len(), start, steps)])
    }
}

/// The indices of a logged input sequence of length `len` that a rollout of `steps`
/// steps from sample `start` reads: `start..start + steps`, cut at the end of the log
/// (empty if `start` is past it).
pub(crate) fn logged_steps(len: usize, start: usize, steps: usize) -> std::ops::Range<usize> {
    let end = start.saturating_add(steps).min(len);
    start.min(end)..end
}

/// `x(1)..=x(n)` of `model` from `x0` under `inputs`, one step each.
fn step_through<D: Dynamics + ?Sized>(model: &D, x0: &State, inputs: &[Input]) -> Vec<State> {
    let mut x = *x0;
    inputs
        .iter()
        .map(|u| {
            x = model.step(&x, u);
            x
        })
        .collect()
}

/// `x` just after the applied command switches from `from` to `to`: moved by the
/// model's feedforward jump `j(to) − j(from)` ([`Dynamics::feedforward`]), unchanged for
/// a model without one.
pub fn switch_command<D: Dynamics + ?Sized>(
    model: &D,
    x: &State,
    from: &Input,
    to: &Input,
) -> State {
    match (model.feedforward(from), model.feedforward(to)) {
        (Some((j_from, _)), Some((j_to, _))) => x + j_to - j_from,
        _ => *x,
    }
}

/// Rolls a model forward from `x0` through `inputs`, returning `x(1)..=x(n)`.
pub fn rollout(model: &dyn Dynamics, x0: &State, inputs: &[Input]) -> Vec<State> {
    step_through(model, x0, inputs)
}

/// Errors in model parameters, reported once when a model is built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModelError {
    /// A parameter was NaN, infinite or outside its valid range.
    #[error("invalid model parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name as in the settings struct.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// Why it is invalid.
        reason: &'static str,
    },
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn require_positive(name: &'static str, value: f64) -> Result<f64, ModelError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ModelError::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}
