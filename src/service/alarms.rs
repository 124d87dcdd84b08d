//! The alarm list: every condition an operator must attend to (a failsafe, a lost
//! link, a predicted loss of separation, a tracking error over the threshold, a
//! rejected GP refit, the flight log dropping or failing, a session panicking) as one
//! stored, acknowledgeable alarm, with the lifecycle of industrial alarm lists
//! (ISA-18.2): raised → acknowledged by an operator → cleared when the condition ends.
//!
//! - A condition that repeats while its alarm is up is that alarm again, counted
//!   (`count`), not a new entry.
//! - An alarm that clears before it is acknowledged stays listed (`cleared_unacked`)
//!   until an operator acknowledges it or it is pushed out; if its condition returns
//!   meanwhile, it is up again, still unacknowledged.
//! - A repeat of an acknowledged alarm that is still up keeps the acknowledgement.
//! - Acknowledged and cleared, an alarm is closed: kept among the recent ones (at most
//!   [`KEPT_CLEARED`] cleared alarms, the oldest closed ones pushed out first), and the
//!   condition's next occurrence is a new alarm.
//!
//! [`AlarmBook`] is the bookkeeping (times come in as arguments); [`Alarms`] is the
//! service's shared book, fed where the conditions happen (the session tasks, the
//! faults, the live separation monitor) and read by `GET /api/alarms`; each change is announced through a callback
//! the service points at the operator stream (`alarm` messages) and the flight log (an
//! `alarm` event in each concerned UAV's current flight).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::clock::unix_ms;

/// Cleared alarms kept (acknowledged or not); past it the oldest closed ones, then
/// the oldest cleared-unacknowledged ones, are pushed out.
pub const KEPT_CLEARED: usize = 256;

/// What an alarm is about.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum AlarmKind {
    /// The live check predicts a loss of separation of a pair (`uavs`: the pair).
    Separation,
    /// The UAV reports a failsafe (hold or landing).
    Failsafe,
    /// The UAV's connection went away.
    LinkLost,
    /// The UAV's tracking RMSE is over the threshold (`tracking_alarm_m`).
    Tracking,
    /// The last live GP refit was rejected by the adoption gate.
    RefitRejected,
    /// Flight-log records were dropped: the writer's queue was full.
    LogDropped,
    /// Flight-log batches failed to write.
    LogWriteFailed,
    /// A session task panicked; a fresh session took over.
    SessionPanicked,
}

/// Where an alarm is in its lifecycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AlarmState {
    /// The condition holds; nobody acknowledged it yet.
    UpUnacked,
    /// The condition holds; an operator acknowledged it.
    UpAcked,
    /// The condition ended before anybody acknowledged it.
    ClearedUnacked,
    /// Acknowledged and cleared: closed.
    ClearedAcked,
}

/// One alarm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Alarm {
    /// Its id (`POST /api/alarms/{id}/ack`), increasing with each new alarm.
    pub id: u64,
    /// What it is about.
    pub kind: AlarmKind,
    /// The UAVs it concerns (none for the service's own faults, two for a separation
    /// alarm, in id order).
    pub uavs: Vec<String>,
    /// What happened, for a human (the newest occurrence's).
    pub detail: String,
    /// Where it is in its lifecycle.
    pub state: AlarmState,
    /// When it was first raised, Unix ms.
    pub raised_at_unix_ms: i64,
    /// When its condition last occurred (raised again or repeated), Unix ms.
    pub last_raised_at_unix_ms: i64,
    /// How often its condition occurred while listed (1 at first).
    pub count: u64,
    /// When an operator acknowledged it, Unix ms.
    pub acknowledged_at_unix_ms: Option<i64>,
    /// Who acknowledged it: `operator` (the service has one operator token) and the
    /// address the request came from, as `operator@ADDRESS`.
    pub acknowledged_by: Option<String>,
    /// When its condition ended (`null` while up), Unix ms.
    pub cleared_at_unix_ms: Option<i64>,
}

