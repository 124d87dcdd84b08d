//! Keeping the fleet apart, in the service: the assignment check (a new trajectory
//! against every other UAV's, refused with 409 unless overridden) and the live monitor
//! (every control period, the sessions' predicted paths through the core's
//! `LiveChecker`, alarms raised and cleared as events, operator-stream messages and
//! metrics, and with resolution on, holds and releases handed to the sessions).
//!
//! The core holds the checks (`crate::separation`, docs/separation.md); this module
//! gathers what they need from the sessions' published views and the server clock.

use std::collections::{BTreeSet, VecDeque};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::core::{Nanos, nanos_to_secs};
use crate::separation::alarm::{AlarmBook, AlarmEvent};
use crate::separation::assignment::{Assigned, AssignmentError, Conflict, check_assignment};
use crate::separation::live::{HorizonView, LiveChecker};
use crate::separation::resolution::{Resolution, Resolver};
use crate::separation::tracking::TrackingErrorSettings;
use crate::separation::{SeparationError, SeparationSettings};
use crate::trajectory::Trajectory;

use super::operator::OperatorMsg;
use super::session::{SessionCmd, SessionHandle};
use super::state::AppState;

/// Check costs kept for the metrics' percentiles.
const COST_WINDOW: usize = 1_000;

/// How the service keeps its fleet apart.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SeparationConfig {
    /// `d_min`, look-ahead, sampling step, hysteresis of the checks and alarms.
    pub settings: SeparationSettings,
    /// How a UAV's tracking-error margin is measured (95th percentile over 30 s).
    pub tracking: TrackingErrorSettings,
    /// Resolution: the lower-priority UAV of an alarmed pair holds until the alarm
    /// clears. Default off.
    pub resolve: bool,
}

impl SeparationConfig {
    /// Checks every setting.
    pub fn validate(&self) -> Result<(), SeparationError> {
        self.settings.validate()?;
        self.tracking.validate()
    }
}

/// One change of the separation alarms, as the operator stream sends it
/// (`"type": "separation"`) and the flight log records it (`separation_alarm`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SeparationAlarm {
    /// `raised` (a loss of separation is predicted) or `cleared`.
    pub state: String,
    /// The pair, in id order.
    pub uav_a: String,
    /// The pair's other UAV.
    pub uav_b: String,
    /// Seconds from now to the predicted closest approach (raised only).
    pub closest_in_secs: Option<f64>,
    /// Seconds from now to the predicted loss of separation (raised only).
    pub first_loss_in_secs: Option<f64>,
    /// The predicted closest distance, m (raised only).
    pub min_distance_m: Option<f64>,
    /// The separation the pair needs, `d_min` plus both margins, m (raised only).
    pub required_m: Option<f64>,
    /// Where `uav_a` is predicted at the closest approach, `[x, y]` m (raised only).
    pub a_at_m: Option<[f64; 2]>,
    /// Where `uav_b` is predicted then (raised only).
    pub b_at_m: Option<[f64; 2]>,
    /// Every UAV in an alarmed pair after this change, sorted.
    pub alarmed_uavs: Vec<String>,
}

/// The separation checks' counters (`GET /api/metrics`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct SeparationMetrics {
    /// Alarms up now.
    pub alarms_active: usize,
    /// Alarms raised since start.
    pub alarms_raised: u64,
    /// Alarms cleared since start.
    pub alarms_cleared: u64,
    /// Holds started by resolution since start.
    pub holds: u64,
    /// Assignments refused for a conflict (409).
    pub assignments_refused: u64,
    /// Conflicting assignments accepted with `"override": true`.
    pub assignments_overridden: u64,
    /// Live checks run (one per control period).
    pub checks: u64,
    /// Pairs the newest live check compared.
    pub pairs_compared: usize,
    /// Median cost of the recent live checks (alarms and resolution included), µs.
    pub check_p50_us: f64,
    /// Largest recent cost, µs.
    pub check_max_us: f64,
}

