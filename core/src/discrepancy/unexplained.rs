//! What the adopted model leaves unexplained, and what it depends on.
//!
//! The residual series is [`super::find::residual_series`] of the adopted model over the
//! whole flight: the end-of-window velocity error of short non-overlapping open-loop
//! windows, each with the mean time, position, velocity and command over its window. For
//! each residual axis and each variable — time, position, velocity, command, each by its
//! x and y component — the residual is binned into quantile bins of the variable and a
//! one-way ANOVA gives the correlation ratio `η² = SS_between / SS_total` and an F-test.
//! Two corrections make that honest on flight data:
//!
//! - **Autocorrelation**: neighbouring residuals are correlated (a slow model error is),
//!   which makes a plain F-test reject far too often. The F-test uses the effective
//!   sample size `n_eff = n (1 − ρ₁)/(1 + ρ₁)` (ρ₁ the lag-one autocorrelation of the
//!   deviations from the bin means, in time order, clamped to ≥ 0).
//! - **Collinearity**: velocity follows command and, on a mission, position follows
//!   time. The search is stepwise: take the variable with the largest significant η²,
//!   remove its bin means from the residual, and test the others on what is left.
//!
//! A variable is named when its p-value (Bonferroni over the components and axes tried
//! in that step) is below `alpha` and its η² at least `min_eta2`. A permutation test is
//! not used: it assumes exchangeable residuals, which correlated flight residuals are not.
//!
//! What decides "unexplained" is this dependence alone. The noise floor
//! ([`super::noise`]) is reported beside it as `over_noise`, but it counts model error
//! and coloured estimator error as white noise, so it is not trustworthy on real data and
//! decides nothing; neither does the Ljung–Box whiteness test (closed-loop commands and a
//! Kalman filter's error make every real residual "not white").

use serde::{Deserialize, Serialize};

use super::find::ResidualSample;
use crate::stats::{autocorrelation, f_upper_tail, mean};

/// The variables a residual may depend on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variable {
    /// Time in flight (a drifting parameter: wind, battery sag).
    Time,
    /// Position (a field: wind near a wall, ground effect).
    Position,
    /// Measured velocity (drag-like, a speed-dependent gain).
    Velocity,
    /// Command (a command-dependent gain, a limit).
    Command,
}

impl Variable {
    /// All four, in report order.
    pub const ALL: [Variable; 4] = [
        Variable::Time,
        Variable::Position,
        Variable::Velocity,
        Variable::Command,
    ];

    /// Component `c` (0 = x, 1 = y; time has one) of sample `s`.
    pub fn value(self, s: &ResidualSample, c: usize) -> f64 {
        match self {
            Variable::Time => s.t_secs,
            Variable::Position => s.position[c],
            Variable::Velocity => s.velocity[c],
            Variable::Command => s.command[c],
        }
    }

    fn components(self) -> usize {
        if self == Variable::Time { 1 } else { 2 }
    }

    /// The name in the report (`"time"`, `"position"`, `"velocity"`, `"command"`).
    pub fn as_str(self) -> &'static str {
        match self {
            Variable::Time => "time",
            Variable::Position => "position",
            Variable::Velocity => "velocity",
            Variable::Command => "command",
        }
    }
}

/// Settings of the dependence search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DependenceSettings {
    /// Quantile bins per variable (5).
    pub bins: usize,
    /// Significance level after the Bonferroni correction (0.01).
    pub alpha: f64,
    /// Smallest η² worth naming (0.05).
    pub min_eta2: f64,
}

impl Default for DependenceSettings {
    fn default() -> Self {
        Self {
            bins: 5,
            alpha: 0.01,
            min_eta2: 0.05,
        }
    }
}

/// One named dependence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Dependence {
    /// The variable.
    pub variable: Variable,
    /// The residual axis it was strongest on (0 = vx, 1 = vy).
    pub axis: usize,
    /// The variable's component (0 = x, 1 = y; 0 for time).
    pub component: usize,
    /// Correlation ratio on what was left at this step.
    pub eta2: f64,
    /// Bonferroni-corrected p-value.
    pub p_value: f64,
}

/// η² of each variable (best component) for one residual axis, on the full residual.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisDependence {
    /// η² against time.
    pub time: f64,
    /// η² against position (the larger of x and y).
    pub position: f64,
    /// η² against velocity.
    pub velocity: f64,
    /// η² against command.
    pub command: f64,
}

/// Per-axis detail of the dependence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PerAxis {
    /// The vx residual.
    pub vx: AxisDependence,
    /// The vy residual.
    pub vy: AxisDependence,
}

