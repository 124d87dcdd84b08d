//! The fleet service: axum HTTP + WebSockets around one control session per UAV.
//!
//! - [`app`] builds the router for an [`AppState`]; [`serve`] runs it on a listener
//!   until a [`CancellationToken`] fires, then stops every session and connection
//!   and flushes the flight log. [`launch`]: a whole server from its settings (flight
//!   log, the MPC session factory, viz sink, listener) and its orderly stop.
//! - [`state`]: configuration and the fleet registry ([`AppState`]); `registry`: its
//!   lifecycle (registration, commands and assignments recorded in the database, the
//!   fleet restored at start); `clock`: the server [`Clock`].
//! - [`control`]: the seam to a UAV's control logic ([`ControlSession`]);
//!   [`ncs_session`]: the real one (the core's session); [`learning`]: its background
//!   GP refits.
//! - `session`: the per-UAV session task, which records its flight through narrow
//!   handles (`recorder`: log writer, operator stream, viz sink; [`metrics`]).
//! - [`rest`], [`ws`]: the endpoints; [`auth`]: tokens; [`access`]: the token checks
//!   behind the wrong-token throttle; [`extract`]: extractors answering [`ApiError`]s;
//!   [`error`]: [`ApiError`]; [`status`]: what they show about a UAV.
//! - [`limits`]: the edge's limits ([`limits::EdgeLimits`]) and their bookkeeping;
//!   `http_server`: the accept loop that applies them under the router;
//!   [`inbound_budget`]: the token bucket each UAV socket's frames draw from.
//! - [`alarms`]: the alarm list (raised, acknowledged, cleared), fed by the session
//!   tasks and the faults, announced on the operator stream and in the flight log.
//! - [`operator`]: the operator stream's messages and fan-out;
//!   [`operator_subscription`]: what a listener may subscribe to;
//!   [`operator_summary`]: the compact fleet summary; [`openapi`]: the API document
//!   (`schema`: the schemas of the core's enums it shows);
//!   [`discrepancy`]: the model-discrepancy workflow on a stored flight;
//!   [`import`]: real flight logs (PX4 ULog, flight CSV) into the flight log;
//!   [`flight_export`]: a stored flight as a rerun recording (`.rrd`).
//! - [`separation`]: keeping the fleet apart (the assignment check's 409, the live
//!   monitor's alarms, opt-in resolution by holds); [`separation_alarm`]: the alarms'
//!   and checks' records the operator stream and the metrics show.
//!   [`viz_feed`]: the frames the visualisation sink (rerun) gets; [`dashboard`]: the
//!   operator dashboard's files, built into the binary; [`prometheus`]: `GET /metrics`
//!   ([`metrics`] and the fleet's statuses in Prometheus's text format; `histogram`: its
//!   latency histograms).

pub mod access;
pub mod alarms;
pub mod auth;
mod clock;
pub mod control;
pub mod dashboard;
pub mod discrepancy;
pub mod error;
pub mod extract;
pub mod faults;
pub mod flight_export;
pub mod histogram;
mod http_server;
pub mod import;
pub mod inbound_budget;
pub mod launch;
pub mod learning;
pub mod limits;
pub mod metrics;
pub mod ncs_session;
pub mod openapi;
pub mod operator;
pub mod operator_subscription;
pub mod operator_summary;
pub mod prometheus;
mod recorder;
mod registry;
pub mod rest;
mod schema;
pub mod separation;
pub mod separation_alarm;
mod separation_live;
mod session;
pub mod state;
pub mod status;
pub mod viz_feed;
pub mod ws;

use axum::Json;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::routing::{get, post, put};
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tower_http::trace::TraceLayer;
use utoipa::OpenApi;

pub use clock::Clock;
pub use control::{ControlSession, Refusal, SessionFactory, SessionOutput, UavCommand};
pub use error::{ApiError, ErrorBody};
pub use operator::OperatorMsg;
pub use state::{AppState, ServiceConfig};
pub use status::{SessionStatus, UavStatus};

