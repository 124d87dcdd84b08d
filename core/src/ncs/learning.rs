//! Online GP learning for a session: the measured telemetry of the flight so far,
//! kept in a sliding time window, turned into residual training pairs against the
//! session's base model, and the policy of when to refit.
//!
//! This is the pure half of live learning. The service runs the fit itself on a
//! worker thread and swaps the fitted model into the session between two ticks
//! (`Session::set_model`), so a tick always plans with one whole model.
//!
//! Telemetry arrives at any rate (20 Hz by default), possibly with gaps (lost
//! packets, a dropped link). The window is cut into runs wherever two consecutive
//! samples are further apart than [`OnlineSettings::max_gap_secs`]; each run is
//! resampled onto the model step (inputs as time-weighted means,
//! [`crate::flight::resample`]) and gives `x(k+1) − f_base(x(k), u(k))` pairs, so a
//! gap never becomes one long interpolated "transition".
//!
//! A refit must predict better than the model flying before it is swapped in: the
//! newest [`OnlineSettings::holdout_secs`] of the window are the held-out block
//! ([`OnlineData::held_out_split`]); the refit procedure, run on the window without
//! that block, is compared with the current model on it by the adoption gate
//! ([`crate::model::adoption`], settings [`OnlineSettings::adoption`]). The current
//! model was fitted one refit period ago, so neither has seen the block while
//! `holdout_secs ≤ refit_every_secs`.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::flight::{UniformSeries, resample_zoh};
use crate::model::Dynamics;
use crate::model::adoption::AdoptionSettings;
use crate::model::evaluate::OpenLoopSettings;
use crate::model::gp::training::{ResidualGpSettings, TrainingData};
use crate::model::gp::{GpError, SparseMethod};
use crate::model::{Input, State};

/// When and on what a session's GP is refitted.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OnlineSettings {
    /// Seconds of the most recent telemetry kept for training. Default 60.
    pub window_secs: f64,
    /// Seconds of telemetry needed before the first fit. Default 15.
    pub min_secs: f64,
    /// Seconds between refits (counted from the start of the previous one). Default 10.
    pub refit_every_secs: f64,
    /// Two samples further apart than this are not interpolated across, s. Default 0.25.
    pub max_gap_secs: f64,
    /// The newest seconds of the window a refit is judged on, not fitted on. Default 6.
    pub holdout_secs: f64,
    /// The gate a refit must pass on the held-out block. Default: 1 s open-loop windows
    /// every 0.2 s (a 6 s block gives 25), one-sided α = 0.05, ≥ 5 % lower loss.
    pub adoption: AdoptionSettings,
    /// The fit itself. Default VFE with M = 30.
    pub gp: ResidualGpSettings,
}

impl Default for OnlineSettings {
    fn default() -> Self {
        Self {
            window_secs: 60.0,
            min_secs: 15.0,
            refit_every_secs: 10.0,
            max_gap_secs: 0.25,
            holdout_secs: 6.0,
            adoption: AdoptionSettings {
                windows: OpenLoopSettings {
                    horizon_secs: 1.0,
                    start_every_secs: 0.2,
                },
                ..AdoptionSettings::default()
            },
            gp: ResidualGpSettings {
                method: SparseMethod::Vfe,
                inducing: 30,
                ..ResidualGpSettings::default()
            },
        }
    }
}

impl OnlineSettings {
    /// Checks every field (finite, positive, consistent).
    pub fn validate(&self) -> Result<(), GpError> {
        let positive = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(GpError::InvalidSetting {
                    name,
                    reason: "must be finite and > 0",
                })
            }
        };
        positive("window_secs", self.window_secs)?;
        positive("min_secs", self.min_secs)?;
        positive("refit_every_secs", self.refit_every_secs)?;
        positive("max_gap_secs", self.max_gap_secs)?;
        positive("holdout_secs", self.holdout_secs)?;
        positive(
            "adoption.windows.horizon_secs",
            self.adoption.windows.horizon_secs,
        )?;
        positive(
            "adoption.windows.start_every_secs",
            self.adoption.windows.start_every_secs,
        )?;
        if self.min_secs > self.window_secs {
            return Err(GpError::InvalidSetting {
                name: "min_secs",
                reason: "must not exceed window_secs",
            });
        }
        if self.gp.inducing == 0 {
            return Err(GpError::InvalidSetting {
                name: "gp.inducing",
                reason: "must be ≥ 1",
            });
        }
        Ok(())
    }
}

