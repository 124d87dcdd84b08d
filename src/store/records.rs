//! Row types of the flight log, as the REST API returns them.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::error::StoreError;

/// A flight to be recorded: one UAV session from connection to shutdown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NewFlight {
    /// The UAV flown.
    pub uav_id: String,
    /// Wall-clock start, Unix ms.
    pub started_at_unix_ms: i64,
    /// Name of the model the MPC uses.
    pub model: String,
    /// The session settings, as JSON.
    pub settings: serde_json::Value,
}

/// A recorded flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Flight {
    /// Flight id.
    pub id: i64,
    /// The UAV flown.
    pub uav_id: String,
    /// Wall-clock start, Unix ms.
    pub started_at_unix_ms: i64,
    /// Wall-clock end, Unix ms; `null` while flying (or if the server died).
    pub ended_at_unix_ms: Option<i64>,
    /// Name of the model the MPC used.
    pub model: String,
    /// The session settings, as JSON.
    #[schema(value_type = Object)]
    pub settings: serde_json::Value,
    /// Number of samples recorded.
    pub sample_count: i64,
    /// Where an imported flight came from; `null` for a live UAV's flight.
    pub source: Option<FlightSource>,
}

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

#[derive(Debug, sqlx::FromRow)]
pub(crate) struct FlightRow {
    id: i64,
    uav_id: String,
    started_at_unix_ms: i64,
    ended_at_unix_ms: Option<i64>,
    model: String,
    settings: String,
    sample_count: i64,
    source: Option<String>,
}

pub(crate) fn parse_json<T: serde::de::DeserializeOwned>(
    column: &'static str,
    text: &str,
) -> Result<T, StoreError> {
    serde_json::from_str(text).map_err(|source| StoreError::CorruptJson { column, source })
}

impl TryFrom<FlightRow> for Flight {
    type Error = StoreError;
    fn try_from(r: FlightRow) -> Result<Self, StoreError> {
        Ok(Flight {
            id: r.id,
            uav_id: r.uav_id,
            started_at_unix_ms: r.started_at_unix_ms,
            ended_at_unix_ms: r.ended_at_unix_ms,
            model: r.model,
            settings: parse_json("settings", &r.settings)?,
            sample_count: r.sample_count,
            source: r
                .source
                .as_deref()
                .map(|text| parse_json("source", text))
                .transpose()?,
        })
    }
}

/// One sample of a flight (one per accepted telemetry message): the measured state, the
/// input applied until the next sample, the link delays and the desired position. The
/// row of the core's `ncs::session_events::LogSample`, placed on the flight's time axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, sqlx::FromRow, ToSchema)]
pub struct Sample {
    /// Flight id.
    pub flight_id: i64,
    /// Time since the flight started, s.
    pub t_secs: f64,
    /// Position, m.
    pub x: f64,
    /// Position, m.
    pub y: f64,
    /// Velocity, m/s.
    pub vx: f64,
    /// Velocity, m/s.
    pub vy: f64,
    /// Velocity command applied, m/s.
    pub ux: f64,
    /// Velocity command applied, m/s.
    pub uy: f64,
    /// Estimated uplink delay, s (`null` until measured).
    pub tau_u_secs: Option<f64>,
    /// Estimated downlink delay, s (`null` until measured).
    pub tau_d_secs: Option<f64>,
    /// Desired position, m.
    pub desired_x: f64,
    /// Desired position, m.
    pub desired_y: f64,
}

/// One control horizon the MPC sent, as a flight-log row. Not the wire type
/// (`ncs::messages::Horizon`): a row belongs to a flight and is placed on its time axis,
/// and this is the shape the API, the operator stream and the dashboard read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Horizon {
    /// Flight id.
    pub flight_id: i64,
    /// Time since the flight started, s.
    pub t_secs: f64,
    /// Sequence number of the horizon message.
    pub seq: i64,
    /// The inputs `U(k)`, `[ux, uy]` m/s, H entries.
    pub inputs: Vec<[f64; 2]>,
    /// The predicted states `X(k)`, `[x, y, vx, vy]`, H entries.
    pub predicted: Vec<[f64; 4]>,
}

