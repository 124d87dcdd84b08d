//! The model-discrepancy workflow on a stored flight, for
//! `POST /api/flights/{id}/discrepancy` and `cloudpilot discrepancy --flight ID --db PATH`.
//!
//! A stored flight is logged per telemetry message (20 Hz by default) with network
//! jitter, the odd lost packet, and a hole wherever the link dropped. The workflow
//! needs uniform samples, so the flight's longest stretch without a hole longer than
//! [`MAX_GAP_SECS`] is resampled onto its own mean step
//! ([`crate::discrepancy::data::from_irregular_samples`]) and analysed; which stretch was used is
//! part of the answer. The analysis is CPU work (about a second for a long flight) and
//! runs on the blocking pool.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::discrepancy::{DiscrepancyReport, DiscrepancySettings, analyse, data};
use crate::flight::{UniformSeries, pieces};
use crate::model::effects::ModelVersion;
use crate::model::nominal::NominalParams;
use crate::model::{Input, State};
use crate::physics::EffectSet;
use crate::store::{Sample, Store};

use super::error::ApiError;

/// Longest hole between two samples inside the analysed stretch, s.
pub const MAX_GAP_SECS: f64 = 0.5;

/// The request body (all optional): the model to start from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DiscrepancyRequest {
    /// Nominal x time constant, s (default 0.3, the service's nominal model).
    pub tau_x_secs: Option<f64>,
    /// Nominal y time constant, s (default 0.3).
    pub tau_y_secs: Option<f64>,
    /// A saved model version (`cloudpilot discrepancy --save-model` output) to start
    /// from instead of the nominal time constants.
    #[schema(value_type = Option<Object>)]
    pub model: Option<ModelVersion>,
}

impl DiscrepancyRequest {
    /// The starting model, validated.
    pub fn start_model(&self) -> Result<ModelVersion, ApiError> {
        if let Some(model) = &self.model {
            if self.tau_x_secs.is_some() || self.tau_y_secs.is_some() {
                return Err(ApiError::BadRequest(
                    "give either `model` or the nominal time constants, not both".into(),
                ));
            }
            return Ok(model.clone());
        }
        let default = NominalParams::default();
        let nominal = NominalParams {
            tau_x_secs: self.tau_x_secs.unwrap_or(default.tau_x_secs),
            tau_y_secs: self.tau_y_secs.unwrap_or(default.tau_y_secs),
        };
        for (name, v) in [
            ("tau_x_secs", nominal.tau_x_secs),
            ("tau_y_secs", nominal.tau_y_secs),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ApiError::Unprocessable(format!(
                    "`{name}` must be a positive number of seconds"
                )));
            }
        }
        Ok(ModelVersion::new(nominal, EffectSet::none(), "nominal"))
    }
}

/// Which part of the flight was analysed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AnalysedStretch {
    /// Start, s since the flight started.
    pub from_secs: f64,
    /// End, s.
    pub to_secs: f64,
    /// The uniform step the samples were resampled onto, s.
    pub dt_secs: f64,
    /// Stored samples in the stretch.
    pub samples: usize,
}

/// The longest run of samples without a hole longer than `max_gap_secs` (times must
/// be in order, as the store returns them): the one covering the most time.
pub fn longest_run(samples: &[Sample], max_gap_secs: f64) -> &[Sample] {
    let times: Vec<f64> = samples.iter().map(|s| s.t_secs).collect();
    let runs = pieces::gap_free_runs(&times, max_gap_secs);
    match pieces::longest_run(&times, &runs) {
        Some(run) => &samples[run],
        None => &samples[..samples.len().min(1)],
    }
}

