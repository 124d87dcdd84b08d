//! Prediction-quality metrics of any [`Dynamics`] on a measured [`UniformSeries`]: the
//! numbers `cloudpilot learn`, the discrepancy workflow and the experiments report.

use serde::{Deserialize, Serialize};

use super::{Dynamics, State};
use crate::flight::UniformSeries;

/// Settings of the open-loop prediction test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OpenLoopSettings {
    /// Length of each open-loop simulation, seconds (2 s = the MPC horizon H·dt).
    pub horizon_secs: f64,
    /// Spacing of the simulations' start times, seconds.
    pub start_every_secs: f64,
}

impl Default for OpenLoopSettings {
    fn default() -> Self {
        Self {
            horizon_secs: 2.0,
            start_every_secs: 0.5,
        }
    }
}

/// The two headline metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PredictionMetrics {
    /// One-step velocity prediction RMSE, m/s ([`one_step_velocity_rmse`]).
    pub vel_rmse: f64,
    /// Open-loop position prediction RMSE over the horizon, m
    /// ([`open_loop_position_rmse`]).
    pub pos_rmse_2s: f64,
}

/// `sqrt(mean_k ‖v̂(k+1) − v(k+1)‖²)` with `v̂(k+1)` the model's one-step prediction
/// from the measured `x(k)` under `u(k)` (Euclidean norm over the two axes). `None`
/// if the series has fewer than two samples.
pub fn one_step_velocity_rmse(model: &dyn Dynamics, series: &UniformSeries) -> Option<f64> {
    let n = series.len();
    if n < 2 {
        return None;
    }
    let sum: f64 = (0..n - 1)
        .map(|k| {
            let pred = model.step(&series.states()[k], &series.inputs()[k]);
            let e = pred.fixed_rows::<2>(2) - series.states()[k + 1].fixed_rows::<2>(2);
            e.norm_squared()
        })
        .sum();
    Some((sum / (n - 1) as f64).sqrt())
}

/// Open-loop position RMSE: from every `start_every_secs` (measured state), roll the
/// model through the logged inputs for `horizon_secs`, and take
/// `sqrt(mean ‖p̂ − p‖²)` over every predicted step of every window (Euclidean XY norm).
/// `None` if the series is shorter than one horizon.
pub fn open_loop_position_rmse(
    model: &dyn Dynamics,
    series: &UniformSeries,
    settings: &OpenLoopSettings,
) -> Option<f64> {
    let dt = series.dt_secs();
    let horizon = (settings.horizon_secs / dt).round().max(1.0) as usize;
    let stride = (settings.start_every_secs / dt).round().max(1.0) as usize;
    let mut sum = 0.0;
    let mut count = 0usize;
    let mut start = 0;
    while start + horizon < series.len() {
        let mut x: State = series.states()[start];
        for k in start..start + horizon {
            x = model.step(&x, &series.inputs()[k]);
            let e = x.fixed_rows::<2>(0) - series.states()[k + 1].fixed_rows::<2>(0);
            sum += e.norm_squared();
            count += 1;
        }
        start += stride;
    }
    (count > 0).then(|| (sum / count as f64).sqrt())
}

/// Both metrics. `None` if the series is shorter than one open-loop horizon.
pub fn prediction_metrics(
    model: &dyn Dynamics,
    series: &UniformSeries,
    settings: &OpenLoopSettings,
) -> Option<PredictionMetrics> {
    Some(PredictionMetrics {
        vel_rmse: one_step_velocity_rmse(model, series)?,
        pos_rmse_2s: open_loop_position_rmse(model, series, settings)?,
    })
}
