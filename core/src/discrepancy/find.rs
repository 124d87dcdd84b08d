//! Finding where a model and the measurement disagree, and whether the disagreement is
//! more than noise.
//!
//! - **Where, by component**: one-step and multi-step open-loop RMSE per state component.
//! - **Where, by regime**: short-horizon velocity residuals binned by speed, acceleration,
//!   command magnitude, command direction and time in flight.
//! - **More than noise?**: Ljung–Box whiteness of the residual series, the correlation of
//!   the residual with each candidate effect's regressor, the mean residual against its
//!   standard error (a constant bias), and a lag scan (residual against
//!   `u(t − L) − u(t)`, whose peak points at an input delay of `L`).
//!
//! The residual series is the velocity error of short open-loop windows
//! (`residual_horizon_secs` long, non-overlapping) rather than a single step: at 100 Hz one
//! step's model error is far below the noise, and non-overlapping windows keep the
//! series close to independent under the true model.

use serde::{Deserialize, Serialize};

use crate::flight::UniformSeries;
use crate::model::effects::EffectsModel;
use crate::model::{Dynamics, Input};
use crate::physics::{Effect, EffectName};

use crate::model::evaluate::{Gap, open_loop_gap, window_starts};
use crate::stats::{LjungBox, correlation, ljung_box, mean};

/// Settings of the diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FindSettings {
    /// Length of the windows whose end velocity error is the residual series, s (0.1).
    pub residual_horizon_secs: f64,
    /// Number of autocorrelation lags in the Ljung–Box statistic (10).
    pub ljung_box_lags: usize,
    /// Longest lag of the lag scan, s (0.3).
    pub max_lag_secs: f64,
}

impl Default for FindSettings {
    fn default() -> Self {
        Self {
            residual_horizon_secs: 0.1,
            ljung_box_lags: 10,
            max_lag_secs: 0.3,
        }
    }
}

impl FindSettings {
    /// The residual windows' length in samples of `dt_secs` (at least one).
    pub fn residual_window_steps(&self, dt_secs: f64) -> usize {
        ((self.residual_horizon_secs / dt_secs).round() as usize).max(1)
    }
}

/// One sample of the residual series with the regressors measured over its window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResidualSample {
    /// Window start time, s.
    pub t_secs: f64,
    /// End-of-window velocity error `measured − predicted`, m/s, per axis.
    pub residual: [f64; 2],
    /// Mean measured position over the window, m.
    pub position: [f64; 2],
    /// Mean measured velocity over the window, m/s.
    pub velocity: [f64; 2],
    /// Mean command over the window, m/s.
    pub command: [f64; 2],
    /// Measured mean acceleration over the window, m/s².
    pub accel: [f64; 2],
}

/// Correlation of the residual with one candidate regressor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegressorCorrelation {
    /// Regressor name (`"v"`, `"v|v|"`, `"u-v"`, `"u_other_axis"`, `"saturation_excess"`,
    /// `"constant"`).
    pub regressor: String,
    /// The effect this regressor points at.
    pub effect: EffectName,
    /// Pearson correlation per axis (for `"constant"`: mean / standard error, a t-statistic).
    pub value: [f64; 2],
}

