//! The adoption gate: does a candidate model predict held-out data better than the current
//! model by more than the noise can explain?
//!
//! Both models predict the same held-out open-loop windows (same starts, same horizon);
//! each window gives a loss (its mean squared position error, so the mean loss is the
//! squared gap). The per-window differences `d_i = loss_current − loss_candidate` of
//! windows that overlap are correlated (a window of horizon `H` started every `S`
//! shares `H − S` of its samples with the next), so a plain t-test on them overstates the
//! evidence. The statistic is **Diebold–Mariano** (1995): `d̄ / √(LRV/n)` with the
//! long-run variance `LRV = γ₀ + 2 Σ_{k≤L} γ_k` over the `L = ⌈H/S⌉ − 1` lags the
//! overlap correlates (Bartlett weights `1 − k/(L+1)` if that is not positive),
//! with Harvey, Leybourne & Newbold's (1997) small-sample correction and a Student t
//! with `n − 1` degrees of freedom. One-sided: the candidate must be better.
//!
//! Fewer than [`GateSettings::min_windows`] windows is "not enough evidence", never
//! adoption; a significant gain smaller than [`GateSettings::min_improvement`] of the
//! loss is not adopted either.

use serde::{Deserialize, Serialize};

use super::descriptive::mean;
use super::distributions::student_t_upper_tail;

/// Settings of the gate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GateSettings {
    /// One-sided significance level (0.05).
    pub alpha: f64,
    /// Fewest held-out windows the test runs on (4).
    pub min_windows: usize,
    /// Least relative reduction of the mean loss (the squared gap) worth adopting (0.05):
    /// with hundreds of windows a negligible but consistent gain is significant.
    pub min_improvement: f64,
}

impl Default for GateSettings {
    fn default() -> Self {
        Self {
            alpha: 0.05,
            min_windows: 4,
            min_improvement: 0.05,
        }
    }
}

/// The outcome of one paired comparison.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GateOutcome {
    /// Windows compared.
    pub windows: usize,
    /// Lags in the long-run variance.
    pub lags: usize,
    /// Mean loss of the current model (squared gap), m².
    pub loss_current_m2: f64,
    /// Mean loss of the candidate, m².
    pub loss_candidate_m2: f64,
    /// The corrected Diebold–Mariano statistic (positive: candidate better).
    pub statistic: f64,
    /// One-sided p-value (1 when the test could not run).
    pub p_value: f64,
    /// Whether the candidate passes at the settings' level.
    pub adopt: bool,
}

/// Compares per-window losses of the current model and a candidate on the same windows
/// (in time order, started every `stride` samples, each `horizon` samples long).
pub fn paired_gate(
    loss_current: &[f64],
    loss_candidate: &[f64],
    horizon: usize,
    stride: usize,
    settings: &GateSettings,
) -> GateOutcome {
    let n = loss_current.len().min(loss_candidate.len());
    let d: Vec<f64> = (0..n)
        .map(|i| loss_current[i] - loss_candidate[i])
        .collect();
    let lags = horizon.div_ceil(stride.max(1)).saturating_sub(1);
    let lags = lags.min(n.saturating_sub(2));
    let mut out = GateOutcome {
        windows: n,
        lags,
        loss_current_m2: mean(loss_current[..n].iter().copied()),
        loss_candidate_m2: mean(loss_candidate[..n].iter().copied()),
        statistic: 0.0,
        p_value: 1.0,
        adopt: false,
    };
    if n < settings.min_windows.max(2) {
        return out;
    }
    let dbar = mean(d.iter().copied());
    let gamma = |k: usize| -> f64 {
        (k..n)
            .map(|i| (d[i] - dbar) * (d[i - k] - dbar))
            .sum::<f64>()
            / n as f64
    };
    // Rectangular weights (exact for the MA(L) that overlap makes); Bartlett's if that
    // is not positive.
    let g: Vec<f64> = (0..=lags).map(gamma).collect();
    let mut lrv = g[0] + 2.0 * g[1..].iter().sum::<f64>();
    if lrv <= 0.0 {
        lrv = g[0];
        for (k, gk) in g.iter().enumerate().skip(1) {
            lrv += 2.0 * (1.0 - k as f64 / (lags as f64 + 1.0)) * gk;
        }
    }
    if lrv <= 0.0 {
        // All differences equal: a sure improvement if positive.
        out.statistic = if dbar > 0.0 { f64::INFINITY } else { 0.0 };
        out.p_value = if dbar > 0.0 { 0.0 } else { 1.0 };
        out.adopt = dbar > 0.0
            && out.loss_candidate_m2 <= (1.0 - settings.min_improvement) * out.loss_current_m2;
        return out;
    }
    let dm = dbar / (lrv / n as f64).sqrt();
    // HLN: scale by √((n + 1 − 2h + h(h − 1)/n) / n), h = lags + 1 (the forecast horizon
    // in windows); when that is not positive the sample is too short to correct.
    let h = (lags + 1) as f64;
    let nf = n as f64;
    let c = (nf + 1.0 - 2.0 * h + h * (h - 1.0) / nf) / nf;
    if c <= 0.0 {
        return out;
    }
    out.statistic = dm * c.sqrt();
    out.p_value = student_t_upper_tail(out.statistic, nf - 1.0);
    out.adopt = out.p_value < settings.alpha
        && out.loss_candidate_m2 <= (1.0 - settings.min_improvement) * out.loss_current_m2;
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// Losses of two equally good models on overlapping windows: an MA(3) difference.
    fn ma_losses(seed: u64, n: usize, shift: f64) -> (Vec<f64>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let z = Normal::new(0.0, 1.0).unwrap();
        let e: Vec<f64> = (0..n + 3).map(|_| z.sample(&mut rng)).collect();
        let cur: Vec<f64> = (0..n).map(|_| 10.0).collect();
        let cand: Vec<f64> = (0..n)
            .map(|i| 10.0 - shift + (e[i] + e[i + 1] + e[i + 2] + e[i + 3]) / 2.0)
            .collect();
        (cur, cand)
    }

    #[test]
    fn false_adoption_rate_is_near_alpha_under_overlap() {
        let settings = GateSettings::default();
        let runs = 2000;
        let adopted = (0..runs)
            .filter(|&s| {
                let (a, b) = ma_losses(s, 40, 0.0);
                paired_gate(&a, &b, 4, 1, &settings).adopt
            })
            .count();
        let rate = adopted as f64 / runs as f64;
        // A naive t-test on these MA(3) differences adopts ≈ 20 % of the time.
        assert!(rate < 0.085, "false adoption rate {rate}");
        let (a, b) = ma_losses(7, 40, 2.0);
        assert!(paired_gate(&a, &b, 4, 1, &settings).adopt);
    }

    #[test]
    fn too_few_windows_never_adopt() {
        let g = paired_gate(
            &[1.0, 1.0, 1.0],
            &[0.1, 0.1, 0.1],
            4,
            1,
            &GateSettings::default(),
        );
        assert!(!g.adopt && g.p_value == 1.0);
    }
}
