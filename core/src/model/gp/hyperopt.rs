//! Evidence maximisation: a small L-BFGS (Nocedal & Wright, Alg. 7.4/7.5) with a
//! backtracking Armijo line search, run in log space from a few starting points.
//!
//! Kept dependency-free on purpose: the problems are 6-dimensional and smooth, so
//! two-loop recursion plus backtracking is all that is needed.

use nalgebra::DVector;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::INPUT_DIM;
use super::kernel::{Hyperparameters, LogHyper, N_HYPER};
use super::sparse::{log_marginal_likelihood, log_marginal_likelihood_with_gradient};
use super::{GpError, GpInput, SparseMethod};

/// L-BFGS settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LbfgsSettings {
    /// Maximum iterations (line searches). Typical 30–100.
    pub max_iters: usize,
    /// Number of curvature pairs kept. Typical 5–10.
    pub memory: usize,
    /// Stop when `‖∇f‖_∞ ≤ grad_tol · max(1, |f|)`.
    pub grad_tol: f64,
    /// Stop when the relative decrease of `f` in one iteration is below this.
    pub f_rel_tol: f64,
    /// Largest step in any coordinate per iteration (log units for hyperparameters), so
    /// one bad quasi-Newton step cannot jump to a degenerate region.
    pub max_step: f64,
}

impl Default for LbfgsSettings {
    fn default() -> Self {
        Self {
            max_iters: 50,
            memory: 8,
            grad_tol: 1e-6,
            f_rel_tol: 1e-9,
            max_step: 2.0,
        }
    }
}

/// How an L-BFGS run ended. A numerical outcome, not an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LbfgsStatus {
    /// Gradient or relative-decrease tolerance met.
    Converged,
    /// `max_iters` reached.
    MaxIterations,
    /// No step along the search direction decreased the objective.
    LineSearchFailed,
    /// The objective could not be evaluated at the starting point.
    InitialPointInvalid,
}

/// The result of [`minimise`].
#[derive(Debug, Clone, PartialEq)]
pub struct LbfgsResult {
    /// Best point found.
    pub x: DVector<f64>,
    /// Objective at `x`.
    pub f: f64,
    /// How the run ended.
    pub status: LbfgsStatus,
    /// Iterations performed.
    pub iterations: usize,
    /// Objective evaluations performed.
    pub evaluations: usize,
}