/// The regressor that points at one candidate effect: what the residual correlates with
/// when that effect is missing from the model. The one definition of the per-effect
/// regressors, used by the diagnostics ([`find`]) and the figures
/// ([`super::figures`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Regressor {
    /// `u − v`, m/s: a different time constant.
    CommandMinusVelocity,
    /// `v`, m/s: linear drag.
    Velocity,
    /// `v|v|`, m²/s²: quadratic drag.
    VelocityTimesSpeed,
    /// The other axis's command, `−u_y` for x and `u_x` for y, m/s: axis coupling.
    OtherAxisCommand,
    /// `(|u| − q75)⁺ · sign(u)`, m/s: the command's excess over the 75th percentile of
    /// `|u|` over the series, where a saturation would cut.
    SaturationExcess,
    /// The constant 1: a bias (constant wind). A constant has no correlation; the
    /// diagnostics test it by the mean residual over its standard error (a t-statistic).
    Constant,
    /// `u`, m/s: a loop gain (the loop settles at `K·u`, not `u`).
    Command,
    /// `u(t₁) − u(t₀⁻)`, m/s: how much the command changed over the residual's window,
    /// the switch at its start included: what a feedforward fraction moves the velocity by
    /// at once.
    CommandRise,
    /// `u − v` beyond the 75th percentile of `|u − v|`, m/s (signed): where the loop's
    /// acceleration `(u − v)/τ` is largest, what an acceleration limit clips.
    DemandExcess,
    /// `u(t − L) − u(t)` averaged over the residual's window, m/s, `L = lag_steps`
    /// samples: the command change an input delay of `L` hides.
    CommandChange {
        /// The lag, samples.
        lag_steps: usize,
    },
}

impl Regressor {
    /// The regressors whose Pearson correlation with the residual the diagnostics
    /// report, in report order (then [`Regressor::Constant`]'s t-statistic).
    pub const CORRELATED: [Regressor; 8] = [
        Regressor::CommandMinusVelocity,
        Regressor::Velocity,
        Regressor::VelocityTimesSpeed,
        Regressor::OtherAxisCommand,
        Regressor::SaturationExcess,
        Regressor::Command,
        Regressor::CommandRise,
        Regressor::DemandExcess,
    ];

    /// The regressor of a named effect (an input delay's at its own delay, rounded to
    /// samples of `dt_secs`).
    pub fn for_effect(effect: &Effect, dt_secs: f64) -> Self {
        match *effect {
            Effect::TimeConstant { .. } => Self::CommandMinusVelocity,
            Effect::LinearDrag { .. } => Self::Velocity,
            Effect::QuadraticDrag { .. } => Self::VelocityTimesSpeed,
            Effect::ConstantWind { .. } => Self::Constant,
            Effect::InputDelay { delay_secs } => Self::CommandChange {
                lag_steps: (delay_secs / dt_secs).round().max(0.0) as usize,
            },
            Effect::InputSaturation { .. } => Self::SaturationExcess,
            Effect::AxisCoupling { .. } => Self::OtherAxisCommand,
            Effect::LoopGain { .. } => Self::Command,
            Effect::Feedforward { .. } => Self::CommandRise,
            Effect::AccelerationLimit { .. } => Self::DemandExcess,
        }
    }

