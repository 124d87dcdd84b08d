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

/// `eˣ` for `x ≤ 0` (clamped below at −708, where eˣ underflows anyway), to within a few
/// ulp of `f64::exp`, branch-free so the mean/Jacobian loop over inducing inputs can be
/// vectorised: `x = k ln 2 + r` with `k = round(x / ln 2)` (magic-number rounding),
/// `e^r` by its degree-12 Taylor polynomial (`|r| ≤ ln2/2`, truncation < 2e-16
/// relative), `2^k` assembled in the exponent bits.
///
/// The polynomial is evaluated by Estrin's scheme (pairs, then `r²`, `r⁴`, `r⁸`): the
/// dependency chain is 8 operations deep instead of Horner's 24, which is what bounds
/// the throughput of the vectorised kernel loop.
#[inline(always)]
pub fn exp_nonpositive(x: f64) -> f64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5·2⁵²: adding it rounds to an integer
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1/n! for n = 0..=12.
    const C: [f64; 13] = [
        1.0,
        1.0,
        0.5,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
    ];
    let x = x.clamp(-708.0, 0.0);
    let t = x * std::f64::consts::LOG2_E + MAGIC;
    let k = t - MAGIC;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let a0 = C[0] + C[1] * r;
    let a1 = C[2] + C[3] * r;
    let a2 = C[4] + C[5] * r;
    let a3 = C[6] + C[7] * r;
    let a4 = C[8] + C[9] * r;
    let a5 = C[10] + C[11] * r;
    let b0 = a0 + a1 * r2;
    let b1 = a2 + a3 * r2;
    let b2 = a4 + a5 * r2;
    let p = (b0 + b1 * r4) + (b2 + C[12] * r4) * r8;
    // k is the integer in t's low mantissa bits; −1022 ≤ k ≤ 0 here, so 2^k is normal.
    let k_int = (t.to_bits() as i64).wrapping_sub(MAGIC.to_bits() as i64);
    p * f64::from_bits(((k_int + 1023) as u64) << 52)
}

#[cfg(test)]
mod tests {
    use super::exp_nonpositive;

    #[test]
    fn fast_exp_matches_std_exp_to_a_few_ulp() {
        let mut worst: f64 = 0.0;
        for i in 0..=200_000 {
            let x = -700.0 * (i as f64 / 200_000.0).powi(3);
            let rel = (exp_nonpositive(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
        }
        assert!(worst < 1e-15, "worst relative error {worst}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        let floor = (-708.0f64).exp();
        assert!((exp_nonpositive(-1e6) - floor).abs() < 1e-15 * floor);
    }
}
