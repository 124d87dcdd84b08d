//! A bounded queue whose sender never blocks: when it is full (or the receiver is gone)
//! the message is dropped and counted.
//!
//! std's `sync_channel` is enough: one consumer (the logger thread), `try_send` is
//! non-blocking, and `SyncSender` is `Sync`, so every caller can share one sender.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};

/// What happened to an offered message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Offer {
    /// Queued for the consumer.
    Queued,
    /// Dropped: the queue was full.
    DroppedFull,
    /// Dropped: the consumer has gone away.
    DroppedClosed,
}

/// The non-blocking sending half; see the module docs.
#[derive(Debug)]
pub(crate) struct DropSender<T> {
    tx: SyncSender<T>,
    dropped: Arc<AtomicU64>,
}

/// A queue holding at most `capacity` messages (`capacity` 0 is raised to 1, since a
/// rendezvous channel would drop everything the consumer is not already waiting for).
pub(crate) fn bounded<T>(capacity: usize) -> (DropSender<T>, Receiver<T>) {
    let (tx, rx) = sync_channel(capacity.max(1));
    let dropped = Arc::new(AtomicU64::new(0));
    (DropSender { tx, dropped }, rx)
}

impl<T> DropSender<T> {
    /// Queues `msg` if there is room, else drops and counts it. Never blocks.
    pub(crate) fn offer(&self, msg: T) -> Offer {
        match self.tx.try_send(msg) {
            Ok(()) => Offer::Queued,
            Err(TrySendError::Full(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                Offer::DroppedFull
            }
            Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                Offer::DroppedClosed
            }
        }
    }

    /// Queues `msg`, waiting for room (only for control messages such as shutdown, never
    /// from a control loop). Gives the message back if the consumer is gone.
    pub(crate) fn send_blocking(&self, msg: T) -> Result<(), T> {
        self.tx.send(msg).map_err(|e| e.0)
    }

    /// A handle on the drop counter, for a consumer that discards messages itself.
    pub(crate) fn counter(&self) -> Arc<AtomicU64> {
        Arc::clone(&self.dropped)
    }

    /// Messages dropped so far.
    pub(crate) fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_queue_drops_and_counts_instead_of_blocking() {
        // No consumer reads: a blocking send would hang this test forever.
        let (tx, rx) = bounded::<u32>(2);
        let offers: Vec<Offer> = (0..5).map(|i| tx.offer(i)).collect();
        assert_eq!(
            offers,
            [
                Offer::Queued,
                Offer::Queued,
                Offer::DroppedFull,
                Offer::DroppedFull,
                Offer::DroppedFull
            ]
        );
        assert_eq!(tx.dropped(), 3);
        // The queued ones are the first two, in order.
        assert_eq!(rx.try_iter().collect::<Vec<_>>(), [0, 1]);
        // Room again after draining.
        assert_eq!(tx.offer(7), Offer::Queued);
        assert_eq!(tx.dropped(), 3);
    }

    #[test]
    fn closed_queue_drops_and_counts() {
        let (tx, rx) = bounded::<u32>(4);
        drop(rx);
        assert_eq!(tx.offer(1), Offer::DroppedClosed);
        assert_eq!(tx.send_blocking(2), Err(2));
        assert_eq!(tx.dropped(), 1);
    }

    #[test]
    fn zero_capacity_still_holds_one_message() {
        let (tx, _rx) = bounded::<u32>(0);
        assert_eq!(tx.offer(1), Offer::Queued);
        assert_eq!(tx.offer(2), Offer::DroppedFull);
    }
}
