//! Resolution of predicted losses of separation, pure half: which UAV of an alarmed
//! pair yields, and when it may go on.
//!
//! The yielding UAV holds: it is given a hover at its position now, and released once
//! every alarm it holds for has cleared, with the time it held so the service can
//! resume its trajectory where it paused (start time shifted by the hold). Which UAV
//! yields: the lower priority (equal priorities: the id that sorts last), except that a
//! UAV whose horizon is already stationary cannot yield by holding, so the moving one
//! does. A hold resolves crossings and overtakings; it cannot resolve a UAV flying
//! straight at a stationary one of higher priority (that one holds too, and the alarm
//! stays up for the operator).

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::Nanos;

use super::alarm::{AlarmEvent, PairKey};
use super::live::HorizonView;

/// A horizon that moves less than this is stationary (≈ 2.5 cm/s over the thesis's 2 s
/// horizon), m.
pub const STATIONARY_REACH_M: f64 = 0.05;

/// What the service should do to one UAV.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Resolution {
    /// Hover at `at_m` from now on (remember the trajectory it was flying).
    Hold {
        /// The UAV.
        uav_id: String,
        /// Where to hold, m: its predicted position now.
        at_m: [f64; 2],
        /// When the hold began, server clock.
        since_server_nanos: Nanos,
    },
    /// Every conflict it held for has cleared: resume its trajectory with its start
    /// time `held_nanos` later, so it goes on from where it paused.
    Release {
        /// The UAV.
        uav_id: String,
        /// How long it held, ns.
        held_nanos: Nanos,
    },
}

/// A UAV holding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hold {
    /// When it began, server clock.
    pub since_server_nanos: Nanos,
    /// Where, m.
    pub at_m: [f64; 2],
    /// The alarmed pairs it holds for.
    pub for_pairs: BTreeSet<PairKey>,
}

/// Which of `a` and `b` yields.
pub fn yielder<'a>(a: &HorizonView<'a>, b: &HorizonView<'a>) -> &'a str {
    let moving = |v: &HorizonView<'_>| v.reach_m() > STATIONARY_REACH_M;
    match (moving(a), moving(b)) {
        (true, false) => a.uav_id,
        (false, true) => b.uav_id,
        _ => match a.priority.cmp(&b.priority) {
            std::cmp::Ordering::Less => a.uav_id,
            std::cmp::Ordering::Greater => b.uav_id,
            std::cmp::Ordering::Equal => a.uav_id.max(b.uav_id),
        },
    }
}

/// The holds of a fleet.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Resolver {
    holds: BTreeMap<String, Hold>,
}

impl Resolver {
    /// No UAV holding.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes one tick's alarm events (from the same tick's `views`) and returns what to
    /// do: a hold for the yielding UAV of each newly alarmed pair (unless it already
    /// holds), a release for each UAV whose last alarm cleared.
    pub fn update(
        &mut self,
        now_server_nanos: Nanos,
        events: &[AlarmEvent],
        views: &[HorizonView<'_>],
    ) -> Vec<Resolution> {
        let mut actions = Vec::new();
        for event in events {
            match event {
                AlarmEvent::Raised { pair, .. } => {
                    let find = |id: &str| views.iter().find(|v| v.uav_id == id);
                    let (Some(va), Some(vb)) = (find(&pair.a), find(&pair.b)) else {
                        continue;
                    };
                    let who = yielder(va, vb);
                    if let Some(hold) = self.holds.get_mut(who) {
                        hold.for_pairs.insert(pair.clone());
                        continue;
                    }
                    let view = if who == va.uav_id { va } else { vb };
                    let at_m = view.position_at(now_server_nanos);
                    self.holds.insert(
                        who.to_string(),
                        Hold {
                            since_server_nanos: now_server_nanos,
                            at_m,
                            for_pairs: BTreeSet::from([pair.clone()]),
                        },
                    );
                    actions.push(Resolution::Hold {
                        uav_id: who.to_string(),
                        at_m,
                        since_server_nanos: now_server_nanos,
                    });
                }
                AlarmEvent::Cleared { pair, .. } => {
                    self.holds.retain(|uav_id, hold| {
                        if !hold.for_pairs.remove(pair) || !hold.for_pairs.is_empty() {
                            return true;
                        }
                        actions.push(Resolution::Release {
                            uav_id: uav_id.clone(),
                            held_nanos: now_server_nanos - hold.since_server_nanos,
                        });
                        false
                    });
                }
            }
        }
        actions
    }

    /// The hold of `uav_id`, if it holds.
    pub fn hold_of(&self, uav_id: &str) -> Option<&Hold> {
        self.holds.get(uav_id)
    }

    /// Drops the hold of `uav_id` without a release (the operator assigned it a new
    /// trajectory). Returns whether it held.
    pub fn forget(&mut self, uav_id: &str) -> bool {
        self.holds.remove(uav_id).is_some()
    }
}
