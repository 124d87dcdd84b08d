//! The operator stream: what `/ws/operator` (live) and `/ws/replay/{flight_id}`
//! (stored) send, one JSON message per WebSocket text frame.

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use tokio::sync::broadcast;
use utoipa::ToSchema;

use crate::store::{Event, Horizon, Sample};

use super::faults::Fault;
use super::separation::SeparationAlarm;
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
    /// A separation alarm was raised or cleared (live only).
    Separation {
        /// The change, with every UAV alarmed after it.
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

/// Fan-out to every connected operator. Sending never waits: a slow operator
/// socket falls behind and is told how much it missed ([`OperatorMsg::Lagged`]).
#[derive(Debug, Clone)]
pub struct Operators {
    tx: broadcast::Sender<Arc<str>>,
}

impl Operators {
    /// A fan-out keeping up to `buffer` messages for slow subscribers.
    pub fn new(buffer: usize) -> Self {
        let (tx, _) = broadcast::channel(buffer.max(1));
        Self { tx }
    }

    /// Sends to every subscriber (serialises only if there is one).
    pub fn send(&self, msg: &OperatorMsg) {
        if self.tx.receiver_count() > 0 {
            let _ = self.tx.send(Arc::from(msg.to_json()));
        }
    }

    /// A new subscriber.
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<str>> {
        self.tx.subscribe()
    }
}
