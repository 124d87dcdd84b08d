//! The OpenAPI document served at `/api/openapi.json`.

use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

use super::alarms::{
    Alarm, AlarmChange, AlarmChangeKind, AlarmCounts, AlarmFilter, AlarmKind, AlarmList, AlarmState,
};
use super::control::UavCommand;
use super::discrepancy::{AnalysedStretch, DiscrepancyRequest};
use super::error::ErrorBody;
use super::faults::{Fault, FaultKind};
use super::import::{ImportAnswer, StoredImport};
use super::metrics::{LatencySummary, MetricsSnapshot};
use super::operator::OperatorMsg;
use super::prometheus;
use super::rest;
use super::schema;
use super::separation_alarm::{SeparationAlarm, SeparationMetrics};
use super::status::{SessionStatus, UavStatus};
use crate::store::{Event, Flight, FlightSource, Horizon, Sample};

/// The API description.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "cloudpilot",
        description = "Fleet GP-MPC service. REST and operator endpoints need `Authorization: Bearer <operator token>`. WebSockets: `/ws/uav/{id}` (UAV protocol, see docs/protocol.md), `/ws/operator` and `/ws/replay/{flight_id}?speed=` (OperatorMsg frames; browsers may pass `?token=`)."
    ),
    paths(
        rest::get_metrics,
        rest::list_alarms,
        rest::ack_alarm,
        prometheus::get_metrics,
        rest::list_uavs,
        rest::get_uav,
        rest::register_uav,
        rest::put_trajectory,
        rest::post_command,
        rest::put_priority,
        rest::list_flights,
        rest::get_flight,
        rest::get_samples,
        rest::get_events,
        rest::export_csv,
        rest::export_rrd,
        rest::post_discrepancy,
        rest::post_import,
    ),
    components(schemas(
        UavStatus, SessionStatus, UavCommand, Flight, Sample, Horizon, Event,
        ErrorBody, OperatorMsg, MetricsSnapshot, Fault, FaultKind, LatencySummary, DiscrepancyRequest, AnalysedStretch, ImportAnswer, StoredImport, FlightSource, SeparationAlarm, SeparationMetrics, rest::RegisterUav, rest::RegisteredUav, Alarm, AlarmChange, AlarmChangeKind, AlarmCounts, AlarmFilter, AlarmKind, AlarmList, AlarmState, rest::SetPriority
    )),
    modifiers(&BearerAuth)
)]
pub struct ApiDoc;

struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        // The core's mode, listed once for clients that look it up by name.
        components.schemas.insert(
            "CompensationMode".into(),
            schema::compensation_mode().into(),
        );
        components.schemas.insert(
            "Trajectory".into(),
            utoipa::openapi::schema::Schema::OneOf(schema::trajectory()).into(),
        );
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}
