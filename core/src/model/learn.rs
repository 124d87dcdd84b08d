//! Learning the residual GP from one logged flight and saying how much it helps: the
//! flight is resampled to the model step, the GP is fitted on its first
//! [`TRAIN_FRACTION`] on top of a base model (nominal, or nominal + named effects), and
//! the base model and base + GP are scored on the rest ([`super::evaluate`]). The GP is
//! adopted only if it predicts the held-out windows better than its base by more than
//! the noise can explain ([`super::adoption`]); otherwise the base stays the model.
//!
//! The core owns no clock: the caller passes one, read just before and after the fit,
//! and the report carries the difference as `fit_secs`.

use std::sync::Arc;

use serde::Serialize;

use super::ModelError;
use super::adoption::{Adoption, AdoptionSettings, compare_on_held_out};
use super::effects::ModelVersion;
use super::evaluate::{OpenLoopSettings, PredictionMetrics, prediction_metrics};
use super::gp::GpError;
use super::gp::kernel::Hyperparameters;
use super::gp::training::{ResidualGpSettings, TrainingData, fit_residual_gp};
use super::learned::{LearnedModel, LearnedModelSpec};
use crate::flight::{Flight, ResampleError};

/// Fraction of the flight used for training; the rest is held out.
pub const TRAIN_FRACTION: f64 = 0.7;

/// Model step, seconds (the MPC's dt).
pub const MODEL_DT_SECS: f64 = 0.1;

/// Hyperparameters of the four output GPs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OutputHyperparameters {
    /// Position-x residual GP.
    pub dx: Hyperparameters,
    /// Position-y residual GP.
    pub dy: Hyperparameters,
    /// Velocity-x residual GP.
    pub dvx: Hyperparameters,
    /// Velocity-y residual GP.
    pub dvy: Hyperparameters,
}

/// What [`learn`] found; serialises to `cloudpilot learn --json`
/// (`nominal`, `gp`, `fit_secs`, `hyperparameters`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LearnReport {
    /// Held-out metrics of the base model (nominal, or the model version learned on;
    /// the key stays `nominal` so the JSON shape does not depend on the base).
    pub nominal: PredictionMetrics,
    /// Held-out metrics of base + GP.
    pub gp: PredictionMetrics,
    /// Time the GP fit took on the caller's clock, seconds.
    pub fit_secs: f64,
    /// The learned hyperparameters.
    pub hyperparameters: OutputHyperparameters,
}

/// Which model [`learn`] adopted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum AdoptedModel {
    /// The base model (nominal, or the model version learned on); the GP was refused.
    Nominal,
    /// Base + GP.
    Gp,
}

/// The adoption decision as `cloudpilot learn --json` reports it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LearnAdoption {
    /// The adopted model.
    pub adopted: AdoptedModel,
    /// Why.
    pub reason: String,
    /// One-sided p-value of "base + GP predicts the held-out windows better".
    pub p_value: f64,
    /// Held-out windows compared.
    pub windows: usize,
    /// Relative reduction of the mean window loss by the GP (negative: worse).
    pub gain: f64,
}

/// What [`learn`] returns: the report, the adoption decision and the learned model.
/// Serialises to `cloudpilot learn --json`: the report's keys, `adopted` and `adoption`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LearnOutcome {
    /// Held-out metrics of base and base + GP.
    #[serde(flatten)]
    pub report: LearnReport,
    /// `"nominal"` or `"gp"` (the same as `adoption.adopted`).
    pub adopted: AdoptedModel,
    /// The decision and its evidence.
    pub adoption: LearnAdoption,
    /// Base + the fitted GP, whether adopted or not (`cloudpilot learn --save` writes
    /// [`LearnOutcome::adopted_spec`]).
    #[serde(skip)]
    pub spec: LearnedModelSpec,
}

