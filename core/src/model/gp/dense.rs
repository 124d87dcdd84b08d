//! The exact GP (3.6)–(3.8): `O(N³)` fit, the reference for the sparse approximations.
//!
//! `μ* = k*ᵀ (K + σ_n² I)⁻¹ z`, `σ*² = k** − k*ᵀ (K + σ_n² I)⁻¹ k*` (latent, without noise),
//! both through one Cholesky of `K + σ_n² I` (the noise variance is the regulariser; no
//! extra jitter).

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};

use super::kernel::Hyperparameters;
use super::{GpError, GpInput};

/// A fitted exact GP for one output.
#[derive(Debug, Clone)]
pub struct DenseGp {
    hyper: Hyperparameters,
    inputs: Vec<GpInput>,
    chol: Cholesky<f64, Dyn>,
    alpha: DVector<f64>,
    log_marginal_likelihood: f64,
}

impl DenseGp {
    /// Conditions the GP prior with `hyper` on `(inputs, targets)`.
    pub fn fit(
        inputs: &[GpInput],
        targets: &[f64],
        hyper: Hyperparameters,
    ) -> Result<Self, GpError> {
        hyper.validate()?;
        super::sparse::check_data(inputs, targets, 1)?;
        let n = inputs.len();
        let mut k = hyper.matrix(inputs, inputs);
        for i in 0..n {
            k[(i, i)] += hyper.noise_variance;
        }
        let chol = Cholesky::new(k).ok_or(GpError::NotPositiveDefinite)?;
        let z = DVector::from_column_slice(targets);
        let alpha = chol.solve(&z);
        let log_det: f64 = chol
            .l_dirty()
            .diagonal()
            .iter()
            .map(|d| d.ln())
            .sum::<f64>()
            * 2.0;
        let log_marginal_likelihood = -0.5 * z.dot(&alpha)
            - 0.5 * log_det
            - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        Ok(Self {
            hyper,
            inputs: inputs.to_vec(),
            chol,
            alpha,
            log_marginal_likelihood,
        })
    }

    /// The exact log marginal likelihood `log p(z | X, θ)`.
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.log_marginal_likelihood
    }

    /// Posterior mean and latent variance (noise excluded) at `x`.
    pub fn predict(&self, x: &GpInput) -> (f64, f64) {
        let kstar = DVector::from_iterator(
            self.inputs.len(),
            self.inputs.iter().map(|xi| self.hyper.k(x, xi)),
        );
        let mean = kstar.dot(&self.alpha);
        let mut v = kstar;
        self.chol.l_dirty().solve_lower_triangular_mut(&mut v);
        let var = self.hyper.signal_variance - v.norm_squared();
        (mean, var)
    }

    /// The hyperparameters the GP was conditioned with.
    pub fn hyperparameters(&self) -> &Hyperparameters {
        &self.hyper
    }

    /// The full `K(X, X)` for tests and diagnostics.
    pub fn gram(&self) -> DMatrix<f64> {
        self.hyper.matrix(&self.inputs, &self.inputs)
    }
}