/// Why a sample was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SampleRejected {
    /// A time, state or input component is NaN or infinite.
    #[error("non-finite sample")]
    NonFinite,
    /// Not later than the newest sample held (a duplicate or reordered packet).
    #[error("sample not newer than the last one")]
    NotNewer,
}

/// The sliding window of measured `(t, state, applied input)` samples.
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineData {
    settings: OnlineSettings,
    samples: VecDeque<(f64, State, Input)>,
    /// Start of the last refit, s (sample clock); `None` before the first.
    last_refit_secs: Option<f64>,
}

impl OnlineData {
    /// An empty window. `settings` must be valid ([`OnlineSettings::validate`]).
    pub fn new(settings: OnlineSettings) -> Result<Self, GpError> {
        settings.validate()?;
        Ok(Self {
            settings,
            samples: VecDeque::new(),
            last_refit_secs: None,
        })
    }

    /// The settings.
    pub fn settings(&self) -> &OnlineSettings {
        &self.settings
    }

    /// Adds a sample at `t_secs` (any monotonic clock of the caller's choosing; the
    /// UAV's sample stamps are the natural one). A time more than one window *before*
    /// the newest sample means the clock restarted (a rebooted UAV): the window starts
    /// over. Other non-increasing times are duplicates or reordered and are rejected.
    pub fn push(&mut self, t_secs: f64, state: State, input: Input) -> Result<(), SampleRejected> {
        if !t_secs.is_finite() || state.iter().chain(input.iter()).any(|v| !v.is_finite()) {
            return Err(SampleRejected::NonFinite);
        }
        if let Some(&(last, _, _)) = self.samples.back() {
            if t_secs < last - self.settings.window_secs {
                self.samples.clear();
                self.last_refit_secs = None;
            } else if t_secs <= last {
                return Err(SampleRejected::NotNewer);
            }
        }
        self.samples.push_back((t_secs, state, input));
        while let Some(&(first, _, _)) = self.samples.front() {
            if t_secs - first > self.settings.window_secs {
                self.samples.pop_front();
            } else {
                break;
            }
        }
        Ok(())
    }

    /// Number of samples held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True if no samples are held.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Time from the oldest to the newest sample held, s.
    pub fn span_secs(&self) -> f64 {
        match (self.samples.front(), self.samples.back()) {
            (Some(a), Some(b)) => b.0 - a.0,
            _ => 0.0,
        }
    }

    /// Whether a refit is due: enough data, and `refit_every_secs` since the last one
    /// started (by the newest sample's time).
    pub fn refit_due(&self) -> bool {
        let Some(&(now, _, _)) = self.samples.back() else {
            return false;
        };
        self.span_secs() >= self.settings.min_secs
            && self
                .last_refit_secs
                .is_none_or(|last| now - last >= self.settings.refit_every_secs)
    }

    /// Marks a refit as started at the newest sample's time.
    pub fn mark_refit(&mut self) {
        self.last_refit_secs = self.samples.back().map(|s| s.0);
    }

    /// Forgets the refit schedule (the next [`OnlineData::refit_due`] only needs data).
    pub fn reset_schedule(&mut self) {
        self.last_refit_secs = None;
    }

    /// Residual training pairs of the window against `base`, run by run (see the
    /// module docs). Runs shorter than two model steps contribute nothing.
    pub fn training_data(&self, base: &dyn Dynamics) -> Result<TrainingData, GpError> {
        pairs_of(
            &self.runs(base.dt_secs(), f64::NEG_INFINITY, f64::INFINITY)?,
            base,
        )
    }