impl LearnOutcome {
    /// The adopted model: base + GP if the GP was adopted, else the base alone (no GP).
    pub fn adopted_spec(&self) -> LearnedModelSpec {
        match self.adopted {
            AdoptedModel::Gp => self.spec.clone(),
            AdoptedModel::Nominal => LearnedModelSpec {
                gp: None,
                ..self.spec.clone()
            },
        }
    }
}

/// Why [`learn`] could not learn.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// The base model is invalid.
    #[error("the base model")]
    BaseModel(#[source] ModelError),
    /// The flight cannot be resampled to the model step.
    #[error("resampling the flight to the model step")]
    Resample(#[source] ResampleError),
    /// The training part yields no usable training data.
    #[error("building training data")]
    TrainingData(#[source] GpError),
    /// The fit failed.
    #[error("fitting the residual GP")]
    Fit(#[source] GpError),
    /// The held-out part is shorter than one open-loop window.
    #[error(
        "the held-out {held_out_percent:.0} % ({samples} samples at {MODEL_DT_SECS} s) is shorter than one {horizon_secs} s open-loop window"
    )]
    HeldOutTooShort {
        /// Share of the flight held out, %.
        held_out_percent: f64,
        /// Samples in it, at the model step.
        samples: usize,
        /// The open-loop horizon, s.
        horizon_secs: f64,
    },
}

/// Fits the residual GP on the first [`TRAIN_FRACTION`] of `flight` on top of `base`
/// and scores base and base + GP on the rest, where the adoption gate decides between
/// them. `now_secs` is the caller's clock, read just before and just after the fit.
pub fn learn(
    flight: &Flight,
    base: &ModelVersion,
    settings: &ResidualGpSettings,
    now_secs: &mut dyn FnMut() -> f64,
) -> Result<LearnOutcome, LearnError> {
    let base_model = base.build(MODEL_DT_SECS).map_err(LearnError::BaseModel)?;
    let series = flight
        .resampled(MODEL_DT_SECS)
        .map_err(LearnError::Resample)?;
    let (train, test) = series.split_at_fraction(TRAIN_FRACTION);
    let data = TrainingData::from_series(&train, &base_model).map_err(LearnError::TrainingData)?;
    let started_secs = now_secs();
    let fit = fit_residual_gp(&data, settings).map_err(LearnError::Fit)?;
    let fit_secs = now_secs() - started_secs;
    let [dx, dy, dvx, dvy] = fit.gp.hyperparameters();
    let learned = LearnedModel::new(Arc::new(base_model.clone()), Some(fit.gp.clone()));
    let ol = OpenLoopSettings::default();
    let too_short = || LearnError::HeldOutTooShort {
        held_out_percent: 100.0 * (1.0 - TRAIN_FRACTION),
        samples: test.len(),
        horizon_secs: ol.horizon_secs,
    };
    let report = LearnReport {
        nominal: prediction_metrics(&base_model, &test, &ol).ok_or_else(too_short)?,
        gp: prediction_metrics(&learned, &test, &ol).ok_or_else(too_short)?,
        fit_secs,
        hyperparameters: OutputHyperparameters { dx, dy, dvx, dvy },
    };
    let Adoption {
        adopt,
        reason,
        p_value,
        windows,
        gain,
        ..
    } = compare_on_held_out(
        &base_model,
        &learned,
        std::slice::from_ref(&test),
        &AdoptionSettings {
            windows: ol,
            ..AdoptionSettings::default()
        },
    );
    let adopted = if adopt {
        AdoptedModel::Gp
    } else {
        AdoptedModel::Nominal
    };
    let spec = LearnedModelSpec {
        nominal: base.nominal,
        effects: base.effects,
        dt_secs: MODEL_DT_SECS,
        gp: Some(fit.gp),
    };
    Ok(LearnOutcome {
        report,
        adopted,
        adoption: LearnAdoption {
            adopted,
            reason,
            p_value,
            windows,
            gain,
        },
        spec,
    })
}
