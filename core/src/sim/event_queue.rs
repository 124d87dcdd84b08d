//! A deterministic priority queue of timed events: the harness schedules its wakeups
//! and deliveries on it, and each emulated link keeps its packets in flight on one.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::Nanos;

/// A min-priority queue of events keyed by `(time_nanos, insertion order)`.
///
/// Events pop in time order; events with equal times pop in the order they were pushed
/// (FIFO). The tie-break is what makes a discrete-event run reproducible: a plain binary
/// heap gives no order among equal keys, so two runs of the same simulation could
/// otherwise process simultaneous events differently.
///
/// ```
/// use cloudpilot_core::sim::event_queue::EventQueue;
///
/// let mut queue = EventQueue::new();
/// queue.push(20, "late");
/// queue.push(10, "first at 10");
/// queue.push(10, "second at 10");
/// assert_eq!(queue.pop(), Some((10, "first at 10")));
/// assert_eq!(queue.pop(), Some((10, "second at 10")));
/// assert_eq!(queue.pop_due(15), None);
/// assert_eq!(queue.pop_due(20), Some((20, "late")));
/// ```
#[derive(Debug, Clone)]
pub struct EventQueue<E> {
    heap: BinaryHeap<Entry<E>>,
    next_seq: u64,
}

impl<E> Default for EventQueue<E> {
    fn default() -> Self {
        Self::new()
    }
}

impl<E> EventQueue<E> {
    /// An empty queue.
    pub fn new() -> Self {
        Self {
            heap: BinaryHeap::new(),
            next_seq: 0,
        }
    }

    /// Schedules `event` at `time_nanos` (on whatever clock the owner uses; the harness
    /// uses true time).
    pub fn push(&mut self, time_nanos: Nanos, event: E) {
        let seq = self.next_seq;
        self.next_seq += 1;
        self.heap.push(Entry {
            time_nanos,
            seq,
            event,
        });
    }

    /// The time of the earliest event, if any.
    pub fn peek_time(&self) -> Option<Nanos> {
        self.heap.peek().map(|entry| entry.time_nanos)
    }

    /// The earliest event, without removing it.
    pub fn peek(&self) -> Option<(Nanos, &E)> {
        self.heap
            .peek()
            .map(|entry| (entry.time_nanos, &entry.event))
    }

    /// Removes and returns the earliest event (FIFO among equal times).
    pub fn pop(&mut self) -> Option<(Nanos, E)> {
        self.heap.pop().map(|entry| (entry.time_nanos, entry.event))
    }

    /// Removes and returns the earliest event if it is due, i.e. its time is at most
    /// `now_nanos`.
    pub fn pop_due(&mut self, now_nanos: Nanos) -> Option<(Nanos, E)> {
        match self.peek_time() {
            Some(time_nanos) if time_nanos <= now_nanos => self.pop(),
            _ => None,
        }
    }

    /// Number of queued events.
    pub fn len(&self) -> usize {
        self.heap.len()
    }

    /// Whether no event is queued.
    pub fn is_empty(&self) -> bool {
        self.heap.is_empty()
    }
}

/// A queued event. Ordered so that the std max-heap pops the smallest
/// `(time_nanos, seq)` first; the event itself never takes part in the comparison.
#[derive(Debug, Clone)]
struct Entry<E> {
    time_nanos: Nanos,
    seq: u64,
    event: E,
}

impl<E> Entry<E> {
    fn key(&self) -> (Nanos, u64) {
        (self.time_nanos, self.seq)
    }
}

impl<E> PartialEq for Entry<E> {
    fn eq(&self, other: &Self) -> bool {
        self.key() == other.key()
    }
}

impl<E> Eq for Entry<E> {}

impl<E> PartialOrd for Entry<E> {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl<E> Ord for Entry<E> {
    fn cmp(&self, other: &Self) -> Ordering {
        // Reversed: BinaryHeap is a max-heap and we want the earliest first.
        other.key().cmp(&self.key())
    }
}
