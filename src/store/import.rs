//! Imported flights in the flight log: [`Store::import_flights`] (where each came from
//! is the row type `FlightSource`, the `flights.source` JSON), which stores several flights
//! with all their samples in one transaction (all or nothing), the samples written in
//! multi-row batches.

use sqlx::QueryBuilder;

use cloudpilot_core::flight::Flight;

use super::db::Store;
use super::error::StoreError;
use super::records::FlightSource;

/// Samples per multi-row `INSERT` (10 bound values each; far below SQLite's limit).
const SAMPLES_PER_STATEMENT: usize = 500;

/// The model name an imported flight is stored with: no MPC flew it.
pub const IMPORTED_MODEL: &str = "imported";

/// A flight to import: its samples (time from 0, s) and where they came from.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportedFlight {
    /// The samples.
    pub flight: Flight,
    /// Where they came from.
    pub source: FlightSource,
}

impl Store {
    /// Stores each flight (UAV id `uav_id`, model [`IMPORTED_MODEL`], started at
    /// `started_at_unix_ms` and ended its duration later) with its samples, all in one
    /// transaction: on any error nothing is stored. Returns the new ids, in order.
    /// An imported flight has no desired path: its desired position is the measured one.
    pub async fn import_flights(
        &self,
        uav_id: &str,
        started_at_unix_ms: i64,
        flights: &[ImportedFlight],
    ) -> Result<Vec<i64>, StoreError> {
        let mut tx = self.pool().begin().await?;
        let mut ids = Vec::with_capacity(flights.len());
        for f in flights {
            let source =
                serde_json::to_string(&f.source).map_err(|source| StoreError::CorruptJson {
                    column: "source",
                    source,
                })?;
            let ended = started_at_unix_ms + (f.flight.duration_secs() * 1e3).round() as i64;
            // The id comes from the same counter as a live flight's, so an import
            // never takes an id a live session holds before its row is written.
            let id = self.allocate_flight_id();
            sqlx::query(
                "INSERT INTO flights (id, uav_id, started_at_unix_ms, ended_at_unix_ms, model, settings, source)
                 VALUES (?1, ?2, ?3, ?4, ?5, '{}', ?6)",
            )
            .bind(id)
            .bind(uav_id)
            .bind(started_at_unix_ms)
            .bind(ended)
            .bind(IMPORTED_MODEL)
            .bind(source)
            .execute(&mut *tx)
            .await?;
            for chunk in f.flight.samples.chunks(SAMPLES_PER_STATEMENT) {
                let mut q = QueryBuilder::new(
                    "INSERT INTO samples (flight_id, t_secs, x, y, vx, vy, ux, uy, desired_x, desired_y) ",
                );
                q.push_values(chunk, |mut row, s| {
                    row.push_bind(id)
                        .push_bind(s.t_secs)
                        .push_bind(s.state[0])
                        .push_bind(s.state[1])
                        .push_bind(s.state[2])
                        .push_bind(s.state[3])
                        .push_bind(s.input[0])
                        .push_bind(s.input[1])
                        .push_bind(s.state[0])
                        .push_bind(s.state[1]);
                });
                q.build().execute(&mut *tx).await?;
            }
            ids.push(id);
        }
        tx.commit().await?;
        Ok(ids)
    }
}
