//! FITC and VFE sparse GPs with `M` inducing inputs `U` (Quiñonero-Candela & Rasmussen
//! 2005; Titsias 2009; notation of Bauer, van der Wilk & Rasmussen 2016).
//!
//! With `Q_ff = K_fu K_uu⁻¹ K_uf` both approximations have the marginal
//! `z ~ N(0, Q_ff + D)` with a diagonal `D`:
//!
//! ```text
//! FITC: D = diag(K_ff − Q_ff) + σ_n² I,   log p = log N(z; 0, Q_ff + D)
//! VFE:  D = σ_n² I,                       log p = log N(z; 0, Q_ff + D) − tr(K_ff − Q_ff) / (2σ_n²)
//! ```
//!
//! Everything goes through `L_uu = chol(K_uu + jitter·I)`, `V = L_uu⁻¹ K_uf` and
//! `L_a = chol(I + V D⁻¹ Vᵀ)` (M × M), so a likelihood costs `O(N M²)` and nothing is
//! inverted explicitly. The gradient is analytic: the derivative with respect to the
//! primitive matrices `K_uu`, `K_uf`, `diag K_ff` and `σ_n²` (derived in the comments of
//! [`log_marginal_likelihood_with_gradient`]) is contracted with the SE-ARD kernel's
//! elementwise derivatives.
//!
//! The posterior predictive at `x*` with `k = K(U, x*)` and `B = K_uu + K_uf D⁻¹ K_fu
//! = L_b L_bᵀ`, `L_b = L_uu L_a`:
//! `μ* = kᵀ α`, `α = B⁻¹ K_uf D⁻¹ z` (computed once at fit time, so the mean and its
//! Jacobian cost `O(M)` per point), `σ*² = k** − ‖L_uu⁻¹ k‖² + ‖L_b⁻¹ k‖²`.

use nalgebra::{Cholesky, DMatrix, DVector, RowVector4};
use serde::{Deserialize, Serialize};

use super::kernel::{Hyperparameters, LogHyper, N_HYPER};
use super::linalg;
use super::simd::{self, Chunk, LANES};
use super::{GpError, GpInput, INPUT_DIM, SparseMethod};

/// Checks lengths and finiteness of training data, and that there are at least `need`
/// points.
pub(crate) fn check_data(inputs: &[GpInput], targets: &[f64], need: usize) -> Result<(), GpError> {
    if inputs.len() != targets.len() {
        return Err(GpError::Malformed("inputs and targets differ in length"));
    }
    if inputs.len() < need {
        return Err(GpError::NotEnoughData {
            got: inputs.len(),
            need,
        });
    }
    for (index, (x, z)) in inputs.iter().zip(targets).enumerate() {
        if !z.is_finite() || x.iter().any(|v| !v.is_finite()) {
            return Err(GpError::NonFinite { index });
        }
    }
    Ok(())
}

/// The factorisation shared by the likelihood, its gradient and the posterior.
struct Factorisation {
    /// `K_uu + jitter·I`.
    kuu: DMatrix<f64>,
    /// `K_uf`, M × N.
    kuf: DMatrix<f64>,
    /// `chol(K_uu + jitter·I)`, lower.
    luu: DMatrix<f64>,
    /// `L_uu⁻¹ K_uf`, M × N.
    v: DMatrix<f64>,
    /// `diag Q_ff`.
    q_diag: DVector<f64>,
    /// The diagonal `D`.
    d: DVector<f64>,
    /// `chol(I + V D⁻¹ Vᵀ)`, lower.
    la: DMatrix<f64>,
    /// `L_a⁻¹ V D⁻¹ z`.
    t: DVector<f64>,
}

fn lower_cholesky(m: DMatrix<f64>) -> Result<DMatrix<f64>, GpError> {
    Cholesky::new(m)
        .map(|c| c.unpack())
        .ok_or(GpError::NotPositiveDefinite)
}

