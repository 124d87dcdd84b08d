//! The four-output residual GP `g(x̃) = [Δx, Δy, Δvx, Δvy]`: one independent
//! [`SparseGp`] per output, each with its own hyperparameters (they share the inducing
//! inputs only because they are chosen from the same training inputs).

use nalgebra::{Matrix4, Vector4};
use serde::{Deserialize, Serialize};

use super::GpInput;
use super::kernel::Hyperparameters;
use super::sparse::SparseGp;
use crate::model::{Input, State};

/// The GP input `x̃ = [vx, vy, ux, uy]` of state `x` and input `u` (3.5); position is
/// left out because it does not affect the residual.
pub fn gp_input(x: &State, u: &Input) -> GpInput {
    GpInput::new(x[2], x[3], u[0], u[1])
}

/// A fitted residual GP, serialisable so a model learned on one flight can fly the next.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResidualGp {
    /// One GP per output `[Δx, Δy, Δvx, Δvy]`.
    outputs: [SparseGp; 4],
}

impl ResidualGp {
    /// Wraps four fitted per-output GPs, in the order `[Δx, Δy, Δvx, Δvy]`.
    pub fn new(outputs: [SparseGp; 4]) -> Self {
        Self { outputs }
    }

    /// The per-output GPs.
    pub fn outputs(&self) -> &[SparseGp; 4] {
        &self.outputs
    }

    /// The per-output hyperparameters.
    pub fn hyperparameters(&self) -> [Hyperparameters; 4] {
        self.outputs.each_ref().map(|g| *g.hyperparameters())
    }

    /// Posterior mean `g(x̃)`.
    pub fn mean(&self, x: &GpInput) -> Vector4<f64> {
        Vector4::from_fn(|i, _| self.outputs[i].mean(x))
    }

    /// Posterior mean and its Jacobian `∂g/∂x̃` (row i = output i, columns
    /// `[vx, vy, ux, uy]`).
    pub fn mean_and_jacobian(&self, x: &GpInput) -> (Vector4<f64>, Matrix4<f64>) {
        let mut mean = Vector4::zeros();
        let mut jac = Matrix4::zeros();
        for (i, gp) in self.outputs.iter().enumerate() {
            let (m, g) = gp.mean_and_gradient(x);
            mean[i] = m;
            jac.set_row(i, &g);
        }
        (mean, jac)
    }

    /// [`ResidualGp::mean_and_jacobian`] over a horizon, written into `out` (cleared
    /// first, so a caller can reuse its allocation across MPC iterations).
    pub fn mean_and_jacobian_batch(
        &self,
        xs: &[GpInput],
        out: &mut Vec<(Vector4<f64>, Matrix4<f64>)>,
    ) {
        out.clear();
        out.extend(xs.iter().map(|x| self.mean_and_jacobian(x)));
    }

    /// Posterior latent variance per output (noise excluded).
    pub fn variance(&self, x: &GpInput) -> Vector4<f64> {
        Vector4::from_fn(|i, _| self.outputs[i].variance(x))
    }
}