impl Alarm {
    fn is_up(&self) -> bool {
        self.cleared_at_unix_ms.is_none()
    }

    fn is_acked(&self) -> bool {
        self.acknowledged_at_unix_ms.is_some()
    }

    fn restate(&mut self) {
        self.state = match (self.is_up(), self.is_acked()) {
            (true, false) => AlarmState::UpUnacked,
            (true, true) => AlarmState::UpAcked,
            (false, false) => AlarmState::ClearedUnacked,
            (false, true) => AlarmState::ClearedAcked,
        };
    }
}

/// What changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AlarmChangeKind {
    /// Raised: new, or up again after it cleared unacknowledged.
    Raised,
    /// Its condition occurred again while it was up (`count` went up).
    Repeated,
    /// An operator acknowledged it.
    Acknowledged,
    /// Its condition ended.
    Cleared,
}

/// One change of one alarm, as the operator stream sends it (`"type": "alarm"`) and a
/// flight's `alarm` event records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AlarmChange {
    /// What changed.
    pub change: AlarmChangeKind,
    /// The alarm after the change.
    pub alarm: Alarm,
}

/// Which alarms `GET /api/alarms` lists.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AlarmFilter {
    /// Up (acknowledged or not).
    Up,
    /// Not acknowledged (up or cleared).
    Unacked,
    /// Cleared (acknowledged or not).
    Cleared,
    /// Up and not acknowledged (the dashboard's header count).
    UpUnacked,
    /// Up and acknowledged.
    UpAcked,
    /// Cleared before anybody acknowledged it.
    ClearedUnacked,
    /// Acknowledged and cleared.
    ClearedAcked,
}

impl AlarmFilter {
    fn admits(self, alarm: &Alarm) -> bool {
        match self {
            AlarmFilter::Up => alarm.is_up(),
            AlarmFilter::Unacked => !alarm.is_acked(),
            AlarmFilter::Cleared => !alarm.is_up(),
            AlarmFilter::UpUnacked => alarm.state == AlarmState::UpUnacked,
            AlarmFilter::UpAcked => alarm.state == AlarmState::UpAcked,
            AlarmFilter::ClearedUnacked => alarm.state == AlarmState::ClearedUnacked,
            AlarmFilter::ClearedAcked => alarm.state == AlarmState::ClearedAcked,
        }
    }
}

/// Query of `GET /api/alarms`.
#[derive(Debug, Clone, Copy, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
pub struct AlarmQuery {
    /// Only alarms in this state (default: every alarm kept).
    #[param(inline)]
    pub state: Option<AlarmFilter>,
}

/// How many alarms are in each state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
pub struct AlarmCounts {
    /// Up, not acknowledged.
    pub up_unacked: usize,
    /// Up, acknowledged.
    pub up_acked: usize,
    /// Cleared, not acknowledged.
    pub cleared_unacked: usize,
    /// Acknowledged and cleared (kept among the recent ones).
    pub cleared_acked: usize,
}

/// Answer of `GET /api/alarms`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AlarmList {
    /// The alarms asked for, newest first (by when their condition last occurred).
    pub alarms: Vec<Alarm>,
    /// Every kept alarm counted by state (independent of the filter).
    pub counts: AlarmCounts,
}

/// No alarm has this id (never raised, or pushed out).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownAlarm;

/// The condition an alarm stands for: its kind and UAVs.
type Condition = (AlarmKind, Vec<String>);

#[derive(Debug)]
struct Entry {
    alarm: Alarm,
    /// Orders the list: increases each time the condition occurs.
    order: u64,
    /// The occurrence the newest raise reported (one occurrence reported more than
    /// once counts once).
    occurrence: Option<i64>,
}

/// The alarms (see the module docs). Clock-free: every call takes the time.
#[derive(Debug)]
pub struct AlarmBook {
    kept_cleared: usize,
    next_id: u64,
    next_order: u64,
    alarms: HashMap<u64, Entry>,
    /// The listed alarm of each condition that is not closed.
    open: HashMap<Condition, u64>,
    cleared: usize,
}

