//! The sink trait the program logs through, and the sinks that do not need rerun.

use std::sync::Mutex;

use super::error::VizError;
use super::frame::{DesiredPath, UavFrame};

/// Where visualisation data goes. Every method has a no-op default, so a sink only
/// implements what it uses, and [`NoViz`] (or `()`) is the "visualisation off" sink.
///
/// Implementations must return quickly from [`frame`](Self::frame) and
/// [`desired_path`](Self::desired_path): they are called from control loops, and a sink
/// that cannot keep up drops data (and counts it) rather than delay a tick.
pub trait VizSink: Send + Sync {
    /// Whether this sink uses what it gets. Producers may skip building frames (and
    /// their allocations) for a sink that does not; [`NoViz`] says no.
    fn is_active(&self) -> bool {
        true
    }

    /// One UAV's state at one instant. Never blocks.
    fn frame(&self, _frame: UavFrame) {}

    /// A newly assigned desired path. Never blocks.
    fn desired_path(&self, _path: DesiredPath) {}

    /// How many messages (frames and paths) were dropped so far because the sink could not
    /// keep up, or was already shut down.
    fn dropped_messages(&self) -> u64 {
        0
    }

    /// Writes out everything accepted so far and closes the sink; later messages are
    /// dropped (and counted). May block (it flushes a file or a network connection).
    /// Calling it twice is harmless.
    fn shutdown(&self) -> Result<(), VizError> {
        Ok(())
    }
}

/// The sink that discards everything (visualisation off).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoViz;

impl VizSink for NoViz {
    fn is_active(&self) -> bool {
        false
    }
}

impl VizSink for () {
    fn is_active(&self) -> bool {
        false
    }
}

/// A sink that keeps everything in memory, for tests of code that produces frames
/// (e.g. "the service emits a frame per UAV per tick").
#[derive(Debug, Default)]
pub struct MemoryViz {
    frames: Mutex<Vec<UavFrame>>,
    paths: Mutex<Vec<DesiredPath>>,
}

impl MemoryViz {
    /// An empty in-memory sink.
    pub fn new() -> Self {
        Self::default()
    }

    /// A copy of every frame received so far, in arrival order.
    pub fn frames(&self) -> Vec<UavFrame> {
        lock(&self.frames).clone()
    }

    /// A copy of every desired path received so far, in arrival order.
    pub fn paths(&self) -> Vec<DesiredPath> {
        lock(&self.paths).clone()
    }
}

impl VizSink for MemoryViz {
    fn frame(&self, frame: UavFrame) {
        lock(&self.frames).push(frame);
    }

    fn desired_path(&self, path: DesiredPath) {
        lock(&self.paths).push(path);
    }
}

/// Locks, ignoring poisoning: a panic elsewhere leaves a `Vec` that is still valid.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_sinks_that_keep_data_ask_for_it() {
        assert!(!NoViz.is_active());
        assert!(!().is_active());
        let memory = MemoryViz::new();
        assert!(memory.is_active());
        memory.desired_path(DesiredPath {
            uav_id: "u".into(),
            t_secs: 0.0,
            points: vec![[0.0, 0.0]],
        });
        assert_eq!(memory.paths().len(), 1);
    }
}
