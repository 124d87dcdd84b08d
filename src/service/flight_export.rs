//! A stored flight as a rerun recording (`.rrd`): `GET /api/flights/{id}/export.rrd` and
//! `cloudpilot export`. The flight log's samples, horizons and failsafe events become the
//! frames the live stream sends ([`crate::viz::stored_flight`]), on the same entity paths
//! and timeline, so a flight can be opened in the viewer after the fact, beside another.

use crate::store::{Store, StoreError};
use crate::viz::{VizError, stored_flight_viz};

/// Why a flight could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// No flight with this id.
    #[error("no flight {0}")]
    NoFlight(i64),
    /// The flight log could not be read.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// rerun could not record it (or this build has no rerun).
    #[error(transparent)]
    Viz(#[from] VizError),
    /// The recording task died.
    #[error("the export task failed: {0}")]
    Task(String),
}

/// The `.rrd` bytes of stored flight `flight_id`, recorded on the blocking pool.
pub async fn flight_rrd(store: &Store, flight_id: i64) -> Result<Vec<u8>, ExportError> {
    let flight = store
        .get_flight(flight_id)
        .await?
        .ok_or(ExportError::NoFlight(flight_id))?;
    let samples = store.samples(flight_id, None, None).await?;
    let horizons = store.horizons(flight_id).await?;
    let events = store.events(flight_id).await?;
    let name = match &flight.source {
        Some(source) => format!("flight {flight_id} ({})", source.label),
        None => format!("flight {flight_id} ({})", flight.uav_id),
    };
    tokio::task::spawn_blocking(move || {
        let viz = stored_flight_viz(&flight.uav_id, &samples, &horizons, &events);
        record(&name, viz)
    })
    .await
    .map_err(|e| ExportError::Task(e.to_string()))?
}

#[cfg(feature = "rerun")]
fn record(name: &str, viz: crate::viz::StoredFlightViz) -> Result<Vec<u8>, ExportError> {
    Ok(crate::viz::rrd_bytes(
        name,
        vec![viz.path],
        viz.frames,
        &crate::viz::RerunSettings::default(),
    )?)
}

#[cfg(not(feature = "rerun"))]
fn record(_: &str, _: crate::viz::StoredFlightViz) -> Result<Vec<u8>, ExportError> {
    Err(VizError::NotBuilt.into())
}