    /// The window split for judging a refit: the residual pairs of everything older than
    /// the newest [`OnlineSettings::holdout_secs`], and that newest block as runs at the
    /// model step (the held-out telemetry).
    pub fn held_out_split(
        &self,
        base: &dyn Dynamics,
    ) -> Result<(TrainingData, Vec<UniformSeries>), GpError> {
        let Some(&(newest, _, _)) = self.samples.back() else {
            return Ok((TrainingData::default(), Vec::new()));
        };
        let cut = newest - self.settings.holdout_secs;
        let dt = base.dt_secs();
        let fit = pairs_of(&self.runs(dt, f64::NEG_INFINITY, cut)?, base)?;
        Ok((fit, self.runs(dt, cut, f64::INFINITY)?))
    }

    /// The samples with `from ≤ t < to`, cut at gaps and each run resampled onto `dt`;
    /// runs shorter than two samples are left out.
    fn runs(&self, dt_secs: f64, from: f64, to: f64) -> Result<Vec<UniformSeries>, GpError> {
        let mut out = Vec::new();
        let mut run: Vec<(f64, State, Input)> = Vec::new();
        let mut flush = |run: &mut Vec<(f64, State, Input)>| -> Result<(), GpError> {
            if run.len() >= 2 {
                out.push(
                    resample_zoh(run, dt_secs)
                        .map_err(|_| GpError::Malformed("telemetry could not be resampled"))?,
                );
            }
            run.clear();
            Ok(())
        };
        for &s in self.samples.iter().filter(|s| from <= s.0 && s.0 < to) {
            if let Some(&(last, _, _)) = run.last()
                && s.0 - last > self.settings.max_gap_secs
            {
                flush(&mut run)?;
            }
            run.push(s);
        }
        flush(&mut run)?;
        Ok(out)
    }
}

