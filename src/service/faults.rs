//! Faults the operator must see: the flight-log writer failing (disk full, database
//! locked or read-only) or dropping records, a session task panicking. Each is logged
//! at ERROR, kept in a bounded list (`GET /api/metrics`: `faults`, `recent_faults`) and
//! announced through a callback, which the service points at the operator stream
//! (a `fault` message the dashboard shows in its header and event list). With an alarm
//! book ([`Faults::with_alarms`]) each fault is also an alarm: a log fault clears when a
//! watch period passes without a new one, a session panic at once (a fresh session took
//! over), so it stays listed until acknowledged.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use tokio_util::sync::CancellationToken;
use utoipa::ToSchema;

use crate::store::LogWriter;

use super::alarms::{AlarmKind, Alarms};
use super::clock::unix_ms;

/// Faults kept for `GET /api/metrics`, newest last.
pub const RECENT_FAULTS: usize = 32;

/// What failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// Flight-log batches failed to write (disk full, database locked or read-only).
    LogWriteFailed,
    /// Flight-log records were dropped: the writer's queue was full.
    LogDropped,
    /// A session task panicked; the UAV got an error and a fresh session.
    SessionPanicked,
}

/// One fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Fault {
    /// What failed.
    pub kind: FaultKind,
    /// The UAV concerned, if one is.
    pub uav_id: Option<String>,
    /// What happened, for a human (e.g. the database's error, how many records).
    pub detail: String,
    /// When, Unix ms.
    pub at_unix_ms: i64,
}

type Announce = Arc<dyn Fn(&Fault) + Send + Sync>;

/// The service's faults: a count, the most recent ones, and where they are announced.
/// Cheap to clone.
#[derive(Clone)]
pub struct Faults {
    log: Arc<Mutex<FaultLog>>,
    announce: Announce,
    alarms: Option<Alarms>,
}

#[derive(Debug, Default)]
struct FaultLog {
    total: u64,
    recent: VecDeque<Fault>,
}

impl std::fmt::Debug for Faults {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Faults").finish_non_exhaustive()
    }
}

impl Faults {
    /// Faults announced through `announce` (besides the log and the list).
    pub fn new(announce: impl Fn(&Fault) + Send + Sync + 'static) -> Self {
        Self {
            log: Arc::new(Mutex::new(FaultLog::default())),
            announce: Arc::new(announce),
            alarms: None,
        }
    }

    /// These faults, each also raised as an alarm in `alarms`.
    pub fn with_alarms(mut self, alarms: Alarms) -> Self {
        self.alarms = Some(alarms);
        self
    }

    /// Faults of `kind` stopped (a watch period without a new one): their alarm clears.
    pub fn settled(&self, kind: FaultKind) {
        if let Some(alarms) = &self.alarms {
            alarms.clear(alarm_kind(kind), &[]);
        }
    }

    /// Records a fault: logs it, keeps it, announces it.
    pub fn raise(&self, kind: FaultKind, uav_id: Option<&str>, detail: String) {
        tracing::error!(fault = ?kind, uav = uav_id.unwrap_or("-"), %detail, "fault");
        let fault = Fault {
            kind,
            uav_id: uav_id.map(str::to_owned),
            detail,
            at_unix_ms: unix_ms(),
        };
        if let Ok(mut log) = self.log.lock() {
            log.total += 1;
            if log.recent.len() == RECENT_FAULTS {
                log.recent.pop_front();
            }
            log.recent.push_back(fault.clone());
        }
        (self.announce)(&fault);
        if let Some(alarms) = &self.alarms {
            let uavs: Vec<&str> = fault.uav_id.as_deref().into_iter().collect();
            alarms.raise(alarm_kind(kind), &uavs, fault.detail.clone(), None);
            if kind == FaultKind::SessionPanicked {
                alarms.clear(alarm_kind(kind), &uavs);
            }
        }
    }

    /// Faults raised since start, and the most recent ones (oldest first).
    pub fn snapshot(&self) -> (u64, Vec<Fault>) {
        self.log.lock().map_or((0, Vec::new()), |log| {
            (log.total, log.recent.iter().cloned().collect())
        })
    }
}

/// The alarm a fault of `kind` raises.
fn alarm_kind(kind: FaultKind) -> AlarmKind {
    match kind {
        FaultKind::LogWriteFailed => AlarmKind::LogWriteFailed,
        FaultKind::LogDropped => AlarmKind::LogDropped,
        FaultKind::SessionPanicked => AlarmKind::SessionPanicked,
    }
}

/// Watches the log writer's counters every `period` until `cancel` fires, and raises
/// a fault whenever more records failed or were dropped than at the last look, and
/// settles each kind in a period without new ones.
pub async fn watch_log_writer(
    log: LogWriter,
    faults: Faults,
    period: Duration,
    cancel: CancellationToken,
) {
    let mut failed = log.failed();
    let mut dropped = log.dropped();
    let mut every = tokio::time::interval(period);
    loop {
        tokio::select! {
            _ = cancel.cancelled() => break,
            _ = every.tick() => {}
        }
        let (now_failed, now_dropped) = (log.failed(), log.dropped());
        if now_failed > failed {
            let why = log.last_error().unwrap_or_else(|| "unknown error".into());
            faults.raise(
                FaultKind::LogWriteFailed,
                None,
                format!(
                    "{} flight-log records not written: {why}",
                    now_failed - failed
                ),
            );
        } else {
            faults.settled(FaultKind::LogWriteFailed);
        }
        if now_dropped > dropped {
            faults.raise(
                FaultKind::LogDropped,
                None,
                format!(
                    "{} flight-log records dropped: the writer's queue was full",
                    now_dropped - dropped
                ),
            );
        } else {
            faults.settled(FaultKind::LogDropped);
        }
        (failed, dropped) = (now_failed, now_dropped);
    }
}
