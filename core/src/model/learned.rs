//! The learned model `f(x, u) = f_base(x, u) + g(x̃)` (thesis (2.1)): a base model (the
//! nominal model, or nominal + named effects from the discrepancy workflow — any
//! [`Dynamics`] slots in as the base) plus an optional residual GP mean.
//!
//! Jacobians by the chain rule through `x̃ = [vx, vy, ux, uy]`:
//! `A = A_base + ∂g/∂x̃ · ∂x̃/∂x` (columns vx, vy), `B = B_base + ∂g/∂x̃ · ∂x̃/∂u`.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::effects::EffectsModel;
use super::gp::residual::{ResidualGp, gp_input};
use super::nominal::{NominalModel, NominalParams};
use super::{Dynamics, Input, Linearization, ModelError, State};
use crate::physics::EffectSet;

/// `f = f_base + g`.
#[derive(Clone)]
pub struct LearnedModel {
    base: Arc<dyn Dynamics>,
    gp: Option<ResidualGp>,
}

impl std::fmt::Debug for LearnedModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnedModel")
            .field("base", &self.base.name())
            .field("gp", &self.gp.is_some())
            .finish()
    }
}

impl LearnedModel {
    /// `base + gp` (just `base` when `gp` is `None`). The GP must have been trained on
    /// residuals against this same base model at its step.
    pub fn new(base: Arc<dyn Dynamics>, gp: Option<ResidualGp>) -> Self {
        Self { base, gp }
    }

    /// The base model.
    pub fn base(&self) -> &Arc<dyn Dynamics> {
        &self.base
    }

    /// The residual GP, if any.
    pub fn gp(&self) -> Option<&ResidualGp> {
        self.gp.as_ref()
    }
}

impl Dynamics for LearnedModel {
    fn dt_secs(&self) -> f64 {
        self.base.dt_secs()
    }

    fn step(&self, x: &State, u: &Input) -> State {
        let next = self.base.step(x, u);
        match &self.gp {
            Some(gp) => next + gp.mean(&gp_input(x, u)),
            None => next,
        }
    }

    fn linearize(&self, x: &State, u: &Input) -> Linearization {
        let mut lin = self.base.linearize(x, u);
        if let Some(gp) = &self.gp {
            let (mean, jac) = gp.mean_and_jacobian(&gp_input(x, u));
            lin.next += mean;
            // x̃ = [x[2], x[3], u[0], u[1]].
            for r in 0..4 {
                lin.a[(r, 2)] += jac[(r, 0)];
                lin.a[(r, 3)] += jac[(r, 1)];
                lin.b[(r, 0)] += jac[(r, 2)];
                lin.b[(r, 1)] += jac[(r, 3)];
            }
        }
        lin
    }

    fn input_delay_secs(&self) -> f64 {
        self.base.input_delay_secs()
    }

    /// The base model's: the GP corrects the step from the state after the jump.
    fn feedforward(&self, u: &Input) -> Option<(State, crate::model::InputJacobian)> {
        self.base.feedforward(u)
    }

    fn name(&self) -> String {
        match self.gp {
            Some(_) => format!("{}+gp", self.base.name()),
            None => self.base.name(),
        }
    }
}

/// The serialisable form of a nominal (+ named effects) + GP model (what
/// `cloudpilot learn --save` writes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedModelSpec {
    /// The nominal model's time constants.
    pub nominal: NominalParams,
    /// Named effects added to the nominal model (a discrepancy model version's);
    /// empty for the plain nominal model. Files written before effects existed have
    /// none.
    #[serde(default)]
    pub effects: EffectSet,
    /// The model step, seconds.
    pub dt_secs: f64,
    /// The residual GP trained against that base model, if any.
    pub gp: Option<ResidualGp>,
}

impl LearnedModelSpec {
    /// The base model: nominal, or nominal + effects.
    pub fn base(&self) -> Result<Arc<dyn Dynamics>, ModelError> {
        Ok(if self.effects.is_empty() {
            Arc::new(NominalModel::new(self.nominal, self.dt_secs)?)
        } else {
            Arc::new(EffectsModel::new(self.nominal, self.effects, self.dt_secs)?)
        })
    }

    /// Builds the [`LearnedModel`] the spec describes.
    pub fn build(&self) -> Result<LearnedModel, ModelError> {
        Ok(LearnedModel::new(self.base()?, self.gp.clone()))
    }
}
