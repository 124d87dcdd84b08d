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

    /// Wraps a recorded [`Flight`] (checks uniform sampling and finiteness).
    pub fn from_flight(flight: &Flight) -> Result<Self, DiscrepancyError> {
        let samples: Vec<(f64, State, Input)> = flight
            .samples
            .iter()
            .map(|s| (s.t_secs, s.state, s.input))
            .collect();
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