struct Monitor {
    checker: LiveChecker,
    alarms: AlarmBook,
    resolver: Resolver,
    /// UAVs with a view in the previous check.
    seen: BTreeSet<String>,
    costs_us: VecDeque<u32>,
    pairs_compared: usize,
}

/// The service's separation state: settings, the live monitor, counters.
pub(crate) struct Separation {
    config: SeparationConfig,
    monitor: Mutex<Monitor>,
    raised: AtomicU64,
    cleared: AtomicU64,
    holds: AtomicU64,
    refused: AtomicU64,
    overridden: AtomicU64,
    checks: AtomicU64,
}

impl Separation {
    /// The state for `config`; bad settings are refused.
    pub fn new(config: SeparationConfig) -> Result<Self, SeparationError> {
        config.validate()?;
        Ok(Self {
            monitor: Mutex::new(Monitor {
                checker: LiveChecker::new(config.settings)?,
                alarms: AlarmBook::new(&config.settings)?,
                resolver: Resolver::new(),
                seen: BTreeSet::new(),
                costs_us: VecDeque::new(),
                pairs_compared: 0,
            }),
            config,
            raised: AtomicU64::new(0),
            cleared: AtomicU64::new(0),
            holds: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            overridden: AtomicU64::new(0),
            checks: AtomicU64::new(0),
        })
    }

    /// The counters.
    pub fn metrics(&self) -> SeparationMetrics {
        let (active, mut costs, pairs) = self.monitor.lock().map_or((0, Vec::new(), 0), |m| {
            (
                m.alarms.active().count(),
                m.costs_us.iter().copied().collect::<Vec<_>>(),
                m.pairs_compared,
            )
        });
        costs.sort_unstable();
        let p50 = costs.get(costs.len().saturating_sub(1) / 2).copied();
        SeparationMetrics {
            alarms_active: active,
            alarms_raised: self.raised.load(Ordering::Relaxed),
            alarms_cleared: self.cleared.load(Ordering::Relaxed),
            holds: self.holds.load(Ordering::Relaxed),
            assignments_refused: self.refused.load(Ordering::Relaxed),
            assignments_overridden: self.overridden.load(Ordering::Relaxed),
            checks: self.checks.load(Ordering::Relaxed),
            pairs_compared: pairs,
            check_p50_us: p50.map_or(0.0, f64::from),
            check_max_us: costs.last().copied().map_or(0.0, f64::from),
        }
    }

    /// Whether `uav_id` is in an alarmed pair.
    pub fn is_alarmed(&self, uav_id: &str) -> bool {
        self.monitor
            .lock()
            .is_ok_and(|m| m.alarms.is_alarmed(uav_id))
    }

    /// Checks `trajectory` for `uav_id` (starting at `now`) against every other UAV's
    /// assigned trajectory in `fleet`. `Ok(conflicts)`: none, or accepted because
    /// `override_conflicts` (counted; the caller records them); `Err` with the
    /// conflicts (409) or the invalid input (400).
    pub fn check_assignment(
        &self,
        uav_id: &str,
        trajectory: &Trajectory,
        fleet: &[(String, SessionHandle)],
        now_nanos: Nanos,
        override_conflicts: bool,
    ) -> Result<Vec<Conflict>, AssignmentError> {
        let views: Vec<_> = fleet
            .iter()
            .map(|(id, h)| (id.as_str(), h.published.borrow().separation.clone()))
            .collect();
        let margin_of = |id: &str| {
            views
                .iter()
                .find(|(other, _)| *other == id)
                .map_or(self.config.tracking.unknown_error_m, |(_, v)| v.margin_m)
        };
        let new = Assigned {
            uav_id,
            trajectory,
            start_server_nanos: now_nanos,
            margin_m: margin_of(uav_id),
        };
        let others: Vec<Assigned<'_>> = views
            .iter()
            .filter_map(|(id, v)| {
                let (trajectory, start) = v.assigned.as_ref()?;
                Some(Assigned {
                    uav_id: id,
                    trajectory,
                    start_server_nanos: *start,
                    margin_m: v.margin_m,
                })
            })
            .collect();
        match check_assignment(&new, &others, now_nanos, &self.config.settings) {
            Ok(()) => Ok(Vec::new()),
            Err(AssignmentError::Conflicts(c)) if override_conflicts => {
                self.overridden.fetch_add(1, Ordering::Relaxed);
                Ok(c)
            }
            Err(e) => {
                if matches!(e, AssignmentError::Conflicts(_)) {
                    self.refused.fetch_add(1, Ordering::Relaxed);
                }
                Err(e)
            }
        }
    }