    /// Its name in [`RegressorCorrelation::regressor`].
    pub fn name(&self) -> &'static str {
        match self {
            Self::CommandMinusVelocity => "u-v",
            Self::Velocity => "v",
            Self::VelocityTimesSpeed => "v|v|",
            Self::OtherAxisCommand => "u_other_axis",
            Self::SaturationExcess => "saturation_excess",
            Self::Constant => "constant",
            Self::Command => "u",
            Self::CommandRise => "command_rise",
            Self::DemandExcess => "demand_excess",
            Self::CommandChange { .. } => "command_change",
        }
    }

    /// The effect it points at.
    pub fn effect(&self) -> EffectName {
        match self {
            Self::CommandMinusVelocity => EffectName::TimeConstant,
            Self::Velocity => EffectName::LinearDrag,
            Self::VelocityTimesSpeed => EffectName::QuadraticDrag,
            Self::OtherAxisCommand => EffectName::AxisCoupling,
            Self::SaturationExcess => EffectName::InputSaturation,
            Self::Constant => EffectName::ConstantWind,
            Self::Command => EffectName::LoopGain,
            Self::CommandRise => EffectName::Feedforward,
            Self::DemandExcess => EffectName::AccelerationLimit,
            Self::CommandChange { .. } => EffectName::InputDelay,
        }
    }

    /// What it is, with its unit (an axis label).
    pub fn label(&self) -> &'static str {
        match self {
            Self::CommandMinusVelocity => "u - v (m/s)",
            Self::Velocity => "v (m/s)",
            Self::VelocityTimesSpeed => "v|v| (m2/s2)",
            Self::OtherAxisCommand => "other axis command (-u_y for x, u_x for y) (m/s)",
            Self::SaturationExcess => "command beyond the 75th percentile of |u| (m/s)",
            Self::Constant => "constant (a bias)",
            Self::Command => "u (m/s)",
            Self::CommandRise => "command change over the window (m/s)",
            Self::DemandExcess => "u - v beyond the 75th percentile of |u - v| (m/s)",
            Self::CommandChange { .. } => "u(t - d) - u(t) (m/s)",
        }
    }

    /// Its value for residual sample `s` on `axis` (0 = x, 1 = y).
    pub fn value(&self, s: &ResidualSample, axis: usize, ctx: &RegressorContext<'_>) -> f64 {
        let (u, v) = (s.command[axis], s.velocity[axis]);
        match *self {
            Self::CommandMinusVelocity => u - v,
            Self::Velocity => v,
            Self::VelocityTimesSpeed => v * v.abs(),
            Self::OtherAxisCommand => {
                if axis == 0 {
                    -s.command[1]
                } else {
                    s.command[0]
                }
            }
            Self::SaturationExcess => {
                (u.abs() - ctx.saturation_threshold_mps).max(0.0) * u.signum()
            }
            Self::Constant => 1.0,
            Self::Command => u,
            Self::DemandExcess => {
                let d = u - v;
                (d.abs() - ctx.demand_threshold_mps).max(0.0) * d.signum()
            }
            Self::CommandRise => {
                let inputs = ctx.inputs;
                let k0 = ((s.t_secs / ctx.dt_secs).round() as usize).min(inputs.len());
                let k1 = (k0 + ctx.window_steps).min(inputs.len());
                let before = if k0 == 0 { 0.0 } else { inputs[k0 - 1][axis] };
                let last = if k1 == 0 { 0.0 } else { inputs[k1 - 1][axis] };
                last - before
            }
            Self::CommandChange { lag_steps } => {
                let inputs = ctx.inputs;
                let k0 = ((s.t_secs / ctx.dt_secs).round() as usize).min(inputs.len());
                let k1 = (k0 + ctx.window_steps).min(inputs.len());
                mean((k0..k1).map(|k| inputs[k.saturating_sub(lag_steps)][axis] - inputs[k][axis]))
            }
        }
    }
}

/// What some regressors need besides the sample: the logged commands and the
/// window length (the command change) and the 75th percentile of `|u|` (the
/// saturation excess).
#[derive(Debug, Clone, Copy)]
pub struct RegressorContext<'a> {
    inputs: &'a [Input],
    dt_secs: f64,
    window_steps: usize,
    saturation_threshold_mps: f64,
    demand_threshold_mps: f64,
}

impl<'a> RegressorContext<'a> {
    /// For `series`, a residual series of `flight` with windows of `window_steps`
    /// samples ([`residual_series`]).
    pub fn new(flight: &'a UniformSeries, series: &[ResidualSample], window_steps: usize) -> Self {
        let mut mags: Vec<f64> = series
            .iter()
            .flat_map(|s| [s.command[0].abs(), s.command[1].abs()])
            .collect();
        mags.sort_by(f64::total_cmp);
        let mut demands: Vec<f64> = series
            .iter()
            .flat_map(|s| (0..2).map(|a| (s.command[a] - s.velocity[a]).abs()))
            .collect();
        demands.sort_by(f64::total_cmp);
        let upper_quartile = |v: &[f64]| v.get(v.len() * 3 / 4).copied().unwrap_or(0.0);
        Self {
            inputs: flight.inputs(),
            dt_secs: flight.dt_secs(),
            window_steps,
            saturation_threshold_mps: upper_quartile(&mags),
            demand_threshold_mps: upper_quartile(&demands),
        }
    }