impl AlarmBook {
    /// An empty book keeping up to `kept_cleared` cleared alarms.
    pub fn new(kept_cleared: usize) -> Self {
        Self {
            kept_cleared,
            next_id: 1,
            next_order: 0,
            alarms: HashMap::new(),
            open: HashMap::new(),
            cleared: 0,
        }
    }

    fn order(&mut self) -> u64 {
        self.next_order += 1;
        self.next_order
    }

    /// The condition `kind` of `uavs` occurs at `at_unix_ms`: a new alarm, the
    /// listed one up again or repeated; `None` if `occurrence` is the one its newest
    /// raise already reported.
    pub fn raise(
        &mut self,
        kind: AlarmKind,
        uavs: &[&str],
        detail: String,
        at_unix_ms: i64,
        occurrence: Option<i64>,
    ) -> Option<AlarmChange> {
        let condition: Condition = (kind, uavs.iter().map(|u| (*u).to_owned()).collect());
        let order = self.order();
        if let Some(entry) = self
            .open
            .get(&condition)
            .and_then(|id| self.alarms.get_mut(id))
        {
            if occurrence.is_some() && entry.occurrence == occurrence {
                return None;
            }
            entry.occurrence = occurrence;
            entry.order = order;
            let alarm = &mut entry.alarm;
            alarm.detail = detail;
            alarm.count += 1;
            alarm.last_raised_at_unix_ms = at_unix_ms;
            let change = if alarm.is_up() {
                AlarmChangeKind::Repeated
            } else {
                alarm.cleared_at_unix_ms = None;
                self.cleared -= 1;
                AlarmChangeKind::Raised
            };
            alarm.restate();
            return Some(AlarmChange {
                change,
                alarm: alarm.clone(),
            });
        }
        let id = self.next_id;
        self.next_id += 1;
        let alarm = Alarm {
            id,
            kind,
            uavs: condition.1.clone(),
            detail,
            state: AlarmState::UpUnacked,
            raised_at_unix_ms: at_unix_ms,
            last_raised_at_unix_ms: at_unix_ms,
            count: 1,
            acknowledged_at_unix_ms: None,
            acknowledged_by: None,
            cleared_at_unix_ms: None,
        };
        self.open.insert(condition, id);
        self.alarms.insert(
            id,
            Entry {
                alarm: alarm.clone(),
                order,
                occurrence,
            },
        );
        Some(AlarmChange {
            change: AlarmChangeKind::Raised,
            alarm,
        })
    }

    /// The condition `kind` of `uavs` ended at `at_unix_ms`: its alarm, if up, clears.
    pub fn clear(
        &mut self,
        kind: AlarmKind,
        uavs: &[&str],
        at_unix_ms: i64,
    ) -> Option<AlarmChange> {
        let condition: Condition = (kind, uavs.iter().map(|u| (*u).to_owned()).collect());
        let id = *self.open.get(&condition)?;
        let entry = self.alarms.get_mut(&id)?;
        if !entry.alarm.is_up() {
            return None;
        }
        entry.alarm.cleared_at_unix_ms = Some(at_unix_ms);
        entry.alarm.restate();
        let alarm = entry.alarm.clone();
        if alarm.is_acked() {
            self.open.remove(&condition);
        }
        self.cleared += 1;
        self.push_out();
        Some(AlarmChange {
            change: AlarmChangeKind::Cleared,
            alarm,
        })
    }

    /// An operator (`by`) acknowledges alarm `id` at `at_unix_ms`: the alarm, and the
    /// change (`None` if it was acknowledged already: acknowledging is idempotent).
    pub fn acknowledge(
        &mut self,
        id: u64,
        by: &str,
        at_unix_ms: i64,
    ) -> Result<(Alarm, Option<AlarmChange>), UnknownAlarm> {
        let entry = self.alarms.get_mut(&id).ok_or(UnknownAlarm)?;
        if entry.alarm.is_acked() {
            return Ok((entry.alarm.clone(), None));
        }
        entry.alarm.acknowledged_at_unix_ms = Some(at_unix_ms);
        entry.alarm.acknowledged_by = Some(by.to_owned());
        entry.alarm.restate();
        let alarm = entry.alarm.clone();
        if !alarm.is_up() {
            self.open.remove(&(alarm.kind, alarm.uavs.clone()));
        }
        Ok((
            alarm.clone(),
            Some(AlarmChange {
                change: AlarmChangeKind::Acknowledged,
                alarm,
            }),
        ))
    }