/// The report's `unexplained`: present when the adopted model's residual depends on
/// something.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unexplained {
    /// Held-out gap of the adopted model, m.
    pub gap_m: f64,
    /// `gap_m / noise_floor_m`: descriptive only (see the module docs).
    pub over_noise: f64,
    /// What `over_noise` is relative to, in words.
    pub over_noise_relative_to: String,
    /// The named variables, strongest first.
    pub depends_on: Vec<Variable>,
    /// The stepwise search's named dependences, in order.
    pub dependences: Vec<Dependence>,
    /// η² of every variable per residual axis.
    pub per_axis: PerAxis,
    /// Residual samples the search ran on.
    pub samples: usize,
}

/// The text of [`Unexplained::over_noise_relative_to`].
pub const OVER_NOISE_RELATIVE_TO: &str = "noise_floor: the gap a perfect model would have under white measurement noise estimated from the adopted model's own errors; model error and coloured estimator error count as noise, so on real data it is not trustworthy and decides nothing";

/// Quantile bins of `key` (at most `bins`, at least 3 samples each): the bin of every
/// sample, and the number of bins.
fn quantile_bins(key: &[f64], bins: usize) -> (Vec<usize>, usize) {
    let n = key.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| key[a].total_cmp(&key[b]));
    let bins = bins.min(n / 3).max(1);
    let mut bin_of = vec![0usize; n];
    for (rank, &i) in order.iter().enumerate() {
        bin_of[i] = rank * bins / n.max(1);
    }
    (bin_of, bins)
}

/// η² and the effective-n F-test p-value of `r` binned by `key` into `bins` quantile
/// bins, with the bin of every sample.
pub fn eta2_test(r: &[f64], key: &[f64], bins: usize) -> (f64, f64, Vec<usize>) {
    let n = r.len();
    let (bin_of, bins) = quantile_bins(key, bins);
    if n < 6 || bins < 2 {
        return (0.0, 1.0, bin_of);
    }
    let m = mean(r.iter().copied());
    let mut sums = vec![0.0; bins];
    let mut counts = vec![0usize; bins];
    for i in 0..n {
        sums[bin_of[i]] += r[i];
        counts[bin_of[i]] += 1;
    }
    let ss_total: f64 = r.iter().map(|x| (x - m) * (x - m)).sum();
    let ss_between: f64 = (0..bins)
        .filter(|&b| counts[b] > 0)
        .map(|b| {
            let mb = sums[b] / counts[b] as f64;
            counts[b] as f64 * (mb - m) * (mb - m)
        })
        .sum();
    if ss_total <= 0.0 {
        return (0.0, 1.0, bin_of);
    }
    let eta2 = ss_between / ss_total;
    // The ANOVA's errors (deviations from the bin means), in time order.
    let within: Vec<f64> = (0..n)
        .map(|i| r[i] - sums[bin_of[i]] / counts[bin_of[i]].max(1) as f64)
        .collect();
    let rho = autocorrelation(&within, 1).max(0.0);
    let n_eff = (n as f64 * (1.0 - rho) / (1.0 + rho)).max(bins as f64 + 2.0);
    let d1 = (bins - 1) as f64;
    let d2 = n_eff - bins as f64;
    let f = (eta2 / d1) / ((1.0 - eta2).max(1e-12) / d2);
    (eta2, f_upper_tail(f, d1, d2), bin_of)
}

fn is_constant(key: &[f64]) -> bool {
    let (lo, hi) = key
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &k| {
            (a.min(k), b.max(k))
        });
    hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater)
}

/// η² of `var` (best component) for the residual `r`.
fn eta2_of(series: &[ResidualSample], r: &[f64], var: Variable, bins: usize) -> f64 {
    (0..var.components())
        .filter_map(|c| {
            let key: Vec<f64> = series.iter().map(|s| var.value(s, c)).collect();
            (!is_constant(&key)).then(|| eta2_test(r, &key, bins).0)
        })
        .fold(0.0, f64::max)
}

/// η² of every variable per residual axis, on the full residual.
pub fn per_axis(series: &[ResidualSample], settings: &DependenceSettings) -> PerAxis {
    let axis = |a: usize| {
        let r: Vec<f64> = series.iter().map(|s| s.residual[a]).collect();
        let e = |v| eta2_of(series, &r, v, settings.bins);
        AxisDependence {
            time: e(Variable::Time),
            position: e(Variable::Position),
            velocity: e(Variable::Velocity),
            command: e(Variable::Command),
        }
    };
    PerAxis {
        vx: axis(0),
        vy: axis(1),
    }
}

