//! Resampling logs onto a uniform step, zero-order-hold consistent: the one resampler
//! (GP training data, online learning, stored service flights).
//!
//! A logged sample `(t_j, x_j, u_j)` means: state `x_j` measured at `t_j`, input
//! `u_j` applied from `t_j` until the next sample. Onto the grid `g_k = t_0 + k·dt`
//! the states are interpolated linearly, and each grid step gets the *time-weighted
//! mean* of the inputs applied over `[g_k, g_k + dt)`. Holding the input of the sample
//! at or before `g_k` instead would make the inputs late by half a sample on average
//! whenever grid and samples are out of phase (jittered telemetry) — which the
//! discrepancy workflow then reads as a faster velocity loop than the true one.
//! On a log sampled exactly on the grid both rules agree.

use super::series::UniformSeries;
use crate::model::{Input, State};

/// Why a log cannot be resampled.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResampleError {
    /// The step is not a positive finite number.
    #[error("the step must be finite and > 0")]
    BadStep,
    /// A time, state or input is NaN or infinite.
    #[error("sample {index} is not finite")]
    NonFinite {
        /// Index of the sample.
        index: usize,
    },
    /// Times do not strictly increase.
    #[error("sample times must be strictly increasing (at sample {index})")]
    NotIncreasing {
        /// Index of the offending sample.
        index: usize,
    },
}

impl super::Flight {
    /// The flight resampled onto `t_0 + k·dt_secs` ([`resample_zoh`]).
    pub fn resampled(&self, dt_secs: f64) -> Result<UniformSeries, ResampleError> {
        let samples: Vec<(f64, State, Input)> = self.points().collect();
        resample_zoh(&samples, dt_secs)
    }
}

/// Resamples `(t_secs, state, input)` onto `t_0 + k·dt_secs` up to the last sample
/// time (see the module docs). The last grid step's input window may run past the
/// last sample; the last input is taken to continue.
pub fn resample_zoh(
    samples: &[(f64, State, Input)],
    dt_secs: f64,
) -> Result<UniformSeries, ResampleError> {
    if !(dt_secs.is_finite() && dt_secs > 0.0) {
        return Err(ResampleError::BadStep);
    }
    for (index, (t, x, u)) in samples.iter().enumerate() {
        if !t.is_finite() || x.iter().chain(u.iter()).any(|v| !v.is_finite()) {
            return Err(ResampleError::NonFinite { index });
        }
        if index > 0 && *t <= samples[index - 1].0 {
            return Err(ResampleError::NotIncreasing { index });
        }
    }
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return Ok(UniformSeries::from_checked_parts(
            dt_secs,
            Vec::new(),
            Vec::new(),
        ));
    };
    let (t0, t_last) = (first.0, last.0);
    let tol = 1e-9 * dt_secs;
    let n = ((t_last - t0 + tol) / dt_secs).floor() as usize + 1;
    let mut states = Vec::with_capacity(n);
    let mut inputs = Vec::with_capacity(n);
    // Index of the segment [t_j, t_{j+1}) containing the grid time.
    let mut j = 0;
    for k in 0..n {
        let g = t0 + k as f64 * dt_secs;
        while j + 1 < samples.len() && samples[j + 1].0 <= g + tol {
            j += 1;
        }
        let (ta, xa, _) = samples[j];
        let x = match samples.get(j + 1) {
            Some(&(tb, xb, _)) if g > ta + tol => xa + (xb - xa) * ((g - ta) / (tb - ta)),
            _ => xa,
        };
        states.push(x);
        // ∫ u over [g, g + dt) through the segments it overlaps.
        let end = g + dt_secs;
        let mut acc = Input::zeros();
        let mut i = j;
        let mut from = g;
        loop {
            let seg_end = samples.get(i + 1).map_or(f64::INFINITY, |s| s.0);
            let to = seg_end.min(end);
            if to > from {
                acc += samples[i].2 * (to - from);
            }
            if seg_end >= end - tol || i + 1 >= samples.len() {
                if seg_end < end && i + 1 >= samples.len() {
                    acc += samples[i].2 * (end - to);
                }
                break;
            }
            from = seg_end;
            i += 1;
        }
        inputs.push(acc / dt_secs);
    }
    Ok(UniformSeries::from_checked_parts(dt_secs, states, inputs))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_grid_samples_come_back_unchanged() {
        let s: Vec<_> = (0..20)
            .map(|k| {
                let t = k as f64 * 0.1;
                (
                    t,
                    State::new(t, 0.0, 1.0, 0.0),
                    Input::new(k as f64, -(k as f64)),
                )
            })
            .collect();
        let r = resample_zoh(&s, 0.1).unwrap();
        assert_eq!(r.len(), 20);
        for (k, (x, u)) in r.states().iter().zip(r.inputs()).enumerate() {
            assert!((x[0] - k as f64 * 0.1).abs() < 1e-12);
            assert!((u[0] - k as f64).abs() < 1e-9, "k {k}: {}", u[0]);
            assert!((u[1] + k as f64).abs() < 1e-9);
        }
    }

    #[test]
    fn off_grid_inputs_are_time_weighted_means() {
        // Samples at 0, 0.03, 0.08, 0.13 with inputs 1, 2, 3, 4; grid step 0.05:
        // [0, 0.05): 0.03·1 + 0.02·2 → 1.4;  [0.05, 0.1): 0.03·2 + 0.02·3 → 2.4;
        // [0.1, 0.15): 0.03·3 + 0.02·4 (the last input continues) → 3.4.
        let s = [0.0, 0.03, 0.08, 0.13]
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                (
                    t,
                    State::new(10.0 * t, 0.0, 0.0, 0.0),
                    Input::new(i as f64 + 1.0, 0.0),
                )
            })
            .collect::<Vec<_>>();
        let r = resample_zoh(&s, 0.05).unwrap();
        assert_eq!(r.len(), 3);
        let want = [1.4, 2.4, 3.4];
        for (u, w) in r.inputs().iter().zip(want) {
            assert!((u[0] - w).abs() < 1e-9, "{} vs {w}", u[0]);
        }
        // States interpolate the linear position exactly.
        for (k, x) in r.states().iter().enumerate() {
            assert!((x[0] - 10.0 * 0.05 * k as f64).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_logs_are_refused() {
        let x = State::zeros();
        let u = Input::zeros();
        assert_eq!(
            resample_zoh(&[(0.0, x, u), (0.0, x, u)], 0.1),
            Err(ResampleError::NotIncreasing { index: 1 })
        );
        assert_eq!(
            resample_zoh(&[(0.0, x, Input::new(f64::NAN, 0.0))], 0.1),
            Err(ResampleError::NonFinite { index: 0 })
        );
        assert_eq!(
            resample_zoh(&[(0.0, x, u)], 0.0),
            Err(ResampleError::BadStep)
        );
        assert!(resample_zoh(&[], 0.1).unwrap().is_empty());
    }
}