    /// Pushes out cleared alarms past the cap: the oldest closed one first, else the
    /// oldest cleared-unacknowledged one.
    fn push_out(&mut self) {
        while self.cleared > self.kept_cleared {
            let victim = self
                .alarms
                .values()
                .filter(|e| !e.alarm.is_up())
                .min_by_key(|e| (!e.alarm.is_acked(), e.alarm.cleared_at_unix_ms, e.order))
                .map(|e| e.alarm.id);
            let Some(id) = victim else { return };
            if let Some(e) = self.alarms.remove(&id) {
                let condition = (e.alarm.kind, e.alarm.uavs);
                if self.open.get(&condition) == Some(&id) {
                    self.open.remove(&condition);
                }
            }
            self.cleared -= 1;
        }
    }

    /// The alarms `filter` admits (all without one), newest first, and the counts.
    pub fn list(&self, filter: Option<AlarmFilter>) -> AlarmList {
        let mut entries: Vec<&Entry> = self
            .alarms
            .values()
            .filter(|e| filter.is_none_or(|f| f.admits(&e.alarm)))
            .collect();
        entries.sort_by_key(|e| std::cmp::Reverse(e.order));
        let mut counts = AlarmCounts::default();
        for e in self.alarms.values() {
            *match e.alarm.state {
                AlarmState::UpUnacked => &mut counts.up_unacked,
                AlarmState::UpAcked => &mut counts.up_acked,
                AlarmState::ClearedUnacked => &mut counts.cleared_unacked,
                AlarmState::ClearedAcked => &mut counts.cleared_acked,
            } += 1;
        }
        AlarmList {
            alarms: entries.into_iter().map(|e| e.alarm.clone()).collect(),
            counts,
        }
    }
}

type Announce = Arc<dyn Fn(&AlarmChange) + Send + Sync>;

/// The service's alarm book, shared by the session tasks, the faults and the REST
/// API, on the server's wall clock; each change is announced (under the book's lock,
/// so announcements keep the book's order). Cheap to clone.
#[derive(Clone)]
pub struct Alarms {
    book: Arc<Mutex<AlarmBook>>,
    announce: Announce,
}

impl std::fmt::Debug for Alarms {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Alarms").finish_non_exhaustive()
    }
}

impl Alarms {
    /// A book keeping [`KEPT_CLEARED`] cleared alarms, announcing through `announce`.
    pub fn new(announce: impl Fn(&AlarmChange) + Send + Sync + 'static) -> Self {
        Self {
            book: Arc::new(Mutex::new(AlarmBook::new(KEPT_CLEARED))),
            announce: Arc::new(announce),
        }
    }

    fn change(&self, f: impl FnOnce(&mut AlarmBook) -> Option<AlarmChange>) {
        if let Ok(mut book) = self.book.lock()
            && let Some(change) = f(&mut book)
        {
            (self.announce)(&change);
        }
    }

    /// The condition `kind` of `uavs` occurs now (see [`AlarmBook::raise`]).
    pub fn raise(&self, kind: AlarmKind, uavs: &[&str], detail: String, occurrence: Option<i64>) {
        self.change(|b| b.raise(kind, uavs, detail, unix_ms(), occurrence));
    }

    /// The condition `kind` of `uavs` ended now.
    pub fn clear(&self, kind: AlarmKind, uavs: &[&str]) {
        self.change(|b| b.clear(kind, uavs, unix_ms()));
    }