/// Loads a flight's longest gap-free stretch as a measured [`UniformSeries`].
pub async fn stored_flight(
    store: &Store,
    flight_id: i64,
) -> Result<(UniformSeries, AnalysedStretch), ApiError> {
    if store.get_flight(flight_id).await?.is_none() {
        return Err(ApiError::NotFound(format!("no flight {flight_id}")));
    }
    let samples = store.samples(flight_id, None, None).await?;
    let run = longest_run(&samples, MAX_GAP_SECS);
    let (Some(first), Some(last)) = (run.first(), run.last()) else {
        return Err(ApiError::Unprocessable(format!(
            "flight {flight_id} has no samples"
        )));
    };
    let points: Vec<(f64, State, Input)> = run
        .iter()
        .map(|s| {
            (
                s.t_secs,
                State::new(s.x, s.y, s.vx, s.vy),
                Input::new(s.ux, s.uy),
            )
        })
        .collect();
    let measured = data::from_irregular_samples(&points, MAX_GAP_SECS).map_err(|e| {
        ApiError::Unprocessable(format!(
            "flight {flight_id} cannot be analysed (its longest stretch without a {MAX_GAP_SECS} s gap is {:.1} s): {e}",
            last.t_secs - first.t_secs
        ))
    })?;
    let stretch = AnalysedStretch {
        from_secs: first.t_secs,
        to_secs: last.t_secs,
        dt_secs: measured.dt_secs(),
        samples: run.len(),
    };
    Ok((measured, stretch))
}

/// The workflow's answer for a stored flight: the report (the same JSON as
/// `cloudpilot discrepancy --json`) plus the flight and the stretch analysed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StoredFlightReport {
    /// The flight.
    pub flight_id: i64,
    /// The stretch analysed.
    pub analysed: AnalysedStretch,
    /// The report.
    #[serde(flatten)]
    pub report: DiscrepancyReport,
}

/// Runs the workflow on a stored flight (on the blocking pool).
pub async fn analyse_stored_flight(
    store: &Store,
    flight_id: i64,
    start: ModelVersion,
) -> Result<(UniformSeries, StoredFlightReport), ApiError> {
    let (measured, analysed) = stored_flight(store, flight_id).await?;
    let (measured, report) = tokio::task::spawn_blocking(move || {
        let report = analyse(&measured, &start, &DiscrepancySettings::default());
        (measured, report)
    })
    .await
    .map_err(|e| ApiError::Internal(format!("discrepancy analysis panicked: {e}")))?;
    let mut report = report.map_err(|e| ApiError::Unprocessable(e.to_string()))?;
    report.model.source = format!("discrepancy: stored flight {flight_id}");
    Ok((
        measured,
        StoredFlightReport {
            flight_id,
            analysed,
            report,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64) -> Sample {
        Sample {
            flight_id: 1,
            t_secs: t,
            x: 0.0,
            y: 0.0,
            vx: 0.0,
            vy: 0.0,
            ux: 0.0,
            uy: 0.0,
            tau_u_secs: None,
            tau_d_secs: None,
            desired_x: 0.0,
            desired_y: 0.0,
        }
    }

    #[test]
    fn the_longest_gap_free_run_is_chosen() {
        let times: Vec<f64> = (0..10)
            .map(|k| k as f64 * 0.05)
            .chain((0..30).map(|k| 5.0 + k as f64 * 0.05))
            .chain((0..5).map(|k| 9.0 + k as f64 * 0.05))
            .collect();
        let samples: Vec<Sample> = times.into_iter().map(sample).collect();
        let run = longest_run(&samples, 0.5);
        assert_eq!(run.len(), 30);
        assert_eq!(run[0].t_secs, 5.0);
        assert!(longest_run(&[], 0.5).is_empty());
    }

    #[test]
    fn the_start_model_is_validated() {
        assert!(DiscrepancyRequest::default().start_model().is_ok());
        let bad = DiscrepancyRequest {
            tau_x_secs: Some(-1.0),
            ..DiscrepancyRequest::default()
        };
        assert!(matches!(bad.start_model(), Err(ApiError::Unprocessable(_))));
        let both = DiscrepancyRequest {
            tau_x_secs: Some(0.3),
            model: Some(ModelVersion::new(
                NominalParams::default(),
                EffectSet::none(),
                "x",
            )),
            ..DiscrepancyRequest::default()
        };
        assert!(matches!(both.start_model(), Err(ApiError::BadRequest(_))));
    }
}
