//! The live separation monitor: once per control period, every session's predicted
//! path through the core's `LiveChecker` and `AlarmBook` (and `Resolver` when
//! resolution is on); alarms become events in both UAVs' flights and `separation`
//! operator-stream messages, holds and releases are handed to the session tasks.

use std::collections::BTreeSet;
use std::sync::atomic::Ordering;
use std::time::Duration;

use serde_json::json;

use crate::core::{Nanos, nanos_to_secs};
use crate::separation::alarm::AlarmEvent;
use crate::separation::live::HorizonView;
use crate::separation::resolution::Resolution;

use super::alarms::{AlarmKind, Alarms};
use super::operator::OperatorMsg;
use super::separation::COST_WINDOW;
use super::separation_alarm::SeparationAlarm;
use super::session::{SessionCmd, SessionHandle};
use super::state::AppState;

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

fn alarm_message(event: &AlarmEvent, now_nanos: Nanos) -> SeparationAlarm {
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
        },
    }
}

/// A separation alarm's change in the service's alarm list: the pair's alarm raised
/// (the check's time is the occurrence) or cleared.
fn raise_or_clear(alarms: &Alarms, event: &AlarmEvent, now_nanos: Nanos) {
    match event {
        AlarmEvent::Raised { pair, approach } => {
            let closest_in_secs = nanos_to_secs(approach.closest_server_nanos - now_nanos);
            alarms.raise(
                AlarmKind::Separation,
                &[&pair.a, &pair.b],
                format!(
                    "predicted closest approach {:.2} m (needs {:.2} m) in {closest_in_secs:.1} s",
                    approach.min_distance_m, approach.required_m
                ),
                Some(now_nanos),
            );
        }
        AlarmEvent::Cleared { pair, .. } => {
            alarms.clear(AlarmKind::Separation, &[&pair.a, &pair.b]);
        }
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
        let priorities = separation.priorities();
        let views: Vec<HorizonView<'_>> = entries
            .iter()
            .map(|e| HorizonView {
                uav_id: &e.uav_id,
                t0_server_nanos: e.t0_server_nanos,
                dt_secs: e.dt_secs,
                positions_m: &e.positions_m,
                margin_m: e.margin_m,
                priority: priorities.get(&e.uav_id).copied().unwrap_or(0),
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
        if !events.is_empty() {
            separation.set_alarmed(
                m.alarms
                    .active()
                    .flat_map(|(k, _)| [k.a.clone(), k.b.clone()])
                    .collect(),
            );
        }
        let handle_of = |id: &str| entries.iter().find(|e| e.uav_id == id);
        for event in &events {
            let msg = alarm_message(event, now_nanos);
            match event {
                AlarmEvent::Raised { .. } => separation.raised.fetch_add(1, Ordering::Relaxed),
                AlarmEvent::Cleared { .. } => separation.cleared.fetch_add(1, Ordering::Relaxed),
            };
            raise_or_clear(self.alarms(), event, now_nanos);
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
        m.pairs_examined = report.examined;
        m.pairs_deferred = report.deferred();
        if report.window.is_some() {
            separation.checks_over_bound.fetch_add(1, Ordering::Relaxed);
        }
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
