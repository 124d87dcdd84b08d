//! The operator stream: what `/ws/operator` (live) and `/ws/replay/{flight_id}`
//! (stored) send, one JSON message per WebSocket text frame, and the fan-out to the
//! live stream's listeners ([`Operators`]). docs/operator-stream.md describes the
//! stream; a listener either takes every message (the firehose) or subscribes
//! ([`super::operator_subscription`]): a fleet summary for all, samples and horizons for
//! the UAVs it selected.

use std::collections::{BTreeSet, HashMap};
use std::sync::{Arc, RwLock};

use serde::{Deserialize, Serialize};
use tokio::sync::broadcast;
use utoipa::ToSchema;

use crate::store::{Event, Horizon, Sample};

use super::alarms::AlarmChange;
use super::faults::Fault;
use super::operator_summary::FleetSummary;
use super::separation_alarm::SeparationAlarm;
use super::status::UavStatus;

/// One message of the operator stream. Tagged by `type`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum OperatorMsg {
    /// Sent first on `/ws/operator`: every UAV's status.
    Fleet {
        /// All registered UAVs.
        uavs: Vec<UavStatus>,
    },
    /// A flight-log sample of one UAV (state, input, desired position, delays).
    Sample {
        /// The UAV.
        uav_id: String,
        /// The sample (`t_secs` is time since its flight started).
        sample: Sample,
    },
    /// A horizon the MPC sent to one UAV (inputs and predicted states).
    Horizon {
        /// The UAV.
        uav_id: String,
        /// The horizon.
        horizon: Horizon,
    },
    /// An event of one UAV (link up/down, command, trajectory, failsafe, error).
    Event {
        /// The UAV.
        uav_id: String,
        /// The event.
        event: Event,
    },
    /// Something failed inside the service (the flight log, a session task).
    Fault {
        /// What failed.
        fault: Fault,
    },
    /// An alarm of the alarm list changed (live only, to every listener): raised,
    /// repeated, acknowledged or cleared, with the alarm after the change.
    Alarm(AlarmChange),
    /// A separation alarm was raised or cleared (live only).
    Separation {
        /// The change, about its pair only.
        alarm: SeparationAlarm,
    },
    /// Replay only: the stored flight has been sent completely.
    ReplayEnd {
        /// The flight replayed.
        flight_id: i64,
    },
    /// Sent when this subscriber fell behind and missed messages.
    Lagged {
        /// How many messages were skipped.
        skipped: u64,
    },
    /// Subscribed listeners, every summary period: every UAV, compactly.
    Summary(FleetSummary),
    /// Subscribed listeners, every summary period: the full status of the UAVs they
    /// selected (those registered).
    Status {
        /// The selected UAVs' statuses, sorted by id.
        uavs: Vec<UavStatus>,
    },
    /// The answer to a valid `subscribe`: what this listener now gets.
    Subscribed {
        /// The UAVs whose samples and horizons it gets, sorted.
        uavs: Vec<String>,
        /// Seconds between summaries.
        summary_period_secs: f64,
    },
    /// A subscribed listener fell behind: its selection was dropped (summaries, events
    /// and faults only) until it subscribes again.
    Degraded {
        /// How many messages it missed.
        skipped: u64,
    },
    /// A message from the listener was refused; its subscription is unchanged.
    Error {
        /// `bad_message` (not a message this stream takes) or `bad_subscribe` (a
        /// `subscribe` out of its limits).
        code: String,
        /// What was wrong.
        message: String,
    },
}