    /// The window length of the residual series, samples.
    pub fn window_steps(&self) -> usize {
        self.window_steps
    }
}

/// Residual statistics of one regime bin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegimeBin {
    /// Which regime (`"speed"`, `"accel"`, `"command"`, `"direction"`, `"time"`).
    pub regime: String,
    /// The bin, e.g. `"0.30–0.45 m/s"`.
    pub bin: String,
    /// Samples in the bin.
    pub count: usize,
    /// Residual RMS per axis in the bin, m/s.
    pub rms: [f64; 2],
}

/// The lag scan's peak.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LagPeak {
    /// The lag with the largest |correlation|, s.
    pub lag_secs: f64,
    /// That correlation (mean over the axes).
    pub correlation: f64,
}

/// Everything the diagnostics found about one model on one flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Findings {
    /// One-step RMSE per state component `[x, y, vx, vy]`, m and m/s.
    pub one_step_rmse: [f64; 4],
    /// Open-loop gap over the diagnostic horizon.
    pub open_loop: Gap,
    /// Residual RMS per axis, m/s.
    pub residual_rms: [f64; 2],
    /// Whiteness per axis.
    pub ljung_box: [LjungBox; 2],
    /// Correlations with the candidate regressors.
    pub correlations: Vec<RegressorCorrelation>,
    /// Residual RMS by regime.
    pub regimes: Vec<RegimeBin>,
    /// Lag scan peak.
    pub lag: LagPeak,
    /// The residual series itself (for plots).
    #[serde(skip)]
    pub series: Vec<ResidualSample>,
}

/// The residual series of `model`: windows of `h` steps, non-overlapping, inside `range`.
pub fn residual_series(
    model: &EffectsModel,
    flight: &UniformSeries,
    range: std::ops::Range<usize>,
    h: usize,
) -> Vec<ResidualSample> {
    let dt = flight.dt_secs();
    let states = flight.states();
    let inputs = flight.inputs();
    window_starts(range, h, h)
        .into_iter()
        .filter_map(|k0| {
            let sim = model.simulate_logged(&states[k0], inputs, k0, h);
            let end = sim.last()?;
            let meas = states[k0 + h];
            let avg = |f: &dyn Fn(usize) -> f64| mean((k0..k0 + h).map(f));
            Some(ResidualSample {
                t_secs: k0 as f64 * dt,
                residual: [meas[2] - end[2], meas[3] - end[3]],
                position: [avg(&|k| states[k][0]), avg(&|k| states[k][1])],
                velocity: [avg(&|k| states[k][2]), avg(&|k| states[k][3])],
                command: [avg(&|k| inputs[k][0]), avg(&|k| inputs[k][1])],
                accel: [
                    (meas[2] - states[k0][2]) / (h as f64 * dt),
                    (meas[3] - states[k0][3]) / (h as f64 * dt),
                ],
            })
        })
        .collect()
}

fn bin_label(edges: &[f64], i: usize, unit: &str) -> String {
    if i + 1 < edges.len() {
        format!("{:.2}-{:.2} {unit}", edges[i], edges[i + 1])
    } else {
        format!(">{:.2} {unit}", edges[i])
    }
}

fn binned(
    regime: &str,
    series: &[ResidualSample],
    key: impl Fn(&ResidualSample) -> f64,
    edges: &[f64],
    unit: &str,
) -> Vec<RegimeBin> {
    (0..edges.len())
        .map(|i| {
            let inside: Vec<&ResidualSample> = series
                .iter()
                .filter(|s| {
                    let v = key(s);
                    v >= edges[i] && (i + 1 == edges.len() || v < edges[i + 1])
                })
                .collect();
            let rms = |axis: usize| mean(inside.iter().map(|s| s.residual[axis].powi(2))).sqrt();
            RegimeBin {
                regime: regime.to_string(),
                bin: bin_label(edges, i, unit),
                count: inside.len(),
                rms: [rms(0), rms(1)],
            }
        })
        .collect()
}

