//! The REST API (JSON). Every handler here requires the operator token.

use axum::Json;
use axum::extract::State;
use axum::http::header::{CONTENT_DISPOSITION, CONTENT_TYPE};
use axum::response::IntoResponse;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use crate::store::{Event, Flight, Sample};
use crate::trajectory::Trajectory;
use crate::viz::VizError;

use super::access::{ClientAddr, Operator};
use super::alarms::{Alarm, AlarmList, AlarmQuery};
use super::auth::generate_token;
use super::control::UavCommand;
use super::discrepancy::{DiscrepancyRequest, StoredFlightReport, analyse_stored_flight};
use super::error::{ApiError, ErrorBody};
use super::extract::{ApiBytes, ApiJson, ApiPath, ApiQuery};
use super::flight_export::{ExportError, flight_rrd};
use super::import::{ImportAnswer, ImportQuery, import_request};
use super::metrics::MetricsSnapshot;
use super::schema::AssignRequestSchema;
use super::state::AppState;
use super::status::UavStatus;

fn not_found_uav(id: &str) -> ApiError {
    ApiError::NotFound(format!("no UAV `{id}` is registered"))
}

/// Service metrics: sessions, ticks, tick-to-horizon latency percentiles, flight-log
/// rows written and dropped.
#[utoipa::path(get, path = "/api/metrics", tag = "service",
    responses((status = 200, body = MetricsSnapshot), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn get_metrics(_: Operator, State(state): State<AppState>) -> Json<MetricsSnapshot> {
    Json(state.metrics())
}

/// The alarm list: alarms up and recent ones (cleared, acknowledged or not), newest
/// first, optionally only those in one `state`; and the counts by state.
#[utoipa::path(get, path = "/api/alarms", tag = "alarms",
    params(AlarmQuery),
    responses((status = 200, body = AlarmList), (status = 400, body = ErrorBody), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn list_alarms(
    _: Operator,
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<AlarmQuery>,
) -> Json<AlarmList> {
    Json(state.alarms().list(query.state))
}

/// Acknowledges an alarm as the operator (recorded as `operator@ADDRESS`); the alarm
/// after it. Acknowledging an acknowledged alarm changes nothing.
#[utoipa::path(post, path = "/api/alarms/{id}/ack", tag = "alarms",
    params(("id" = u64, Path, description = "Alarm id")),
    responses((status = 200, body = Alarm), (status = 404, body = ErrorBody), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn ack_alarm(
    _: Operator,
    ClientAddr(addr): ClientAddr,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<u64>,
) -> Result<Json<Alarm>, ApiError> {
    let by = addr.map_or_else(|| "operator".to_owned(), |a| format!("operator@{}", a.ip()));
    state
        .alarms()
        .acknowledge(id, &by)
        .map(Json)
        .map_err(|_| ApiError::NotFound(format!("no alarm {id} (never raised, or pushed out)")))
}

/// List every UAV's status.
#[utoipa::path(get, path = "/api/uavs", tag = "uavs",
    responses((status = 200, body = [UavStatus]), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn list_uavs(_: Operator, State(state): State<AppState>) -> Json<Vec<UavStatus>> {
    Json(state.fleet_status())
}

/// One UAV's status: state, link (τu, τd, clock offset, last seen), failsafe,
/// tracking RMSE, model.
#[utoipa::path(get, path = "/api/uavs/{id}", tag = "uavs",
    params(("id" = String, Path, description = "UAV id")),
    responses((status = 200, body = UavStatus), (status = 404, body = ErrorBody), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn get_uav(
    _: Operator,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<UavStatus>, ApiError> {
    state
        .uav_status(&id)
        .map(Json)
        .ok_or_else(|| not_found_uav(&id))
}

/// Body of `POST /api/uavs`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RegisterUav {
    /// The new UAV's id: 1-64 characters of `[A-Za-z0-9_-]`, starting with a letter or
    /// digit.
    #[schema(pattern = "^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")]
    pub id: String,
    /// Its token: 16-256 printable ASCII characters without spaces, unique (not the
    /// operator's, not another UAV's); generated (48 hex characters) if absent.
    pub token: Option<String>,
    /// Its separation priority: of a conflicting pair the lower one yields (with
    /// resolution on; equal priorities: the id that sorts last). Absent: 0 for a new
    /// UAV, unchanged for a registered one.
    #[serde(default)]
    pub priority: Option<i32>,
}

/// Answer of `POST /api/uavs`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct RegisteredUav {
    /// The UAV id.
    pub id: String,
    /// The UAV's token (shown only here; the server keeps only its hash).
    pub token: String,
}

/// Register a UAV (or replace its token) and get its token.
#[utoipa::path(post, path = "/api/uavs", tag = "uavs", request_body = RegisterUav,
    responses((status = 201, body = RegisteredUav), (status = 400, body = ErrorBody), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn register_uav(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(body): ApiJson<RegisterUav>,
) -> Result<impl IntoResponse, ApiError> {
    let token = body.token.unwrap_or_else(generate_token);
    state
        .register_uav_with(&body.id, &token, body.priority)
        .await?;
    Ok((
        axum::http::StatusCode::CREATED,
        Json(RegisteredUav { id: body.id, token }),
    ))
}

/// Body of `PUT /api/uavs/{id}/trajectory`: a trajectory, or
/// `{"trajectory": ..., "override": true}`.
#[derive(Debug, Clone, PartialEq)]
pub struct AssignTrajectory {
    /// The trajectory.
    pub trajectory: Trajectory,
    /// Accept it although it loses separation with other UAVs.
    pub override_conflicts: bool,
}

impl<'de> Deserialize<'de> for AssignTrajectory {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Wrapped {
            trajectory: Trajectory,
            #[serde(default, rename = "override")]
            override_conflicts: bool,
        }
        let value = serde_json::Value::deserialize(d)?;
        if value.get("trajectory").is_some() {
            let w: Wrapped = serde_json::from_value(value).map_err(serde::de::Error::custom)?;
            Ok(Self {
                trajectory: w.trajectory,
                override_conflicts: w.override_conflicts,
            })
        } else {
            let trajectory = serde_json::from_value(value).map_err(serde::de::Error::custom)?;
            Ok(Self {
                trajectory,
                override_conflicts: false,
            })
        }
    }
}

/// Assign a trajectory. Validated (finite numbers, inside the geofence, within the
/// speed limit; 422 with the reason otherwise) and checked against every other UAV's
/// trajectory: one that comes closer than d_min plus both UAVs' tracking-error margins
/// is refused with 409 (`separation_conflict`, the body's `conflicts` name each other
/// UAV with the time, place and distance of the closest approach), unless the body is
/// `{"trajectory": ..., "override": true}`, which accepts it and records the conflicts
/// as a `separation_override` event.
#[utoipa::path(put, path = "/api/uavs/{id}/trajectory", tag = "uavs",
    params(("id" = String, Path, description = "UAV id")),
    request_body(content = AssignRequestSchema, description = "A trajectory (one of the `kind`s), or `{\"trajectory\", \"override\"}`; unknown fields are refused (422)"),
    responses((status = 204), (status = 400, body = ErrorBody), (status = 409, body = ErrorBody, description = "The trajectory loses separation with other UAVs (`separation_conflict`, with `conflicts`)"), (status = 413, body = ErrorBody), (status = 415, body = ErrorBody), (status = 422, body = ErrorBody), (status = 404, body = ErrorBody), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn put_trajectory(
    _: Operator,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiJson(body): ApiJson<AssignTrajectory>,
) -> Result<axum::http::StatusCode, ApiError> {
    state
        .assign_trajectory_with(&id, body.trajectory, body.override_conflicts)
        .await?;
    Ok(axum::http::StatusCode::NO_CONTENT)
}

/// Send a command: hover, land, GP learning on/off, delay-compensation mode.
#[utoipa::path(post, path = "/api/uavs/{id}/command", tag = "uavs",
    params(("id" = String, Path, description = "UAV id")),
    request_body = UavCommand,
    responses((status = 204), (status = 422, body = ErrorBody), (status = 404, body = ErrorBody), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn post_command(
    _: Operator,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiJson(command): ApiJson<UavCommand>,
) -> Result<axum::http::StatusCode, ApiError> {
    state.command_uav(&id, command).await?;
    Ok(axum::http::StatusCode::NO_CONTENT)
}

/// Body of `PUT /api/uavs/{id}/priority`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SetPriority {
    /// The UAV's separation priority: of a conflicting pair the lower one yields
    /// (resolution); equal priorities: the id that sorts last. Default 0.
    pub priority: i32,
}

/// Set a UAV's separation priority (kept in the registry across restarts).
#[utoipa::path(put, path = "/api/uavs/{id}/priority", tag = "uavs",
    params(("id" = String, Path, description = "UAV id")),
    request_body = SetPriority,
    responses((status = 204), (status = 422, body = ErrorBody), (status = 404, body = ErrorBody), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn put_priority(
    _: Operator,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiJson(body): ApiJson<SetPriority>,
) -> Result<axum::http::StatusCode, ApiError> {
    state.set_priority(&id, body.priority).await?;
    Ok(axum::http::StatusCode::NO_CONTENT)
}

/// List recorded flights, newest first.
#[utoipa::path(get, path = "/api/flights", tag = "flights",
    responses((status = 200, body = [Flight]), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn list_flights(
    _: Operator,
    State(state): State<AppState>,
) -> Result<Json<Vec<Flight>>, ApiError> {
    Ok(Json(state.store().list_flights().await?))
}

async fn flight_or_404(state: &AppState, id: i64) -> Result<Flight, ApiError> {
    state
        .store()
        .get_flight(id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no flight {id}")))
}

/// One recorded flight.
#[utoipa::path(get, path = "/api/flights/{id}", tag = "flights",
    params(("id" = i64, Path, description = "Flight id")),
    responses((status = 200, body = Flight), (status = 404, body = ErrorBody), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn get_flight(
    _: Operator,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<Flight>, ApiError> {
    Ok(Json(flight_or_404(&state, id).await?))
}

/// Time window of `GET /api/flights/{id}/samples`.
#[derive(Debug, Clone, Copy, Deserialize, IntoParams)]
pub struct SampleWindow {
    /// Earliest sample time, s since the flight started (inclusive; default: start).
    pub from: Option<f64>,
    /// Latest sample time, s (inclusive; default: end).
    pub to: Option<f64>,
}

/// A flight's samples with `from <= t_secs <= to`, in time order.
#[utoipa::path(get, path = "/api/flights/{id}/samples", tag = "flights",
    params(("id" = i64, Path, description = "Flight id"), SampleWindow),
    responses((status = 200, body = [Sample]), (status = 404, body = ErrorBody), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn get_samples(
    _: Operator,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(window): ApiQuery<SampleWindow>,
) -> Result<Json<Vec<Sample>>, ApiError> {
    if window.from.is_some_and(|v| !v.is_finite()) || window.to.is_some_and(|v| !v.is_finite()) {
        return Err(ApiError::BadRequest(
            "`from` and `to` must be finite".into(),
        ));
    }
    flight_or_404(&state, id).await?;
    Ok(Json(
        state.store().samples(id, window.from, window.to).await?,
    ))
}

/// A flight's events (link, command, trajectory, failsafe, alarm, ...), in time order.
#[utoipa::path(get, path = "/api/flights/{id}/events", tag = "flights",
    params(("id" = i64, Path, description = "Flight id")),
    responses((status = 200, body = [Event]), (status = 404, body = ErrorBody), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn get_events(
    _: Operator,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<Vec<Event>>, ApiError> {
    flight_or_404(&state, id).await?;
    Ok(Json(state.store().events(id).await?))
}

/// A flight's samples in the flight CSV format (`t,x,y,vx,vy,ux,uy`): one row per
/// accepted telemetry message, so at the UAV's telemetry rate with the link's jitter
/// and gaps, not uniformly sampled (`cloudpilot discrepancy --flight` resamples a
/// stored flight itself).
#[utoipa::path(get, path = "/api/flights/{id}/export.csv", tag = "flights",
    params(("id" = i64, Path, description = "Flight id")),
    responses((status = 200, content_type = "text/csv", body = String), (status = 404, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn export_csv(
    _: Operator,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<impl IntoResponse, ApiError> {
    flight_or_404(&state, id).await?;
    let csv = state.store().export_csv(id).await?;
    Ok(([(CONTENT_TYPE, "text/csv; charset=utf-8")], csv))
}

/// A stored flight as a rerun recording (`.rrd`): the frames the live `--rerun` stream
/// sends (position, reference, predicted horizon, τu, τd, tracking error, failsafe, the
/// flown and desired paths), on the same entity paths (`uav/{id}/…`) and the timeline
/// `flight_time` (seconds since the flight started). Open it with the rerun viewer of the
/// pinned version (docs/rerun.md); two exported flights open side by side.
#[utoipa::path(get, path = "/api/flights/{id}/export.rrd", tag = "flights",
    params(("id" = i64, Path, description = "Flight id")),
    responses(
        (status = 200, content_type = "application/octet-stream", body = Vec<u8>),
        (status = 404, body = ErrorBody),
        (status = 503, description = "this build has no rerun support", body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn export_rrd(
    _: Operator,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<impl IntoResponse, ApiError> {
    flight_or_404(&state, id).await?;
    let bytes = flight_rrd(state.store(), id).await.map_err(|e| match e {
        ExportError::NoFlight(_) => ApiError::NotFound(e.to_string()),
        ExportError::Viz(VizError::NotBuilt) => ApiError::Unavailable(e.to_string()),
        ExportError::Store(e) => e.into(),
        e => ApiError::Internal(e.to_string()),
    })?;
    let disposition = format!("attachment; filename=\"flight-{id}.rrd\"");
    Ok((
        [
            (CONTENT_TYPE, "application/octet-stream".to_owned()),
            (CONTENT_DISPOSITION, disposition),
        ],
        bytes,
    ))
}

/// Import a real flight log: a PX4 ULog (`Content-Type: application/octet-stream`;
/// every airborne, velocity-controlled stretch becomes a flight) or a flight CSV
/// (`text/csv`, any spacing; one flight). The flights then show in `GET /api/flights`
/// (with their `source`), replay, CSV export and the discrepancy workflow. A body over
/// the limit (64 MiB) is a 413; a file that cannot be read is a 422 with the reason,
/// and nothing is stored.
#[utoipa::path(post, path = "/api/flights/import", tag = "flights",
    params(ImportQuery),
    request_body(description = "The file's bytes", content(
        (Vec<u8> = "application/octet-stream"),
        (String = "text/csv"))),
    responses((status = 201, body = ImportAnswer),
        (status = 400, body = ErrorBody, description = "No or an unknown Content-Type, an empty body, a bad `name`"),
        (status = 413, body = ErrorBody, description = "Over the size limit"),
        (status = 422, body = ErrorBody, description = "Not a readable ULog or flight CSV, or no usable flight in it"),
        (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn post_import(
    _: Operator,
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<ImportQuery>,
    headers: axum::http::HeaderMap,
    body: axum::body::Body,
) -> Result<(axum::http::StatusCode, Json<ImportAnswer>), ApiError> {
    let answer = import_request(state.store(), &headers, query, body).await?;
    Ok((axum::http::StatusCode::CREATED, Json(answer)))
}

/// Run the model-discrepancy workflow on a stored flight: where the model and the
/// measured flight disagree, the missing effects named with fitted parameters, the
/// held-out gap before and after, and the new model version. The body is optional:
/// `{"tau_x_secs", "tau_y_secs"}` or `{"model": <model version>}` (default: the
/// nominal 0.3 s time constants). The flight's longest stretch without a 0.5 s gap is
/// analysed; `analysed` says which.
#[utoipa::path(post, path = "/api/flights/{id}/discrepancy", tag = "flights",
    params(("id" = i64, Path, description = "Flight id")),
    request_body(content = DiscrepancyRequest, description = "Optional starting model"),
    responses((status = 200, body = Object, description = "The report: `flight_id`, `analysed`, `effects`, `gap_before`, `gap_after`, ... (the same fields as `cloudpilot discrepancy --json`)"),
        (status = 400, body = ErrorBody), (status = 404, body = ErrorBody), (status = 422, body = ErrorBody), (status = 401, body = ErrorBody)),
    security(("bearer" = [])))]
pub async fn post_discrepancy(
    _: Operator,
    State(state): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiBytes(body): ApiBytes,
) -> Result<Json<StoredFlightReport>, ApiError> {
    let request: DiscrepancyRequest = if body.iter().all(u8::is_ascii_whitespace) {
        DiscrepancyRequest::default()
    } else {
        serde_json::from_slice(&body)
            .map_err(|e| ApiError::BadRequest(format!("invalid request body: {e}")))?
    };
    let start = request.start_model()?;
    let (_, report) = analyse_stored_flight(state.store(), id, start).await?;
    Ok(Json(report))
}
