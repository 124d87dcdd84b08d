//! A jitter buffer: puts items that arrive out of order back in stamp order.
//!
//! On a link whose delay varies (the thesis's N(0.5, 0.1) s), about half of the 20 Hz
//! telemetry overtakes its predecessor. Logging only the newest by stamp drops all of
//! those; this buffer holds each item until one stamped `window` later has arrived (or
//! the buffer is full), then releases items in stamp order. It also releases by time
//! ([`JitterBuffer::release_due`], on the session's tick): an item that arrived `window`
//! ago comes out with everything stamped before it, so a sender that goes quiet does not
//! leave its last items held. An item stamped at or before one already released is late
//! and refused, so what comes out is strictly increasing.
//! A window of 0 releases every item that is the newest on arrival at once (no
//! reordering is repaired).
//!
//! Memory is bounded by [`MAX_HELD`] whatever the stamps.

use std::collections::VecDeque;

use crate::Nanos;

/// Most items held at once; beyond it the oldest is released early.
pub const MAX_HELD: usize = 1024;

/// What happened to an offered item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// Held (and possibly already released in the same call).
    Taken,
    /// Stamped at or before an item already released: dropped.
    Late,
    /// Same stamp as an item held: dropped.
    Duplicate,
}

/// Items in stamp order, held for a window of stamps.
#[derive(Debug, Clone)]
pub struct JitterBuffer<T> {
    window_nanos: Nanos,
    /// `(stamp, arrived, item)` in stamp order.
    held: VecDeque<(Nanos, Nanos, T)>,
    newest_nanos: Option<Nanos>,
    released_nanos: Option<Nanos>,
}

impl<T> JitterBuffer<T> {
    /// A buffer that holds each item until one stamped `window_nanos` later arrived
    /// (negative windows act as 0).
    pub fn new(window_nanos: Nanos) -> Self {
        Self {
            window_nanos: window_nanos.max(0),
            held: VecDeque::new(),
            newest_nanos: None,
            released_nanos: None,
        }
    }

    /// Offers an item stamped `stamp_nanos` that arrived at `arrived_nanos` (the
    /// receiver's clock, the one [`Self::release_due`] is called with); returns what
    /// happened to it and the items released by it, in stamp order.
    pub fn push(
        &mut self,
        stamp_nanos: Nanos,
        arrived_nanos: Nanos,
        item: T,
    ) -> (Admission, Vec<(Nanos, T)>) {
        if self.released_nanos.is_some_and(|r| stamp_nanos <= r) {
            return (Admission::Late, Vec::new());
        }
        let at = self.held.partition_point(|(s, _, _)| *s < stamp_nanos);
        if self.held.get(at).is_some_and(|(s, _, _)| *s == stamp_nanos) {
            return (Admission::Duplicate, Vec::new());
        }
        self.held.insert(at, (stamp_nanos, arrived_nanos, item));
        let newest = self
            .newest_nanos
            .map_or(stamp_nanos, |n| n.max(stamp_nanos));
        self.newest_nanos = Some(newest);
        let release_to = newest.saturating_sub(self.window_nanos);
        let mut out = Vec::new();
        while let Some((s, _, _)) = self.held.front() {
            if *s > release_to && self.held.len() <= MAX_HELD {
                break;
            }
            if let Some(front) = self.pop() {
                out.push(front);
            }
        }
        (Admission::Taken, out)
    }

    /// Releases, in stamp order, every item that arrived at least the window before
    /// `now_nanos` and every item stamped before one of those.
    pub fn release_due(&mut self, now_nanos: Nanos) -> Vec<(Nanos, T)> {
        let arrived_by = now_nanos.saturating_sub(self.window_nanos);
        let Some(release_to) = self
            .held
            .iter()
            .filter(|(_, arrived, _)| *arrived <= arrived_by)
            .map(|(s, _, _)| *s)
            .max()
        else {
            return Vec::new();
        };
        let mut out = Vec::new();
        while self.held.front().is_some_and(|(s, _, _)| *s <= release_to) {
            if let Some(front) = self.pop() {
                out.push(front);
            }
        }
        out
    }

    fn pop(&mut self) -> Option<(Nanos, T)> {
        let (stamp, _, item) = self.held.pop_front()?;
        self.released_nanos = Some(stamp);
        Some((stamp, item))
    }