impl OperatorMsg {
    /// A sample message.
    pub fn sample(uav_id: &str, sample: &Sample) -> Self {
        OperatorMsg::Sample {
            uav_id: uav_id.to_owned(),
            sample: *sample,
        }
    }
    /// A horizon message.
    pub fn horizon(uav_id: &str, horizon: &Horizon) -> Self {
        OperatorMsg::Horizon {
            uav_id: uav_id.to_owned(),
            horizon: horizon.clone(),
        }
    }
    /// An event message.
    pub fn event(uav_id: &str, event: &Event) -> Self {
        OperatorMsg::Event {
            uav_id: uav_id.to_owned(),
            event: event.clone(),
        }
    }
    /// As JSON text.
    pub fn to_json(&self) -> String {
        // Serialising this enum cannot fail: no maps with non-string keys, and
        // non-finite floats serialise as `null`.
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// One message on its way to the live stream's listeners, with what a listener's
/// filter needs to know without parsing it.
#[derive(Debug)]
pub struct Outgoing {
    /// The UAV of a sample or horizon: only listeners that take every message or
    /// selected this UAV get it. `None`: every listener gets it (events, faults, fleet).
    pub full_rate_uav: Option<String>,
    /// The message as JSON text.
    pub json: Arc<str>,
}

/// How many subscribed listeners selected each UAV: a sample or horizon of a UAV
/// nobody selected does not go on the subscribed channel.
#[derive(Debug, Default)]
struct Interest {
    selected: RwLock<HashMap<String, usize>>,
}

impl Interest {
    fn selected(&self, uav_id: &str) -> bool {
        self.selected
            .read()
            .is_ok_and(|s| s.get(uav_id).is_some_and(|&n| n > 0))
    }

    fn select(&self, uav_id: &str, delta: isize) {
        if let Ok(mut selected) = self.selected.write() {
            let n = selected.entry(uav_id.to_owned()).or_default();
            *n = n.saturating_add_signed(delta);
            if *n == 0 {
                selected.remove(uav_id);
            }
        }
    }
}

/// Fan-out to every connected operator. Sending never waits: a slow operator
/// socket falls behind and is told how much it missed ([`OperatorMsg::Lagged`], or
/// [`OperatorMsg::Degraded`] for a subscribed one).
///
/// Two channels: the firehose carries every message, the subscribed channel only the
/// events, faults and the full-rate messages of UAVs some subscribed listener selected,
/// so that subscribed listeners never wade through the firehose's volume.
#[derive(Debug, Clone)]
pub struct Operators {
    firehose: broadcast::Sender<Arc<Outgoing>>,
    subscribed: broadcast::Sender<Arc<Outgoing>>,
    interest: Arc<Interest>,
}

impl Operators {
    /// A fan-out keeping up to `buffer` messages per channel for slow listeners.
    pub fn new(buffer: usize) -> Self {
        Self {
            firehose: broadcast::channel(buffer.max(1)).0,
            subscribed: broadcast::channel(buffer.max(1)).0,
            interest: Arc::default(),
        }
    }

    /// Sends to every listener that wants it (serialises only if one does).
    pub fn send(&self, msg: &OperatorMsg) {
        let to_firehose = self.firehose.receiver_count() > 0;
        let to_subscribed = self.subscribed.receiver_count() > 0;
        let (full_rate_uav, to_subscribed) = match msg {
            OperatorMsg::Sample { uav_id, .. } | OperatorMsg::Horizon { uav_id, .. } => (
                Some(uav_id.clone()),
                to_subscribed && self.interest.selected(uav_id),
            ),
            _ => (None, to_subscribed),
        };
        if !(to_firehose || to_subscribed) {
            return;
        }
        let out = Arc::new(Outgoing {
            full_rate_uav,
            json: Arc::from(msg.to_json()),
        });
        if to_subscribed {
            let _ = self.subscribed.send(out.clone());
        }
        if to_firehose {
            let _ = self.firehose.send(out);
        }
    }

    /// A new listener, taking every message until it selects
    /// ([`Listener::select`]).
    pub fn subscribe(&self) -> Listener {
        Listener {
            rx: self.firehose.subscribe(),
            subscribed: self.subscribed.clone(),
            interest: self.interest.clone(),
            selection: None,
        }
    }
}

/// One listener of the live stream: its receiver and what it selected. Dropping it
/// withdraws its interest.
#[derive(Debug)]
pub struct Listener {
    /// The messages for it since it subscribed, and more when other listeners selected
    /// other UAVs: [`Listener::wants`] filters.
    pub rx: broadcast::Receiver<Arc<Outgoing>>,
    subscribed: broadcast::Sender<Arc<Outgoing>>,
    interest: Arc<Interest>,
    /// `None`: every message (the firehose); else the UAVs whose samples and horizons
    /// it takes.
    selection: Option<BTreeSet<String>>,
}

impl Listener {
    /// Takes from now on only the full-rate messages of `uavs` (none: summaries,
    /// events and faults only).
    pub fn select(&mut self, uavs: BTreeSet<String>) {
        if self.selection.is_none() {
            self.rx = self.subscribed.subscribe();
        }
        self.withdraw();
        uavs.iter().for_each(|id| self.interest.select(id, 1));
        self.selection = Some(uavs);
    }

    fn withdraw(&mut self) {
        if let Some(old) = self.selection.take() {
            old.iter().for_each(|id| self.interest.select(id, -1));
        }
    }

    /// Whether it selected (else it takes every message).
    pub fn is_subscribed(&self) -> bool {
        self.selection.is_some()
    }

    /// The UAVs it selected (empty for the firehose).
    pub fn selected(&self) -> impl Iterator<Item = &String> {
        self.selection.iter().flatten()
    }

    /// Whether this listener takes `msg`.
    pub fn wants(&self, msg: &Outgoing) -> bool {
        match (&self.selection, &msg.full_rate_uav) {
            (None, _) | (_, None) => true,
            (Some(selected), Some(uav_id)) => selected.contains(uav_id),
        }
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.withdraw();
    }
}
