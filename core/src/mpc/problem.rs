//! The data of one MPC solve and what comes back.

use serde::{Deserialize, Serialize};

use crate::model::{Input, State};

/// One solve's data: the current state, the reference over the horizon and, in flight,
/// the previous horizon. All slices borrowed, so building one allocates nothing.
#[derive(Debug, Clone, Copy)]
pub struct MpcProblem<'a> {
    /// `x(k)`, the (delay-compensated) current state, `[x, y, vx, vy]` in m, m/s.
    pub x0: State,
    /// `x_d(k+1), ..., x_d(k+H)`: exactly `H` desired states (see
    /// [`super::fill_reference`]).
    pub reference: &'a [State],
    /// `U(k−1)`, the horizon solved one step earlier (`H` inputs), or `None` on the first
    /// solve. It defines the consistency term (`u(k+i|k−1)` = element `i+1`) and, unless
    /// `initial_guess` is given, the warm start (shifted by one, last element repeated).
    pub previous: Option<&'a [Input]>,
    /// Inputs to start the iterations from (`H` inputs, clamped to the box), overriding
    /// the warm start. `None`: the shifted previous horizon, or zeros (hover) without one.
    pub initial_guess: Option<&'a [Input]>,
    /// The command in force when `x0` was reached, which `u(k|k)` replaces. A model with
    /// a feedforward ([`crate::model::Dynamics::feedforward`]) jumps by
    /// `j(u(k|k)) − j(applied)` at the first step. `None`: zero (hover).
    pub applied: Option<Input>,
}

impl<'a> MpcProblem<'a> {
    /// A problem without a previous horizon (no `S` term, cold start from zeros).
    pub fn new(x0: State, reference: &'a [State]) -> Self {
        Self {
            x0,
            reference,
            previous: None,
            initial_guess: None,
            applied: None,
        }
    }

    /// The same problem with the command in force at `x0`.
    pub fn with_applied(mut self, applied: Input) -> Self {
        self.applied = Some(applied);
        self
    }

    /// The same problem with the previous horizon `U(k−1)`.
    pub fn with_previous(mut self, previous: &'a [Input]) -> Self {
        self.previous = Some(previous);
        self
    }

    /// The same problem started from `initial_guess`.
    pub fn with_initial_guess(mut self, initial_guess: &'a [Input]) -> Self {
        self.initial_guess = Some(initial_guess);
        self
    }
}

/// How a solve ended. A numerical outcome, not an error: every status comes with the
/// best input horizon found (feasible: always inside the box).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MpcStatus {
    /// The feed-forward step fell below `step_tolerance_mps` (or the cost stopped
    /// improving by more than `cost_tolerance_rel`, or by more than round-off).
    Converged,
    /// `max_iterations` ran out; the horizon is the best found, usable but not optimal.
    MaxIterations,
    /// No step size decreased the cost even at the largest regularisation.
    LineSearchFailed,
    /// The model returned NaN/∞ along the initial rollout, or `Q_uu` stayed indefinite
    /// up to the largest regularisation. The horizon is the (clamped) initial guess.
    NumericalError,
}

impl MpcStatus {
    /// `true` for [`MpcStatus::Converged`].
    pub fn is_converged(self) -> bool {
        self == MpcStatus::Converged
    }
}

/// The result of a solve: (2.2)'s `U(k)` and `X(k)` with how it went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MpcSolution {
    /// How the solve ended.
    pub status: MpcStatus,
    /// `U(k) = u(k|k), ..., u(k+H−1|k)`, m/s, inside the box.
    pub inputs: Vec<Input>,
    /// `X(k) = x(k+1|k), ..., x(k+H|k)`, the model's prediction under `inputs`.
    pub states: Vec<State>,
    /// `J` of the module docs at `inputs` (without the constant stage-0 state term).
    pub cost: f64,
    /// Backward passes run (each followed by a forward pass unless it converged).
    pub iterations: usize,
}

/// Bad settings or bad problem data. Numerical outcomes are [`MpcStatus`], not errors.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MpcError {
    /// A settings field breaks its documented rule.
    #[error("invalid MPC setting `{field}` = {value}: {reason}")]
    InvalidSettings {
        /// The field's name in [`super::MpcSettings`].
        field: &'static str,
        /// Its value (counts converted to f64).
        value: f64,
        /// The rule it breaks.
        reason: &'static str,
    },
    /// A horizon slice has the wrong length.
    #[error("`{what}` has {got} entries, the horizon needs {expected}")]
    WrongLength {
        /// Which slice (`reference`, `previous`, `initial_guess`).
        what: &'static str,
        /// `horizon_steps`.
        expected: usize,
        /// Its length.
        got: usize,
    },
    /// A number in the problem data is NaN or infinite.
    #[error("`{what}` contains a non-finite number at index {index}")]
    NotFinite {
        /// Which datum (`x0`, `reference`, `previous`, `initial_guess`, `applied`).
        what: &'static str,
        /// Index of the offending element in the slice (0 for `x0`).
        index: usize,
    },
    /// The model's step differs from the settings' `dt_secs`.
    #[error("the model steps {model_dt_secs} s but the MPC is set to {settings_dt_secs} s")]
    StepMismatch {
        /// [`crate::model::Dynamics::dt_secs`].
        model_dt_secs: f64,
        /// [`super::MpcSettings::dt_secs`].
        settings_dt_secs: f64,
    },
}

/// Checks lengths and finiteness of the problem data against `horizon_steps`.
pub(crate) fn validate_problem(problem: &MpcProblem<'_>, horizon: usize) -> Result<(), MpcError> {
    if !problem.x0.iter().all(|v| v.is_finite()) {
        return Err(MpcError::NotFinite {
            what: "x0",
            index: 0,
        });
    }
    check_slice("reference", problem.reference, horizon, |s: &State| {
        s.iter().all(|v| v.is_finite())
    })?;
    let input_ok = |u: &Input| u.iter().all(|v| v.is_finite());
    if problem.applied.is_some_and(|u| !input_ok(&u)) {
        return Err(MpcError::NotFinite {
            what: "applied",
            index: 0,
        });
    }
    if let Some(prev) = problem.previous {
        check_slice("previous", prev, horizon, input_ok)?;
    }
    if let Some(guess) = problem.initial_guess {
        check_slice("initial_guess", guess, horizon, input_ok)?;
    }
    Ok(())
}

fn check_slice<T>(
    what: &'static str,
    items: &[T],
    horizon: usize,
    finite: impl Fn(&T) -> bool,
) -> Result<(), MpcError> {
    if items.len() != horizon {
        return Err(MpcError::WrongLength {
            what,
            expected: horizon,
            got: items.len(),
        });
    }
    match items.iter().position(|item| !finite(item)) {
        Some(index) => Err(MpcError::NotFinite { what, index }),
        None => Ok(()),
    }
}