/// The stepwise dependence search (see the module docs), strongest first.
pub fn depends_on(series: &[ResidualSample], settings: &DependenceSettings) -> Vec<Dependence> {
    let mut resid: [Vec<f64>; 2] = [0, 1].map(|a| series.iter().map(|s| s.residual[a]).collect());
    let mut remaining: Vec<Variable> = Variable::ALL.to_vec();
    let mut out = Vec::new();
    while !remaining.is_empty() {
        let tests: usize = remaining.iter().map(|v| 2 * v.components()).sum();
        let mut best: Option<(Dependence, Vec<usize>)> = None;
        for &variable in &remaining {
            for (axis, r) in resid.iter().enumerate() {
                for component in 0..variable.components() {
                    let key: Vec<f64> = series
                        .iter()
                        .map(|s| variable.value(s, component))
                        .collect();
                    if is_constant(&key) {
                        // A constant variable has no bins (ranks would fall back to time).
                        continue;
                    }
                    let (eta2, p, bins) = eta2_test(r, &key, settings.bins);
                    let p_value = (p * tests as f64).min(1.0);
                    if p_value < settings.alpha
                        && eta2 >= settings.min_eta2
                        && best.as_ref().is_none_or(|b| eta2 > b.0.eta2)
                    {
                        let d = Dependence {
                            variable,
                            axis,
                            component,
                            eta2,
                            p_value,
                        };
                        best = Some((d, bins));
                    }
                }
            }
        }
        let Some((d, bins)) = best else { break };
        // Remove the chosen variable's bin means from the axis it explains.
        let nb = bins.iter().copied().max().unwrap_or(0) + 1;
        let mut sums = vec![0.0; nb];
        let mut counts = vec![0usize; nb];
        for (i, &b) in bins.iter().enumerate() {
            sums[b] += resid[d.axis][i];
            counts[b] += 1;
        }
        for (i, &b) in bins.iter().enumerate() {
            resid[d.axis][i] -= sums[b] / counts[b].max(1) as f64;
        }
        remaining.retain(|v| *v != d.variable);
        out.push(d);
    }
    out
}

/// The report's `unexplained` for the adopted model's residual `series` (whole flight),
/// its held-out gap and the noise floor: `None` when nothing is named.
pub fn unexplained(
    series: &[ResidualSample],
    gap_m: f64,
    noise_floor_m: f64,
    settings: &DependenceSettings,
) -> Option<Unexplained> {
    let dependences = depends_on(series, settings);
    if dependences.is_empty() {
        return None;
    }
    Some(Unexplained {
        gap_m,
        over_noise: if noise_floor_m > 0.0 {
            gap_m / noise_floor_m
        } else {
            f64::INFINITY
        },
        over_noise_relative_to: OVER_NOISE_RELATIVE_TO.to_string(),
        depends_on: dependences.iter().map(|d| d.variable).collect(),
        per_axis: per_axis(series, settings),
        dependences,
        samples: series.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// 400 residual samples every 0.1 s: `f(t, x)` on vx plus AR(`ar`) noise on both
    /// axes; the position sweeps x slowly, velocity and command share a pattern.
    fn series(f: impl Fn(f64, f64) -> f64, ar: f64, seed: u64) -> Vec<ResidualSample> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let z = Normal::new(0.0, 1.0).unwrap();
        let mut e = 0.0;
        (0..400)
            .map(|k| {
                let t = k as f64 * 0.1;
                let px = (t * 0.3).sin() * 2.0;
                e = ar * e + z.sample(&mut rng);
                let v = [(t * 1.3).cos(), (t * 0.7).sin()];
                ResidualSample {
                    t_secs: t,
                    residual: [f(t, px) + e * 0.01, e * 0.01],
                    position: [px, 0.0],
                    velocity: v,
                    command: v,
                    accel: [0.0; 2],
                }
            })
            .collect()
    }

    #[test]
    fn autocorrelated_noise_alone_rarely_names_anything() {
        // The effective-n correction is approximate: allow 2 of 40 (the nominal rate is
        // 1 %; a plain F-test names something on most seeds of this AR(0.8) noise).
        let named = (0..40)
            .filter(|&seed| {
                unexplained(
                    &series(|_, _| 0.0, 0.8, seed),
                    0.1,
                    0.1,
                    &DependenceSettings::default(),
                )
                .is_some()
            })
            .count();
        assert!(named <= 2, "{named} of 40");
    }

    #[test]
    fn a_drift_is_time_and_a_field_is_position() {
        let s = DependenceSettings::default();
        let d = unexplained(&series(|t, _| 0.001 * t, 0.5, 1), 0.2, 0.1, &s).unwrap();
        assert_eq!(d.depends_on.first(), Some(&Variable::Time), "{d:?}");
        assert!((d.over_noise - 2.0).abs() < 1e-12);
        assert!(d.per_axis.vx.time > d.per_axis.vy.time);
        let d = unexplained(&series(|_, p| 0.02 * p, 0.5, 1), 0.2, 0.1, &s).unwrap();
        assert_eq!(d.depends_on.first(), Some(&Variable::Position), "{d:?}");
        let json = serde_json::to_value(&d).unwrap();
        assert_eq!(json["depends_on"][0], "position");
        assert!(json["per_axis"]["vx"]["position"].as_f64().unwrap() > 0.5);
    }
}