/// Minimises `objective`, which returns `Some((f, ∇f))` or `None` where it cannot be
/// evaluated (treated as +∞ by the line search).
pub fn minimise<F>(mut objective: F, x0: DVector<f64>, settings: &LbfgsSettings) -> LbfgsResult
where
    F: FnMut(&DVector<f64>) -> Option<(f64, DVector<f64>)>,
{
    let mut evaluations = 1;
    let Some((mut f, mut g)) =
        objective(&x0).filter(|(f, g)| f.is_finite() && g.iter().all(|v| v.is_finite()))
    else {
        return LbfgsResult {
            f: f64::INFINITY,
            x: x0,
            status: LbfgsStatus::InitialPointInvalid,
            iterations: 0,
            evaluations,
        };
    };
    let mut x = x0;
    let mut s_hist: Vec<DVector<f64>> = Vec::new();
    let mut y_hist: Vec<DVector<f64>> = Vec::new();
    let mut status = LbfgsStatus::MaxIterations;
    let mut iterations = 0;
    while iterations < settings.max_iters {
        if g.amax() <= settings.grad_tol * f.abs().max(1.0) {
            status = LbfgsStatus::Converged;
            break;
        }
        iterations += 1;
        // Two-loop recursion: direction = −H g.
        let mut q = g.clone();
        let mut alphas = Vec::with_capacity(s_hist.len());
        for (s, y) in s_hist.iter().zip(&y_hist).rev() {
            let rho = 1.0 / y.dot(s);
            let a = rho * s.dot(&q);
            q.axpy(-a, y, 1.0);
            alphas.push((a, rho));
        }
        let gamma = match (s_hist.last(), y_hist.last()) {
            (Some(s), Some(y)) => s.dot(y) / y.dot(y),
            // First iteration: scale so the first trial step has unit length.
            _ => 1.0 / g.norm().max(1e-12),
        };
        q *= gamma;
        for ((s, y), (a, rho)) in s_hist.iter().zip(&y_hist).zip(alphas.iter().rev()) {
            let b = rho * y.dot(&q);
            q.axpy(a - b, s, 1.0);
        }
        let mut dir = -q;
        let mut slope = g.dot(&dir);
        if slope >= 0.0 {
            // Not a descent direction (stale curvature): fall back to steepest descent.
            s_hist.clear();
            y_hist.clear();
            dir = -g.clone() / g.norm().max(1e-12);
            slope = g.dot(&dir);
        }
        let mut step = 1.0f64.min(settings.max_step / dir.amax().max(1e-300));
        // Backtracking Armijo (c1 = 1e-4, halve the step).
        let mut accepted = None;
        for _ in 0..30 {
            let trial = &x + &dir * step;
            evaluations += 1;
            if let Some((ft, gt)) = objective(&trial)
                && ft.is_finite()
                && gt.iter().all(|v| v.is_finite())
                && ft <= f + 1e-4 * step * slope
            {
                accepted = Some((trial, ft, gt));
                break;
            }
            step *= 0.5;
        }
        let Some((x_new, f_new, g_new)) = accepted else {
            status = LbfgsStatus::LineSearchFailed;
            break;
        };
        let s = &x_new - &x;
        let y = &g_new - &g;
        if s.dot(&y) > 1e-12 * s.norm() * y.norm() {
            if s_hist.len() == settings.memory.max(1) {
                s_hist.remove(0);
                y_hist.remove(0);
            }
            s_hist.push(s);
            y_hist.push(y);
        }
        let decrease = f - f_new;
        x = x_new;
        f = f_new;
        g = g_new;
        if decrease <= settings.f_rel_tol * f.abs().max(1.0) {
            status = LbfgsStatus::Converged;
            break;
        }
    }
    LbfgsResult {
        x,
        f,
        status,
        iterations,
        evaluations,
    }
}

/// Settings of the evidence maximisation of one output's hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HyperoptSettings {
    /// L-BFGS settings per start.
    pub lbfgs: LbfgsSettings,
    /// Extra random starting points besides the data-driven initial guess. All starts
    /// are screened by their likelihood (one cheap evaluation each) and the best
    /// `optimised_starts` are optimised with L-BFGS.
    pub restarts: usize,
    /// How many of the screened starts are fully optimised (≥ 1).
    pub optimised_starts: usize,
    /// Half-width of the uniform perturbation of `θ` for restarts, log units.
    pub restart_spread: f64,
    /// Largest number of training points the likelihood is optimised on; a larger set is
    /// evenly subsampled for the optimisation (the final posterior uses all points).
    /// Bounds the fit time: the likelihood costs `O(N M²)`.
    pub max_points: usize,
    /// Where each hyperparameter may go, relative to the data's scale.
    pub bounds: HyperBounds,
}

/// Per-hyperparameter bounds in units of the data's scale, so that the evidence is
/// maximised as if inputs and targets were normalised: a length scale `ℓ_d` in
/// `length_scale_sd × sd(x̃_d)`, `σ_s²` in `signal_variance_rel × s_z²` and `σ_n²` in
/// `noise_variance_rel × s_z²`, with `s_z² = mean(z²)` (the targets' second moment, so a
/// constant residual stays representable by the zero-mean GP). The SE kernel is
/// stationary, so this is exactly the normalised problem in raw units.
///
/// Without them the evidence of closed-loop flight data has degenerate optima (length
/// scales of hundreds of input SDs with a huge signal variance: a near-linear trend that
/// a 20-step rollout integrates). The lower bound of `σ_n²` is the noise floor: the GP
/// never claims to explain more than `1 − noise_variance_rel[0]` of the targets' power.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HyperBounds {
    /// `[lo, hi]` of `ℓ_d / sd(x̃_d)`. Default `[0.3, 10]`.
    pub length_scale_sd: [f64; 2],
    /// `[lo, hi]` of `σ_s² / s_z²`. Default `[0.01, 10]`.
    pub signal_variance_rel: [f64; 2],
    /// `[lo, hi]` of `σ_n² / s_z²`; `lo` is the noise floor. Default `[1e-3, 2]`.
    pub noise_variance_rel: [f64; 2],
}

