//! A parameter that drifts during the flight: the constant wind (a bias acceleration)
//! refitted block by block, and a test of its trend.
//!
//! The flight is cut into [`DriftSettings::blocks`] contiguous blocks; in each, the wind
//! alone is fitted (output error over the fit windows inside the block) on top of the
//! starting model and every other adopted effect, held fixed. The block estimates are
//! regressed on the blocks' mid times per axis; the slope's two-sided t-test with
//! `blocks − 2` degrees of freedom decides, at `alpha` per axis. A windowed refit is
//! about ten times more sensitive to a slow drift than the `time` dependence of
//! [`super::unexplained`], which stays the model-free cross-check.
//!
//! Not identifiable when the velocity loop is faster than two samples (a time constant
//! near 0, as on an autopilot with setpoint feedforward): the wind then moves the
//! velocity by `τ·w`, which the data cannot separate from noise; no drift is reported.

use serde::{Deserialize, Serialize};

use crate::model::evaluate::window_starts;
use crate::physics::{Effect, EffectName};
use crate::stats::student_t_upper_tail;

use super::fit::{FitProblem, FitSettings, fit};

/// Settings of the drift test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriftSettings {
    /// Blocks the flight is cut into (6).
    pub blocks: usize,
    /// Two-sided significance level per axis (0.01).
    pub alpha: f64,
}

impl Default for DriftSettings {
    fn default() -> Self {
        Self {
            blocks: 6,
            alpha: 0.01,
        }
    }
}

/// A drift found: the wind's rate of change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Drift {
    /// The drifting effect (`constant_wind`).
    pub name: EffectName,
    /// Slope of the block estimates per axis, m/s³.
    pub rate_mps3: [f64; 2],
    /// Two-sided p-value of each slope.
    pub p_value: [f64; 2],
    /// Mid time of each block, s.
    pub block_mid_secs: Vec<f64>,
    /// The wind fitted in each block, m/s².
    pub block_mps2: Vec<[f64; 2]>,
}

/// Slope of `y` on `x` and its two-sided t-test p-value (1 when it cannot run).
fn slope_test(x: &[f64], y: &[f64]) -> (f64, f64) {
    let m = x.len();
    if m < 3 {
        return (0.0, 1.0);
    }
    let mx = x.iter().sum::<f64>() / m as f64;
    let my = y.iter().sum::<f64>() / m as f64;
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    if sxx <= 0.0 {
        return (0.0, 1.0);
    }
    let slope = sxy / sxx;
    let sse: f64 = x
        .iter()
        .zip(y)
        .map(|(a, b)| {
            let r = b - my - slope * (a - mx);
            r * r
        })
        .sum();
    let se = (sse / (m - 2) as f64 / sxx).sqrt();
    if se <= 0.0 {
        return (slope, if slope == 0.0 { 1.0 } else { 0.0 });
    }
    let t = slope / se;
    (
        slope,
        (2.0 * student_t_upper_tail(t.abs(), (m - 2) as f64)).min(1.0),
    )
}

/// The drift test on `problem`'s flight, the other adopted effects `adopted` held fixed
/// (an adopted wind is the starting value of each block's fit). `None` when no axis
/// drifts significantly or the wind is not identifiable.
pub fn wind_drift(
    problem: &FitProblem<'_>,
    adopted: &[Effect],
    fit_settings: &FitSettings,
    settings: &DriftSettings,
) -> Option<Drift> {
    let flight = problem.flight;
    let dt = flight.dt_secs();
    let mut base = problem.base;
    let mut wind = Effect::neutral(EffectName::ConstantWind, &problem.nominal);
    for e in adopted {
        if e.name() == EffectName::ConstantWind {
            wind = *e;
        } else {
            base = base.with(*e);
        }
    }
    let tau = base.time_constants(&problem.nominal);
    if tau.tau_x_secs.min(tau.tau_y_secs) < 2.0 * dt {
        return None;
    }
    let n = flight.len();
    let blocks = settings.blocks.max(3);
    let mut mids = Vec::new();
    let mut values = Vec::new();
    for b in 0..blocks {
        let (lo, hi) = (b * n / blocks, (b + 1) * n / blocks);
        let starts = window_starts(lo..hi, problem.horizon, problem.horizon);
        if starts.len() < 2 {
            continue;
        }
        let block = FitProblem {
            base,
            starts,
            ..problem.clone()
        };
        let fitted = fit(&block, &[wind], fit_settings);
        let p = fitted
            .effects
            .first()
            .map_or(vec![0.0, 0.0], Effect::params);
        mids.push(0.5 * (lo + hi) as f64 * dt);
        values.push([p[0], p[1]]);
    }
    let axis = |a: usize| {
        let y: Vec<f64> = values.iter().map(|v| v[a]).collect();
        slope_test(&mids, &y)
    };
    let (sx, px) = axis(0);
    let (sy, py) = axis(1);
    (px < settings.alpha || py < settings.alpha).then_some(Drift {
        name: EffectName::ConstantWind,
        rate_mps3: [sx, sy],
        p_value: [px, py],
        block_mid_secs: mids,
        block_mps2: values,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_slope_test_finds_a_trend_and_not_noise() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let (s, p) = slope_test(&x, &[0.11, 0.19, 0.32, 0.38, 0.52, 0.61]);
        assert!((s - 0.1).abs() < 0.01 && p < 1e-3, "{s} {p}");
        let (_, p) = slope_test(&x, &[0.1, -0.1, 0.05, -0.05, 0.1, -0.1]);
        assert!(p > 0.3, "{p}");
    }
}
