//! One inner-loop tick of a networked flight, as the experiments record it.

use serde::{Deserialize, Serialize};

use crate::ncs::messages::FailsafeStatus;

/// One inner-loop tick of a flight, true time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlightSample {
    /// True time, s.
    pub t_secs: f64,
    /// UAV clock time since its first tick, s (uniform 100 Hz: what the UAV would log).
    pub t_uav_secs: f64,
    /// True state.
    pub state: [f64; 4],
    /// Measured state (what the UAV sent), m, m/s.
    pub measured: [f64; 4],
    /// Desired state.
    pub desired: [f64; 4],
    /// Command applied from this tick on, m/s.
    pub command: [f64; 2],
    /// UAV failsafe state.
    pub failsafe: FailsafeStatus,
}