/// Solves `L X = B` in place for lower-triangular `L` ([`linalg::solve_lower`]).
fn solve_lower(l: &DMatrix<f64>, b: &mut DMatrix<f64>) -> Result<(), GpError> {
    if linalg::solve_lower(l, b) {
        Ok(())
    } else {
        Err(GpError::NotPositiveDefinite)
    }
}

/// Solves `Lᵀ X = B` in place for lower-triangular `L` ([`linalg::solve_lower_tr`]).
fn solve_lower_tr(l: &DMatrix<f64>, b: &mut DMatrix<f64>) -> Result<(), GpError> {
    if linalg::solve_lower_tr(l, b) {
        Ok(())
    } else {
        Err(GpError::NotPositiveDefinite)
    }
}

fn solve_lower_vec(l: &DMatrix<f64>, b: &mut DVector<f64>) -> Result<(), GpError> {
    if l.solve_lower_triangular_mut(b) {
        Ok(())
    } else {
        Err(GpError::NotPositiveDefinite)
    }
}

fn solve_lower_tr_vec(l: &DMatrix<f64>, b: &mut DVector<f64>) -> Result<(), GpError> {
    if l.tr_solve_lower_triangular_mut(b) {
        Ok(())
    } else {
        Err(GpError::NotPositiveDefinite)
    }
}

fn factorise(
    inputs: &[GpInput],
    targets: &[f64],
    inducing: &[GpInput],
    hyper: &Hyperparameters,
    method: SparseMethod,
) -> Result<Factorisation, GpError> {
    let n = inputs.len();
    let m = inducing.len();
    let kuu = hyper.gram_jittered(inducing);
    let kuf = hyper.matrix(inducing, inputs);
    let luu = lower_cholesky(kuu.clone())?;
    let mut v = kuf.clone();
    solve_lower(&luu, &mut v)?;
    let q_diag = DVector::from_iterator(n, v.column_iter().map(|c| c.norm_squared()));
    let d = match method {
        // K_ff − Q_ff is PSD in exact arithmetic; clamp rounding below zero.
        SparseMethod::Fitc => {
            q_diag.map(|q| (hyper.signal_variance - q).max(0.0) + hyper.noise_variance)
        }
        SparseMethod::Vfe => DVector::from_element(n, hyper.noise_variance),
    };
    // V D^{-1/2}, so that A = I + (V D^{-1/2})(V D^{-1/2})ᵀ.
    let mut v_scaled = v.clone();
    for (j, mut col) in v_scaled.column_iter_mut().enumerate() {
        col /= d[j].sqrt();
    }
    let mut a = &v_scaled * v_scaled.transpose();
    for i in 0..m {
        a[(i, i)] += 1.0;
    }
    let la = lower_cholesky(a)?;
    let z_over_d = DVector::from_iterator(n, targets.iter().zip(d.iter()).map(|(z, d)| z / d));
    let mut t = &v * &z_over_d;
    solve_lower_vec(&la, &mut t)?;
    Ok(Factorisation {
        kuu,
        kuf,
        luu,
        v,
        q_diag,
        d,
        la,
        t,
    })
}

fn lml_from(
    f: &Factorisation,
    targets: &[f64],
    hyper: &Hyperparameters,
    method: SparseMethod,
) -> f64 {
    let n = targets.len();
    let quad: f64 = targets
        .iter()
        .zip(f.d.iter())
        .map(|(z, d)| z * z / d)
        .sum::<f64>()
        - f.t.norm_squared();
    let log_det: f64 = f.d.iter().map(|d| d.ln()).sum::<f64>()
        + 2.0 * f.la.diagonal().iter().map(|x| x.ln()).sum::<f64>();
    let mut lml = -0.5 * quad - 0.5 * log_det - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
    if method == SparseMethod::Vfe {
        let trace: f64 = f.q_diag.iter().map(|q| hyper.signal_variance - q).sum();
        lml -= 0.5 * trace / hyper.noise_variance;
    }
    lml
}

