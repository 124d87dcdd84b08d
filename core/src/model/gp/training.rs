//! Training data for the residual GP and the end-to-end fit.
//!
//! 1. [`resample`] a flight time series (any sample rate) onto the model's step:
//!    states are linearly interpolated, the input is held (zero-order hold: the command
//!    in force at each grid time), matching the model's ZOH assumption.
//! 2. [`TrainingData::from_series`] forms `x̃(k) = [v(k); u(k)]` and the residual
//!    targets `z(k) = x(k+1) − f_n(x(k), u(k))` (3.5) against any base [`Dynamics`].
//! 3. [`TrainingWindow`] keeps the most recent `capacity` pairs for online learning.
//! 4. [`fit_residual_gp`] chooses inducing inputs, maximises the evidence per output
//!    and conditions the four sparse GPs.

use std::collections::VecDeque;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::hyperopt::{
    HyperoptOutcome, HyperoptSettings, initial_hyperparameters, optimise_hyperparameters,
};
use super::inducing::{InducingSelection, greedy_variance, kmeans};
use super::residual::{ResidualGp, gp_input};
use super::sparse::{SparseGp, check_data};
use super::{GpError, GpInput, SparseMethod};
use crate::model::{Dynamics, Input, State};
use crate::sim::flight_csv::Flight;

/// A uniformly sampled state/input series at the model step: `states[k]` at
/// `t0 + k·dt_secs`, `inputs[k]` the command applied from then until the next sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UniformSeries {
    /// Sample period, seconds.
    pub dt_secs: f64,
    /// Measured states.
    pub states: Vec<State>,
    /// Applied inputs, same length as `states`.
    pub inputs: Vec<Input>,
}

impl UniformSeries {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// True if there are no samples.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// Splits into the first `round(fraction·len)` samples and the rest.
    pub fn split_at_fraction(&self, fraction: f64) -> (UniformSeries, UniformSeries) {
        let cut = ((self.len() as f64) * fraction.clamp(0.0, 1.0)).round() as usize;
        let part = |r: std::ops::Range<usize>| UniformSeries {
            dt_secs: self.dt_secs,
            states: self.states[r.clone()].to_vec(),
            inputs: self.inputs[r].to_vec(),
        };
        (part(0..cut), part(cut..self.len()))
    }
}

/// Resamples `(t_secs, state, input)` samples (strictly increasing times, any rate) onto
/// the grid `t0 + k·dt_secs` up to the last sample time.
pub fn resample(
    samples: impl IntoIterator<Item = (f64, State, Input)>,
    dt_secs: f64,
) -> Result<UniformSeries, GpError> {
    if !(dt_secs.is_finite() && dt_secs > 0.0) {
        return Err(GpError::InvalidSetting {
            name: "dt_secs",
            reason: "must be finite and > 0",
        });
    }
    let samples: Vec<(f64, State, Input)> = samples.into_iter().collect();
    for (index, (t, x, u)) in samples.iter().enumerate() {
        if !t.is_finite() || x.iter().chain(u.iter()).any(|v| !v.is_finite()) {
            return Err(GpError::NonFinite { index });
        }
    }
    if samples.windows(2).any(|w| w[1].0 <= w[0].0) {
        return Err(GpError::Malformed(
            "sample times must be strictly increasing",
        ));
    }
    let Some(&(t0, _, _)) = samples.first() else {
        return Ok(UniformSeries {
            dt_secs,
            states: Vec::new(),
            inputs: Vec::new(),
        });
    };
    let t_last = samples[samples.len() - 1].0;
    // Grid times within a hair of a sample count as that sample (float round-off).
    let tol = 1e-9 * dt_secs;
    let n_grid = ((t_last - t0 + tol) / dt_secs).floor() as usize + 1;
    let mut states = Vec::with_capacity(n_grid);
    let mut inputs = Vec::with_capacity(n_grid);
    let mut j = 0; // samples[j].0 ≤ t < samples[j+1].0
    for k in 0..n_grid {
        let t = t0 + k as f64 * dt_secs;
        while j + 1 < samples.len() && samples[j + 1].0 <= t + tol {
            j += 1;
        }
        let (ta, xa, ua) = samples[j];
        let x = if j + 1 < samples.len() && t > ta + tol {
            let (tb, xb, _) = samples[j + 1];
            let w = (t - ta) / (tb - ta);
            xa + (xb - xa) * w
        } else {
            xa
        };
        states.push(x);
        inputs.push(ua);
    }
    Ok(UniformSeries {
        dt_secs,
        states,
        inputs,
    })
}

/// GP training pairs: inputs `x̃` and four-dimensional residual targets `z`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainingData {
    /// `x̃(k) = [vx, vy, ux, uy]`.
    pub inputs: Vec<GpInput>,
    /// `z(k) = x(k+1) − f_base(x(k), u(k))`, `[Δx, Δy, Δvx, Δvy]`.
    pub targets: Vec<State>,
}

impl TrainingData {
    /// Residuals of `series` against `base` (3.5). The series must be sampled at the
    /// base model's step.
    pub fn from_series(series: &UniformSeries, base: &dyn Dynamics) -> Result<Self, GpError> {
        if (series.dt_secs - base.dt_secs()).abs() > 1e-9 * base.dt_secs() {
            return Err(GpError::Malformed(
                "series step differs from the model step",
            ));
        }
        let mut data = TrainingData::default();
        for k in 0..series.len().saturating_sub(1) {
            let (x, u) = (series.states[k], series.inputs[k]);
            data.inputs.push(gp_input(&x, &u));
            data.targets.push(series.states[k + 1] - base.step(&x, &u));
        }
        Ok(data)
    }

