//! A jitter buffer: puts items that arrive out of order back in stamp order.
//!
//! On a link whose delay varies (the thesis's N(0.5, 0.1) s), about half of the 20 Hz
//! telemetry overtakes its predecessor. Logging only the newest by stamp drops all of
//! those; this buffer holds each item until one stamped `window` later has arrived (or
//! the buffer is full), then releases items in stamp order. An item stamped at or before
//! one already released is late and refused, so what comes out is strictly increasing.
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
    held: VecDeque<(Nanos, T)>,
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

    /// Offers an item stamped `stamp_nanos`; returns what happened to it and the items
    /// released by it, in stamp order.
    pub fn push(&mut self, stamp_nanos: Nanos, item: T) -> (Admission, Vec<(Nanos, T)>) {
        if self.released_nanos.is_some_and(|r| stamp_nanos <= r) {
            return (Admission::Late, Vec::new());
        }
        let at = self.held.partition_point(|(s, _)| *s < stamp_nanos);
        if self.held.get(at).is_some_and(|(s, _)| *s == stamp_nanos) {
            return (Admission::Duplicate, Vec::new());
        }
        self.held.insert(at, (stamp_nanos, item));
        let newest = self
            .newest_nanos
            .map_or(stamp_nanos, |n| n.max(stamp_nanos));
        self.newest_nanos = Some(newest);
        let release_to = newest.saturating_sub(self.window_nanos);
        let mut out = Vec::new();
        while let Some((s, _)) = self.held.front() {
            if *s > release_to && self.held.len() <= MAX_HELD {
                break;
            }
            if let Some(front) = self.pop() {
                out.push(front);
            }
        }
        (Admission::Taken, out)
    }

    fn pop(&mut self) -> Option<(Nanos, T)> {
        let front = self.held.pop_front()?;
        self.released_nanos = Some(front.0);
        Some(front)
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
        assert_eq!(b.push(50, 0).1, vec![]);
        assert_eq!(b.push(0, 1).1, vec![]); // overtaken: put before 50
        assert_eq!(b.push(50, 2).0, Admission::Duplicate);
        let (a, out) = b.push(120, 3);
        assert_eq!(a, Admission::Taken);
        assert_eq!(stamps(&out), [0]); // 0 ≤ 120 − 100; 50 waits
        assert_eq!(b.push(-5, 4).0, Admission::Late); // behind the released 0
        assert_eq!(b.push(0, 4).0, Admission::Late);
        // After it: still in order, and already a window behind the newest.
        assert_eq!(stamps(&b.push(10, 4).1), [10]);
        assert_eq!(stamps(&b.push(300, 5).1), [50, 120]);
        assert_eq!(stamps(&b.flush()), [300]);
        assert_eq!(b.push(300, 6).0, Admission::Late);
        assert!(b.is_empty());
        b.reset();
        assert_eq!(
            b.push(1, 7).0,
            Admission::Taken,
            "a reset accepts older stamps"
        );
    }

    #[test]
    fn a_zero_window_passes_the_newest_through_and_drops_the_rest() {
        let mut b = JitterBuffer::new(0);
        assert_eq!(stamps(&b.push(10, 0).1), [10]);
        assert_eq!(b.push(5, 1).0, Admission::Late);
        assert_eq!(b.push(10, 1).0, Admission::Late);
        assert_eq!(stamps(&b.push(20, 2).1), [20]);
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
            let (_, out) = b.push(stamp, 0u32);
            released += out.len();
            assert!(b.len() <= MAX_HELD);
        }
        assert!(released > 0);
    }
}
