//! The measured flight as the workflow sees it: a [`UniformSeries`] of measured states
//! and the commands logged with them. Nothing else (no truth, no noise levels) is known.

use crate::flight::pieces::typical_step_secs;
use crate::flight::{UniformSeries, resample_zoh};
use crate::model::{Input, State};

use super::error::DiscrepancyError;

/// Fewest samples the workflow accepts (2 s at 100 Hz would be far too little to name
/// anything; this is only the floor below which nothing can be computed).
pub const MIN_SAMPLES: usize = 50;

/// Refuses a flight with fewer than [`MIN_SAMPLES`] samples.
pub fn check_length(flight: &UniformSeries) -> Result<(), DiscrepancyError> {
    if flight.len() < MIN_SAMPLES {
        return Err(DiscrepancyError::InvalidFlight(format!(
            "{} samples, need at least {MIN_SAMPLES}",
            flight.len()
        )));
    }
    Ok(())
}

/// A flight from irregularly timed samples — a stored service flight, logged per
/// telemetry message with network jitter and the odd lost packet: samples not later
/// than their predecessor are dropped (duplicates, reordering), the step is the mean
/// spacing of the ordinary steps (those up to 1.5 × the median; longer ones are lost
/// packets), rounded to 1 ms, and the samples are resampled onto that grid by
/// [`resample_zoh`] (states interpolated, each step's input the time-weighted mean of
/// what was applied over it). Errors on non-finite values, fewer than [`MIN_SAMPLES`]
/// samples, or a gap longer than `max_gap_secs`, which would otherwise become one long
/// interpolated stretch.
pub fn from_irregular_samples(
    samples: &[(f64, State, Input)],
    max_gap_secs: f64,
) -> Result<UniformSeries, DiscrepancyError> {
    let mut kept: Vec<(f64, State, Input)> = Vec::with_capacity(samples.len());
    for &s in samples {
        if kept.last().is_none_or(|last| s.0 > last.0) {
            kept.push(s);
        }
    }
    if kept.len() < MIN_SAMPLES {
        return Err(DiscrepancyError::InvalidFlight(format!(
            "{} samples, need at least {MIN_SAMPLES}",
            kept.len()
        )));
    }
    let mut steps: Vec<f64> = kept.windows(2).map(|w| w[1].0 - w[0].0).collect();
    if let Some((i, gap)) = steps
        .iter()
        .copied()
        .enumerate()
        .find(|&(_, g)| g > max_gap_secs)
    {
        return Err(DiscrepancyError::InvalidFlight(format!(
            "a {gap:.2} s gap in the samples at t = {:.2} s (longest allowed {max_gap_secs} s)",
            kept[i].0
        )));
    }
    steps.sort_by(f64::total_cmp);
    let mean = typical_step_secs(&steps);
    let dt_secs = ((mean * 1000.0).round() / 1000.0).max(1e-3);
    let series =
        resample_zoh(&kept, dt_secs).map_err(|e| DiscrepancyError::InvalidFlight(e.to_string()))?;
    check_length(&series)?;
    Ok(series)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 20 Hz samples with ±5 ms jitter of a flight whose position is linear in time.
    fn jittered(n: usize) -> Vec<(f64, State, Input)> {
        (0..n)
            .map(|k| {
                let t = k as f64 * 0.05 + if k % 2 == 0 { 0.004 } else { -0.003 };
                let u = Input::new(k as f64, 0.0);
                (t, State::new(2.0 * t, -t, 2.0, -1.0), u)
            })
            .collect()
    }

    #[test]
    fn irregular_samples_are_resampled_onto_the_median_step() {
        let mut s = jittered(200);
        // A duplicate and a reordered sample are dropped, not interpolated.
        s.insert(50, s[49]);
        s.insert(80, s[70]);
        let f = from_irregular_samples(&s, 0.25).unwrap();
        assert_eq!(f.dt_secs(), 0.05);
        let t0 = s[0].0;
        for (k, x) in f.states().iter().enumerate() {
            let t = t0 + k as f64 * 0.05;
            assert!(
                (x[0] - 2.0 * t).abs() < 1e-9,
                "k {k}: {} vs {}",
                x[0],
                2.0 * t
            );
            assert!((x[1] + t).abs() < 1e-9);
        }
        // Each grid step's input is the time-weighted mean over the step: the first,
        // [0.004, 0.054), has 43 ms of u = 0 and 7 ms of u = 1.
        assert!(
            (f.inputs()[0][0] - 0.14).abs() < 1e-9,
            "{}",
            f.inputs()[0][0]
        );
        assert!(f.len() >= 198);
    }

    #[test]
    fn gaps_and_bad_values_are_refused() {
        let mut s = jittered(200);
        for p in &mut s[120..] {
            p.0 += 1.0;
        }
        let err = from_irregular_samples(&s, 0.25).unwrap_err();
        assert!(err.to_string().contains("gap"), "{err}");
        let mut s = jittered(200);
        s[10].1[2] = f64::NAN;
        assert!(from_irregular_samples(&s, 0.25).is_err());
        assert!(from_irregular_samples(&jittered(10), 0.25).is_err());
    }
}