    /// Residuals of a recorded flight (any uniform rate) against `base`: the flight
    /// resampled onto the base model's step, then [`TrainingData::from_series`].
    pub fn from_flight(flight: &Flight, base: &dyn Dynamics) -> Result<Self, GpError> {
        let series = resample(flight.points(), base.dt_secs())?;
        Self::from_series(&series, base)
    }

    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.inputs.len()
    }

    /// True if there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }

    /// Output `i`'s targets as a vector.
    pub fn target_column(&self, i: usize) -> Vec<f64> {
        self.targets.iter().map(|z| z[i]).collect()
    }
}

/// A sliding window of the most recent `capacity` training pairs, for online learning
/// with a bounded fit cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingWindow {
    capacity: usize,
    inputs: VecDeque<GpInput>,
    targets: VecDeque<State>,
}

impl TrainingWindow {
    /// An empty window keeping at most `capacity` (≥ 1) pairs.
    pub fn new(capacity: usize) -> Result<Self, GpError> {
        if capacity == 0 {
            return Err(GpError::InvalidSetting {
                name: "capacity",
                reason: "must be ≥ 1",
            });
        }
        Ok(Self {
            capacity,
            inputs: VecDeque::with_capacity(capacity),
            targets: VecDeque::with_capacity(capacity),
        })
    }

    /// Adds a pair, dropping the oldest when full.
    pub fn push(&mut self, input: GpInput, target: State) {
        if self.inputs.len() == self.capacity {
            self.inputs.pop_front();
            self.targets.pop_front();
        }
        self.inputs.push_back(input);
        self.targets.push_back(target);
    }

    /// Adds the residual pair of one observed transition `x → x_next` under `u`.
    pub fn push_transition(&mut self, base: &dyn Dynamics, x: &State, u: &Input, x_next: &State) {
        self.push(gp_input(x, u), x_next - base.step(x, u));
    }

    /// Number of pairs held.
    pub fn len(&self) -> usize {
        self.inputs.len()
    }

    /// True if empty.
    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }

    /// The window's contents, oldest first.
    pub fn to_data(&self) -> TrainingData {
        TrainingData {
            inputs: self.inputs.iter().copied().collect(),
            targets: self.targets.iter().copied().collect(),
        }
    }
}

/// Settings of [`fit_residual_gp`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResidualGpSettings {
    /// Sparse approximation. Default VFE.
    pub method: SparseMethod,
    /// Number of inducing inputs M. Typical 30–50; default 40.
    pub inducing: usize,
    /// How inducing inputs are chosen. Default k-means.
    pub selection: InducingSelection,
    /// Lloyd iterations for k-means selection.
    pub kmeans_iters: usize,
    /// Evidence-maximisation settings (per output).
    pub hyperopt: HyperoptSettings,
    /// Seed of the RNG used by k-means and restarts (fits are reproducible).
    pub seed: u64,
}

impl Default for ResidualGpSettings {
    fn default() -> Self {
        Self {
            method: SparseMethod::Vfe,
            inducing: 40,
            selection: InducingSelection::KMeans,
            kmeans_iters: 20,
            hyperopt: HyperoptSettings::default(),
            seed: 0,
        }
    }
}

/// A fitted residual GP together with how each output's optimisation went.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualFit {
    /// The fitted model.
    pub gp: ResidualGp,
    /// Per-output evidence-maximisation outcomes, `[Δx, Δy, Δvx, Δvy]`.
    pub outcomes: [HyperoptOutcome; 4],
}

/// Fits the four-output residual GP: inducing inputs from the data, evidence
/// maximisation per output, then the sparse posterior on all pairs.
pub fn fit_residual_gp(
    data: &TrainingData,
    settings: &ResidualGpSettings,
) -> Result<ResidualFit, GpError> {
    if settings.inducing == 0 {
        return Err(GpError::InvalidSetting {
            name: "inducing",
            reason: "must be ≥ 1",
        });
    }
    let targets: [Vec<f64>; 4] = std::array::from_fn(|i| data.target_column(i));
    check_data(&data.inputs, &targets[0], 2)?;
    for t in &targets[1..] {
        check_data(&data.inputs, t, 2)?;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let kmeans_inducing = match settings.selection {
        InducingSelection::KMeans => Some(kmeans(
            &data.inputs,
            settings.inducing,
            settings.kmeans_iters,
            &mut rng,
        )),
        InducingSelection::GreedyVariance => None,
    };
    let mut fitted = Vec::with_capacity(4);
    let mut outcomes = Vec::with_capacity(4);
    for z in &targets {
        let init = initial_hyperparameters(&data.inputs, z);
        let inducing = match &kmeans_inducing {
            Some(u) => u.clone(),
            None => greedy_variance(&data.inputs, settings.inducing, &init),
        };
        let outcome = optimise_hyperparameters(
            &data.inputs,
            z,
            &inducing,
            &init,
            settings.method,
            &settings.hyperopt,
            &mut rng,
        )?;
        fitted.push(SparseGp::fit(
            &data.inputs,
            z,
            &inducing,
            outcome.hyper,
            settings.method,
        )?);
        outcomes.push(outcome);
    }
    let gp: [SparseGp; 4] = fitted.try_into().expect("exactly four outputs were fitted");
    let outcomes: [HyperoptOutcome; 4] = outcomes
        .try_into()
        .expect("exactly four outputs were fitted");
    Ok(ResidualFit {
        gp: ResidualGp::new(gp),
        outcomes,
    })
}