impl Default for HyperBounds {
    fn default() -> Self {
        Self {
            length_scale_sd: [0.3, 10.0],
            signal_variance_rel: [0.01, 10.0],
            noise_variance_rel: [1e-3, 2.0],
        }
    }
}

impl HyperBounds {
    /// Checks that every interval is finite, positive and not empty.
    pub fn validate(&self) -> Result<(), GpError> {
        for (name, [lo, hi]) in [
            ("bounds.length_scale_sd", self.length_scale_sd),
            ("bounds.signal_variance_rel", self.signal_variance_rel),
            ("bounds.noise_variance_rel", self.noise_variance_rel),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi) {
                return Err(GpError::InvalidSetting {
                    name,
                    reason: "must be finite with 0 < lo < hi",
                });
            }
        }
        Ok(())
    }

    /// The box `[lo, hi]` of the log hyperparameters `θ` for these inputs and targets.
    pub fn log_box(&self, inputs: &[GpInput], targets: &[f64]) -> (LogHyper, LogHyper) {
        let n = targets.len().max(1) as f64;
        let scale2 = (targets.iter().map(|z| z * z).sum::<f64>() / n).max(1e-300);
        let sds = input_sds(inputs);
        let mut lo = LogHyper::zeros();
        let mut hi = LogHyper::zeros();
        lo[0] = (self.signal_variance_rel[0] * scale2).ln();
        hi[0] = (self.signal_variance_rel[1] * scale2).ln();
        for d in 0..INPUT_DIM {
            lo[1 + d] = (self.length_scale_sd[0] * sds[d]).ln();
            hi[1 + d] = (self.length_scale_sd[1] * sds[d]).ln();
        }
        lo[N_HYPER - 1] = (self.noise_variance_rel[0] * scale2).ln();
        hi[N_HYPER - 1] = (self.noise_variance_rel[1] * scale2).ln();
        (lo, hi)
    }
}

/// Standard deviation of each input dimension; 1 where the input barely varies.
fn input_sds(inputs: &[GpInput]) -> [f64; INPUT_DIM] {
    let n = inputs.len().max(1) as f64;
    std::array::from_fn(|d| {
        let m = inputs.iter().map(|x| x[d]).sum::<f64>() / n;
        let sd = (inputs.iter().map(|x| (x[d] - m).powi(2)).sum::<f64>() / n).sqrt();
        if sd > 1e-6 { sd } else { 1.0 }
    })
}

impl Default for HyperoptSettings {
    fn default() -> Self {
        Self {
            lbfgs: LbfgsSettings {
                max_iters: 30,
                ..LbfgsSettings::default()
            },
            restarts: 4,
            optimised_starts: 1,
            restart_spread: 1.0,
            max_points: 300,
            bounds: HyperBounds::default(),
        }
    }
}

/// The outcome of [`optimise_hyperparameters`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HyperoptOutcome {
    /// Best hyperparameters found.
    pub hyper: Hyperparameters,
    /// Approximate log marginal likelihood at `hyper` (on the optimisation subset).
    pub log_marginal_likelihood: f64,
    /// Status of the run that produced `hyper`.
    pub status: LbfgsStatus,
    /// Total objective evaluations over all starts.
    pub evaluations: usize,
}

/// A data-driven starting point: `σ_s²` = target variance, `ℓ_d` = input standard
/// deviation, `σ_n²` = a tenth of the target variance.
pub fn initial_hyperparameters(inputs: &[GpInput], targets: &[f64]) -> Hyperparameters {
    let n = targets.len().max(1) as f64;
    let mean = targets.iter().sum::<f64>() / n;
    let var = (targets.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / n).max(1e-12);
    Hyperparameters {
        signal_variance: var,
        length_scales: input_sds(inputs),
        noise_variance: 0.1 * var,
    }
}

/// Every `stride`-th point so that at most `max_points` remain.
pub(crate) fn subsample<'a>(
    inputs: &'a [GpInput],
    targets: &'a [f64],
    max_points: usize,
) -> (Vec<GpInput>, Vec<f64>) {
    let n = inputs.len();
    if n <= max_points || max_points == 0 {
        return (inputs.to_vec(), targets.to_vec());
    }
    let idx: Vec<usize> = (0..max_points).map(|i| i * n / max_points).collect();
    (
        idx.iter().map(|&i| inputs[i]).collect(),
        idx.iter().map(|&i| targets[i]).collect(),
    )
}