/// The approximate log marginal likelihood `log q(z | X, U, θ)` of one output.
pub fn log_marginal_likelihood(
    inputs: &[GpInput],
    targets: &[f64],
    inducing: &[GpInput],
    hyper: &Hyperparameters,
    method: SparseMethod,
) -> Result<f64, GpError> {
    hyper.validate()?;
    check_data(inputs, targets, 1)?;
    let f = factorise(inputs, targets, inducing, hyper, method)?;
    Ok(lml_from(&f, targets, hyper, method))
}

/// The approximate log marginal likelihood and its gradient with respect to the
/// log-space hyperparameters `θ = [ln σ_s², ln ℓ_1..4, ln σ_n²]` (inducing inputs fixed).
pub fn log_marginal_likelihood_with_gradient(
    inputs: &[GpInput],
    targets: &[f64],
    inducing: &[GpInput],
    hyper: &Hyperparameters,
    method: SparseMethod,
) -> Result<(f64, LogHyper), GpError> {
    hyper.validate()?;
    check_data(inputs, targets, 1)?;
    let f = factorise(inputs, targets, inducing, hyper, method)?;
    let lml = lml_from(&f, targets, hyper, method);
    let n = inputs.len();
    let sn2 = hyper.noise_variance;
    let ss2 = hyper.signal_variance;

    // Main term L = −½ zᵀΣ⁻¹z − ½ log|Σ|, Σ = Q_ff + D:
    //   dL = tr(W dΣ),  W = ½(ββᵀ − Σ⁻¹),  β = Σ⁻¹z.
    // With dQ_ff = dK_fu R + Rᵀ dK_uf − Rᵀ dK_uu R  (R = K_uu⁻¹ K_uf):
    //   ∂L/∂K_uf = 2 K_uu⁻¹ K_uf W = g βᵀ − H,     g = Rβ,  H = L_uu⁻ᵀ A⁻¹ V D⁻¹
    //   ∂L/∂K_uu = −K_uu⁻¹ K_uf W K_fu K_uu⁻¹ = −½ (g gᵀ − H Rᵀ)
    //   ∂L/∂D_ii = W_ii = ½(β_i² − (Σ⁻¹)_ii),  (Σ⁻¹)_ii = 1/d_i − ‖(L_a⁻¹ V D⁻¹)_{:,i}‖²
    // using K_uf Σ⁻¹ = L_uu A⁻¹ V D⁻¹ (Woodbury), so no N × N matrix is ever formed.
    let mut beta_tail = f.t.clone();
    solve_lower_tr_vec(&f.la, &mut beta_tail)?; // A⁻¹ V D⁻¹ z
    let vt_tail = f.v.tr_mul(&beta_tail);
    let beta = DVector::from_iterator(n, (0..n).map(|i| (targets[i] - vt_tail[i]) / f.d[i]));
    let mut c = f.v.clone();
    for (j, mut col) in c.column_iter_mut().enumerate() {
        col /= f.d[j];
    }
    solve_lower(&f.la, &mut c)?; // C = L_a⁻¹ V D⁻¹
    let w = DVector::from_iterator(
        n,
        (0..n).map(|i| 0.5 * (beta[i] * beta[i] - (1.0 / f.d[i] - c.column(i).norm_squared()))),
    );
    // P = L_a⁻ᵀ C = A⁻¹ V D⁻¹, so H = L_uu⁻ᵀ P; with R = L_uu⁻ᵀ V and g = L_uu⁻ᵀ (V β)
    // every term of the two matrix gradients has L_uu⁻ᵀ in front (and ∂L/∂K_uu also
    // L_uu⁻¹ behind), which is applied once at the end rather than to H and R apiece:
    // two M × N triangular solves here instead of three.
    let mut p = c;
    solve_lower_tr(&f.la, &mut p)?;
    let vb = &f.v * &beta;

    // Diagonal terms. FITC: D_ii = k_ii − q_ii + σ_n², so ∂/∂q_ii = −W_ii, ∂/∂k_ii = W_ii.
    // VFE: D = σ_n² I, plus the trace term −Σ(k_ii − q_ii)/(2σ_n²):
    //   ∂/∂q_ii = 1/(2σ_n²), ∂/∂k_ii = −1/(2σ_n²), ∂/∂σ_n² = Σ W_ii + Σ(k_ii − q_ii)/(2σ_n⁴).
    // A coefficient c_i on dq_ii adds 2 R diag(c) to ∂L/∂K_uf and −R diag(c) Rᵀ to ∂L/∂K_uu.
    let sum_w: f64 = w.sum();
    let (coef_q, sum_coef_k, d_noise) = match method {
        SparseMethod::Fitc => (-w.clone(), sum_w, sum_w),
        SparseMethod::Vfe => {
            let trace: f64 = f.q_diag.iter().map(|q| ss2 - q).sum();
            (
                DVector::from_element(n, 0.5 / sn2),
                -0.5 * n as f64 / sn2,
                sum_w + 0.5 * trace / (sn2 * sn2),
            )
        }
    };
    // Y = ½ P − V diag(c). Then
    //   ∂L/∂K_uf = g βᵀ − H + 2 R diag(c)              = L_uu⁻ᵀ (V β βᵀ − 2 Y),
    //   ∂L/∂K_uu = −½ (g gᵀ − H Rᵀ) − R diag(c) Rᵀ     = L_uu⁻ᵀ (Y Vᵀ − ½ V β βᵀ Vᵀ) L_uu⁻¹.
    let mut y = p;
    for (j, (mut col, v)) in y.column_iter_mut().zip(f.v.column_iter()).enumerate() {
        col *= 0.5;
        col.axpy(-coef_q[j], &v, 1.0);
    }
    let mut core_uu = &y * f.v.transpose();
    core_uu.ger(-0.5, &vb, &vb, 1.0);
    // ∂L/∂K_uu (symmetric): L_uu⁻ᵀ core L_uu⁻¹ = L_uu⁻ᵀ (L_uu⁻ᵀ coreᵀ)ᵀ.
    solve_lower_tr(&f.luu, &mut core_uu)?;
    let mut g_uu = core_uu.transpose();
    solve_lower_tr(&f.luu, &mut g_uu)?;
    let g_uu = (&g_uu + g_uu.transpose()) * 0.5;
    // ∂L/∂K_uf
    let mut g_uf = y;
    g_uf *= -2.0;
    g_uf.ger(1.0, &vb, &beta, 1.0);
    solve_lower_tr(&f.luu, &mut g_uf)?;

    // Contract with the SE-ARD derivatives: ∂k/∂ln σ_s² = k, ∂k/∂ln ℓ_d = k (a_d − b_d)²/ℓ_d².
    let inv = hyper.inv_length_sq();
    let mut grad = LogHyper::zeros();
    g_uf.component_mul_assign(&f.kuf);
    for (j, x) in inputs.iter().enumerate() {
        for (mi, u) in inducing.iter().enumerate() {
            let s = g_uf[(mi, j)];
            grad[0] += s;
            for dim in 0..INPUT_DIM {
                let diff = u[dim] - x[dim];
                grad[1 + dim] += s * diff * diff * inv[dim];
            }
        }
    }
    for (j, uj) in inducing.iter().enumerate() {
        for (i, ui) in inducing.iter().enumerate() {
            // The jitter scales with σ_s², so ∂(K_uu + jitter I)/∂ln σ_s² = K_uu + jitter I.
            let s = g_uu[(i, j)] * f.kuu[(i, j)];
            grad[0] += s;
            if i != j {
                for dim in 0..INPUT_DIM {
                    let diff = ui[dim] - uj[dim];
                    grad[1 + dim] += s * diff * diff * inv[dim];
                }
            }
        }
    }
    grad[0] += sum_coef_k * ss2;
    grad[N_HYPER - 1] = d_noise * sn2;
    Ok((lml, grad))
}