/// Runs all diagnostics of `model` on samples `range` of `flight`; the open-loop gap uses
/// windows of `gap_horizon` steps every `gap_stride` steps.
pub fn find(
    model: &EffectsModel,
    flight: &UniformSeries,
    range: std::ops::Range<usize>,
    gap_horizon: usize,
    gap_stride: usize,
    settings: &FindSettings,
) -> Findings {
    let dt = flight.dt_secs();
    let states = flight.states();
    let one_step = open_loop_gap(model, flight, &window_starts(range.clone(), 1, 1), 1);
    let open_loop = open_loop_gap(
        model,
        flight,
        &window_starts(range.clone(), gap_horizon, gap_stride),
        gap_horizon,
    );
    let h = settings.residual_window_steps(dt);
    let series = residual_series(model, flight, range.clone(), h);
    let res = |axis: usize| -> Vec<f64> { series.iter().map(|s| s.residual[axis]).collect() };
    let r = [res(0), res(1)];
    let residual_rms = [
        mean(r[0].iter().map(|x| x * x)).sqrt(),
        mean(r[1].iter().map(|x| x * x)).sqrt(),
    ];
    let ljung = [
        ljung_box(&r[0], settings.ljung_box_lags),
        ljung_box(&r[1], settings.ljung_box_lags),
    ];

    // Candidate regressors per axis.
    let ctx = RegressorContext::new(flight, &series, h);
    let mut correlations: Vec<RegressorCorrelation> = Regressor::CORRELATED
        .iter()
        .map(|reg| {
            let value = [0, 1].map(|a| {
                let x: Vec<f64> = series.iter().map(|s| reg.value(s, a, &ctx)).collect();
                correlation(&r[a], &x)
            });
            RegressorCorrelation {
                regressor: reg.name().to_string(),
                effect: reg.effect(),
                value,
            }
        })
        .collect();
    let t_stat = [0, 1].map(|a| {
        let n = r[a].len().max(2) as f64;
        let m = mean(r[a].iter().copied());
        let sd = (r[a].iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        if sd > 0.0 { m / (sd / n.sqrt()) } else { 0.0 }
    });
    correlations.push(RegressorCorrelation {
        regressor: Regressor::Constant.name().to_string(),
        effect: Regressor::Constant.effect(),
        value: t_stat,
    });

    // Lag scan: residual against the command change over the last L steps, window-averaged.
    let max_lag = ((settings.max_lag_secs / dt).round() as usize).max(1);
    let mut lag = LagPeak {
        lag_secs: 0.0,
        correlation: 0.0,
    };
    for l in 1..=max_lag {
        let reg = Regressor::CommandChange { lag_steps: l };
        let c = mean([0, 1].into_iter().map(|a| {
            let x: Vec<f64> = series.iter().map(|s| reg.value(s, a, &ctx)).collect();
            correlation(&r[a], &x)
        }));
        if c.abs() > lag.correlation.abs() {
            lag = LagPeak {
                lag_secs: l as f64 * dt,
                correlation: c,
            };
        }
    }

    let mut regimes = Vec::new();
    let speed = |s: &ResidualSample| s.velocity[0].hypot(s.velocity[1]);
    regimes.extend(binned(
        "speed",
        &series,
        speed,
        &[0.0, 0.15, 0.3, 0.45, 0.6],
        "m/s",
    ));
    let accel = |s: &ResidualSample| s.accel[0].hypot(s.accel[1]);
    regimes.extend(binned(
        "accel",
        &series,
        accel,
        &[0.0, 0.25, 0.5, 1.0, 2.0],
        "m/s2",
    ));
    let cmd = |s: &ResidualSample| s.command[0].hypot(s.command[1]);
    regimes.extend(binned(
        "command",
        &series,
        cmd,
        &[0.0, 0.15, 0.3, 0.45, 0.6],
        "m/s",
    ));
    let dir = |s: &ResidualSample| s.command[1].atan2(s.command[0]).to_degrees();
    let dir_edges: Vec<f64> = (0..8).map(|i| -180.0 + 45.0 * i as f64).collect();
    regimes.extend(binned("direction", &series, dir, &dir_edges, "deg"));
    let t_end = states.len() as f64 * dt;
    let t_edges: Vec<f64> = (0..4).map(|i| t_end * i as f64 / 4.0).collect();
    regimes.extend(binned("time", &series, |s| s.t_secs, &t_edges, "s"));

    Findings {
        one_step_rmse: [one_step.x_m, one_step.y_m, one_step.vx_mps, one_step.vy_mps],
        open_loop,
        residual_rms,
        ljung_box: ljung,
        correlations,
        regimes,
        lag,
        series,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regressors_follow_their_definitions() {
        // Commands u_x = k (sample index), u_y = −2k; velocities 0.
        let n = 60;
        let states = vec![crate::model::State::zeros(); n];
        let inputs: Vec<Input> = (0..n)
            .map(|k| Input::new(k as f64, -2.0 * k as f64))
            .collect();
        let flight = UniformSeries::new(0.01, states, inputs).unwrap();
        let sample = |k0: usize, command: [f64; 2]| ResidualSample {
            t_secs: k0 as f64 * 0.01,
            residual: [0.0; 2],
            position: [0.0; 2],
            velocity: [0.5, -0.25],
            command,
            accel: [0.0; 2],
        };
        // |u| over the series: 1, 2, 3, 4, 5, 6, 7, 8 → the 75th percentile is 7.
        let series: Vec<ResidualSample> = (0..4)
            .map(|i| sample(10 * i, [i as f64 + 1.0, -(i as f64) - 5.0]))
            .collect();
        let ctx = RegressorContext::new(&flight, &series, 10);
        let s = series[3]; // command [4, −8]
        assert_eq!(Regressor::SaturationExcess.value(&s, 0, &ctx), 0.0);
        assert_eq!(Regressor::SaturationExcess.value(&s, 1, &ctx), -1.0);
        assert_eq!(Regressor::CommandMinusVelocity.value(&s, 0, &ctx), 3.5);
        assert_eq!(Regressor::VelocityTimesSpeed.value(&s, 1, &ctx), -0.0625);
        assert_eq!(Regressor::OtherAxisCommand.value(&s, 0, &ctx), 8.0);
        assert_eq!(Regressor::OtherAxisCommand.value(&s, 1, &ctx), 4.0);
        // Window 30..40, lag 3: u_x(k − 3) − u_x(k) = −3, u_y: +6.
        let lag = Regressor::CommandChange { lag_steps: 3 };
        assert!((lag.value(&s, 0, &ctx) + 3.0).abs() < 1e-12);
        assert!((lag.value(&s, 1, &ctx) - 6.0).abs() < 1e-12);
        // Window 30..40: u(39) − u(29) = 10 on x, −20 on y; the first window starts
        // from the zero command before the log.
        assert_eq!(Regressor::Command.value(&s, 1, &ctx), -8.0);
        assert_eq!(Regressor::CommandRise.value(&s, 0, &ctx), 10.0);
        assert_eq!(Regressor::CommandRise.value(&s, 1, &ctx), -20.0);
        assert_eq!(Regressor::CommandRise.value(&series[0], 0, &ctx), 9.0);
        // An input delay's regressor is the command change at its delay.
        let delay = Effect::InputDelay { delay_secs: 0.031 };
        assert_eq!(Regressor::for_effect(&delay, 0.01), lag);
        assert_eq!(lag.effect(), EffectName::InputDelay);
        for r in Regressor::CORRELATED {
            assert_eq!(
                Regressor::for_effect(&Effect::neutral(r.effect(), &Default::default()), 0.01),
                r
            );
        }
    }
}