/// Maximises the approximate log marginal likelihood over the hyperparameters of one
/// output (inducing inputs fixed) inside the box of `settings.bounds`: `init` (moved
/// into the box) and `settings.restarts` perturbed starts are screened, the best
/// `settings.optimised_starts` optimised.
///
/// The box is enforced by construction: L-BFGS runs on `φ` with
/// `θ = lo + (hi − lo)·sigmoid(φ)`, so every trial point is admissible and an optimum on a
/// bound is approached smoothly instead of stalling the line search at a wall.
pub fn optimise_hyperparameters(
    inputs: &[GpInput],
    targets: &[f64],
    inducing: &[GpInput],
    init: &Hyperparameters,
    method: SparseMethod,
    settings: &HyperoptSettings,
    rng: &mut ChaCha8Rng,
) -> Result<HyperoptOutcome, GpError> {
    init.validate()?;
    settings.bounds.validate()?;
    super::sparse::check_data(inputs, targets, 1)?;
    let (lo, hi) = settings.bounds.log_box(inputs, targets);
    let (xs, zs) = subsample(inputs, targets, settings.max_points);
    let width = hi - lo;
    let to_theta = |phi: &DVector<f64>| -> LogHyper {
        LogHyper::from_fn(|i, _| lo[i] + width[i] * sigmoid(phi[i]))
    };
    // Starts stay a thousandth of the width inside the box, where φ is finite.
    let to_phi = |theta: &LogHyper| -> DVector<f64> {
        DVector::from_fn(N_HYPER, |i, _| {
            let r = ((theta[i] - lo[i]) / width[i]).clamp(1e-3, 1.0 - 1e-3);
            (r / (1.0 - r)).ln()
        })
    };
    let objective = |phi: &DVector<f64>| -> Option<(f64, DVector<f64>)> {
        let hyper = Hyperparameters::from_log(&to_theta(phi));
        let (lml, grad) =
            log_marginal_likelihood_with_gradient(&xs, &zs, inducing, &hyper, method).ok()?;
        Some((
            -lml,
            DVector::from_fn(N_HYPER, |i, _| {
                let s = sigmoid(phi[i]);
                -grad[i] * width[i] * s * (1.0 - s)
            }),
        ))
    };
    let theta0 = init.to_log();
    let mut starts: Vec<(f64, DVector<f64>)> = Vec::with_capacity(settings.restarts + 1);
    let mut evaluations = 0;
    for start in 0..=settings.restarts {
        let mut theta = theta0;
        if start > 0 {
            for v in theta.iter_mut() {
                *v += rng.random_range(-settings.restart_spread..=settings.restart_spread);
            }
        }
        let phi = to_phi(&theta);
        evaluations += 1;
        let hyper = Hyperparameters::from_log(&to_theta(&phi));
        let score = log_marginal_likelihood(&xs, &zs, inducing, &hyper, method)
            .ok()
            .filter(|v| v.is_finite())
            .map_or(f64::INFINITY, |lml| -lml);
        starts.push((score, phi));
    }
    // Best (lowest negative likelihood) first; the initial guess wins ties.
    starts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut best: Option<LbfgsResult> = None;
    for (_, x0) in starts.into_iter().take(settings.optimised_starts.max(1)) {
        let result = minimise(objective, x0, &settings.lbfgs);
        evaluations += result.evaluations;
        if best.as_ref().is_none_or(|b| result.f < b.f) {
            best = Some(result);
        }
    }
    let best = best.expect("at least one start ran");
    if best.status == LbfgsStatus::InitialPointInvalid {
        return Err(GpError::NotPositiveDefinite);
    }
    let hyper = Hyperparameters::from_log(&to_theta(&best.x));
    Ok(HyperoptOutcome {
        hyper,
        log_marginal_likelihood: -best.f,
        status: best.status,
        evaluations,
    })
}

fn sigmoid(v: f64) -> f64 {
    1.0 / (1.0 + (-v).exp())
}
