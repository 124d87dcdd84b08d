//! The adoption check: a candidate effect set replaces the current one only if it
//! predicts data it was not fitted on better than the current set, by more than the noise
//! can explain and by a gain worth having, and its held-out gap is not larger.
//!
//! - **Out-of-fold losses** over the whole flight: the flight is cut into
//!   [`AdoptionSettings::folds`] contiguous blocks; for each block both sets are refitted
//!   on the fit windows that do not touch it (from their fit-part parameters) and score
//!   the open-loop windows inside it ([`AdoptionSettings::score_horizon_secs`] long,
//!   every [`AdoptionSettings::score_stride_secs`]). That gives every window of the flight
//!   an honest prediction, tens of windows where the held-out part alone has a handful.
//! - **The paired test** on those losses: [`crate::stats::paired::paired_gate`]
//!   (Diebold–Mariano with the Harvey–Leybourne–Newbold correction, one-sided, with the
//!   effect-size floor `min_improvement`).
//! - **The held-out veto**: the candidate fitted on the fit part must not have a larger
//!   held-out gap than the current model. A chain of adopted steps therefore never ends
//!   with a held-out gap above the starting model's.

use std::cmp::Ordering;

use serde::{Deserialize, Serialize};

use crate::flight::UniformSeries;
use crate::model::effects::EffectsModel;
use crate::model::evaluate::{window_losses, window_starts};
use crate::physics::Effect;
use crate::stats::paired::{GateOutcome, GateSettings, paired_gate};

use super::fit::{FitProblem, FitSettings, fit};

/// Settings of the adoption check.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdoptionSettings {
    /// Contiguous blocks of the out-of-fold losses (5).
    pub folds: usize,
    /// Open-loop length of a scoring window, s (1.0).
    pub score_horizon_secs: f64,
    /// Spacing of the scoring windows, s (0.5).
    pub score_stride_secs: f64,
    /// The paired test (α = 0.05 one-sided, ≥ 4 windows, ≥ 5 % lower mean loss).
    pub gate: GateSettings,
}

impl Default for AdoptionSettings {
    fn default() -> Self {
        Self {
            folds: 5,
            score_horizon_secs: 1.0,
            score_stride_secs: 0.5,
            gate: GateSettings::default(),
        }
    }
}

/// Why a candidate was not adopted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rejection {
    /// It did not lower the fit part's BIC, or lowered its RSS too little.
    InSample,
    /// Too few out-of-fold windows for the paired test.
    NotEnoughWindows,
    /// The out-of-fold improvement is within the noise (p ≥ α).
    NotSignificant,
    /// Significant, but the mean out-of-fold loss fell by less than the effect-size floor.
    GainTooSmall,
    /// Its held-out gap is larger than the current model's.
    HeldOutWorse,
}

impl Rejection {
    /// The reason in words.
    pub fn describe(self) -> &'static str {
        match self {
            Rejection::InSample => "no better on the fit part (BIC / RSS rule)",
            Rejection::NotEnoughWindows => "too few out-of-fold windows to test",
            Rejection::NotSignificant => "out-of-fold gain within the noise",
            Rejection::GainTooSmall => "out-of-fold gain below the effect-size floor",
            Rejection::HeldOutWorse => "larger held-out gap",
        }
    }
}

/// The evidence on one candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdoptionCheck {
    /// The paired test on the out-of-fold losses (current vs candidate).
    pub out_of_fold: GateOutcome,
    /// Relative reduction of the mean out-of-fold loss, `1 − loss_candidate/loss_current`.
    pub gain: f64,
    /// Held-out gap of the current model, m.
    pub held_out_current_m: f64,
    /// Held-out gap of the candidate fitted on the fit part, m.
    pub held_out_candidate_m: f64,
    /// `None`: adopted.
    pub rejection: Option<Rejection>,
}

/// The windows the check runs on, laid out once per flight.
#[derive(Debug, Clone)]
pub struct AdoptionLayout {
    /// Per block: the fit windows outside it, and the scoring windows inside it.
    folds: Vec<(Vec<usize>, Vec<usize>)>,
    score_horizon: usize,
    score_stride: usize,
    /// Held-out gap windows and their horizon.
    held_out: Vec<usize>,
    gap_horizon: usize,
    settings: AdoptionSettings,
}

impl AdoptionLayout {
    /// The layout for `flight`: fit windows of `fit_horizon` steps (non-overlapping) over
    /// the whole flight, held-out gap windows `held_out` of `gap_horizon` steps.
    pub fn new(
        flight: &UniformSeries,
        fit_horizon: usize,
        held_out: Vec<usize>,
        gap_horizon: usize,
        settings: &AdoptionSettings,
    ) -> Self {
        let dt = flight.dt_secs();
        let steps = |secs: f64| ((secs / dt).round() as usize).max(1);
        let (score_horizon, score_stride) = (
            steps(settings.score_horizon_secs),
            steps(settings.score_stride_secs),
        );
        let n = flight.len();
        let folds = settings.folds.max(2);
        let all_fit = window_starts(0..n, fit_horizon, fit_horizon);
        let folds = (0..folds)
            .map(|f| {
                let lo = f * n / folds;
                let hi = (f + 1) * n / folds;
                let train: Vec<usize> = all_fit
                    .iter()
                    .copied()
                    .filter(|&k| k + fit_horizon < lo || k >= hi)
                    .collect();
                (train, window_starts(lo..hi, score_horizon, score_stride))
            })
            .filter(|(train, test)| !train.is_empty() && !test.is_empty())
            .collect();
        Self {
            folds,
            score_horizon,
            score_stride,
            held_out,
            gap_horizon,
            settings: *settings,
        }
    }