/// The residual pairs of every run against `base`, in order.
fn pairs_of(runs: &[UniformSeries], base: &dyn Dynamics) -> Result<TrainingData, GpError> {
    let mut data = TrainingData::default();
    for series in runs {
        let part = TrainingData::from_series(series, base)?;
        data.inputs.extend(part.inputs);
        data.targets.extend(part.targets);
    }
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::nominal::{NominalModel, NominalParams};

    fn base() -> NominalModel {
        NominalModel::new(NominalParams::default(), 0.1).unwrap()
    }

    /// Samples of the base model itself at 20 Hz under a slowly varying input held
    /// over each 0.1 s step, so every residual is exactly zero.
    fn exact_flight(from: f64, secs: f64) -> Vec<(f64, State, Input)> {
        let m = base();
        let mut x = State::new(0.0, 0.0, 0.1, 0.0);
        let mut out = Vec::new();
        let steps = (secs / 0.1).round() as usize;
        for k in 0..steps {
            let t = from + k as f64 * 0.1;
            let u = Input::new((0.3 * t).sin() * 0.5, (0.2 * t).cos() * 0.4);
            out.push((t, x, u));
            let half = crate::model::nominal::NominalModel::new(NominalParams::default(), 0.05)
                .unwrap()
                .step(&x, &u);
            out.push((t + 0.05, half, u));
            x = m.step(&x, &u);
        }
        out
    }

    #[test]
    fn pairs_of_an_exact_model_have_zero_residual() {
        let mut d = OnlineData::new(OnlineSettings::default()).unwrap();
        for (t, x, u) in exact_flight(0.0, 20.0) {
            d.push(t, x, u).unwrap();
        }
        let data = d.training_data(&base()).unwrap();
        // 200 steps of 0.1 s, the last without a successor.
        assert_eq!(data.len(), 199);
        let worst = data
            .targets
            .iter()
            .map(|z| z.amax())
            .fold(0.0_f64, f64::max);
        assert!(worst < 1e-12, "residual {worst}");
    }

    #[test]
    fn a_gap_splits_the_runs_instead_of_interpolating() {
        let mut d = OnlineData::new(OnlineSettings::default()).unwrap();
        // 10 s, a 2 s hole, 10 s more: two runs of 100 steps → 99 + 99 pairs.
        for (t, x, u) in exact_flight(0.0, 10.0)
            .into_iter()
            .chain(exact_flight(12.0, 10.0))
        {
            d.push(t, x, u).unwrap();
        }
        let data = d.training_data(&base()).unwrap();
        assert_eq!(data.len(), 198);
        let worst = data
            .targets
            .iter()
            .map(|z| z.amax())
            .fold(0.0_f64, f64::max);
        assert!(worst < 1e-12, "a pair spans the gap: residual {worst}");
    }

    #[test]
    fn the_held_out_block_is_the_newest_holdout_secs_and_not_in_the_fit_pairs() {
        let mut d = OnlineData::new(OnlineSettings::default()).unwrap();
        for (t, x, u) in exact_flight(0.0, 20.0) {
            d.push(t, x, u).unwrap();
        }
        let (fit, held_out) = d.held_out_split(&base()).unwrap();
        // Newest sample at 19.95 s: the block is [13.95, 19.95], the fit part before it.
        assert_eq!(held_out.len(), 1);
        let block = &held_out[0];
        assert_eq!(block.len(), 60, "6 s at the 0.1 s step");
        let fit_secs = fit.len() as f64 * 0.1;
        assert!((fit_secs - 13.9).abs() < 0.15, "fit part {fit_secs} s");
        // The block's first state is the flight's at 13.95 s, after the fit part's end.
        let all = d.training_data(&base()).unwrap();
        assert_eq!(all.len(), 199);
        assert!(fit.len() + block.len() <= all.len() + 1);
    }

    #[test]
    fn rejects_bad_samples_and_keeps_the_window() {
        let mut d = OnlineData::new(OnlineSettings::default()).unwrap();
        let x = State::zeros();
        let u = Input::zeros();
        d.push(1.0, x, u).unwrap();
        assert_eq!(d.push(1.0, x, u), Err(SampleRejected::NotNewer));
        assert_eq!(d.push(0.5, x, u), Err(SampleRejected::NotNewer));
        assert_eq!(
            d.push(2.0, State::new(f64::NAN, 0.0, 0.0, 0.0), u),
            Err(SampleRejected::NonFinite)
        );
        assert_eq!(d.push(f64::INFINITY, x, u), Err(SampleRejected::NonFinite));
        assert_eq!(d.len(), 1);
        // A restarted clock (far in the past) starts the window over.
        d.push(-1000.0, x, u).unwrap();
        assert_eq!(d.len(), 1);
    }

    #[test]
    fn window_slides_and_refits_follow_the_schedule() {
        let settings = OnlineSettings::default();
        let mut d = OnlineData::new(settings).unwrap();
        let (x, u) = (State::zeros(), Input::zeros());
        let mut due_at = Vec::new();
        for k in 0..=1000 {
            let t = k as f64 * 0.1;
            d.push(t, x, u).unwrap();
            if d.refit_due() {
                due_at.push(t);
                d.mark_refit();
            }
            assert!(d.span_secs() <= settings.window_secs + 1e-9);
        }
        // First at min_secs, then every refit_every_secs.
        let want: Vec<f64> = (0..9).map(|i| 15.0 + 10.0 * i as f64).collect();
        assert_eq!(due_at.len(), want.len(), "{due_at:?}");
        for (a, b) in due_at.iter().zip(&want) {
            assert!((a - b).abs() < 1e-9, "{due_at:?}");
        }
    }

    #[test]
    fn settings_are_validated() {
        let bad = OnlineSettings {
            min_secs: 100.0,
            ..OnlineSettings::default()
        };
        assert!(OnlineData::new(bad).is_err());
        let bad = OnlineSettings {
            refit_every_secs: f64::NAN,
            ..OnlineSettings::default()
        };
        assert!(OnlineData::new(bad).is_err());
        let bad = OnlineSettings {
            holdout_secs: 0.0,
            ..OnlineSettings::default()
        };
        assert!(OnlineData::new(bad).is_err());
    }
}
