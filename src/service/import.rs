//! Importing a real flight log into the flight log, for `POST /api/flights/import` and
//! `cloudpilot import`: a PX4 ULog (every airborne, velocity-controlled stretch becomes
//! a flight, see `import::px4`) or a flight CSV (any spacing; stored as it is, with the
//! warnings `flight::pieces` gives about its gaps and sampling).
//!
//! Parsing a log of a few MB is CPU work, so [`import_bytes`] runs it on the blocking
//! pool; the flights are then stored in one transaction ([`Store::import_flights`]): a
//! file that cannot be read stores nothing.

use cloudpilot_core::flight::{
    DEFAULT_MAX_GAP_SECS, Flight, FlightCsvError, PieceError, Spacing, longest_uniform_piece,
};
use cloudpilot_core::import::px4::{ImportError, Px4ImportSettings, extract_flights};
use cloudpilot_core::ulog::{Ulog, UlogError};

use axum::body::Body;
use axum::http::HeaderMap;
use axum::http::header::{CONTENT_LENGTH, CONTENT_TYPE};
use futures_util::StreamExt;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use crate::store::{FlightSource, ImportedFlight};
use crate::store::{Store, StoreError};

use super::clock::unix_ms;
use super::error::ApiError;

/// Largest file `POST /api/flights/import` accepts, bytes (64 MiB: a long PX4 log at
/// the default logging profile; the real logs we have are about 3 MB).
pub const MAX_IMPORT_BYTES: usize = 64 * 1024 * 1024;

/// The UAV id imported flights are stored under (no live UAV has flown them).
pub const IMPORTED_UAV_ID: &str = "imported";

/// What kind of file is imported.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImportKind {
    /// A PX4 ULog (`.ulg`).
    Ulog,
    /// A flight CSV (`t,x,y,vx,vy,ux,uy`).
    Csv,
}

