//! Imported flights in the flight log: where each came from ([`FlightSource`], the
//! `flights.source` JSON) and [`Store::import_flights`], which stores several flights
//! with all their samples in one transaction (all or nothing), the samples written in
//! multi-row batches.

use serde::{Deserialize, Serialize};
use sqlx::QueryBuilder;
use utoipa::ToSchema;

use cloudpilot_core::flight::Flight;

use super::db::Store;
use super::error::StoreError;

/// Samples per multi-row `INSERT` (10 bound values each; far below SQLite's limit).
const SAMPLES_PER_STATEMENT: usize = 500;

/// The model name an imported flight is stored with: no MPC flew it.
pub const IMPORTED_MODEL: &str = "imported";

/// Where an imported flight came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FlightSource {
    /// `ulog` (a PX4 log) or `csv` (a flight CSV).
    pub kind: String,
    /// The file's name, without directories.
    pub file: String,
    /// Which stretch of the log, from 1 (`null` for a CSV).
    pub stretch: Option<usize>,
    /// How many stretches the log has (`null` for a CSV).
    pub stretches: Option<usize>,
    /// First time stamp of the stretch in the log's clock, µs (`null` for a CSV).
    pub log_start_us: Option<u64>,
    /// Last time stamp of the stretch in the log's clock, µs.
    pub log_end_us: Option<u64>,
    /// The topic the velocity commands came from (`null` for a CSV).
    pub setpoint_topic: Option<String>,
    /// Duration of the stored samples, s.
    pub duration_secs: f64,
    /// Largest horizontal speed in the flight, m/s (kept as logged, however fast).
    pub max_speed_mps: f64,
    /// What a user should know (damage, dropouts, gaps, non-uniform sampling).
    pub warnings: Vec<String>,
    /// One line for flight lists, e.g. `imported: log_27.ulg stretch 1 of 3`.
    pub label: String,
}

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
            let (id,): (i64,) = sqlx::query_as(
                "INSERT INTO flights (uav_id, started_at_unix_ms, ended_at_unix_ms, model, settings, source)
                 VALUES (?1, ?2, ?3, ?4, '{}', ?5) RETURNING id",
            )
            .bind(uav_id)
            .bind(started_at_unix_ms)
            .bind(ended)
            .bind(IMPORTED_MODEL)
            .bind(source)
            .fetch_one(&mut *tx)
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