    /// A new assignment ends any hold of `uav_id`.
    pub fn forget_hold(&self, uav_id: &str) {
        if let Ok(mut m) = self.monitor.lock() {
            m.resolver.forget(uav_id);
        }
    }
}

/// A view's owned data for one check.
struct Entry {
    uav_id: String,
    handle: SessionHandle,
    t0_server_nanos: Nanos,
    dt_secs: f64,
    positions_m: Vec<[f64; 2]>,
    margin_m: f64,
}

/// The fleet's entries at `now`. A path that ended before `now` (the session has not
/// planned since) becomes its last position held over the same span from now, so the
/// pair is still compared.
fn entries(fleet: Vec<(String, SessionHandle)>, now_nanos: Nanos) -> Vec<Entry> {
    fleet
        .into_iter()
        .filter_map(|(uav_id, handle)| {
            let view = handle.published.borrow().separation.clone();
            let path = view.path?;
            let last = *path.positions_m.last()?;
            let steps = path.positions_m.len().saturating_sub(1).max(1);
            let span_nanos = crate::core::secs_to_nanos(path.dt_secs * steps as f64);
            let (t0, positions_m) = if path.t0_server_nanos + span_nanos <= now_nanos {
                (now_nanos, vec![last; steps + 1])
            } else {
                (path.t0_server_nanos, path.positions_m)
            };
            Some(Entry {
                uav_id,
                handle,
                t0_server_nanos: t0,
                dt_secs: path.dt_secs,
                positions_m,
                margin_m: view.margin_m,
            })
        })
        .collect()
}

fn alarm_message(event: &AlarmEvent, now_nanos: Nanos, alarmed: &[String]) -> SeparationAlarm {
    let in_secs = |t: Nanos| nanos_to_secs(t - now_nanos);
    match event {
        AlarmEvent::Raised { pair, approach } => SeparationAlarm {
            state: "raised".into(),
            uav_a: pair.a.clone(),
            uav_b: pair.b.clone(),
            closest_in_secs: Some(in_secs(approach.closest_server_nanos)),
            first_loss_in_secs: approach.first_loss_server_nanos.map(in_secs),
            min_distance_m: Some(approach.min_distance_m),
            required_m: Some(approach.required_m),
            a_at_m: Some(approach.a_at_m),
            b_at_m: Some(approach.b_at_m),
            alarmed_uavs: alarmed.to_vec(),
        },
        AlarmEvent::Cleared { pair, .. } => SeparationAlarm {
            state: "cleared".into(),
            uav_a: pair.a.clone(),
            uav_b: pair.b.clone(),
            closest_in_secs: None,
            first_loss_in_secs: None,
            min_distance_m: None,
            required_m: None,
            a_at_m: None,
            b_at_m: None,
            alarmed_uavs: alarmed.to_vec(),
        },
    }
}

/// Hands a session task a command without waiting (a full queue loses it, logged).
fn tell(handle: &SessionHandle, uav_id: &str, cmd: SessionCmd) {
    if handle.tx.try_send(cmd).is_err() {
        tracing::warn!(uav = %uav_id, "session queue full or closed; a separation message was dropped");
    }
}

