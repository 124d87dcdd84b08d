//! How much of a remaining gap is measurement noise.
//!
//! Even the true model has an open-loop gap: each window starts from a *measured* state,
//! so the start's velocity error `δv` grows into a position error
//! `τ(1 − e^{−t/τ})·δv`, and the start and end positions are measured with error too.
//! With white measurement noise of standard deviations `σ_p`, `σ_v` per axis the floor of
//! the position gap at horizon `t` is, per axis,
//!
//! ```text
//! E[e_p(t)²] = 2σ_p² + τ²(1 − e^{−t/τ})²·σ_v²
//! ```
//!
//! `σ_v` is estimated from the velocity error at the **end** of the gap windows of the
//! fitted model: there `e_v(T) = n_v(T) − e^{−T/τ} n_v(0)`, variance
//! `(1 + e^{−2T/τ}) σ_v²` if the model is right. `σ_p` comes from one-step position
//! residuals (`n_p(k+1) − n_p(k) − τ(1−a) n_v(k)`, `a = e^{−dt/τ}`). This sees the
//! slowly varying part of a Kalman filter's velocity error, which one-step residuals miss
//! (a filter's error is coloured). It assumes the fitted model is right: model error left
//! in the data is counted as noise, so read the floor together with the residual
//! whiteness and regressor correlations of the new model.

use serde::{Deserialize, Serialize};

use crate::flight::UniformSeries;
use crate::model::Dynamics;
use crate::model::effects::EffectsModel;
use crate::model::nominal::NominalParams;

/// Estimated measurement noise and the resulting floor of the gap metric.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseFloor {
    /// Estimated position noise per axis, m.
    pub sigma_position_m: f64,
    /// Estimated velocity noise per axis, m/s.
    pub sigma_velocity_mps: f64,
    /// The gap (total position RMSE over the horizon) the true model would have, m.
    pub floor_m: f64,
}

/// Estimates the noise from one-step residuals of `model` over samples `range`, and the
/// floor of the gap metric with windows of `horizon` steps.
pub fn estimate(
    model: &EffectsModel,
    tau: &NominalParams,
    flight: &UniformSeries,
    range: std::ops::Range<usize>,
    horizon: usize,
) -> NoiseFloor {
    let dt = flight.dt_secs();
    let states = flight.states();
    let tau_mean = 0.5 * (tau.tau_x_secs + tau.tau_y_secs);
    let a = (-dt / tau_mean).exp();
    let g = tau_mean * (1.0 - a);
    let horizon = horizon.max(1);
    let t_end = horizon as f64 * dt;
    let (mut sp, mut np) = (0.0, 0usize);
    let (mut sv, mut nv) = (0.0, 0usize);
    for k in crate::model::evaluate::window_starts(range, horizon, (horizon / 10).max(1)) {
        let pred = model.simulate_logged(&states[k], flight.inputs(), k, horizon);
        if let Some(p) = pred.first() {
            let e = p - states[k + 1];
            sp += e[0] * e[0] + e[1] * e[1];
            np += 2;
        }
        if let Some(p) = pred.last() {
            let e = p - states[k + horizon];
            sv += e[2] * e[2] + e[3] * e[3];
            nv += 2;
        }
    }
    let var_v = sv / nv.max(1) as f64 / (1.0 + (-2.0 * t_end / tau_mean).exp());
    let var_p = ((sp / np.max(1) as f64 - g * g * var_v) / 2.0).max(0.0);
    let mut floor_sq = 0.0;
    for j in 1..=horizon {
        let t = j as f64 * dt;
        let grow = tau_mean * (1.0 - (-t / tau_mean).exp());
        floor_sq += 2.0 * var_p + grow * grow * var_v;
    }
    // Two axes.
    floor_sq = 2.0 * floor_sq / horizon as f64;
    NoiseFloor {
        sigma_position_m: var_p.sqrt(),
        sigma_velocity_mps: var_v.sqrt(),
        floor_m: floor_sq.sqrt(),
    }
}
