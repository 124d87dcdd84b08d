//! The service's shared state: configuration, the token table, the fleet registry
//! (UAV id → session task handle), and what every session task gets a share of (the
//! clock, the flight log, the operator fan-out, the viz sink, the metrics).

use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};

use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use crate::separation::SeparationError;
use crate::separation::assignment::{AssignmentError, Conflict};
use crate::store::{LogWriter, Store};
use crate::trajectory::TrajectoryLimits;
use crate::viz::{NoViz, VizSink};

use super::alarms::{AlarmChange, Alarms};
use super::auth::{TokenError, Tokens};
use super::clock::Clock;
use super::control::SessionFactory;
use super::error::ApiError;
use super::faults::Faults;
use super::inbound_budget::InboundBudgets;
use super::limits::{AuthThrottle, Connections, EdgeLimits, ThrottleSettings, UavSockets};
use super::metrics::{Metrics, MetricsSnapshot, Totals};
use super::operator::{OperatorMsg, Operators};
use super::recorder::Outlets;
use super::separation::{Separation, SeparationConfig};
use super::session::{SessionCmd, SessionHandle, TaskContext};
use super::status::UavStatus;

/// Service settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceConfig {
    /// Limits every assigned trajectory must respect (geofence, speed).
    pub limits: TrajectoryLimits,
    /// Control period of every session, s. Default 0.1 (10 Hz, the thesis's rate).
    pub tick_period_secs: f64,
    /// Largest UAV message the protocol accepts, bytes. Larger ones (up to
    /// `max_frame_bytes`) get an error message and the connection stays. Default 64 KiB.
    pub max_message_bytes: usize,
    /// Largest WebSocket frame/message the transport reads at all, bytes; past it
    /// the connection is closed (code 1009) and the UAV must reconnect (its session
    /// survives). Default 1 MiB.
    pub max_frame_bytes: usize,
    /// Commands/messages queued per session before the socket reader waits. Default 256.
    pub session_queue: usize,
    /// Messages queued per UAV socket before outgoing messages are dropped. Default 64.
    pub uav_send_queue: usize,
    /// Operator-stream messages kept for slow operator sockets. Default 4096.
    pub operator_buffer: usize,
    /// Directory to serve the dashboard from instead of the copy built into the
    /// binary (development): its `index.html`, `js/`, `css/` and `assets/` are served
    /// at `/`, nothing else of it. Default `None`: the built-in copy.
    pub web_dir: Option<std::path::PathBuf>,
    /// A session whose UAV has had no connection for this long stops ticking until
    /// the UAV returns, s. Default 10.
    pub idle_after_secs: f64,
    /// Limits at the service's edge: connections, timeouts, body size, the
    /// wrong-token throttle.
    pub edge: EdgeLimits,
    /// Tracking RMSE above which the operator stream's summary flags a UAV, m.
    /// Default 0.5 (the separation minimum).
    pub tracking_alarm_m: f64,
    /// Separation between the fleet's UAVs: the assignment check, the live alarms and
    /// the opt-in resolution (docs/separation.md).
    pub separation: SeparationConfig,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self {
            limits: TrajectoryLimits::default(),
            tick_period_secs: 0.1,
            max_message_bytes: 64 * 1024,
            max_frame_bytes: 1024 * 1024,
            session_queue: 256,
            uav_send_queue: 64,
            operator_buffer: 4096,
            web_dir: None,
            idle_after_secs: 10.0,
            edge: EdgeLimits::default(),
            tracking_alarm_m: 0.5,
            separation: SeparationConfig::default(),
        }
    }
}

