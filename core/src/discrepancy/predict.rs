//! Simulating a model against the measurement: open-loop windows that start from a
//! measured state and are driven by the logged commands, and the gap metric built on
//! them (multi-step open-loop position RMSE).
//!
//! The gap metric is written here rather than taken from `model::evaluate` because that
//! module did not exist when this was written; it needs the input-delay aware
//! [`EffectsModel::simulate_logged`] in any case.

use serde::{Deserialize, Serialize};

use crate::model::State;
use crate::model::effects::EffectsModel;

use super::data::MeasuredFlight;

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

/// Multi-step open-loop position error of a model on part of a flight.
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

/// The gap of `model` on `flight`: windows of `horizon` steps from each start in
/// `starts`, each begun at the measured state and driven by the logged commands.
pub fn open_loop_gap(
    model: &EffectsModel,
    flight: &MeasuredFlight,
    starts: &[usize],
    horizon: usize,
) -> Gap {
    let states = flight.states();
    let mut sums = [0.0; 4];
    let mut n = 0usize;
    for &k0 in starts {
        let sim = model.simulate_logged(&states[k0], flight.inputs(), k0, horizon);
        for (j, s) in sim.iter().enumerate() {
            let e = s - states[k0 + 1 + j];
            for (i, sum) in sums.iter_mut().enumerate() {
                *sum += e[i] * e[i];
            }
            n += 1;
        }
    }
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

/// Velocity errors of `model` over open-loop windows, flattened as
/// `[e_vx, e_vy]` per step per window: the residual vector the fits minimise.
pub fn velocity_residuals(
    model: &EffectsModel,
    flight: &MeasuredFlight,
    starts: &[usize],
    horizon: usize,
    out: &mut Vec<f64>,
) {
    out.clear();
    let states = flight.states();
    for &k0 in starts {
        let sim = model.simulate_logged(&states[k0], flight.inputs(), k0, horizon);
        for (j, s) in sim.iter().enumerate() {
            let m = &states[k0 + 1 + j];
            out.push(s[2] - m[2]);
            out.push(s[3] - m[3]);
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

/// The open-loop windows of `model` on `flight`, `horizon` steps from each start in
/// `starts`: the simulations [`open_loop_gap`] scores, for showing them.
pub fn open_loop_windows(
    model: &EffectsModel,
    flight: &MeasuredFlight,
    starts: &[usize],
    horizon: usize,
) -> Vec<OpenLoopWindow> {
    let states = flight.states();
    starts
        .iter()
        .map(|&start| OpenLoopWindow {
            start,
            predicted: model.simulate_logged(&states[start], flight.inputs(), start, horizon),
        })
        .collect()
}
