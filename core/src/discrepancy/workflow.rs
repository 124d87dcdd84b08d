//! [`analyse`]: the whole workflow on one measured flight (see the module docs of
//! [`crate::discrepancy`] for the steps).

use serde::{Deserialize, Serialize};

use crate::flight::UniformSeries;
use crate::model::effects::{EffectsModel, ModelVersion};
use crate::model::evaluate::{Gap, open_loop_gap, window_starts};
use crate::physics::EffectSet;

use super::drift::{self, Drift, DriftSettings};
use super::error::DiscrepancyError;
use super::find::{self, FindSettings, Findings};
use super::select::{self, Selection, SelectionSettings};
use super::unexplained::{self, DependenceSettings, Unexplained};
use super::{data, fit, noise};

/// Settings of the workflow.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiscrepancySettings {
    /// Share of the flight (its end) held out for the before/after gap (0.3).
    pub holdout_fraction: f64,
    /// Open-loop horizon of the gap metric, s (2.0: the MPC's horizon, 20 × 0.1 s).
    pub gap_horizon_secs: f64,
    /// Spacing of the gap windows' starts, s (0.5).
    pub gap_stride_secs: f64,
    /// Open-loop window length of the fits, s (1.0).
    pub fit_horizon_secs: f64,
    /// Spacing of the fit windows' starts, s (1.0: non-overlapping).
    pub fit_stride_secs: f64,
    /// Largest input delay considered, s (0.3).
    pub max_delay_secs: f64,
    /// Selection settings.
    pub selection: SelectionSettings,
    /// Diagnostics settings.
    pub find: FindSettings,
    /// The search for what the adopted model leaves unexplained.
    pub unexplained: DependenceSettings,
    /// The test for a drifting wind.
    pub drift: DriftSettings,
}

impl Default for DiscrepancySettings {
    fn default() -> Self {
        Self {
            holdout_fraction: 0.3,
            gap_horizon_secs: 2.0,
            gap_stride_secs: 0.5,
            fit_horizon_secs: 1.0,
            fit_stride_secs: 1.0,
            max_delay_secs: 0.3,
            selection: SelectionSettings::default(),
            find: FindSettings::default(),
            unexplained: DependenceSettings::default(),
            drift: DriftSettings::default(),
        }
    }
}

impl DiscrepancySettings {
    fn validate(&self) -> Result<(), DiscrepancyError> {
        let bad = |name: &'static str, reason: &str| {
            Err(DiscrepancyError::InvalidSetting {
                name,
                reason: reason.to_string(),
            })
        };
        if !(self.holdout_fraction > 0.0 && self.holdout_fraction < 1.0) {
            return bad("holdout_fraction", "must be in (0, 1)");
        }
        for (name, v) in [
            ("gap_horizon_secs", self.gap_horizon_secs),
            ("gap_stride_secs", self.gap_stride_secs),
            ("fit_horizon_secs", self.fit_horizon_secs),
            ("fit_stride_secs", self.fit_stride_secs),
            ("max_delay_secs", self.max_delay_secs),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, "must be finite and > 0");
            }
        }
        if !(self.selection.min_rss_reduction >= 0.0 && self.selection.min_rss_reduction < 1.0) {
            return bad("selection.min_rss_reduction", "must be in [0, 1)");
        }
        Ok(())
    }
}

/// The workflow's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Nothing was adopted and the residual depends on nothing: the starting model
    /// explains the data as far as this flight can tell.
    NoSignificantDiscrepancy,
    /// One or more effects were adopted and the residual depends on nothing.
    EffectsNamed,
    /// The residual of the adopted model (which may be the starting model) still depends
    /// on time, position, velocity or command: see `unexplained`.
    PartiallyExplained,
}

/// What the workflow found, named, and achieved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiscrepancyReport {
    /// The named effects with fitted parameters (`[{"name", "params"}]`).
    pub effects: EffectSet,
    /// Held-out multi-step open-loop position RMSE of the starting model, m.
    pub gap_before: f64,
    /// The same metric, same windows, of the new model, m.
    pub gap_after: f64,
    /// `1 − gap_after / gap_before`.
    pub gap_reduction: f64,
    /// The verdict.
    pub verdict: Verdict,
    /// What the adopted model leaves unexplained (`null`: nothing found).
    pub unexplained: Option<Unexplained>,
    /// A wind that changes during the flight (`null`: no significant trend, or not
    /// identifiable).
    pub drift: Option<Drift>,
    /// One line for people, e.g. `"named: input_delay (delay_secs=0.081)"`.
    pub summary: String,
    /// Per-component detail of `gap_before`.
    pub gap_before_detail: Gap,
    /// Per-component detail of `gap_after`.
    pub gap_after_detail: Gap,
    /// Estimated gap of a perfect model (measurement noise only), m.
    pub noise_floor: f64,
    /// `min(1, noise_floor² / gap_after²)`: the share of the remaining squared gap that is
    /// noise.
    pub noise_share: f64,
    /// Noise estimate behind `noise_floor`.
    pub noise: noise::NoiseFloor,
    /// Horizon of the gap metric, s.
    pub gap_horizon_secs: f64,
    /// Held-out part of the flight, s.
    pub holdout_secs: f64,
    /// First sample of the held-out part.
    pub holdout_start_sample: usize,
    /// Diagnostics of the starting model (fitting part of the flight).
    pub findings_before: Findings,
    /// Diagnostics of the new model (fitting part).
    pub findings_after: Findings,
    /// The selection's rounds.
    pub selection: Selection,
    /// The new model version (starting model + named effects).
    pub model: ModelVersion,
}