pub(crate) struct Shared {
    pub config: ServiceConfig,
    /// What each session task gets (the clock, store, outlets, metrics, shutdown).
    pub tasks: TaskContext,
    pub tokens: RwLock<Tokens>,
    pub fleet: Arc<RwLock<BTreeMap<String, SessionHandle>>>,
    pub factory: Arc<dyn SessionFactory>,
    pub tracker: TaskTracker,
    pub next_conn_id: std::sync::atomic::AtomicU64,
    /// Edge limits: open connections, sockets per UAV, the wrong-token throttle.
    pub connections: Arc<Connections>,
    pub uav_sockets: UavSockets,
    pub throttle: AuthThrottle,
    /// Each UAV's inbound budget between its sockets.
    pub inbound_budgets: InboundBudgets,
    /// The separation checks (bad settings: the service refuses to start).
    pub separation: Result<Separation, SeparationError>,
    /// Assignments are checked and handed over one at a time, so two cannot both pass
    /// a check that each would fail against the other.
    pub assigning: tokio::sync::Mutex<()>,
}

/// Everything the handlers share. Cheap to clone.
#[derive(Clone)]
pub struct AppState {
    pub(crate) shared: Arc<Shared>,
}

impl std::fmt::Debug for AppState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AppState").finish_non_exhaustive()
    }
}

/// The pattern UAV ids must match, as documented in docs/protocol.md and the OpenAPI.
pub const UAV_ID_PATTERN: &str = "^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$";