/// Why a file could not be imported.
#[derive(Debug, thiserror::Error)]
pub enum ImportFileError {
    /// The bytes are not a ULog.
    #[error("not a readable ULog: {0}")]
    Ulog(#[from] UlogError),
    /// The ULog holds no usable flight.
    #[error("{0}")]
    Px4(#[from] ImportError),
    /// The CSV cannot be read.
    #[error("not a readable flight CSV: {0}")]
    Csv(#[from] FlightCsvError),
    /// The CSV holds no usable flight.
    #[error("the CSV holds no usable flight: {0}")]
    Piece(#[from] PieceError),
    /// The flight log refused the samples.
    #[error("storing the flights: {0}")]
    Store(#[from] StoreError),
    /// The parsing task died.
    #[error("the import task failed: {0}")]
    Task(String),
}

impl ImportFileError {
    /// True when the file's content is at fault (the answer is a 4xx); false for the
    /// store or the task (a 500).
    pub fn is_bad_file(&self) -> bool {
        !matches!(self, ImportFileError::Store(_) | ImportFileError::Task(_))
    }
}

/// Every stretch of a PX4 log as a flight to import, with its source (`file` names it).
pub fn ulog_flights(bytes: &[u8], file: &str) -> Result<Vec<ImportedFlight>, ImportFileError> {
    let ulog = Ulog::parse(bytes)?;
    let import = extract_flights(&ulog, &Px4ImportSettings::default())?;
    let count = import.stretches.len();
    Ok(import
        .stretches
        .into_iter()
        .enumerate()
        .map(|(i, s)| {
            let mut warnings = import.warnings.clone();
            warnings.extend(s.warnings);
            let source = FlightSource {
                kind: "ulog".into(),
                file: file.into(),
                stretch: Some(i + 1),
                stretches: Some(count),
                log_start_us: Some(s.span.start_us),
                log_end_us: Some(s.span.end_us),
                setpoint_topic: Some(s.setpoint_topic.into()),
                duration_secs: s.flight.duration_secs(),
                max_speed_mps: s.max_speed_mps,
                warnings,
                label: format!("imported: {file} stretch {} of {count}", i + 1),
            };
            ImportedFlight {
                flight: s.flight,
                source,
            }
        })
        .collect())
}

/// The source of a flight CSV, with `warnings`: what `flight::pieces` said about its
/// gaps and sampling.
pub fn csv_source(file: &str, flight: &Flight, warnings: Vec<String>) -> FlightSource {
    FlightSource {
        kind: "csv".into(),
        file: file.into(),
        stretch: None,
        stretches: None,
        log_start_us: None,
        log_end_us: None,
        setpoint_topic: None,
        duration_secs: flight.duration_secs(),
        max_speed_mps: flight
            .samples
            .iter()
            .map(|s| s.state[2].hypot(s.state[3]))
            .fold(0.0, f64::max),
        warnings,
        label: format!("imported: {file}"),
    }
}

/// A flight CSV (any spacing) as one flight to import; refused when it holds no usable
/// piece. Times are shifted to start at 0.
pub fn csv_flight(bytes: &[u8], file: &str) -> Result<ImportedFlight, ImportFileError> {
    let mut flight = Flight::read_csv_with(bytes, Spacing::Increasing)?;
    let t0 = flight.samples.first().map_or(0.0, |s| s.t_secs);
    for s in &mut flight.samples {
        s.t_secs -= t0;
    }
    let piece = longest_uniform_piece(&flight, DEFAULT_MAX_GAP_SECS)?;
    let source = csv_source(file, &flight, piece.info.warnings);
    Ok(ImportedFlight { flight, source })
}

/// Parses `bytes` (on the blocking pool) and stores every flight in them, started now;
/// returns the stored flights' ids and sources. Nothing is stored on any error.
pub async fn import_bytes(
    store: &Store,
    kind: ImportKind,
    bytes: Vec<u8>,
    file: String,
) -> Result<Vec<StoredImport>, ImportFileError> {
    let started_at_unix_ms = unix_ms();
    let flights = tokio::task::spawn_blocking(move || match kind {
        ImportKind::Ulog => ulog_flights(&bytes, &file),
        ImportKind::Csv => csv_flight(&bytes, &file).map(|f| vec![f]),
    })
    .await
    .map_err(|e| ImportFileError::Task(e.to_string()))??;
    let ids = store
        .import_flights(IMPORTED_UAV_ID, started_at_unix_ms, &flights)
        .await?;
    Ok(ids
        .into_iter()
        .zip(flights)
        .map(|(flight_id, f)| StoredImport {
            flight_id,
            source: f.source,
        })
        .collect())
}

/// One stored flight of an import.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StoredImport {
    /// The new flight's id.
    pub flight_id: i64,
    /// Where it came from: file, stretch, span in the log, warnings.
    pub source: FlightSource,
}

/// The answer of `POST /api/flights/import` (201).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ImportAnswer {
    /// The stored flights, in log order.
    pub flights: Vec<StoredImport>,
}

/// Query of `POST /api/flights/import`.
#[derive(Debug, Clone, Default, Deserialize, IntoParams)]
pub struct ImportQuery {
    /// The file's name, shown in the flight list (default `upload.ulg` or `upload.csv`);
    /// directories are dropped, at most 128 characters.
    pub name: Option<String>,
}

/// Longest file name kept, characters.
const MAX_NAME_CHARS: usize = 128;

/// The kind of file from the request's `Content-Type`.
fn kind_of(headers: &HeaderMap) -> Result<ImportKind, ApiError> {
    let content_type = headers
        .get(CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let essence = content_type
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    match essence.as_str() {
        "application/octet-stream" => Ok(ImportKind::Ulog),
        "text/csv" => Ok(ImportKind::Csv),
        _ => Err(ApiError::BadRequest(format!(
            "Content-Type `{content_type}`: send a PX4 ULog as `application/octet-stream` or a flight CSV as `text/csv`"
        ))),
    }
}

/// The name to record: the last path component of `name`, or the default.
fn file_name(name: Option<&str>, kind: ImportKind) -> Result<String, ApiError> {
    let default = match kind {
        ImportKind::Ulog => "upload.ulg",
        ImportKind::Csv => "upload.csv",
    };
    let name = name
        .map(|n| n.rsplit(['/', '\\']).next().unwrap_or("").trim())
        .filter(|n| !n.is_empty())
        .unwrap_or(default);
    if name.chars().count() > MAX_NAME_CHARS || name.chars().any(char::is_control) {
        return Err(ApiError::BadRequest(format!(
            "`name` must be at most {MAX_NAME_CHARS} printable characters"
        )));
    }
    Ok(name.to_owned())
}

fn too_large() -> ApiError {
    ApiError::PayloadTooLarge(format!(
        "the file is larger than the import limit of {MAX_IMPORT_BYTES} bytes"
    ))
}

/// Reads the body up to [`MAX_IMPORT_BYTES`]: a declared or streamed size over it is a
/// 413 before anything is parsed.
async fn read_limited(headers: &HeaderMap, body: Body) -> Result<Vec<u8>, ApiError> {
    let declared = headers
        .get(CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if declared.is_some_and(|n| n > MAX_IMPORT_BYTES as u64) {
        return Err(too_large());
    }
    let mut bytes = Vec::with_capacity(declared.map_or(0, |n| n as usize));
    let mut stream = body.into_data_stream();
    while let Some(chunk) = stream.next().await {
        let chunk =
            chunk.map_err(|e| ApiError::BadRequest(format!("reading the request body: {e}")))?;
        if bytes.len() + chunk.len() > MAX_IMPORT_BYTES {
            return Err(too_large());
        }
        bytes.extend_from_slice(&chunk);
    }
    if bytes.is_empty() {
        return Err(ApiError::BadRequest("the request body is empty".into()));
    }
    Ok(bytes)
}

/// `POST /api/flights/import`: the body checked and imported; a file that cannot be
/// read is a 422 with the reason and stores nothing.
pub async fn import_request(
    store: &Store,
    headers: &HeaderMap,
    query: ImportQuery,
    body: Body,
) -> Result<ImportAnswer, ApiError> {
    let kind = kind_of(headers)?;
    let file = file_name(query.name.as_deref(), kind)?;
    let bytes = read_limited(headers, body).await?;
    match import_bytes(store, kind, bytes, file).await {
        Ok(flights) => Ok(ImportAnswer { flights }),
        Err(e) if e.is_bad_file() => Err(ApiError::Unprocessable(e.to_string())),
        Err(e) => Err(ApiError::Internal(e.to_string())),
    }
}
