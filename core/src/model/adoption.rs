//! Whether a candidate model is adopted over the current one: both predict the same
//! held-out open-loop windows, and the candidate is adopted only if its per-window
//! losses are lower by more than the noise can explain ([`crate::stats::paired_gate`],
//! Diebold–Mariano with the HLN correction on the overlapping windows) and by at least
//! the gate's minimum gain. Used by `cloudpilot learn` (base vs base + GP on the
//! held-out part of a flight) and by live refits (the session's model vs the refit on
//! the newest telemetry, which the refit was not fitted on).
//!
//! The held-out data must not have been used to fit the candidate: a validation block
//! inside the training data passes GPs that are several times worse on later data.

use serde::{Deserialize, Serialize};

use super::Dynamics;
use super::evaluate::{OpenLoopSettings, window_losses, window_starts};
use crate::flight::UniformSeries;
use crate::stats::{GateSettings, paired_gate};

/// The held-out windows and the gate (default: 2 s windows every 0.5 s, the gate's
/// defaults).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AdoptionSettings {
    /// The open-loop windows each model predicts.
    pub windows: OpenLoopSettings,
    /// The paired test and its minimum gain.
    pub gate: GateSettings,
}

/// The outcome of [`compare_on_held_out`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adoption {
    /// Whether the candidate is adopted.
    pub adopt: bool,
    /// Why, in one sentence.
    pub reason: String,
    /// One-sided p-value of "the candidate is better" (1 when the test could not run).
    pub p_value: f64,
    /// Held-out windows compared.
    pub windows: usize,
    /// Relative reduction of the mean window loss (the squared open-loop gap),
    /// `1 − loss_candidate / loss_current`; negative when the candidate is worse.
    pub gain: f64,
    /// Mean window loss of the current model, m².
    pub loss_current_m2: f64,
    /// Mean window loss of the candidate, m².
    pub loss_candidate_m2: f64,
}

/// Compares `candidate` with `current` on the open-loop windows of every series in
/// `held_out` (in time order; each series is one contiguous run at the models' step).
pub fn compare_on_held_out(
    current: &dyn Dynamics,
    candidate: &dyn Dynamics,
    held_out: &[UniformSeries],
    settings: &AdoptionSettings,
) -> Adoption {
    let dt = current.dt_secs();
    let horizon = (settings.windows.horizon_secs / dt).round().max(1.0) as usize;
    let stride = (settings.windows.start_every_secs / dt).round().max(1.0) as usize;
    let mut loss_current = Vec::new();
    let mut loss_candidate = Vec::new();
    for series in held_out {
        let starts = window_starts(0..series.len(), horizon, stride);
        loss_current.extend(window_losses(current, series, &starts, horizon));
        loss_candidate.extend(window_losses(candidate, series, &starts, horizon));
    }
    let g = paired_gate(
        &loss_current,
        &loss_candidate,
        horizon,
        stride,
        &settings.gate,
    );
    let gain = if g.loss_current_m2 > 0.0 {
        1.0 - g.loss_candidate_m2 / g.loss_current_m2
    } else if g.loss_candidate_m2 > 0.0 {
        f64::NEG_INFINITY
    } else {
        0.0
    };
    let pct = 100.0 * gain;
    let reason = if g.windows < settings.gate.min_windows.max(2) {
        format!(
            "not enough held-out evidence: {} windows of {} s, the gate needs {}",
            g.windows, settings.windows.horizon_secs, settings.gate.min_windows
        )
    } else if g.adopt {
        format!(
            "predicts {} held-out windows better: loss −{pct:.0} %, p = {:.2e}",
            g.windows, g.p_value
        )
    } else if gain <= 0.0 {
        format!(
            "no better on {} held-out windows: loss {:+.0} %",
            g.windows, -pct
        )
    } else if g.p_value >= settings.gate.alpha {
        format!(
            "the gain on {} held-out windows (loss −{pct:.0} %) is within the noise: p = {:.2} ≥ {}",
            g.windows, g.p_value, settings.gate.alpha
        )
    } else {
        format!(
            "the gain on {} held-out windows (loss −{pct:.1} %) is below the {:.0} % minimum",
            g.windows,
            100.0 * settings.gate.min_improvement
        )
    };
    Adoption {
        adopt: g.adopt,
        reason,
        p_value: g.p_value,
        windows: g.windows,
        gain,
        loss_current_m2: g.loss_current_m2,
        loss_candidate_m2: g.loss_candidate_m2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::nominal::{NominalModel, NominalParams};
    use crate::model::{Input, State};

    /// 30 s of the `tau` model itself at 0.1 s under a varying command.
    fn series_of(tau: f64) -> UniformSeries {
        let m = NominalModel::new(
            NominalParams {
                tau_x_secs: tau,
                tau_y_secs: tau,
            },
            0.1,
        )
        .unwrap();
        let mut x = State::zeros();
        let (mut xs, mut us) = (Vec::new(), Vec::new());
        for k in 0..300 {
            let t = k as f64 * 0.1;
            let u = Input::new(0.5 * (0.9 * t).sin(), 0.4 * (0.6 * t).cos());
            xs.push(x);
            us.push(u);
            x = m.step(&x, &u);
        }
        UniformSeries::new(0.1, xs, us).unwrap()
    }

    fn nominal(tau: f64) -> NominalModel {
        NominalModel::new(
            NominalParams {
                tau_x_secs: tau,
                tau_y_secs: tau,
            },
            0.1,
        )
        .unwrap()
    }

    #[test]
    fn the_true_model_is_adopted_and_a_wrong_one_is_not() {
        let data = [series_of(0.5)];
        let s = AdoptionSettings::default();
        let better = compare_on_held_out(&nominal(0.3), &nominal(0.5), &data, &s);
        assert!(better.adopt, "{better:?}");
        assert!(better.loss_candidate_m2 < 1e-20 && better.gain > 0.99);
        // 30 s: 2 s windows every 0.5 s whose end stays inside.
        assert_eq!(better.windows, 56);
        let worse = compare_on_held_out(&nominal(0.5), &nominal(0.3), &data, &s);
        assert!(!worse.adopt && worse.gain < 0.0, "{worse:?}");
        assert!(worse.reason.starts_with("no better"), "{}", worse.reason);
        // The same model is never adopted over itself.
        let same = compare_on_held_out(&nominal(0.5), &nominal(0.5), &data, &s);
        assert!(!same.adopt, "{same:?}");
    }

    #[test]
    fn too_little_held_out_data_keeps_the_current_model() {
        let short = series_of(0.5);
        let short = UniformSeries::new(
            0.1,
            short.states()[..30].to_vec(),
            short.inputs()[..30].to_vec(),
        )
        .unwrap();
        let a = compare_on_held_out(
            &nominal(0.3),
            &nominal(0.5),
            &[short],
            &AdoptionSettings::default(),
        );
        assert!(!a.adopt && a.windows < 4, "{a:?}");
        assert!(a.reason.starts_with("not enough"), "{}", a.reason);
    }
}