impl AppState {
    /// One live check at server time `now_nanos`: the sessions' predicted paths
    /// compared, alarms raised and cleared (events in both UAVs' flights, a
    /// `separation` message on the operator stream), holds and releases handed out
    /// when resolution is on.
    pub(crate) fn check_separation(&self, now_nanos: Nanos) {
        let Ok(separation) = self.separation() else {
            return;
        };
        let started = std::time::Instant::now();
        let entries = entries(self.fleet_handles(), now_nanos);
        let views: Vec<HorizonView<'_>> = entries
            .iter()
            .map(|e| HorizonView {
                uav_id: &e.uav_id,
                t0_server_nanos: e.t0_server_nanos,
                dt_secs: e.dt_secs,
                positions_m: &e.positions_m,
                margin_m: e.margin_m,
                priority: 0,
            })
            .collect();
        let Ok(mut m) = separation.monitor.lock() else {
            return;
        };
        let report = m.checker.check(now_nanos, &views);
        let mut events = m.alarms.update(now_nanos, &views, &report);
        let current: BTreeSet<String> = entries.iter().map(|e| e.uav_id.clone()).collect();
        let gone: Vec<String> = m.seen.difference(&current).cloned().collect();
        for id in &gone {
            events.extend(m.alarms.remove_uav(id));
            m.resolver.forget(id);
        }
        m.seen = current;
        let actions = if separation.config.resolve {
            m.resolver.update(now_nanos, &events, &views)
        } else {
            Vec::new()
        };
        let mut alarmed: Vec<String> = m
            .alarms
            .active()
            .flat_map(|(k, _)| [k.a.clone(), k.b.clone()])
            .collect();
        alarmed.sort();
        alarmed.dedup();
        let handle_of = |id: &str| entries.iter().find(|e| e.uav_id == id);
        for event in &events {
            let msg = alarm_message(event, now_nanos, &alarmed);
            match event {
                AlarmEvent::Raised { .. } => separation.raised.fetch_add(1, Ordering::Relaxed),
                AlarmEvent::Cleared { .. } => separation.cleared.fetch_add(1, Ordering::Relaxed),
            };
            let detail = serde_json::to_value(&msg).unwrap_or_default();
            for id in [&msg.uav_a, &msg.uav_b] {
                if let Some(e) = handle_of(id) {
                    let cmd = SessionCmd::Record {
                        at_nanos: now_nanos,
                        kind: "separation_alarm".into(),
                        detail: detail.clone(),
                    };
                    tell(&e.handle, id, cmd);
                }
            }
            self.operators()
                .send(&OperatorMsg::Separation { alarm: msg });
        }
        for action in actions {
            match action {
                Resolution::Hold { uav_id, at_m, .. } => {
                    if let Some(e) = handle_of(&uav_id) {
                        separation.holds.fetch_add(1, Ordering::Relaxed);
                        let detail = json!({ "at_m": at_m });
                        tell(&e.handle, &uav_id, SessionCmd::Hold { at_m, detail });
                    }
                }
                Resolution::Release { uav_id, held_nanos } => {
                    if let Some(e) = handle_of(&uav_id) {
                        let detail = json!({ "held_secs": nanos_to_secs(held_nanos) });
                        tell(
                            &e.handle,
                            &uav_id,
                            SessionCmd::Release { held_nanos, detail },
                        );
                    }
                }
            }
        }
        m.pairs_compared = report.compared;
        let us = u32::try_from(started.elapsed().as_micros()).unwrap_or(u32::MAX);
        if m.costs_us.len() == COST_WINDOW {
            m.costs_us.pop_front();
        }
        m.costs_us.push_back(us);
        separation.checks.fetch_add(1, Ordering::Relaxed);
    }
}

/// The live monitor: one check per control period until `cancel`.
pub(crate) async fn run_monitor(state: AppState, cancel: tokio_util::sync::CancellationToken) {
    let period = Duration::from_secs_f64(state.config().tick_period_secs);
    let mut interval = tokio::time::interval(period);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = cancel.cancelled() => break,
            _ = interval.tick() => state.check_separation(state.clock().now_nanos()),
        }
    }
}
