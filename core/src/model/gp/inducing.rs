//! Choosing the `M` inducing inputs from the training inputs.
//!
//! - [`kmeans`]: k-means++ seeding and Lloyd iterations in standardised coordinates
//!   (each input dimension divided by its standard deviation, so velocities and commands
//!   weigh alike). Hyperparameter-free, so it runs before the evidence maximisation.
//! - [`greedy_variance`]: pivoted Cholesky — repeatedly take the training input whose
//!   prior variance is worst explained by the points chosen so far (Burt et al. 2020's
//!   "greedy variance" selection). Needs (initial) hyperparameters.
//!
//! Both are deterministic given their arguments (k-means takes a seeded RNG).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::kernel::{Hyperparameters, scaled_sq_dist};
use super::{GpInput, INPUT_DIM};

/// How inducing inputs are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InducingSelection {
    /// k-means centres of the standardised inputs.
    #[default]
    KMeans,
    /// Greedy variance (pivoted Cholesky) under the initial hyperparameters.
    GreedyVariance,
}

/// `m` k-means centres of `inputs` after `iterations` Lloyd steps. Returns all inputs if
/// `m ≥ inputs.len()`.
pub fn kmeans(
    inputs: &[GpInput],
    m: usize,
    iterations: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<GpInput> {
    let n = inputs.len();
    if m >= n {
        return inputs.to_vec();
    }
    if m == 0 {
        return Vec::new();
    }
    // Standardise: distances use 1/std² per dimension.
    let mut inv_var = [1.0; INPUT_DIM];
    for (d, iv) in inv_var.iter_mut().enumerate() {
        let mean = inputs.iter().map(|x| x[d]).sum::<f64>() / n as f64;
        let var = inputs.iter().map(|x| (x[d] - mean).powi(2)).sum::<f64>() / n as f64;
        if var > 1e-12 {
            *iv = 1.0 / var;
        }
    }
    // k-means++ seeding.
    let mut centres: Vec<GpInput> = Vec::with_capacity(m);
    centres.push(inputs[rng.random_range(0..n)]);
    let mut best_d2: Vec<f64> = inputs
        .iter()
        .map(|x| scaled_sq_dist(&inv_var, x, &centres[0]))
        .collect();
    while centres.len() < m {
        let total: f64 = best_d2.iter().sum();
        let next = if total <= 0.0 {
            // All remaining points coincide with a centre; any point will do.
            rng.random_range(0..n)
        } else {
            let mut target = rng.random::<f64>() * total;
            let mut pick = n - 1;
            for (i, d2) in best_d2.iter().enumerate() {
                target -= d2;
                if target <= 0.0 {
                    pick = i;
                    break;
                }
            }
            pick
        };
        let c = inputs[next];
        for (x, bd) in inputs.iter().zip(best_d2.iter_mut()) {
            *bd = bd.min(scaled_sq_dist(&inv_var, x, &c));
        }
        centres.push(c);
    }
    // Lloyd iterations.
    let mut assign = vec![0usize; n];
    for _ in 0..iterations {
        let mut changed = false;
        for (i, x) in inputs.iter().enumerate() {
            let mut best = (f64::INFINITY, 0);
            for (j, c) in centres.iter().enumerate() {
                let d2 = scaled_sq_dist(&inv_var, x, c);
                if d2 < best.0 {
                    best = (d2, j);
                }
            }
            if assign[i] != best.1 {
                assign[i] = best.1;
                changed = true;
            }
        }
        let mut sums = vec![GpInput::zeros(); m];
        let mut counts = vec![0usize; m];
        for (x, &a) in inputs.iter().zip(&assign) {
            sums[a] += x;
            counts[a] += 1;
        }
        for j in 0..m {
            // An empty cluster keeps its centre.
            if counts[j] > 0 {
                centres[j] = sums[j] / counts[j] as f64;
            }
        }
        if !changed {
            break;
        }
    }
    centres
}

/// `m` training inputs chosen by greedy variance selection (pivoted Cholesky of
/// `K(X, X)` under `hyper`). Returns all inputs if `m ≥ inputs.len()`.
pub fn greedy_variance(inputs: &[GpInput], m: usize, hyper: &Hyperparameters) -> Vec<GpInput> {
    let n = inputs.len();
    if m >= n {
        return inputs.to_vec();
    }
    let mut residual = vec![hyper.signal_variance; n];
    // Rows of the partial Cholesky factor, one per chosen pivot.
    let mut rows: Vec<Vec<f64>> = Vec::with_capacity(m);
    let mut chosen = Vec::with_capacity(m);
    for _ in 0..m {
        let (pivot, &var) = residual
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("n > m ≥ 0, so there is at least one candidate");
        if var <= hyper.jitter() {
            break; // the chosen points already explain every input
        }
        let sqrt_var = var.sqrt();
        let row: Vec<f64> = (0..n)
            .map(|i| {
                let mut k = hyper.k(&inputs[i], &inputs[pivot]);
                for prev in &rows {
                    k -= prev[i] * prev[pivot];
                }
                k / sqrt_var
            })
            .collect();
        for (r, l) in residual.iter_mut().zip(&row) {
            *r -= l * l;
        }
        residual[pivot] = f64::NEG_INFINITY;
        rows.push(row);
        chosen.push(inputs[pivot]);
    }
    chosen
}