/// A fitted sparse GP for one output: everything prediction needs, precomputed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "SparseGpStored")]
pub struct SparseGp {
    method: SparseMethod,
    hyper: Hyperparameters,
    inducing: Vec<GpInput>,
    /// `σ_s² · α`, so the mean is `Σ_m alpha_scaled_m · exp(−½ r_m²)`.
    alpha_scaled: Vec<f64>,
    /// `chol(K_uu + jitter·I)`, lower.
    luu: DMatrix<f64>,
    /// `L_uu L_a = chol(K_uu + K_uf D⁻¹ K_fu)`, lower.
    lb: DMatrix<f64>,
    /// The approximate log marginal likelihood at fit time.
    log_marginal_likelihood: f64,
    /// Derived from the fields above; rebuilt on deserialisation.
    #[serde(skip)]
    cache: MeanCache,
}

/// The serialised fields of [`SparseGp`] (everything but the derived cache).
#[derive(Deserialize)]
struct SparseGpStored {
    method: SparseMethod,
    hyper: Hyperparameters,
    inducing: Vec<GpInput>,
    alpha_scaled: Vec<f64>,
    luu: DMatrix<f64>,
    lb: DMatrix<f64>,
    log_marginal_likelihood: f64,
}

impl From<SparseGpStored> for SparseGp {
    fn from(s: SparseGpStored) -> Self {
        let cache = MeanCache::new(&s.hyper, &s.inducing, &s.alpha_scaled);
        Self {
            method: s.method,
            hyper: s.hyper,
            inducing: s.inducing,
            alpha_scaled: s.alpha_scaled,
            luu: s.luu,
            lb: s.lb,
            log_marginal_likelihood: s.log_marginal_likelihood,
            cache,
        }
    }
}

