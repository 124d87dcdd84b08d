//! Prediction-quality metrics of any [`Dynamics`] on a measured [`UniformSeries`]: the
//! numbers `cloudpilot learn`, the discrepancy workflow and the experiments report.
//!
//! Every metric is built on one open-loop simulation, [`open_loop_gap`]: windows that
//! start from a measured state and are driven by the logged inputs through
//! [`Dynamics::simulate_logged`], so a model with an input delay reads its delayed
//! commands from the log.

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

/// Multi-step open-loop error of a model on part of a flight.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gap {
    /// RMS of the Euclidean position error over all windows and steps, m.
    pub total_m: f64,
    /// RMS of the x position error, m.
    pub x_m: f64,
    /// RMS of the y position error, m.
    pub y_m: f64,
    /// RMS of the vx error, m/s.
    pub vx_mps: f64,
    /// RMS of the vy error, m/s.
    pub vy_mps: f64,
    /// Number of windows averaged.
    pub windows: usize,
}

/// Start indices of open-loop windows of `horizon` steps every `stride` steps inside
/// samples `range` (each window's end stays inside the range).
pub fn window_starts(range: std::ops::Range<usize>, horizon: usize, stride: usize) -> Vec<usize> {
    let stride = stride.max(1);
    let mut out = Vec::new();
    let mut k = range.start;
    while k + horizon < range.end {
        out.push(k);
        k += stride;
    }
    out
}

/// Open-loop windows of `horizon` steps from each start in `starts`, each begun at the
/// measured state and driven by the logged inputs: `visit` gets the error
/// `predicted − measured` of every predicted step of every window, in order.
pub fn for_each_open_loop_error(
    model: &dyn Dynamics,
    series: &UniformSeries,
    starts: &[usize],
    horizon: usize,
    mut visit: impl FnMut(&State),
) {
    let states = series.states();
    for &k0 in starts {
        let sim = model.simulate_logged(&states[k0], series.inputs(), k0, horizon);
        for (j, s) in sim.iter().enumerate() {
            visit(&(s - states[k0 + 1 + j]));
        }
    }
}

/// One open-loop window: begun at the measured state of sample `start`, driven by the
/// logged commands.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenLoopWindow {
    /// The sample it starts from.
    pub start: usize,
    /// The predicted states at samples `start + 1 ..= start + horizon`.
    pub predicted: Vec<State>,
}

/// The open-loop windows of `model` on `series`, `horizon` steps from each start in
/// `starts`: the simulations [`open_loop_gap`] scores, kept for showing them.
pub fn open_loop_windows(
    model: &dyn Dynamics,
    series: &UniformSeries,
    starts: &[usize],
    horizon: usize,
) -> Vec<OpenLoopWindow> {
    let states = series.states();
    starts
        .iter()
        .map(|&start| OpenLoopWindow {
            start,
            predicted: model.simulate_logged(&states[start], series.inputs(), start, horizon),
        })
        .collect()
}

/// The open-loop gap of `model` on `series` over the windows of
/// [`for_each_open_loop_error`].
pub fn open_loop_gap(
    model: &dyn Dynamics,
    series: &UniformSeries,
    starts: &[usize],
    horizon: usize,
) -> Gap {
    let mut sums = [0.0; 4];
    let mut n = 0usize;
    for_each_open_loop_error(model, series, starts, horizon, |e| {
        for (i, sum) in sums.iter_mut().enumerate() {
            *sum += e[i] * e[i];
        }
        n += 1;
    });
    let n_f = n.max(1) as f64;
    Gap {
        total_m: ((sums[0] + sums[1]) / n_f).sqrt(),
        x_m: (sums[0] / n_f).sqrt(),
        y_m: (sums[1] / n_f).sqrt(),
        vx_mps: (sums[2] / n_f).sqrt(),
        vy_mps: (sums[3] / n_f).sqrt(),
        windows: starts.len(),
    }
}

/// Per-window losses of `model` on the windows of [`for_each_open_loop_error`]: each
/// window's mean squared position error (XY), m². Their mean over windows of one horizon
/// is the square of [`Gap::total_m`]; paired between two models they are what an
/// adoption test compares.
pub fn window_losses(
    model: &dyn Dynamics,
    series: &UniformSeries,
    starts: &[usize],
    horizon: usize,
) -> Vec<f64> {
    let states = series.states();
    starts
        .iter()
        .map(|&k0| {
            let sim = model.simulate_logged(&states[k0], series.inputs(), k0, horizon);
            let sum: f64 = sim
                .iter()
                .enumerate()
                .map(|(j, s)| {
                    let e = s - states[k0 + 1 + j];
                    e[0] * e[0] + e[1] * e[1]
                })
                .sum();
            sum / sim.len().max(1) as f64
        })
        .collect()
}

/// `sqrt(mean_k ‖v̂(k+1) − v(k+1)‖²)` with `v̂(k+1)` the model's one-step prediction
/// from the measured `x(k)` (Euclidean norm over the two axes): the one-step
/// [`open_loop_gap`]. `None` if the series has fewer than two samples.
pub fn one_step_velocity_rmse(model: &dyn Dynamics, series: &UniformSeries) -> Option<f64> {
    let starts = window_starts(0..series.len(), 1, 1);
    if starts.is_empty() {
        return None;
    }
    let gap = open_loop_gap(model, series, &starts, 1);
    Some(gap.vx_mps.hypot(gap.vy_mps))
}

/// Open-loop position RMSE: from every `start_every_secs` (measured state), roll the
/// model through the logged inputs for `horizon_secs`, and take
/// `sqrt(mean ‖p̂ − p‖²)` over every predicted step of every window (Euclidean XY norm):
/// [`Gap::total_m`]. `None` if the series is shorter than one horizon.
pub fn open_loop_position_rmse(
    model: &dyn Dynamics,
    series: &UniformSeries,
    settings: &OpenLoopSettings,
) -> Option<f64> {
    let dt = series.dt_secs();
    let horizon = (settings.horizon_secs / dt).round().max(1.0) as usize;
    let stride = (settings.start_every_secs / dt).round().max(1.0) as usize;
    let starts = window_starts(0..series.len(), horizon, stride);
    (!starts.is_empty()).then(|| open_loop_gap(model, series, &starts, horizon).total_m)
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
