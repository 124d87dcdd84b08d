//! Training data for the residual GP and the end-to-end fit.
//!
//! 1. A flight (any sample rate) is resampled onto the model's step by the one
//!    resampler, [`crate::flight::resample_zoh`].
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
use crate::flight::{Flight, ResampleError, UniformSeries};
use crate::model::{Dynamics, Input, State};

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
        if (series.dt_secs() - base.dt_secs()).abs() > 1e-9 * base.dt_secs() {
            return Err(GpError::Malformed(
                "series step differs from the model step",
            ));
        }
        let mut data = TrainingData::default();
        let (states, inputs) = (series.states(), series.inputs());
        for k in 0..series.len().saturating_sub(1) {
            let (x, u) = (states[k], inputs[k]);
            data.inputs.push(gp_input(&x, &u));
            data.targets.push(states[k + 1] - base.step(&x, &u));
        }
        Ok(data)
    }

    /// Residuals of a recorded flight (any rate) against `base`: the flight resampled
    /// onto the base model's step, then [`TrainingData::from_series`].
    pub fn from_flight(flight: &Flight, base: &dyn Dynamics) -> Result<Self, GpError> {
        let series = flight.resampled(base.dt_secs()).map_err(resample_error)?;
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

/// The resampler's refusal as a training-data error.
fn resample_error(e: ResampleError) -> GpError {
    match e {
        ResampleError::BadStep => GpError::InvalidSetting {
            name: "dt_secs",
            reason: "must be finite and > 0",
        },
        ResampleError::NonFinite { index } => GpError::NonFinite { index },
        ResampleError::NotIncreasing { .. } => {
            GpError::Malformed("sample times must be strictly increasing")
        }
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