/// What the `O(M)` mean and Jacobian need, laid out for one straight pass
/// ([`super::simd`]): the inducing inputs scaled by `1/(√2 ℓ)` with their weights, in
/// chunks.
#[derive(Debug, Clone, PartialEq, Default)]
struct MeanCache {
    chunks: Vec<Chunk>,
    /// `1 / (√2 ℓ_d)`: `x̃ ↦ xs`.
    input_scale: [f64; INPUT_DIM],
    /// `√2 / ℓ_d`: `Σ w (z − xs)_d ↦ ∂μ/∂x̃_d`.
    grad_scale: [f64; INPUT_DIM],
}

impl MeanCache {
    fn new(hyper: &Hyperparameters, inducing: &[GpInput], alpha_scaled: &[f64]) -> Self {
        let input_scale = hyper
            .length_scales
            .map(|l| 1.0 / (std::f64::consts::SQRT_2 * l));
        let grad_scale = hyper.length_scales.map(|l| std::f64::consts::SQRT_2 / l);
        let chunks = inducing
            .chunks(LANES)
            .zip(alpha_scaled.chunks(LANES))
            .map(|(us, alphas)| {
                let mut chunk = Chunk::default();
                for (lane, (u, a)) in us.iter().zip(alphas).enumerate() {
                    for d in 0..INPUT_DIM {
                        chunk.z[d][lane] = u[d] * input_scale[d];
                    }
                    chunk.alpha[lane] = *a;
                }
                chunk
            })
            .collect();
        Self {
            chunks,
            input_scale,
            grad_scale,
        }
    }

    /// `xs = x / (√2 ℓ)`.
    fn scale(&self, x: &GpInput) -> [f64; INPUT_DIM] {
        std::array::from_fn(|d| x[d] * self.input_scale[d])
    }
}

