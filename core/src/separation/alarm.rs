//! Loss-of-separation alarms with hysteresis, as a pure state machine over the live
//! check's reports.
//!
//! An alarm is raised once per pair, the first tick a loss of separation is predicted
//! for it. It stays up while the pair is predicted closer than `required + near_band`
//! and clears only after the pair has been predicted beyond that (or not been near at
//! all) for `clear_after_secs` without interruption, so a pair flying near the limit
//! does not flap. A pair the check did not examine this tick (its round-robin over a
//! fleet denser than its bound) keeps its alarm as it is.

use std::collections::{BTreeMap, HashMap};

use serde::{Deserialize, Serialize};

use crate::{Nanos, secs_to_nanos};

use super::live::{HorizonView, LiveReport, PredictedApproach};
use super::{SeparationError, SeparationSettings};

/// Two UAVs, in order (`a < b`), so a pair has one key.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct PairKey {
    /// The UAV whose id sorts first.
    pub a: String,
    /// The other.
    pub b: String,
}

impl PairKey {
    /// The key of `x` and `y`, and whether they were swapped to put it in order.
    pub fn new(x: &str, y: &str) -> (Self, bool) {
        let swapped = y < x;
        let (a, b) = if swapped { (y, x) } else { (x, y) };
        (
            Self {
                a: a.to_string(),
                b: b.to_string(),
            },
            swapped,
        )
    }

    /// Whether `uav_id` is one of the two.
    pub fn contains(&self, uav_id: &str) -> bool {
        self.a == uav_id || self.b == uav_id
    }
}

/// An alarm that is up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActiveAlarm {
    /// When it was raised, server clock.
    pub raised_server_nanos: Nanos,
    /// The latest prediction for the pair (`a_at_m` is the key's `a`).
    pub approach: PredictedApproach,
    /// Since when the pair has been predicted clear, if it is now.
    pub clear_since_server_nanos: Option<Nanos>,
    seen_tick: u64,
}

/// A change of the alarms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum AlarmEvent {
    /// A loss of separation is predicted for a pair that had no alarm.
    Raised {
        /// The pair.
        pair: PairKey,
        /// The prediction (`a_at_m` is `pair.a`'s position).
        approach: PredictedApproach,
    },
    /// The pair has been predicted clear for `clear_after_secs`, or a UAV was removed.
    Cleared {
        /// The pair.
        pair: PairKey,
        /// When its alarm was raised.
        raised_server_nanos: Nanos,
    },
}

fn cleared(pair: &PairKey, alarm: &ActiveAlarm) -> AlarmEvent {
    AlarmEvent::Cleared {
        pair: pair.clone(),
        raised_server_nanos: alarm.raised_server_nanos,
    }
}

/// The alarms of a fleet.
#[derive(Debug, Clone, PartialEq)]
pub struct AlarmBook {
    near_band_m: f64,
    clear_after_nanos: Nanos,
    active: BTreeMap<PairKey, ActiveAlarm>,
    tick: u64,
}

impl AlarmBook {
    /// No alarm up; `settings` gives the band and the clearing time.
    pub fn new(settings: &SeparationSettings) -> Result<Self, SeparationError> {
        settings.validate()?;
        Ok(Self {
            near_band_m: settings.near_band_m,
            clear_after_nanos: secs_to_nanos(settings.clear_after_secs),
            active: BTreeMap::new(),
            tick: 0,
        })
    }

    /// Takes one tick's report (checked at `now_server_nanos` over `views`) and
    /// returns the alarms raised and cleared.
    pub fn update(
        &mut self,
        now_server_nanos: Nanos,
        views: &[HorizonView<'_>],
        report: &LiveReport,
    ) -> Vec<AlarmEvent> {
        self.tick += 1;
        let mut events = Vec::new();
        for p in &report.pairs {
            let (Some(va), Some(vb)) = (views.get(p.a), views.get(p.b)) else {
                continue;
            };
            let (key, swapped) = PairKey::new(va.uav_id, vb.uav_id);
            let approach = if swapped {
                p.approach.swapped()
            } else {
                p.approach
            };
            let near = approach.min_distance_m < approach.required_m + self.near_band_m;
            if let Some(alarm) = self.active.get_mut(&key) {
                alarm.approach = approach;
                if near {
                    alarm.clear_since_server_nanos = None;
                    alarm.seen_tick = self.tick;
                }
            } else if approach.is_loss() {
                self.active.insert(
                    key.clone(),
                    ActiveAlarm {
                        raised_server_nanos: now_server_nanos,
                        approach,
                        clear_since_server_nanos: None,
                        seen_tick: self.tick,
                    },
                );
                events.push(AlarmEvent::Raised {
                    pair: key,
                    approach,
                });
            }
        }
        let (tick, clear_after) = (self.tick, self.clear_after_nanos);
        // A check that examined only part of the near pairs (a fleet denser than its
        // bound) says nothing of the others: their alarms stay as they are.
        let index: HashMap<&str, usize> = if report.window.is_some() {
            views
                .iter()
                .enumerate()
                .map(|(i, v)| (v.uav_id, i))
                .collect()
        } else {
            HashMap::new()
        };
        let unexamined =
            |pair: &PairKey| match (index.get(pair.a.as_str()), index.get(pair.b.as_str())) {
                (Some(&a), Some(&b)) => !report.examined_pair(a, b),
                _ => false,
            };
        self.active.retain(|pair, alarm| {
            if alarm.seen_tick == tick || unexamined(pair) {
                return true;
            }
            let since = *alarm
                .clear_since_server_nanos
                .get_or_insert(now_server_nanos);
            if now_server_nanos - since < clear_after {
                return true;
            }
            events.push(cleared(pair, alarm));
            false
        });
        events
    }

    /// Clears every alarm of `uav_id` at once (it landed, disconnected or was removed).
    pub fn remove_uav(&mut self, uav_id: &str) -> Vec<AlarmEvent> {
        let mut events = Vec::new();
        self.active.retain(|pair, alarm| {
            if !pair.contains(uav_id) {
                return true;
            }
            events.push(cleared(pair, alarm));
            false
        });
        events
    }

    /// The alarms that are up.
    pub fn active(&self) -> impl Iterator<Item = (&PairKey, &ActiveAlarm)> {
        self.active.iter()
    }

    /// Whether `uav_id` is in an alarmed pair (for the dashboard's highlight).
    pub fn is_alarmed(&self, uav_id: &str) -> bool {
        self.active.keys().any(|k| k.contains(uav_id))
    }
}