    /// `by` acknowledges alarm `id` now: the alarm after it.
    pub fn acknowledge(&self, id: u64, by: &str) -> Result<Alarm, UnknownAlarm> {
        let mut book = self.book.lock().map_err(|_| UnknownAlarm)?;
        let (alarm, change) = book.acknowledge(id, by, unix_ms())?;
        if let Some(change) = change {
            (self.announce)(&change);
        }
        Ok(alarm)
    }

    /// The alarms `filter` admits, newest first, and the counts.
    pub fn list(&self, filter: Option<AlarmFilter>) -> AlarmList {
        self.book.lock().map_or_else(
            |_| AlarmList {
                alarms: Vec::new(),
                counts: AlarmCounts::default(),
            },
            |b| b.list(filter),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(list: &AlarmList) -> Vec<u64> {
        list.alarms.iter().map(|a| a.id).collect()
    }

    #[test]
    fn raised_acknowledged_cleared_is_closed_and_the_next_occurrence_is_new() {
        let mut b = AlarmBook::new(8);
        let raised = b
            .raise(AlarmKind::Failsafe, &["u1"], "hold".into(), 10, None)
            .unwrap();
        assert_eq!(raised.change, AlarmChangeKind::Raised);
        assert_eq!(raised.alarm.state, AlarmState::UpUnacked);
        let (acked, change) = b
            .acknowledge(raised.alarm.id, "operator@1.2.3.4", 20)
            .unwrap();
        assert_eq!(change.unwrap().change, AlarmChangeKind::Acknowledged);
        assert_eq!(acked.state, AlarmState::UpAcked);
        assert_eq!(acked.acknowledged_by.as_deref(), Some("operator@1.2.3.4"));
        // A repeat while up keeps the acknowledgement.
        let again = b
            .raise(AlarmKind::Failsafe, &["u1"], "landing".into(), 25, None)
            .unwrap();
        assert_eq!(again.change, AlarmChangeKind::Repeated);
        assert_eq!(
            (again.alarm.state, again.alarm.count),
            (AlarmState::UpAcked, 2)
        );
        assert_eq!(again.alarm.detail, "landing");
        let cleared = b.clear(AlarmKind::Failsafe, &["u1"], 30).unwrap();
        assert_eq!(cleared.alarm.state, AlarmState::ClearedAcked);
        assert_eq!(cleared.alarm.cleared_at_unix_ms, Some(30));
        assert!(b.clear(AlarmKind::Failsafe, &["u1"], 31).is_none());
        let next = b
            .raise(AlarmKind::Failsafe, &["u1"], "hold".into(), 40, None)
            .unwrap();
        assert_ne!(next.alarm.id, raised.alarm.id);
        assert_eq!(ids(&b.list(None)), [next.alarm.id, raised.alarm.id]);
    }

    #[test]
    fn cleared_before_acknowledged_stays_listed_and_comes_back_up_unacknowledged() {
        let mut b = AlarmBook::new(8);
        let id = b
            .raise(AlarmKind::LinkLost, &["u1"], "gone".into(), 1, None)
            .unwrap()
            .alarm
            .id;
        let cleared = b.clear(AlarmKind::LinkLost, &["u1"], 2).unwrap();
        assert_eq!(cleared.alarm.state, AlarmState::ClearedUnacked);
        let back = b
            .raise(AlarmKind::LinkLost, &["u1"], "gone again".into(), 3, None)
            .unwrap();
        assert_eq!(back.change, AlarmChangeKind::Raised);
        assert_eq!((back.alarm.id, back.alarm.count), (id, 2));
        assert_eq!(back.alarm.state, AlarmState::UpUnacked);
        assert_eq!(back.alarm.cleared_at_unix_ms, None);
        b.clear(AlarmKind::LinkLost, &["u1"], 4);
        let list = b.list(Some(AlarmFilter::ClearedUnacked));
        assert_eq!(ids(&list), [id]);
        assert_eq!(list.counts.cleared_unacked, 1);
        let (closed, _) = b.acknowledge(id, "operator", 5).unwrap();
        assert_eq!(closed.state, AlarmState::ClearedAcked);
        // Acknowledging again changes nothing and announces nothing.
        let (same, change) = b.acknowledge(id, "someone else", 6).unwrap();
        assert!(change.is_none());
        assert_eq!(same, closed);
        assert_eq!(b.acknowledge(999, "operator", 7), Err(UnknownAlarm));
    }

    #[test]
    fn one_occurrence_reported_twice_counts_once() {
        let mut b = AlarmBook::new(8);
        let pair = ["a", "b"];
        assert!(
            b.raise(AlarmKind::Separation, &pair, "x".into(), 1, Some(77))
                .is_some()
        );
        assert!(
            b.raise(AlarmKind::Separation, &pair, "x".into(), 1, Some(77))
                .is_none()
        );
        let up = b.list(Some(AlarmFilter::Up));
        assert_eq!((up.alarms.len(), up.alarms[0].count), (1, 1));
        assert!(b.clear(AlarmKind::Separation, &pair, 2).is_some());
        assert!(b.clear(AlarmKind::Separation, &pair, 2).is_none());
    }

    #[test]
    fn cleared_alarms_past_the_cap_are_pushed_out_closed_ones_first() {
        let mut b = AlarmBook::new(2);
        let raise = |b: &mut AlarmBook, u: &str, t| {
            b.raise(AlarmKind::Tracking, &[u], "e".into(), t, None)
                .unwrap()
                .alarm
                .id
        };
        let unacked = raise(&mut b, "u1", 1);
        let closed = raise(&mut b, "u2", 2);
        let up = raise(&mut b, "u3", 3);
        b.acknowledge(closed, "operator", 4).unwrap();
        b.clear(AlarmKind::Tracking, &["u1"], 5);
        b.clear(AlarmKind::Tracking, &["u2"], 6);
        assert_eq!(b.list(None).alarms.len(), 3);
        let fourth = raise(&mut b, "u4", 7);
        b.clear(AlarmKind::Tracking, &["u4"], 8);
        // Three cleared, two kept: the closed one went first, though cleared later.
        assert_eq!(ids(&b.list(None)), [fourth, up, unacked]);
        let fifth = raise(&mut b, "u5", 9);
        b.clear(AlarmKind::Tracking, &["u5"], 10);
        assert_eq!(ids(&b.list(None)), [fifth, fourth, up]);
        // The pushed-out alarm's condition starts a new alarm.
        assert_ne!(raise(&mut b, "u1", 11), unacked);
        assert_eq!(b.acknowledge(unacked, "operator", 12), Err(UnknownAlarm));
    }

    #[test]
    fn filters_admit_their_states() {
        let mut b = AlarmBook::new(8);
        let up_unacked = b
            .raise(AlarmKind::Failsafe, &["a"], String::new(), 1, None)
            .unwrap()
            .alarm
            .id;
        let up_acked = b
            .raise(AlarmKind::Failsafe, &["b"], String::new(), 2, None)
            .unwrap()
            .alarm
            .id;
        let cleared = b
            .raise(AlarmKind::Failsafe, &["c"], String::new(), 3, None)
            .unwrap()
            .alarm
            .id;
        b.acknowledge(up_acked, "operator", 4).unwrap();
        b.clear(AlarmKind::Failsafe, &["c"], 5);
        let of = |f| ids(&b.list(Some(f)));
        assert_eq!(of(AlarmFilter::Up), [up_acked, up_unacked]);
        assert_eq!(of(AlarmFilter::Unacked), [cleared, up_unacked]);
        assert_eq!(of(AlarmFilter::Cleared), [cleared]);
        assert_eq!(of(AlarmFilter::UpUnacked), [up_unacked]);
        assert_eq!(of(AlarmFilter::UpAcked), [up_acked]);
        assert!(of(AlarmFilter::ClearedAcked).is_empty());
        let json = serde_json::to_value(b.list(None).counts).unwrap();
        assert_eq!(
            json,
            serde_json::json!({"up_unacked": 1, "up_acked": 1, "cleared_unacked": 1, "cleared_acked": 0})
        );
    }
}
