//! The squared-exponential ARD kernel (3.7):
//! `k(a, b) = σ_s² · exp(−½ Σ_d (a_d − b_d)² / ℓ_d²)`, plus the noise variance `σ_n²`.
//!
//! The optimiser works on the log-space vector
//! `θ = [ln σ_s², ln ℓ_1, ln ℓ_2, ln ℓ_3, ln ℓ_4, ln σ_n²]` ([`Hyperparameters::to_log`]),
//! which keeps every hyperparameter positive without constraints.

use nalgebra::{DMatrix, SVector};
use serde::{Deserialize, Serialize};

use super::{GpError, GpInput, INPUT_DIM};

/// Number of hyperparameters per output: σ_s², four length scales, σ_n².
pub const N_HYPER: usize = INPUT_DIM + 2;

/// The log-space hyperparameter vector `[ln σ_s², ln ℓ_1..4, ln σ_n²]`.
pub type LogHyper = SVector<f64, N_HYPER>;

/// Hyperparameters of one output's GP.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hyperparameters {
    /// Signal variance σ_s², in the output's unit squared (m² or (m/s)²).
    pub signal_variance: f64,
    /// Length scales ℓ_d of `[vx, vy, ux, uy]`, m/s.
    pub length_scales: [f64; INPUT_DIM],
    /// Observation-noise variance σ_n², in the output's unit squared.
    pub noise_variance: f64,
}

impl Hyperparameters {
    /// Checks that every hyperparameter is finite and positive.
    pub fn validate(&self) -> Result<(), GpError> {
        let check = |name: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(GpError::InvalidHyperparameter { name, value })
            }
        };
        check("signal_variance", self.signal_variance)?;
        for l in self.length_scales {
            check("length_scales", l)?;
        }
        check("noise_variance", self.noise_variance)
    }

    /// `θ = [ln σ_s², ln ℓ_1..4, ln σ_n²]`.
    pub fn to_log(&self) -> LogHyper {
        let mut t = LogHyper::zeros();
        t[0] = self.signal_variance.ln();
        for d in 0..INPUT_DIM {
            t[1 + d] = self.length_scales[d].ln();
        }
        t[N_HYPER - 1] = self.noise_variance.ln();
        t
    }

    /// Inverse of [`Hyperparameters::to_log`].
    pub fn from_log(t: &LogHyper) -> Self {
        let mut length_scales = [0.0; INPUT_DIM];
        for (d, l) in length_scales.iter_mut().enumerate() {
            *l = t[1 + d].exp();
        }
        Self {
            signal_variance: t[0].exp(),
            length_scales,
            noise_variance: t[N_HYPER - 1].exp(),
        }
    }

    /// `1 / ℓ_d²`, the per-dimension precision the kernel multiplies by.
    pub fn inv_length_sq(&self) -> [f64; INPUT_DIM] {
        self.length_scales.map(|l| 1.0 / (l * l))
    }

    /// The jitter added to this kernel's Gram matrices, `JITTER_REL · σ_s²`.
    pub fn jitter(&self) -> f64 {
        super::JITTER_REL * self.signal_variance
    }

    /// `k(a, b)`.
    pub fn k(&self, a: &GpInput, b: &GpInput) -> f64 {
        self.signal_variance * (-0.5 * scaled_sq_dist(&self.inv_length_sq(), a, b)).exp()
    }

    /// The cross-covariance matrix `K(a_i, b_j)`, `a.len() × b.len()`.
    pub fn matrix(&self, a: &[GpInput], b: &[GpInput]) -> DMatrix<f64> {
        let inv = self.inv_length_sq();
        DMatrix::from_fn(a.len(), b.len(), |i, j| {
            self.signal_variance * (-0.5 * scaled_sq_dist(&inv, &a[i], &b[j])).exp()
        })
    }

    /// `K(a, a) + jitter·I`, the matrix every Cholesky is taken of.
    pub fn gram_jittered(&self, a: &[GpInput]) -> DMatrix<f64> {
        let mut k = self.matrix(a, a);
        let jitter = self.jitter();
        for i in 0..a.len() {
            k[(i, i)] += jitter;
        }
        k
    }
}

/// `Σ_d (a_d − b_d)² · inv_length_sq_d`.
#[inline]
pub fn scaled_sq_dist(inv_length_sq: &[f64; INPUT_DIM], a: &GpInput, b: &GpInput) -> f64 {
    let mut s = 0.0;
    for d in 0..INPUT_DIM {
        let diff = a[d] - b[d];
        s += diff * diff * inv_length_sq[d];
    }
    s
}
