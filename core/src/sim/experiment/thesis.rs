//! The thesis's Experiments 1 and 2 end to end: the real MPC ([`MpcPlanner`], thesis
//! settings), the truth plant with a fixed set of hidden effects, and for the GP cases a
//! residual GP trained on a *previous* flight of the same plant.
//!
//! The training flight is a separate networked flight — case (b)'s setting (nominal
//! model, compensated) under a different seed — logged by the UAV
//! ([`super::FlightResult::to_flight`]). It covers the speeds and commands the circle
//! actually uses, with commands held at the 10 Hz control rate, which is what the GP
//! needs; an excitation flight covers ±0.6 m/s mostly outside the circle's operating
//! region.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::{
    Exp1Case, Exp2Result, ExperimentError, FlightResult, FlightSpec, Rmse, exp1_case,
    exp2 as fly_exp2, fly,
};
use crate::model::Dynamics;
use crate::model::gp::training::{ResidualGpSettings, TrainingData, fit_residual_gp};
use crate::model::learned::LearnedModel;
use crate::model::nominal::{NominalModel, NominalParams};
use crate::mpc::MpcSettings;
use crate::ncs::CompensationMode;
use crate::ncs::planner::{MpcPlanner, Planner};
use crate::physics::{EffectName, EffectSet};
use crate::sim::plant::PlantSettings;

/// The thesis's Table 5.1 (m): `(case, X-, Y-, XY-RMSE)`.
pub const THESIS_TABLE_5_1: [(Exp1Case, Rmse); 3] = [
    (
        Exp1Case::A,
        Rmse {
            x_rmse: 0.1048,
            y_rmse: 0.0861,
            xy_rmse: 0.1352,
        },
    ),
    (
        Exp1Case::B,
        Rmse {
            x_rmse: 0.0807,
            y_rmse: 0.0495,
            xy_rmse: 0.0946,
        },
    ),
    (
        Exp1Case::C,
        Rmse {
            x_rmse: 0.0507,
            y_rmse: 0.0350,
            xy_rmse: 0.0616,
        },
    ),
];

/// The hidden effects every case flies with: a slower, axis-dependent velocity response
/// (`time_constant`, τ = 0.42/0.38 s vs the nominal 0.3 s) and `linear_drag`
/// (0.4 1/s) — what a real quadrotor's velocity loop shows and the nominal model misses.
pub fn thesis_effects() -> EffectSet {
    EffectSet::realistic(EffectName::TimeConstant)
        .merged(&EffectSet::realistic(EffectName::LinearDrag))
}

/// Settings of [`exp1`] and [`exp2`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThesisSettings {
    /// Hidden effects in the truth plant (the same in every case). Default
    /// [`thesis_effects`].
    pub effects: EffectSet,
    /// Compensation for the compensated cases. Default [`CompensationMode::Thesis`].
    pub compensation: CompensationMode,
    /// The MPC. Default: the thesis's (H = 20, dt = 0.1 s, |u| ≤ 0.6 m/s).
    pub mpc: MpcSettings,
    /// The nominal model. Default τ = 0.3 s both axes.
    pub nominal: NominalParams,
    /// The residual GP fit. Default [`ResidualGpSettings::default`] (VFE, M = 40).
    pub gp: ResidualGpSettings,
    /// Seed offset of the training flight (its seed is `seed + this`), so the GP never
    /// sees the links and noise of the flight it is scored on. Default 1000.
    pub training_seed_offset: u64,
}

impl Default for ThesisSettings {
    fn default() -> Self {
        Self {
            effects: thesis_effects(),
            compensation: CompensationMode::Thesis,
            mpc: MpcSettings::default(),
            nominal: NominalParams::default(),
            gp: ResidualGpSettings::default(),
            training_seed_offset: 1000,
        }
    }
}

impl ThesisSettings {
    /// The truth plant: default measurement, [`Self::effects`] hidden.
    pub fn plant(&self) -> PlantSettings {
        PlantSettings::with_effects(self.effects)
    }

    /// The nominal model at the MPC step.
    pub fn nominal_model(&self) -> Result<NominalModel, ExperimentError> {
        NominalModel::new(self.nominal, self.mpc.dt_secs)
            .map_err(|e| ExperimentError::Model(e.to_string()))
    }

    /// A fresh MPC planner.
    pub fn planner(&self) -> Result<Box<dyn Planner>, ExperimentError> {
        Ok(Box::new(MpcPlanner::new(self.mpc.clone())?))
    }
}

/// What the GP was trained on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainingReport {
    /// Seed of the training flight.
    pub seed: u64,
    /// Training pairs (model steps).
    pub pairs: usize,
    /// The training flight's own XY-RMSE, m.
    pub flight_rmse: Rmse,
}