impl SparseGp {
    /// Conditions the sparse GP with fixed `hyper` and `inducing` on `(inputs, targets)`.
    pub fn fit(
        inputs: &[GpInput],
        targets: &[f64],
        inducing: &[GpInput],
        hyper: Hyperparameters,
        method: SparseMethod,
    ) -> Result<Self, GpError> {
        hyper.validate()?;
        check_data(inputs, targets, 1)?;
        if inducing.is_empty() {
            return Err(GpError::InvalidSetting {
                name: "inducing",
                reason: "need at least one inducing input",
            });
        }
        let f = factorise(inputs, targets, inducing, &hyper, method)?;
        let lml = lml_from(&f, targets, &hyper, method);
        let mut alpha = f.t.clone();
        solve_lower_tr_vec(&f.la, &mut alpha)?;
        solve_lower_tr_vec(&f.luu, &mut alpha)?;
        let lb = &f.luu * &f.la;
        Ok(Self {
            method,
            hyper,
            inducing: inducing.to_vec(),
            alpha_scaled: alpha.iter().map(|a| a * hyper.signal_variance).collect(),
            luu: f.luu,
            lb,
            log_marginal_likelihood: lml,
            cache: MeanCache::default(),
        }
        .with_cache())
    }

    /// The approximation used.
    pub fn method(&self) -> SparseMethod {
        self.method
    }

    /// The hyperparameters.
    pub fn hyperparameters(&self) -> &Hyperparameters {
        &self.hyper
    }

    /// The inducing inputs.
    pub fn inducing(&self) -> &[GpInput] {
        &self.inducing
    }

    /// The approximate log marginal likelihood of the training data at fit time.
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.log_marginal_likelihood
    }

    fn with_cache(mut self) -> Self {
        self.cache = MeanCache::new(&self.hyper, &self.inducing, &self.alpha_scaled);
        self
    }

    /// Posterior mean at `x`: `O(M)`, no solves, no allocation (cheaper than
    /// [`SparseGp::mean_and_gradient`]: no gradient accumulators).
    pub fn mean(&self, x: &GpInput) -> f64 {
        simd::mean(&self.cache.chunks, &self.cache.scale(x))
    }

    /// Posterior mean and its gradient `∂μ/∂x̃` at `x`: `O(M)`, no solves, no allocation.
    ///
    /// `μ = Σ_m w_m`, `w_m = σ_s² α_m exp(−½‖(u_m − x)/ℓ‖²)`, and
    /// `∂μ/∂x_d = Σ_m w_m (u_{m,d} − x_d) / ℓ_d²`, fused in one pass over the inducing
    /// inputs.
    pub fn mean_and_gradient(&self, x: &GpInput) -> (f64, RowVector4<f64>) {
        let c = &self.cache;
        let (mean, acc) = simd::mean_and_gradient(&c.chunks, &c.scale(x));
        let inv = c.grad_scale;
        let grad = RowVector4::new(
            acc[0] * inv[0],
            acc[1] * inv[1],
            acc[2] * inv[2],
            acc[3] * inv[3],
        );
        (mean, grad)
    }

    /// Posterior latent variance at `x` (noise excluded): two `M × M` triangular solves.
    pub fn variance(&self, x: &GpInput) -> f64 {
        let k = DVector::from_iterator(
            self.inducing.len(),
            self.inducing.iter().map(|u| self.hyper.k(x, u)),
        );
        let mut a = k.clone();
        let mut b = k;
        // The factors were produced by successful Choleskys, so their diagonals are > 0.
        let ok_a = self.luu.solve_lower_triangular_mut(&mut a);
        let ok_b = self.lb.solve_lower_triangular_mut(&mut b);
        if !(ok_a && ok_b) {
            return f64::NAN;
        }
        (self.hyper.signal_variance - a.norm_squared() + b.norm_squared()).max(0.0)
    }

    /// Posterior mean and latent variance at `x`.
    pub fn predict(&self, x: &GpInput) -> (f64, f64) {
        (self.mean(x), self.variance(x))
    }
}