/// The router: REST under `/api`, WebSockets under `/ws`, the dashboard's own files
/// at `/` ([`dashboard`]: built in, or from `ServiceConfig::web_dir`). Request bodies are limited to
/// `EdgeLimits::max_body_bytes` (413 past it); a route may set its own
/// `DefaultBodyLimit` layer, which wins.
pub fn app(state: AppState) -> Router {
    let web_dir = state.config().web_dir.clone();
    let max_body_bytes = state.config().edge.max_body_bytes;
    let router = Router::new()
        .route("/api/openapi.json", get(openapi_json))
        .route("/api/uavs", get(rest::list_uavs).post(rest::register_uav))
        .route("/api/uavs/{id}", get(rest::get_uav))
        .route("/api/uavs/{id}/trajectory", put(rest::put_trajectory))
        .route("/api/uavs/{id}/command", post(rest::post_command))
        .route("/api/alarms", get(rest::list_alarms))
        .route("/api/alarms/{id}/ack", post(rest::ack_alarm))
        .route("/api/uavs/{id}/priority", put(rest::put_priority))
        .route("/api/metrics", get(rest::get_metrics))
        .route("/metrics", get(prometheus::get_metrics))
        .route("/api/flights", get(rest::list_flights))
        .route(
            "/api/flights/import",
            post(rest::post_import).layer(DefaultBodyLimit::disable()),
        )
        .route("/api/flights/{id}", get(rest::get_flight))
        .route("/api/flights/{id}/samples", get(rest::get_samples))
        .route("/api/flights/{id}/events", get(rest::get_events))
        .route("/api/flights/{id}/export.csv", get(rest::export_csv))
        .route("/api/flights/{id}/export.rrd", get(rest::export_rrd))
        .route(
            "/api/flights/{id}/discrepancy",
            post(rest::post_discrepancy),
        )
        .route("/api/{*rest}", get(api_not_found))
        .route("/ws/uav/{id}", get(ws::uav_ws))
        .route("/ws/operator", get(ws::operator_ws))
        .route("/ws/replay/{flight_id}", get(ws::replay_ws))
        .with_state(state)
        .layer(DefaultBodyLimit::max(max_body_bytes))
        .layer(TraceLayer::new_for_http());
    dashboard::routes(router, web_dir.as_deref()).fallback(not_found)
}

async fn not_found() -> ApiError {
    ApiError::NotFound("no such page".into())
}

async fn openapi_json() -> Json<utoipa::openapi::OpenApi> {
    Json(openapi::ApiDoc::openapi())
}

async fn api_not_found() -> ApiError {
    ApiError::NotFound("no such endpoint".into())
}

/// Serves `app(state)` on `listener` until `shutdown` fires, then shuts down in
/// order: stop accepting, cancel every session and WebSocket task (they send Close
/// frames and record the end of their flights), wait for them, flush the log.
pub async fn serve(
    listener: TcpListener,
    state: AppState,
    shutdown: CancellationToken,
) -> std::io::Result<()> {
    let cancel = state.shutdown_token();
    // Our own token follows the caller's (and can also be fired from inside).
    let forward = {
        let cancel = cancel.clone();
        tokio::spawn(async move {
            tokio::select! {
                _ = shutdown.cancelled() => cancel.cancel(),
                _ = cancel.cancelled() => {}
            }
        })
    };
    let watch = tokio::spawn(faults::watch_log_writer(
        state.log().clone(),
        state.faults().clone(),
        std::time::Duration::from_secs(1),
        cancel.clone(),
    ));
    if let Err(e) = state.separation() {
        cancel.cancel();
        let _ = forward.await;
        let _ = watch.await;
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("separation settings: {e}"),
        ));
    }
    state
        .shared
        .tracker
        .spawn(separation_live::run_monitor(state.clone(), cancel.clone()));
    let config = state.config();
    let result = http_server::run(
        listener,
        app(state.clone()),
        state.shared.connections.clone(),
        config.edge.header_timeout,
        cancel.clone(),
    )
    .await;
    // If the server failed, still stop the sessions cleanly.
    cancel.cancel();
    let _ = forward.await;
    let _ = watch.await;
    let tracker = &state.shared.tracker;
    tracker.close();
    tracker.wait().await;
    if state.log().flush().await.is_err() {
        tracing::warn!("the flight-log writer had already stopped; nothing flushed");
    }
    result
}