/// Runs the workflow (see the module docs).
pub fn analyse(
    flight: &UniformSeries,
    start: &ModelVersion,
    settings: &DiscrepancySettings,
) -> Result<DiscrepancyReport, DiscrepancyError> {
    settings.validate()?;
    data::check_length(flight)?;
    let dt = flight.dt_secs();
    let steps = |secs: f64| ((secs / dt).round() as usize).max(1);
    let n = flight.len();
    let split = ((1.0 - settings.holdout_fraction) * n as f64).round() as usize;
    let gap_h = steps(settings.gap_horizon_secs);
    let fit_h = steps(settings.fit_horizon_secs);
    if split <= fit_h + 1 || n - split <= gap_h + 1 {
        return Err(DiscrepancyError::InvalidFlight(format!(
            "{:.1} s is too short for {:.1} s fit windows and {:.1} s held-out gap windows",
            flight.duration_secs(),
            settings.fit_horizon_secs,
            settings.gap_horizon_secs
        )));
    }
    let before = start.build(dt)?;
    let problem = fit::FitProblem {
        flight,
        nominal: start.nominal,
        base: start.effects,
        starts: window_starts(0..split, fit_h, steps(settings.fit_stride_secs)),
        horizon: fit_h,
        max_delay_secs: settings.max_delay_secs,
    };
    let gap_stride = steps(settings.gap_stride_secs);
    let held_out = window_starts(split..n, gap_h, gap_stride);
    let selection = select::select(&problem, held_out.clone(), gap_h, &settings.selection);
    let all_effects = start.effects.iter().chain(&selection.effects).copied();
    let after = EffectsModel::new(start.nominal, all_effects, dt)?;

    let gap_before_detail = open_loop_gap(&before, flight, &held_out, gap_h);
    let gap_after_detail = open_loop_gap(&after, flight, &held_out, gap_h);
    let findings_before = find::find(&before, flight, 0..split, gap_h, gap_stride, &settings.find);
    let findings_after = find::find(&after, flight, 0..split, gap_h, gap_stride, &settings.find);
    let noise = noise::estimate(
        &after,
        &after.effects().time_constants(&start.nominal),
        flight,
        split..n,
        gap_h,
    );
    let gap_before = gap_before_detail.total_m;
    let gap_after = gap_after_detail.total_m;
    let residual = find::residual_series(
        &after,
        flight,
        0..n,
        settings.find.residual_window_steps(dt),
    );
    let unexplained =
        unexplained::unexplained(&residual, gap_after, noise.floor_m, &settings.unexplained);
    let drift = drift::wind_drift(
        &problem,
        &selection.effects,
        &settings.selection.fit,
        &settings.drift,
    );
    let verdict = match (&unexplained, selection.effects.is_empty()) {
        (Some(_), _) => Verdict::PartiallyExplained,
        (None, true) => Verdict::NoSignificantDiscrepancy,
        (None, false) => Verdict::EffectsNamed,
    };
    let named = if selection.effects.is_empty() {
        "nothing named".to_string()
    } else {
        let parts: Vec<String> = selection
            .effects
            .iter()
            .map(|e| {
                let params: Vec<String> = e
                    .param_names()
                    .iter()
                    .zip(e.params())
                    .map(|(k, v)| format!("{k}={v:.4}"))
                    .collect();
                format!("{} ({})", e.name(), params.join(", "))
            })
            .collect();
        format!("named: {}", parts.join("; "))
    };
    let summary = match (&verdict, &unexplained) {
        (Verdict::NoSignificantDiscrepancy, _) => "no significant discrepancy".to_string(),
        (_, Some(u)) => {
            let on: Vec<&str> = u.depends_on.iter().map(|v| v.as_str()).collect();
            format!("{named}; unexplained, depends on {}", on.join(", "))
        }
        _ => named,
    };
    Ok(DiscrepancyReport {
        // Checked with the starting model's effects by `EffectsModel::new` above.
        effects: selection
            .effects
            .iter()
            .fold(EffectSet::none(), |set, e| set.with(*e)),
        gap_before,
        gap_after,
        gap_reduction: if gap_before > 0.0 {
            1.0 - gap_after / gap_before
        } else {
            0.0
        },
        verdict,
        unexplained,
        drift,
        summary,
        gap_before_detail,
        gap_after_detail,
        noise_floor: noise.floor_m,
        noise_share: if gap_after > 0.0 {
            (noise.floor_m * noise.floor_m / (gap_after * gap_after)).min(1.0)
        } else {
            1.0
        },
        noise,
        gap_horizon_secs: gap_h as f64 * dt,
        holdout_secs: (n - split) as f64 * dt,
        holdout_start_sample: split,
        findings_before,
        findings_after,
        model: after.to_version(format!("discrepancy workflow on top of `{}`", start.source)),
        selection,
    })
}
