//! Keeping the fleet apart, in the service: the assignment check (a new trajectory
//! against every other UAV's, refused with 409 unless overridden) and the live monitor
//! (every control period, the sessions' predicted paths through the core's
//! `LiveChecker`, alarms raised and cleared as events, operator-stream messages and
//! metrics, and with resolution on, holds and releases handed to the sessions).
//!
//! The core holds the checks (`crate::separation`, docs/separation.md); this module
//! gathers what they need from the sessions' published views and the server clock;
//! `separation_live` runs the live monitor.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, RwLock};

use crate::core::Nanos;
use crate::separation::alarm::AlarmBook;
use crate::separation::assignment::{Assigned, AssignmentError, Conflict, check_assignment};
use crate::separation::live::LiveChecker;
use crate::separation::resolution::Resolver;
use crate::separation::tracking::TrackingErrorSettings;
use crate::separation::{SeparationError, SeparationSettings};
use crate::trajectory::Trajectory;

use super::separation_alarm::SeparationMetrics;
use super::session::SessionHandle;

/// Check costs kept for the metrics' percentiles.
pub(crate) const COST_WINDOW: usize = 1_000;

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

pub(crate) struct Monitor {
    pub(crate) checker: LiveChecker,
    pub(crate) alarms: AlarmBook,
    pub(crate) resolver: Resolver,
    /// UAVs with a view in the previous check.
    pub(crate) seen: BTreeSet<String>,
    pub(crate) costs_us: VecDeque<u32>,
    pub(crate) pairs_compared: usize,
    pub(crate) pairs_examined: usize,
    pub(crate) pairs_deferred: usize,
}

/// The service's separation state: settings, the UAVs' priorities, the live monitor,
/// counters.
pub(crate) struct Separation {
    pub(crate) config: SeparationConfig,
    pub(crate) monitor: Mutex<Monitor>,
    /// Priorities other than the default 0 (the registry's `priority`), by UAV.
    priorities: RwLock<BTreeMap<String, i32>>,
    /// The UAVs in an alarmed pair, as the newest check left them (read by the status
    /// and the summary without waiting for a check).
    alarmed: RwLock<BTreeSet<String>>,
    pub(crate) raised: AtomicU64,
    pub(crate) cleared: AtomicU64,
    pub(crate) holds: AtomicU64,
    pub(crate) refused: AtomicU64,
    pub(crate) overridden: AtomicU64,
    pub(crate) checks: AtomicU64,
    pub(crate) checks_over_bound: AtomicU64,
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
                pairs_examined: 0,
                pairs_deferred: 0,
            }),
            config,
            priorities: RwLock::new(BTreeMap::new()),
            alarmed: RwLock::new(BTreeSet::new()),
            raised: AtomicU64::new(0),
            cleared: AtomicU64::new(0),
            holds: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            overridden: AtomicU64::new(0),
            checks: AtomicU64::new(0),
            checks_over_bound: AtomicU64::new(0),
        })
    }

    /// The counters.
    pub fn metrics(&self) -> SeparationMetrics {
        let (active, mut costs, pairs) =
            self.monitor.lock().map_or((0, Vec::new(), (0, 0, 0)), |m| {
                (
                    m.alarms.active().count(),
                    m.costs_us.iter().copied().collect::<Vec<_>>(),
                    (m.pairs_compared, m.pairs_examined, m.pairs_deferred),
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
            pairs_compared: pairs.0,
            pairs_examined: pairs.1,
            pairs_deferred: pairs.2,
            checks_over_bound: self.checks_over_bound.load(Ordering::Relaxed),
            check_p50_us: p50.map_or(0.0, f64::from),
            check_max_us: costs.last().copied().map_or(0.0, f64::from),
        }
    }

    /// Whether `uav_id` is in an alarmed pair.
    pub fn is_alarmed(&self, uav_id: &str) -> bool {
        self.alarmed.read().is_ok_and(|a| a.contains(uav_id))
    }

    /// Publishes the UAVs in an alarmed pair after a check that changed the alarms.
    pub(crate) fn set_alarmed(&self, alarmed: BTreeSet<String>) {
        if let Ok(mut a) = self.alarmed.write() {
            *a = alarmed;
        }
    }

    /// The priority of `uav_id` (0 unless set).
    pub fn priority_of(&self, uav_id: &str) -> i32 {
        self.priorities
            .read()
            .ok()
            .and_then(|p| p.get(uav_id).copied())
            .unwrap_or(0)
    }

    /// Sets the priority of `uav_id` (from the registry or the operator API).
    pub fn set_priority(&self, uav_id: &str, priority: i32) {
        if let Ok(mut p) = self.priorities.write() {
            if priority == 0 {
                p.remove(uav_id);
            } else {
                p.insert(uav_id.to_owned(), priority);
            }
        }
    }

    /// Every priority other than 0, for one check.
    pub(crate) fn priorities(&self) -> BTreeMap<String, i32> {
        self.priorities
            .read()
            .map_or_else(|_| BTreeMap::new(), |p| p.clone())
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
