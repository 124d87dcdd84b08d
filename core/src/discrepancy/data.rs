//! The measured flight as the workflow sees it: uniformly sampled measured states and the
//! commands logged with them. Nothing else (no truth, no noise levels) is known.

use crate::model::{Input, State};
use crate::sim::flight_csv::Flight;

use super::DiscrepancyError;

/// A measured flight: `states[k]` measured at `k·dt_secs`, `inputs[k]` the command held
/// over `[k·dt, (k+1)·dt)`.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredFlight {
    dt_secs: f64,
    states: Vec<State>,
    inputs: Vec<Input>,
}

impl MeasuredFlight {
    /// Fewest samples the workflow accepts (2 s at 100 Hz would be far too little to
    /// name anything; this is only the floor below which nothing can be computed).
    pub const MIN_SAMPLES: usize = 50;

    /// Checks and wraps the samples. Errors if the step is not positive, the lengths
    /// differ, there are too few samples or a value is not finite.
    pub fn new(
        dt_secs: f64,
        states: Vec<State>,
        inputs: Vec<Input>,
    ) -> Result<Self, DiscrepancyError> {
        if !(dt_secs.is_finite() && dt_secs > 0.0) {
            return Err(DiscrepancyError::InvalidFlight(format!(
                "sample step {dt_secs} s is not positive"
            )));
        }
        if states.len() != inputs.len() {
            return Err(DiscrepancyError::InvalidFlight(format!(
                "{} states but {} inputs",
                states.len(),
                inputs.len()
            )));
        }
        if states.len() < Self::MIN_SAMPLES {
            return Err(DiscrepancyError::InvalidFlight(format!(
                "{} samples, need at least {}",
                states.len(),
                Self::MIN_SAMPLES
            )));
        }
        let finite = states.iter().all(|s| s.iter().all(|v| v.is_finite()))
            && inputs.iter().all(|u| u.iter().all(|v| v.is_finite()));
        if !finite {
            return Err(DiscrepancyError::InvalidFlight(
                "a state or input is not finite".to_string(),
            ));
        }
        Ok(Self {
            dt_secs,
            states,
            inputs,
        })
    }

    /// Builds a flight from `(t_secs, state, input)` samples, checking that the sampling
    /// is uniform (within 1 % of the mean step).
    pub fn from_samples(samples: &[(f64, State, Input)]) -> Result<Self, DiscrepancyError> {
        if samples.len() < 2 {
            return Err(DiscrepancyError::InvalidFlight(
                "fewer than two samples".to_string(),
            ));
        }
        let span = samples[samples.len() - 1].0 - samples[0].0;
        let dt_secs = span / (samples.len() - 1) as f64;
        for w in samples.windows(2) {
            let step = w[1].0 - w[0].0;
            if (step - dt_secs).abs() > 0.01 * dt_secs {
                return Err(DiscrepancyError::InvalidFlight(format!(
                    "non-uniform sampling: step {step} s at t = {} s, mean {dt_secs} s",
                    w[0].0
                )));
            }
        }
        Self::new(
            dt_secs,
            samples.iter().map(|s| s.1).collect(),
            samples.iter().map(|s| s.2).collect(),
        )
    }

    /// Builds a flight from irregularly timed samples — a stored service flight,
    /// logged per telemetry message with network jitter and the odd lost packet:
    /// samples not later than their predecessor are dropped (duplicates, reordering),
    /// the step is the mean spacing of the ordinary steps (those up to 1.5 × the
    /// median; longer ones are lost packets), rounded to 1 ms, and the states are
    /// linearly interpolated onto that grid, each grid step's input the time-weighted
    /// mean of what was applied over it ([`crate::model::resample`]).
    /// Errors on non-finite values or a gap longer than `max_gap_secs`, which would
    /// otherwise become one long interpolated stretch.
    pub fn from_irregular_samples(
        samples: &[(f64, State, Input)],
        max_gap_secs: f64,
    ) -> Result<Self, DiscrepancyError> {
        let mut kept: Vec<(f64, State, Input)> = Vec::with_capacity(samples.len());
        for &s in samples {
            if kept.last().is_none_or(|last| s.0 > last.0) {
                kept.push(s);
            }
        }
        if kept.len() < Self::MIN_SAMPLES {
            return Err(DiscrepancyError::InvalidFlight(format!(
                "{} samples, need at least {}",
                kept.len(),
                Self::MIN_SAMPLES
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
        let median = steps[steps.len() / 2];
        // The mean of the ordinary steps: robust to jitter (which makes the median
        // itself land on either side) and to lost packets (the long steps).
        let ordinary: Vec<f64> = steps.into_iter().filter(|&g| g <= 1.5 * median).collect();
        let mean = ordinary.iter().sum::<f64>() / ordinary.len() as f64;
        let dt_secs = ((mean * 1000.0).round() / 1000.0).max(1e-3);
        let series = crate::model::resample::resample_zoh(&kept, dt_secs)
            .map_err(|e| DiscrepancyError::InvalidFlight(e.to_string()))?;
        Self::new(dt_secs, series.states, series.inputs)
    }

    /// Wraps a recorded [`Flight`] (checks uniform sampling and finiteness).
    pub fn from_flight(flight: &Flight) -> Result<Self, DiscrepancyError> {
        let samples: Vec<(f64, State, Input)> = flight.points().collect();
        Self::from_samples(&samples)
    }

    /// Sample step, s.
    pub fn dt_secs(&self) -> f64 {
        self.dt_secs
    }

    /// Measured states.
    pub fn states(&self) -> &[State] {
        &self.states
    }

    /// Logged commands.
    pub fn inputs(&self) -> &[Input] {
        &self.inputs
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Always false (a flight has at least [`MeasuredFlight::MIN_SAMPLES`] samples).
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// Duration, s.
    pub fn duration_secs(&self) -> f64 {
        self.len() as f64 * self.dt_secs
    }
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
        let f = MeasuredFlight::from_irregular_samples(&s, 0.25).unwrap();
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
        let err = MeasuredFlight::from_irregular_samples(&s, 0.25).unwrap_err();
        assert!(err.to_string().contains("gap"), "{err}");
        let mut s = jittered(200);
        s[10].1[2] = f64::NAN;
        assert!(MeasuredFlight::from_irregular_samples(&s, 0.25).is_err());
        assert!(MeasuredFlight::from_irregular_samples(&jittered(10), 0.25).is_err());
    }
}