    /// Out-of-fold losses of `effects` (on top of `problem`'s base), refitted per block
    /// from their given parameters; the base alone when `effects` is empty.
    pub fn out_of_fold_losses(
        &self,
        problem: &FitProblem<'_>,
        effects: &[Effect],
        fit_settings: &FitSettings,
    ) -> Vec<f64> {
        let mut losses = Vec::new();
        for (train, test) in &self.folds {
            let fold_problem = FitProblem {
                starts: train.clone(),
                ..problem.clone()
            };
            let refit = if effects.is_empty() {
                Vec::new()
            } else {
                fit(&fold_problem, effects, fit_settings).effects
            };
            match fold_problem.model(&refit) {
                Some(m) => {
                    losses.extend(window_losses(&m, problem.flight, test, self.score_horizon))
                }
                None => losses.extend(test.iter().map(|_| f64::INFINITY)),
            }
        }
        losses
    }

    /// Held-out gap of `model`, m.
    pub fn held_out_gap_m(&self, model: &EffectsModel, flight: &UniformSeries) -> f64 {
        let l = window_losses(model, flight, &self.held_out, self.gap_horizon);
        (l.iter().sum::<f64>() / l.len().max(1) as f64).sqrt()
    }

    /// Compares a candidate with the current set: out-of-fold losses of each (the current
    /// set's may be passed in when already known) and the held-out gaps of their
    /// fit-part fits.
    pub fn check(
        &self,
        current_oof: &[f64],
        candidate_oof: &[f64],
        held_out_current_m: f64,
        held_out_candidate_m: f64,
    ) -> AdoptionCheck {
        let out_of_fold = paired_gate(
            current_oof,
            candidate_oof,
            self.score_horizon,
            self.score_stride,
            &self.settings.gate,
        );
        let gain = if out_of_fold.loss_current_m2 > 0.0 {
            1.0 - out_of_fold.loss_candidate_m2 / out_of_fold.loss_current_m2
        } else {
            0.0
        };
        let rejection = if out_of_fold.windows < self.settings.gate.min_windows.max(2) {
            Some(Rejection::NotEnoughWindows)
        } else if out_of_fold.p_value.partial_cmp(&self.settings.gate.alpha) != Some(Ordering::Less)
        {
            Some(Rejection::NotSignificant)
        } else if !out_of_fold.adopt {
            Some(Rejection::GainTooSmall)
        } else if !matches!(
            held_out_candidate_m.partial_cmp(&held_out_current_m),
            Some(Ordering::Less | Ordering::Equal)
        ) {
            Some(Rejection::HeldOutWorse)
        } else {
            None
        };
        AdoptionCheck {
            out_of_fold,
            gain,
            held_out_current_m,
            held_out_candidate_m,
            rejection,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::nominal::NominalParams;
    use crate::model::{Input, State};
    use crate::physics::{EffectSet, rk4};

    /// 40 s at 50 Hz of the nominal loop with time constants `tau`, with small white
    /// measurement noise on the velocity.
    fn flight(tau: f64, seed: u64) -> UniformSeries {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 0.005).unwrap();
        let dt = 0.02;
        let mut x = State::zeros();
        let (mut states, mut inputs) = (Vec::new(), Vec::new());
        for k in 0..2000 {
            let t = k as f64 * dt;
            let u = Input::new(0.5 * (0.7 * t).sin(), 0.4 * (1.1 * t).cos());
            let mut m = x;
            m[2] += noise.sample(&mut rng);
            m[3] += noise.sample(&mut rng);
            states.push(m);
            inputs.push(u);
            let field = |_: f64, s: &State| {
                State::new(s[2], s[3], (u[0] - s[2]) / tau, (u[1] - s[3]) / tau)
            };
            x = rk4::integrate(&field, t, &x, dt, dt);
        }
        UniformSeries::new(dt, states, inputs).unwrap()
    }

    fn check_tau(flight: &UniformSeries) -> AdoptionCheck {
        let n = flight.len();
        let split = n * 7 / 10;
        let problem = FitProblem {
            flight,
            nominal: NominalParams::default(),
            base: EffectSet::none(),
            starts: window_starts(0..split, 50, 50),
            horizon: 50,
            max_delay_secs: 0.3,
        };
        let layout = AdoptionLayout::new(
            flight,
            50,
            window_starts(split..n, 100, 25),
            100,
            &AdoptionSettings::default(),
        );
        let fs = FitSettings::default();
        let nominal = NominalParams::default();
        let init = Effect::TimeConstant {
            tau_x_secs: nominal.tau_x_secs,
            tau_y_secs: nominal.tau_y_secs,
        };
        let fitted = fit(&problem, &[init], &fs).effects;
        let cur = layout.out_of_fold_losses(&problem, &[], &fs);
        let cand = layout.out_of_fold_losses(&problem, &fitted, &fs);
        let g0 = layout.held_out_gap_m(&problem.model(&[]).unwrap(), flight);
        let g1 = layout.held_out_gap_m(&problem.model(&fitted).unwrap(), flight);
        layout.check(&cur, &cand, g0, g1)
    }

    #[test]
    fn a_real_time_constant_is_adopted_and_a_spurious_one_is_not() {
        // The truth's τ differs from the nominal one by a third: adopted.
        let real = check_tau(&flight(0.6, 1));
        assert!(real.rejection.is_none(), "{real:?}");
        assert!(
            real.out_of_fold.p_value < 1e-3 && real.gain > 0.5,
            "{real:?}"
        );
        // The truth is the nominal model: refitting τ gains nothing worth adopting.
        let nominal = NominalParams::default().tau_x_secs;
        for seed in 0..4 {
            let spurious = check_tau(&flight(nominal, seed));
            assert!(spurious.rejection.is_some(), "seed {seed}: {spurious:?}");
        }
    }
}