    /// Releases everything held, in stamp order. Later items must still be newer than
    /// the last released.
    pub fn flush(&mut self) -> Vec<(Nanos, T)> {
        let mut out = Vec::with_capacity(self.held.len());
        while let Some(front) = self.pop() {
            out.push(front);
        }
        out
    }

    /// Starts afresh (a new connection: its stamps are judged on their own).
    pub fn reset(&mut self) {
        self.held.clear();
        self.newest_nanos = None;
        self.released_nanos = None;
    }

    /// Items held now.
    pub fn len(&self) -> usize {
        self.held.len()
    }

    /// Whether nothing is held.
    pub fn is_empty(&self) -> bool {
        self.held.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stamps(out: &[(Nanos, u32)]) -> Vec<Nanos> {
        out.iter().map(|(s, _)| *s).collect()
    }

    #[test]
    fn reordered_items_within_the_window_come_out_in_order() {
        let mut b = JitterBuffer::new(100);
        assert_eq!(b.push(50, 0, 0).1, vec![]);
        assert_eq!(b.push(0, 0, 1).1, vec![]); // overtaken: put before 50
        assert_eq!(b.push(50, 0, 2).0, Admission::Duplicate);
        let (a, out) = b.push(120, 0, 3);
        assert_eq!(a, Admission::Taken);
        assert_eq!(stamps(&out), [0]); // 0 ≤ 120 − 100; 50 waits
        assert_eq!(b.push(-5, 0, 4).0, Admission::Late); // behind the released 0
        assert_eq!(b.push(0, 0, 4).0, Admission::Late);
        // After it: still in order, and already a window behind the newest.
        assert_eq!(stamps(&b.push(10, 0, 4).1), [10]);
        assert_eq!(stamps(&b.push(300, 0, 5).1), [50, 120]);
        assert_eq!(stamps(&b.flush()), [300]);
        assert_eq!(b.push(300, 0, 6).0, Admission::Late);
        assert!(b.is_empty());
        b.reset();
        assert_eq!(
            b.push(1, 0, 7).0,
            Admission::Taken,
            "a reset accepts older stamps"
        );
    }

    #[test]
    fn held_items_are_released_a_window_after_they_arrived() {
        let mut b = JitterBuffer::new(100);
        // Stamps 0, 20, 10 arrive at 1000, 1020, 1030; nothing newer follows.
        assert!(b.push(0, 1000, 0).1.is_empty());
        assert!(b.push(20, 1020, 1).1.is_empty());
        assert!(b.push(10, 1030, 2).1.is_empty());
        assert!(b.release_due(1099).is_empty());
        // 0 arrived a window ago: it comes out alone.
        assert_eq!(stamps(&b.release_due(1100)), [0]);
        // 20 arrived a window ago: 10, stamped before it, comes out with it although it
        // arrived later.
        assert_eq!(stamps(&b.release_due(1120)), [10, 20]);
        assert!(b.is_empty());
        assert!(b.release_due(5000).is_empty());
        // Released by time, later stamps are late as after any release.
        assert_eq!(b.push(15, 5000, 3).0, Admission::Late);
        assert_eq!(b.push(30, 5000, 3).0, Admission::Taken);
        // Clock values at the ends of the range saturate, not wrap.
        let mut b = JitterBuffer::new(1000);
        b.push(1, Nanos::MIN + 5, 0);
        assert!(b.release_due(Nanos::MIN + 5).is_empty());
        assert_eq!(stamps(&b.release_due(Nanos::MAX)), [1]);
    }

    #[test]
    fn a_zero_window_passes_the_newest_through_and_drops_the_rest() {
        let mut b = JitterBuffer::new(0);
        assert_eq!(stamps(&b.push(10, 0, 0).1), [10]);
        assert_eq!(b.push(5, 0, 1).0, Admission::Late);
        assert_eq!(b.push(10, 0, 1).0, Admission::Late);
        assert_eq!(stamps(&b.push(20, 0, 2).1), [20]);
    }

    #[test]
    fn memory_is_bounded_whatever_the_stamps() {
        let mut b = JitterBuffer::new(Nanos::MAX);
        let mut released = 0;
        for k in 0..(3 * MAX_HELD as Nanos) {
            let stamp = if k % 2 == 0 {
                Nanos::MIN + k
            } else {
                Nanos::MAX - k
            };
            let (_, out) = b.push(stamp, 0, 0u32);
            released += out.len();
            assert!(b.len() <= MAX_HELD);
        }
        assert!(released > 0);
    }
}