#[derive(Debug, sqlx::FromRow)]
pub(crate) struct HorizonRow {
    flight_id: i64,
    t_secs: f64,
    seq: i64,
    inputs: Vec<u8>,
    predicted: Vec<u8>,
    encoding: i64,
}

/// How a horizon's `inputs` and `predicted` are stored (migration 0011).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum HorizonEncoding {
    /// JSON text, `[[ux, uy], ...]` (rows written before migration 0011).
    Json = 0,
    /// Little-endian f64, the steps one after another.
    F64Le = 1,
}

/// `steps` as little-endian f64, one step after another (the BLOB of
/// [`HorizonEncoding::F64Le`]).
pub(crate) fn f64_le_blob<const N: usize>(steps: &[[f64; N]]) -> Vec<u8> {
    let mut out = Vec::with_capacity(steps.len() * N * 8);
    for v in steps.iter().flatten() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The steps of a [`HorizonEncoding::F64Le`] BLOB; `None` unless its length is a
/// whole number of steps.
fn steps_of_f64_le<const N: usize>(blob: &[u8]) -> Option<Vec<[f64; N]>> {
    let step_bytes = N * 8;
    if !blob.len().is_multiple_of(step_bytes) {
        return None;
    }
    blob.chunks_exact(step_bytes)
        .map(|step| {
            let mut out = [0.0; N];
            for (o, b) in out.iter_mut().zip(step.chunks_exact(8)) {
                *o = f64::from_le_bytes(b.try_into().ok()?);
            }
            Some(out)
        })
        .collect()
}

/// A horizon column's steps, in either encoding.
fn horizon_steps<const N: usize>(
    column: &'static str,
    encoding: i64,
    value: &[u8],
) -> Result<Vec<[f64; N]>, StoreError>
where
    Vec<[f64; N]>: serde::de::DeserializeOwned,
{
    if encoding == HorizonEncoding::F64Le as i64 {
        steps_of_f64_le(value).ok_or(StoreError::CorruptBlob { column })
    } else if encoding == HorizonEncoding::Json as i64 {
        serde_json::from_slice(value).map_err(|source| StoreError::CorruptJson { column, source })
    } else {
        Err(StoreError::CorruptBlob { column: "encoding" })
    }
}

impl TryFrom<HorizonRow> for Horizon {
    type Error = StoreError;
    fn try_from(r: HorizonRow) -> Result<Self, StoreError> {
        Ok(Horizon {
            flight_id: r.flight_id,
            t_secs: r.t_secs,
            seq: r.seq,
            inputs: horizon_steps("inputs", r.encoding, &r.inputs)?,
            predicted: horizon_steps("predicted", r.encoding, &r.predicted)?,
        })
    }
}

/// Something that happened in a flight: a command, a failsafe, an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Event {
    /// Flight id.
    pub flight_id: i64,
    /// Time since the flight started, s.
    pub t_secs: f64,
    /// What kind of event (`command`, `trajectory`, `failsafe`, `error`, ...).
    pub kind: String,
    /// Details, as JSON.
    #[schema(value_type = Object)]
    pub detail: serde_json::Value,
}

#[derive(Debug, sqlx::FromRow)]
pub(crate) struct EventRow {
    flight_id: i64,
    t_secs: f64,
    kind: String,
    detail: String,
}

impl TryFrom<EventRow> for Event {
    type Error = StoreError;
    fn try_from(r: EventRow) -> Result<Self, StoreError> {
        Ok(Event {
            flight_id: r.flight_id,
            t_secs: r.t_secs,
            kind: r.kind,
            detail: parse_json("detail", &r.detail)?,
        })
    }
}

/// The flight CSV format: header `t,x,y,vx,vy,ux,uy`, then one row per sample.
/// Numbers are written with Rust's shortest round-trip formatting, so reading the
/// file back gives the stored values exactly.
pub fn samples_to_csv(samples: &[Sample]) -> String {
    let mut out = String::from("t,x,y,vx,vy,ux,uy\n");
    for s in samples {
        // Writing to a String cannot fail.
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{}",
            s.t_secs, s.x, s.y, s.vx, s.vy, s.ux, s.uy
        );
    }
    out
}