/// Flies the training flight (case (b)'s setting under `seed + training_seed_offset`)
/// and fits the residual GP on the UAV's log of it.
pub fn train_learned_model(
    settings: &ThesisSettings,
    seed: u64,
) -> Result<(LearnedModel, TrainingReport), ExperimentError> {
    let nominal = settings.nominal_model()?;
    let train_seed = seed.wrapping_add(settings.training_seed_offset);
    let flight = fly(
        &FlightSpec::thesis(settings.compensation, settings.plant(), train_seed),
        settings.nominal,
        Arc::new(nominal),
        settings.planner()?,
    )?;
    let log = flight.to_flight();
    // The log is at the UAV's 100 Hz; the nominal model's step is the MPC's.
    let data = TrainingData::from_flight(&log, &nominal)
        .map_err(|e| ExperimentError::Learning(e.to_string()))?;
    let fit = fit_residual_gp(&data, &settings.gp)
        .map_err(|e| ExperimentError::Learning(e.to_string()))?;
    Ok((
        LearnedModel::new(Arc::new(nominal), Some(fit.gp)),
        TrainingReport {
            seed: train_seed,
            pairs: data.len(),
            flight_rmse: flight.rmse,
        },
    ))
}

/// One Experiment 1 case with the MPC through [`exp1_case`]: the nominal model for (a)
/// and (b), `learned` for (c) (required there).
fn mpc_case(
    settings: &ThesisSettings,
    case: Exp1Case,
    seed: u64,
    learned: Option<&LearnedModel>,
) -> Result<FlightResult, ExperimentError> {
    let model: Arc<dyn Dynamics> = match case {
        Exp1Case::A | Exp1Case::B => Arc::new(settings.nominal_model()?),
        Exp1Case::C => Arc::new(
            learned
                .ok_or(ExperimentError::Spec("case (c) needs a learned model"))?
                .clone(),
        ),
    };
    exp1_case(
        case,
        settings.compensation,
        settings.plant(),
        seed,
        settings.nominal,
        model,
        settings.planner()?,
    )
}

/// One seed of Experiment 1: the three flights and the GP's training.
#[derive(Debug, Clone, PartialEq)]
pub struct Exp1Outcome {
    /// Case (a).
    pub a: FlightResult,
    /// Case (b).
    pub b: FlightResult,
    /// Case (c).
    pub c: FlightResult,
    /// The GP's training flight.
    pub training: TrainingReport,
}

/// The steps of [`exp1`], reported to `progress` as each one finishes.
pub const EXP1_STEPS: u64 = 4;

/// Runs Experiment 1 for `seed`: training flight + fit, then (a), (b), (c). `progress`
/// is called with a short label after each of the [`EXP1_STEPS`] steps.
pub fn exp1(
    settings: &ThesisSettings,
    seed: u64,
    progress: &mut dyn FnMut(&str),
) -> Result<Exp1Outcome, ExperimentError> {
    let (learned, training) = train_learned_model(settings, seed)?;
    progress("GP trained");
    let a = mpc_case(settings, Exp1Case::A, seed, None)?;
    progress("case a");
    let b = mpc_case(settings, Exp1Case::B, seed, None)?;
    progress("case b");
    let c = mpc_case(settings, Exp1Case::C, seed, Some(&learned))?;
    progress("case c");
    Ok(Exp1Outcome { a, b, c, training })
}

/// Experiment 2 with and without compensation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Exp2Outcome {
    /// No compensation, nominal model.
    pub without: Exp2Result,
    /// Compensation with the GP model.
    pub with: Exp2Result,
}

/// The steps of [`exp2`].
pub const EXP2_STEPS: u64 = 3;

/// Runs Experiment 2 for `seed` with the MPC: without compensation (nominal model) and
/// with compensation + the GP trained on a previous flight (one GP: both UAVs fly the
/// same plant).
pub fn exp2(
    settings: &ThesisSettings,
    seed: u64,
    progress: &mut dyn FnMut(&str),
) -> Result<Exp2Outcome, ExperimentError> {
    let (learned, _) = train_learned_model(settings, seed)?;
    progress("GP trained");
    let nominal: Arc<dyn Dynamics> = Arc::new(settings.nominal_model()?);
    // Validated once here so the factories below cannot fail.
    let template = MpcPlanner::new(settings.mpc.clone())?;
    let planner = || -> Box<dyn Planner> {
        let mut p = template.clone();
        p.reset();
        Box::new(p)
    };
    let without = fly_exp2(
        CompensationMode::None,
        settings.plant(),
        seed,
        settings.nominal,
        &|| nominal.clone(),
        &planner,
    )?;
    progress("without");
    let learned: Arc<dyn Dynamics> = Arc::new(learned);
    let with = fly_exp2(
        settings.compensation,
        settings.plant(),
        seed,
        settings.nominal,
        &|| learned.clone(),
        &planner,
    )?;
    progress("with");
    Ok(Exp2Outcome { without, with })
}