/// UAV ids are path segments, file names of exports and log keys: 1-64 characters of
/// `[A-Za-z0-9_-]`, starting with a letter or digit (so `.`, `..` and `-` are not ids).
pub fn valid_uav_id(id: &str) -> bool {
    let mut bytes = id.bytes();
    bytes.next().is_some_and(|b| b.is_ascii_alphanumeric())
        && id.len() <= 64
        && bytes.all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

pub(crate) fn token_refusal(e: TokenError) -> ApiError {
    match e {
        TokenError::OperatorToken | TokenError::Duplicate => ApiError::Conflict(e.to_string()),
        TokenError::Length(_) | TokenError::Characters => ApiError::BadRequest(e.to_string()),
    }
}

/// An alarm's change goes to every operator-stream listener and, as an `alarm` event,
/// into the current flight of each UAV it concerns (through its session task, which
/// owns the flight; a full queue loses the event, logged).
fn announce_alarm(
    operators: &Operators,
    fleet: &RwLock<BTreeMap<String, SessionHandle>>,
    clock: Clock,
    change: &AlarmChange,
) {
    operators.send(&OperatorMsg::Alarm(change.clone()));
    if change.alarm.uavs.is_empty() {
        return;
    }
    let detail = serde_json::to_value(change).unwrap_or_default();
    let at_nanos = clock.now_nanos();
    let Ok(fleet) = fleet.read() else { return };
    for uav_id in &change.alarm.uavs {
        let Some(handle) = fleet.get(uav_id) else {
            continue;
        };
        let cmd = SessionCmd::Record {
            at_nanos,
            kind: "alarm".into(),
            detail: detail.clone(),
        };
        if handle.tx.try_send(cmd).is_err() {
            tracing::warn!(uav = %uav_id, alarm = change.alarm.id, "session queue full or closed; an alarm event was not recorded");
        }
    }
}

impl AppState {
    /// The state of a service with this configuration, flight log (store + the
    /// writer feeding it), operator token and session factory.
    pub fn new(
        config: ServiceConfig,
        store: Store,
        log: LogWriter,
        operator_token: &str,
        factory: Arc<dyn SessionFactory>,
    ) -> Self {
        Self::with_viz(config, store, log, operator_token, factory, Arc::new(NoViz))
    }

    /// Like [`AppState::new`], also streaming every UAV's samples, horizons and
    /// assigned paths to `viz` (e.g. rerun).
    pub fn with_viz(
        config: ServiceConfig,
        store: Store,
        log: LogWriter,
        operator_token: &str,
        factory: Arc<dyn SessionFactory>,
        viz: Arc<dyn VizSink>,
    ) -> Self {
        let operators = Operators::new(config.operator_buffer);
        let clock = Clock::new();
        let fleet: Arc<RwLock<BTreeMap<String, SessionHandle>>> = Arc::default();
        let alarms = {
            let (operators, fleet) = (operators.clone(), fleet.clone());
            Alarms::new(move |change| announce_alarm(&operators, &fleet, clock, change))
        };
        let faults = {
            let operators = operators.clone();
            Faults::new(move |fault| {
                operators.send(&OperatorMsg::Fault {
                    fault: fault.clone(),
                })
            })
            .with_alarms(alarms.clone())
        };
        let tasks = TaskContext {
            clock,
            alarms,
            tracking_alarm_m: config.tracking_alarm_m,
            store,
            outlets: Outlets {
                log,
                operators,
                viz,
            },
            faults,
            factory: factory.clone(),
            idle_after_secs: config.idle_after_secs,
            metrics: Arc::new(Metrics::default()),
            tick_period_secs: config.tick_period_secs,
            queue: config.session_queue,
            tracking: config.separation.tracking,
            cancel: CancellationToken::new(),
        };
        Self {
            shared: Arc::new(Shared {
                tasks,
                tokens: RwLock::new(Tokens::new(operator_token)),
                fleet,
                factory,
                tracker: TaskTracker::new(),
                next_conn_id: std::sync::atomic::AtomicU64::new(1),
                connections: Arc::new(Connections::new(
                    config.edge.max_connections,
                    config.edge.max_connections_per_ip,
                )),
                uav_sockets: UavSockets::new(usize::MAX, config.edge.max_sockets_per_uav),
                throttle: AuthThrottle::new(ThrottleSettings {
                    failures: config.edge.auth_failures,
                    window: config.edge.auth_failure_window,
                    lockout: config.edge.auth_lockout,
                }),
                inbound_budgets: InboundBudgets::default(),
                separation: Separation::new(config.separation),
                assigning: tokio::sync::Mutex::new(()),
                config,
            }),
        }
    }

    /// The ids of the registered UAVs, sorted.
    pub fn uav_ids(&self) -> Vec<String> {
        self.shared
            .fleet
            .read()
            .map(|f| f.keys().cloned().collect())
            .unwrap_or_default()
    }

    /// One UAV's status, or `None` if it is not registered.
    pub fn uav_status(&self, uav_id: &str) -> Option<UavStatus> {
        let handle = self.handle(uav_id)?;
        let p = handle.published.borrow().clone();
        let now = self.shared.tasks.clock.now_nanos();
        Some(UavStatus {
            id: uav_id.to_owned(),
            connected: p.connected,
            last_seen_secs_ago: p
                .last_seen_nanos
                .map(|t| crate::core::nanos_to_secs(now - t)),
            flight_id: p.flight_id,
            priority: self.separation().map_or(0, |s| s.priority_of(uav_id)),
            separation_alarmed: self.separation_alarmed(uav_id),
            session: p.status,
        })
    }

    /// Every UAV's status, sorted by id.
    pub fn fleet_status(&self) -> Vec<UavStatus> {
        self.uav_ids()
            .iter()
            .filter_map(|id| self.uav_status(id))
            .collect()
    }

    /// Validates `trajectory` against the service's limits and the other UAVs'
    /// trajectories (separation) and hands it to the UAV's session; returns once the
    /// session has taken it. A conflict is refused (409 with the conflicts). The REST
    /// endpoint and the demo both assign trajectories through here.
    pub async fn assign_trajectory(
        &self,
        uav_id: &str,
        trajectory: crate::trajectory::Trajectory,
    ) -> Result<(), ApiError> {
        self.assign_trajectory_with(uav_id, trajectory, false)
            .await
            .map(|_| ())
    }

    /// Like [`AppState::assign_trajectory`]; with `override_conflicts` a conflicting
    /// trajectory is accepted anyway, its conflicts recorded as a
    /// `separation_override` event and returned.
    pub async fn assign_trajectory_with(
        &self,
        uav_id: &str,
        trajectory: crate::trajectory::Trajectory,
        override_conflicts: bool,
    ) -> Result<Vec<Conflict>, ApiError> {
        let handle = self
            .handle(uav_id)
            .ok_or_else(|| ApiError::NotFound(format!("no UAV `{uav_id}` is registered")))?;
        trajectory
            .validate(&self.config().limits)
            .map_err(|e| ApiError::Unprocessable(e.to_string()))?;
        let separation = self
            .separation()
            .map_err(|e| ApiError::Internal(e.to_string()))?;
        let _one_at_a_time = self.shared.assigning.lock().await;
        let now = self.clock().now_nanos();
        let conflicts = separation
            .check_assignment(
                uav_id,
                &trajectory,
                &self.fleet_handles(),
                now,
                override_conflicts,
            )
            .map_err(|e| {
                refusal(
                    e,
                    "; send {\"trajectory\": ..., \"override\": true} to accept it",
                )
            })?;
        // Kept first: an assignment the registry could not record is not made.
        self.store().set_uav_trajectory(uav_id, &trajectory).await?;
        let note = (!conflicts.is_empty()).then(|| {
            (
                "separation_override".to_owned(),
                serde_json::json!({ "conflicts": conflicts }),
            )
        });
        self.hand_trajectory(&handle, trajectory, note).await?;
        separation.forget_hold(uav_id);
        Ok(conflicts)
    }

    /// Assigns many UAVs their trajectories as [`AppState::assign_trajectory`] does one,
    /// with one database transaction for all (a fleet taking off at once would
    /// otherwise wait for the flight log's write lock once per UAV). Each is checked
    /// against the fleet as it stands, not against the other new trajectories of the
    /// batch: for trajectories known to keep apart (the demo's grid cells,
    /// `demo::layout_tests`). The first refusal refuses the whole batch; nothing is
    /// assigned then.
    pub(crate) async fn assign_trajectories(
        &self,
        batch: &[(&str, crate::trajectory::Trajectory)],
    ) -> Result<(), ApiError> {
        let mut handles = Vec::with_capacity(batch.len());
        for (uav_id, trajectory) in batch {
            handles.push(
                self.handle(uav_id).ok_or_else(|| {
                    ApiError::NotFound(format!("no UAV `{uav_id}` is registered"))
                })?,
            );
            trajectory
                .validate(&self.config().limits)
                .map_err(|e| ApiError::Unprocessable(format!("`{uav_id}`: {e}")))?;
        }
        let separation = self
            .separation()
            .map_err(|e| ApiError::Internal(e.to_string()))?;
        let _one_at_a_time = self.shared.assigning.lock().await;
        let now = self.clock().now_nanos();
        let fleet = self.fleet_handles();
        for (uav_id, trajectory) in batch {
            separation
                .check_assignment(uav_id, trajectory, &fleet, now, false)
                .map_err(|e| refusal(e, &format!(" (`{uav_id}`)")))?;
        }
        let records: Vec<(&str, &crate::trajectory::Trajectory)> =
            batch.iter().map(|(id, t)| (*id, t)).collect();
        // Kept first: an assignment the registry could not record is not made.
        self.store().set_uav_trajectories(&records).await?;
        for ((uav_id, trajectory), handle) in batch.iter().zip(&handles) {
            self.hand_trajectory(handle, trajectory.clone(), None)
                .await?;
            separation.forget_hold(uav_id);
        }
        Ok(())
    }

    /// Hands a trajectory to a session (with an event to record after it); returns
    /// once the session has taken it.
    pub(crate) async fn hand_trajectory(
        &self,
        handle: &SessionHandle,
        trajectory: crate::trajectory::Trajectory,
        note: Option<(String, serde_json::Value)>,
    ) -> Result<(), ApiError> {
        let stopped = || ApiError::Unavailable("the UAV's session has stopped".into());
        let (done, wait) = tokio::sync::oneshot::channel();
        handle
            .tx
            .send(SessionCmd::SetTrajectory {
                trajectory,
                note,
                done,
            })
            .await
            .map_err(|_| stopped())?;
        wait.await.map_err(|_| stopped())
    }

    /// Every registered UAV's session handle, sorted by id.
    pub(crate) fn fleet_handles(&self) -> Vec<(String, SessionHandle)> {
        self.shared.fleet.read().map_or_else(
            |_| Vec::new(),
            |f| f.iter().map(|(id, h)| (id.clone(), h.clone())).collect(),
        )
    }

    /// The separation checks, or why the settings are refused.
    pub(crate) fn separation(&self) -> Result<&Separation, &SeparationError> {
        self.shared.separation.as_ref()
    }

    /// Whether `uav_id` is in a pair with a separation alarm up.
    pub fn separation_alarmed(&self, uav_id: &str) -> bool {
        self.separation().is_ok_and(|s| s.is_alarmed(uav_id))
    }

    pub(crate) fn handle(&self, uav_id: &str) -> Option<SessionHandle> {
        self.shared.fleet.read().ok()?.get(uav_id).cloned()
    }

    /// Sessions, ticks, tick-to-horizon latency and the flight log's counters.
    pub fn metrics(&self) -> MetricsSnapshot {
        let log = &self.shared.tasks.outlets.log;
        let (faults, recent_faults) = self.shared.tasks.faults.snapshot();
        MetricsSnapshot {
            sessions: self.shared.fleet.read().map_or(0, |f| f.len()),
            log_written: log.written(),
            log_dropped: log.dropped(),
            log_failed: log.failed(),
            faults,
            recent_faults,
            separation: self
                .separation()
                .map(Separation::metrics)
                .unwrap_or_default(),
            ..self.shared.tasks.metrics.snapshot()
        }
    }

    /// The counters and histograms since start (`GET /metrics`).
    pub fn metric_totals(&self) -> Totals {
        self.shared.tasks.metrics.totals()
    }

    /// Forgets the tick latencies kept so far (the counters keep counting).
    pub fn clear_latencies(&self) {
        self.shared.tasks.metrics.clear_latencies();
    }

    /// The alarm list.
    pub fn alarms(&self) -> &Alarms {
        &self.shared.tasks.alarms
    }

    /// The service's faults (raised by the log-writer watch and the session tasks).
    pub fn faults(&self) -> &Faults {
        &self.shared.tasks.faults
    }

    /// The flight store.
    pub fn store(&self) -> &Store {
        &self.shared.tasks.store
    }

    /// The flight-log writer (its `dropped()` count is the number of records lost
    /// to a full queue).
    pub fn log(&self) -> &LogWriter {
        &self.shared.tasks.outlets.log
    }

    /// The server clock.
    pub fn clock(&self) -> Clock {
        self.shared.tasks.clock
    }

    /// The live operator stream.
    pub(crate) fn operators(&self) -> &Operators {
        &self.shared.tasks.outlets.operators
    }

    /// The service configuration.
    pub fn config(&self) -> &ServiceConfig {
        &self.shared.config
    }

    /// The token that stops every session and connection task. [`super::serve`]
    /// cancels it when its own shutdown token fires.
    pub fn shutdown_token(&self) -> CancellationToken {
        self.shared.tasks.cancel.clone()
    }
}

/// The answer to an assignment the separation check refused: 409 with the conflicts
/// (`hint` appended to the message), or 400 for invalid input.
pub(crate) fn refusal(e: AssignmentError, hint: &str) -> ApiError {
    match e {
        AssignmentError::Conflicts(ref conflicts) => ApiError::SeparationConflict {
            message: format!("{e}{hint}"),
            conflicts: conflicts.clone(),
        },
        AssignmentError::Invalid(e) => ApiError::BadRequest(e.to_string()),
    }
}
