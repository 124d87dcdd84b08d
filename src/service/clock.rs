//! The server clock: monotonic nanoseconds since the server started, the clock every
//! session and the clock-sync protocol use; and wall-clock Unix ms for the records
//! that need a date (flight start and end, registrations, faults).

use std::time::Instant;

use crate::core::Nanos;

/// The server clock (cheap to copy).
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    start: Instant,
}

impl Clock {
    /// A clock starting now.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
        }
    }
    /// Nanoseconds since the clock started.
    pub fn now_nanos(&self) -> Nanos {
        self.start.elapsed().as_nanos() as Nanos
    }
}

impl Default for Clock {
    fn default() -> Self {
        Self::new()
    }
}

/// Wall-clock now, Unix ms (for dated records only; control uses the monotonic
/// [`Clock`]).
pub(crate) fn unix_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}
