//! Sparse Gaussian-process residual learner: `g(x, u)` in `f = f_n + g` (thesis §3.2).
//!
//! Inputs are `x̃ = [vx, vy, ux, uy]` (3.5) and the targets are the one-step residuals
//! `z = x(k+1) − f_n(x(k), u(k))`, one independent GP per output dimension, each with
//! its own squared-exponential ARD kernel (3.7) and noise variance.
//!
//! - [`kernel`]: the SE-ARD kernel, its hyperparameters and their log-space vector.
//! - [`dense`]: the exact GP (3.8), the reference the sparse GPs are tested against.
//! - [`sparse`]: FITC (the thesis) and VFE (Titsias 2009) marginal likelihoods with
//!   analytic gradients, and the fitted sparse posterior with O(M) mean prediction.
//! - [`inducing`]: choosing the inducing inputs from the data (k-means, greedy variance).
//! - [`hyperopt`]: a small L-BFGS with a backtracking line search and restarts.
//! - [`residual`]: the four-output residual GP and the input map `x̃(x, u)`.
//! - [`training`]: resampling a flight to the model step, residual targets, a sliding
//!   window for online use, and [`training::fit_residual_gp`] which ties it together.
//! - `simd` (private): the `O(M)` mean/gradient kernel over chunked inducing inputs,
//!   AVX-512 or AVX2+FMA when the CPU has them (detected at run time), portable otherwise.
//! - `linalg` (private): triangular solves with many right-hand sides for the evidence
//!   gradient.
//!
//! Numerical conventions: every Cholesky of a kernel matrix is taken of
//! `K + jitter·I` with `jitter = JITTER_REL · σ_s²` ([`JITTER_REL`] = 1e-8); no matrix
//! is ever inverted explicitly (triangular solves only).

pub mod dense;
pub mod hyperopt;
pub mod inducing;
pub mod kernel;
mod linalg;
pub mod residual;
mod simd;
pub mod sparse;
pub mod training;

use nalgebra::Vector4;
use serde::{Deserialize, Serialize};

/// A GP input `x̃ = [vx, vy, ux, uy]` (m/s).
pub type GpInput = Vector4<f64>;

/// Number of GP input dimensions.
pub const INPUT_DIM: usize = 4;

/// Relative diagonal jitter added to every kernel matrix before its Cholesky:
/// `K + JITTER_REL·σ_s²·I`. Small enough not to bias predictions beyond ~1e-8 relative,
/// large enough to keep `K_uu` factorisable when inducing inputs nearly coincide.
pub const JITTER_REL: f64 = 1e-8;

/// Which sparse approximation of the GP marginal likelihood and posterior to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SparseMethod {
    /// Fully independent training conditional (Snelson & Ghahramani 2006), the thesis's.
    Fitc,
    /// Variational free energy (Titsias 2009). The safer default: Bauer, van der Wilk &
    /// Rasmussen (2016) show FITC underestimates the noise and misplaces inducing points.
    #[default]
    Vfe,
}

impl std::str::FromStr for SparseMethod {
    type Err = GpError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "fitc" => Ok(Self::Fitc),
            "vfe" => Ok(Self::Vfe),
            _ => Err(GpError::InvalidSetting {
                name: "method",
                reason: "must be `fitc` or `vfe`",
            }),
        }
    }
}

impl std::fmt::Display for SparseMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Fitc => "fitc",
            Self::Vfe => "vfe",
        })
    }
}

/// Bad input to the GP learner (numerical outcomes of a fit are statuses, not errors).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GpError {
    /// Too few training points for the requested fit.
    #[error("not enough training data: {got} points, need at least {need}")]
    NotEnoughData {
        /// Points available.
        got: usize,
        /// Points required.
        need: usize,
    },
    /// Inputs and targets have different lengths, or a time series is malformed.
    #[error("malformed training data: {0}")]
    Malformed(&'static str),
    /// A training input or target is NaN or infinite.
    #[error("training data contains a non-finite value at index {index}")]
    NonFinite {
        /// Index of the first offending point.
        index: usize,
    },
    /// A setting is out of range.
    #[error("invalid GP setting `{name}`: {reason}")]
    InvalidSetting {
        /// The setting's name.
        name: &'static str,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// A hyperparameter is not finite and positive.
    #[error("invalid hyperparameter `{name}` = {value}: must be finite and > 0")]
    InvalidHyperparameter {
        /// The hyperparameter's name.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A kernel matrix could not be factorised even with jitter (e.g. duplicate inducing
    /// inputs with a degenerate kernel). The hyperparameters are unusable.
    #[error("kernel matrix is not positive definite even with jitter")]
    NotPositiveDefinite,
}
