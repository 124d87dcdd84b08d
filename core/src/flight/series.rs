//! A flight on a uniform time grid: the form every model fit, metric and workflow reads.

use crate::model::{Input, State};

use super::csv::Flight;

/// Why samples do not form a uniform series.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SeriesError {
    /// The step is not a positive finite number.
    #[error("sample step {0} s is not finite and > 0")]
    BadStep(f64),
    /// `states` and `inputs` differ in length.
    #[error("{states} states but {inputs} inputs")]
    LengthMismatch {
        /// Number of states.
        states: usize,
        /// Number of inputs.
        inputs: usize,
    },
    /// A state or input is NaN or infinite.
    #[error("sample {index}: a state or input is not finite")]
    NonFinite {
        /// Index of the sample.
        index: usize,
    },
    /// Fewer than two samples where a step has to be measured.
    #[error("fewer than two samples")]
    TooFew,
    /// The sample times are not uniform.
    #[error("non-uniform sampling: step {step_secs} s at t = {t_secs} s, mean {mean_secs} s")]
    NonUniform {
        /// The offending step, s.
        step_secs: f64,
        /// Where it starts, s.
        t_secs: f64,
        /// The mean step, s.
        mean_secs: f64,
    },
}

/// Samples at a uniform step: `states[k]` measured at `t0 + k·dt_secs`, `inputs[k]` the
/// command applied from then until the next sample (zero-order hold). Always as many
/// inputs as states, every value finite, the step finite and positive.
#[derive(Debug, Clone, PartialEq)]
pub struct UniformSeries {
    dt_secs: f64,
    states: Vec<State>,
    inputs: Vec<Input>,
}

impl UniformSeries {
    /// Checks and wraps the samples.
    pub fn new(dt_secs: f64, states: Vec<State>, inputs: Vec<Input>) -> Result<Self, SeriesError> {
        if !(dt_secs.is_finite() && dt_secs > 0.0) {
            return Err(SeriesError::BadStep(dt_secs));
        }
        if states.len() != inputs.len() {
            return Err(SeriesError::LengthMismatch {
                states: states.len(),
                inputs: inputs.len(),
            });
        }
        let bad = states
            .iter()
            .zip(&inputs)
            .position(|(x, u)| x.iter().chain(u.iter()).any(|v| !v.is_finite()));
        if let Some(index) = bad {
            return Err(SeriesError::NonFinite { index });
        }
        Ok(Self::from_checked_parts(dt_secs, states, inputs))
    }

    /// Wraps samples the caller has already checked (the resampler).
    pub(super) fn from_checked_parts(dt_secs: f64, states: Vec<State>, inputs: Vec<Input>) -> Self {
        Self {
            dt_secs,
            states,
            inputs,
        }
    }

    /// Builds a series from `(t_secs, state, input)` samples that are already uniform
    /// (every step within 1 % of the mean step).
    pub fn from_uniform_samples(samples: &[(f64, State, Input)]) -> Result<Self, SeriesError> {
        if samples.len() < 2 {
            return Err(SeriesError::TooFew);
        }
        let span = samples[samples.len() - 1].0 - samples[0].0;
        let dt_secs = span / (samples.len() - 1) as f64;
        for w in samples.windows(2) {
            let step = w[1].0 - w[0].0;
            if (step - dt_secs).abs() > 0.01 * dt_secs {
                return Err(SeriesError::NonUniform {
                    step_secs: step,
                    t_secs: w[0].0,
                    mean_secs: dt_secs,
                });
            }
        }
        Self::new(
            dt_secs,
            samples.iter().map(|s| s.1).collect(),
            samples.iter().map(|s| s.2).collect(),
        )
    }

    /// A recorded [`Flight`] at its own (uniform) sample step.
    pub fn from_flight(flight: &Flight) -> Result<Self, SeriesError> {
        let samples: Vec<(f64, State, Input)> = flight.points().collect();
        Self::from_uniform_samples(&samples)
    }

    /// Sample step, s.
    pub fn dt_secs(&self) -> f64 {
        self.dt_secs
    }

    /// The states, `states()[k]` at `t0 + k·dt`.
    pub fn states(&self) -> &[State] {
        &self.states
    }

    /// The inputs, `inputs()[k]` held over `[k·dt, (k+1)·dt)`.
    pub fn inputs(&self) -> &[Input] {
        &self.inputs
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// True if there are no samples.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// Duration covered by the samples (each holds one step), s.
    pub fn duration_secs(&self) -> f64 {
        self.len() as f64 * self.dt_secs
    }

    /// Splits into the first `round(fraction·len)` samples and the rest.
    pub fn split_at_fraction(&self, fraction: f64) -> (UniformSeries, UniformSeries) {
        let cut = ((self.len() as f64) * fraction.clamp(0.0, 1.0)).round() as usize;
        let part = |r: std::ops::Range<usize>| UniformSeries {
            dt_secs: self.dt_secs,
            states: self.states[r.clone()].to_vec(),
            inputs: self.inputs[r].to_vec(),
        };
        (part(0..cut), part(cut..self.len()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_inconsistent_samples() {
        let x = State::zeros();
        let u = Input::zeros();
        assert_eq!(
            UniformSeries::new(0.0, vec![x], vec![u]),
            Err(SeriesError::BadStep(0.0))
        );
        assert!(matches!(
            UniformSeries::new(0.1, vec![x, x], vec![u]),
            Err(SeriesError::LengthMismatch {
                states: 2,
                inputs: 1
            })
        ));
        assert_eq!(
            UniformSeries::new(0.1, vec![x, x], vec![u, Input::new(0.0, f64::NAN)]),
            Err(SeriesError::NonFinite { index: 1 })
        );
        let jumpy = [(0.0, x, u), (0.1, x, u), (0.25, x, u)];
        assert!(matches!(
            UniformSeries::from_uniform_samples(&jumpy),
            Err(SeriesError::NonUniform { .. })
        ));
        let s =
            UniformSeries::from_uniform_samples(&[(1.0, x, u), (1.1, x, u), (1.2, x, u)]).unwrap();
        assert!((s.dt_secs() - 0.1).abs() < 1e-12);
        let (a, b) = s.split_at_fraction(0.7);
        assert_eq!((a.len(), b.len()), (2, 1));
    }
}
