//! The inbound message budget of a UAV: a token bucket that every text or binary frame
//! of its sockets draws from before it is parsed. A frame over the budget is dropped
//! unread and counted; a socket that keeps sending past its budget (more than
//! `abuse_drops` dropped frames within `abuse_window`) is closed (1008). Dropped
//! frames are reported to the session at most once per `report_every`, so a flood
//! costs the flight log a bounded number of events.
//!
//! The bucket is the UAV's, shared by its sockets ([`InboundBudgets`]): a client
//! closed for flooding that reconnects, or opens a second socket, goes on with the
//! bucket it emptied, not with a fresh burst.
//!
//! The defaults leave a legitimate UAV (telemetry at up to 100 Hz, clock sync, a
//! backlog after a network stall) far inside the budget; `EdgeLimits` holds them.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

/// Settings of [`InboundBudget`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BudgetSettings {
    /// Frames per second the bucket refills with (the sustained rate allowed).
    pub rate_hz: f64,
    /// Frames the bucket holds (the burst allowed after a quiet spell), ≥ 1.
    pub burst: u32,
    /// Dropped frames within `abuse_window` past which the socket is closed.
    pub abuse_drops: u32,
    /// Window the dropped frames are counted in.
    pub abuse_window: Duration,
    /// Shortest time between two reports of dropped frames to the session.
    pub report_every: Duration,
}

/// What to do with one inbound frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Within the budget: handle it.
    Admit,
    /// Over the budget: drop it unread.
    Drop,
    /// Over the budget for too long: drop it and close the socket.
    Close,
}

/// One UAV's budget. Time is passed in, so the bucket is tested without a clock.
#[derive(Debug, Clone)]
pub struct InboundBudget {
    settings: BudgetSettings,
    tokens: f64,
    refilled_at: Instant,
    window_start: Instant,
    window_drops: u32,
    dropped: u64,
    unreported: u64,
    reported_at: Option<Instant>,
    locked_until: Option<Instant>,
}

impl InboundBudget {
    /// A full bucket at `now`.
    pub fn new(settings: BudgetSettings, now: Instant) -> Self {
        Self {
            settings,
            tokens: f64::from(settings.burst.max(1)),
            refilled_at: now,
            window_start: now,
            window_drops: 0,
            dropped: 0,
            unreported: 0,
            reported_at: None,
            locked_until: None,
        }
    }

    /// Draws one frame arriving at `now` from the bucket.
    pub fn on_frame(&mut self, now: Instant) -> Verdict {
        let s = self.settings;
        let elapsed_secs = now
            .saturating_duration_since(self.refilled_at)
            .as_secs_f64();
        let burst = f64::from(s.burst.max(1));
        self.tokens = (self.tokens + elapsed_secs * s.rate_hz.max(0.0)).min(burst);
        self.refilled_at = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            return Verdict::Admit;
        }
        self.dropped = self.dropped.saturating_add(1);
        self.unreported = self.unreported.saturating_add(1);
        if self.window_drops == 0
            || now.saturating_duration_since(self.window_start) > s.abuse_window
        {
            self.window_start = now;
            self.window_drops = 0;
        }
        self.window_drops = self.window_drops.saturating_add(1);
        if self.window_drops > s.abuse_drops {
            self.locked_until = now.checked_add(s.abuse_window);
            Verdict::Close
        } else {
            Verdict::Drop
        }
    }

    /// If new sockets are refused at `now` (for `abuse_window` after a close): how long
    /// until one may connect again.
    pub fn locked_out(&self, now: Instant) -> Option<Duration> {
        let until = self.locked_until?;
        (until > now).then(|| until - now)
    }

    /// Frames dropped on this socket so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Frames dropped since the last report, if there are some and a report is due
    /// at `now` (the first one at once, then at most one per `report_every`).
    pub fn report_due(&self, now: Instant) -> Option<u64> {
        let due = self
            .reported_at
            .is_none_or(|t| now.saturating_duration_since(t) >= self.settings.report_every);
        (self.unreported > 0 && due).then_some(self.unreported)
    }

    /// Frames dropped since the last report, whether a report is due or not (for the
    /// last report when the socket closes).
    pub fn unreported(&self) -> u64 {
        self.unreported
    }

    /// `count` dropped frames were reported at `now`.
    pub fn reported(&mut self, count: u64, now: Instant) {
        self.unreported = self.unreported.saturating_sub(count);
        self.reported_at = Some(now);
    }
}

/// Each UAV's budget, by UAV id, shared by its sockets: the bucket and the drop count
/// outlive a socket. At most one per registered UAV (only a UAV's own token opens its
/// socket).
#[derive(Debug, Default)]
pub struct InboundBudgets {
    by_uav: Mutex<HashMap<String, SharedBudget>>,
}

/// One UAV's budget, drawn from by each of its sockets.
pub type SharedBudget = Arc<Mutex<InboundBudget>>;

/// Locks one budget; its state stays consistent under a panic (each update is short
/// and leaves it valid).
pub fn lock(budget: &SharedBudget) -> MutexGuard<'_, InboundBudget> {
    budget.lock().unwrap_or_else(PoisonError::into_inner)
}

impl InboundBudgets {
    /// If `uav_id` was closed for abuse and may not open a socket at `now`: how long
    /// until it may.
    pub fn locked_out(&self, uav_id: &str, now: Instant) -> Option<Duration> {
        let budget = self
            .by_uav
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(uav_id)?
            .clone();
        lock(&budget).locked_out(now)
    }

    /// The budget of `uav_id`'s sockets: the one its earlier sockets drew from, or a
    /// full one with `settings`.
    pub fn of(&self, uav_id: &str, settings: BudgetSettings, now: Instant) -> SharedBudget {
        self.by_uav
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .entry(uav_id.to_owned())
            .or_insert_with(|| Arc::new(Mutex::new(InboundBudget::new(settings, now))))
            .clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> BudgetSettings {
        BudgetSettings {
            rate_hz: 10.0,
            burst: 5,
            abuse_drops: 3,
            abuse_window: Duration::from_secs(1),
            report_every: Duration::from_secs(1),
        }
    }

    #[test]
    fn a_burst_passes_then_the_rate_refills() {
        let t0 = Instant::now();
        let mut b = InboundBudget::new(settings(), t0);
        for _ in 0..5 {
            assert_eq!(b.on_frame(t0), Verdict::Admit);
        }
        assert_eq!(b.on_frame(t0), Verdict::Drop);
        // 10 Hz: one frame per 100 ms comes back.
        assert_eq!(b.on_frame(t0 + Duration::from_millis(100)), Verdict::Admit);
        assert_eq!(b.on_frame(t0 + Duration::from_millis(100)), Verdict::Drop);
        assert_eq!(b.dropped(), 2);
        // A long quiet spell refills to the burst, not more.
        let t1 = t0 + Duration::from_secs(60);
        for _ in 0..5 {
            assert_eq!(b.on_frame(t1), Verdict::Admit);
        }
        assert_eq!(b.on_frame(t1), Verdict::Drop);
    }

    #[test]
    fn sustained_drops_close_and_sparse_drops_do_not() {
        let t0 = Instant::now();
        let mut b = InboundBudget::new(settings(), t0);
        for _ in 0..5 {
            b.on_frame(t0);
        }
        // Three drops within the window are tolerated, the fourth closes.
        for _ in 0..3 {
            assert_eq!(b.on_frame(t0), Verdict::Drop);
        }
        assert_eq!(b.on_frame(t0), Verdict::Close);
        // New sockets are refused for the window, then allowed.
        assert_eq!(b.locked_out(t0), Some(Duration::from_secs(1)));
        assert_eq!(
            b.locked_out(t0 + Duration::from_millis(400)),
            Some(Duration::from_millis(600))
        );
        assert_eq!(b.locked_out(t0 + Duration::from_secs(1)), None);

        // One drop every 2 s (windows of 1 s) never closes.
        let mut b = InboundBudget::new(settings(), t0);
        for _ in 0..5 {
            b.on_frame(t0);
        }
        for i in 0..50 {
            let t = t0 + Duration::from_secs(2 * i);
            // Drain what refilled, then one over.
            while b.on_frame(t) == Verdict::Admit {}
        }
        assert_eq!(b.dropped(), 50);
        assert_eq!(b.locked_out(t0 + Duration::from_secs(100)), None);
    }

    #[test]
    fn reports_are_rate_bounded_and_lose_no_count() {
        let t0 = Instant::now();
        let mut b = InboundBudget::new(settings(), t0);
        assert_eq!(b.report_due(t0), None);
        for _ in 0..7 {
            b.on_frame(t0);
        }
        assert_eq!(b.report_due(t0), Some(2));
        b.reported(2, t0);
        b.on_frame(t0 + Duration::from_millis(10));
        assert_eq!(b.report_due(t0 + Duration::from_millis(10)), None);
        assert_eq!(b.unreported(), 1);
        assert_eq!(b.report_due(t0 + Duration::from_secs(1)), Some(1));
    }

    #[test]
    fn a_uavs_sockets_share_one_bucket_and_a_reconnect_gets_no_fresh_one() {
        let t0 = Instant::now();
        let budgets = InboundBudgets::default();
        let first = budgets.of("a", settings(), t0);
        while lock(&first).on_frame(t0) == Verdict::Admit {}
        drop(first);
        // A reconnect, at once: still empty, and the drops still count towards the close.
        let again = budgets.of("a", settings(), t0);
        let second = budgets.of("a", settings(), t0);
        assert_eq!(lock(&again).on_frame(t0), Verdict::Drop);
        assert_eq!(lock(&second).on_frame(t0), Verdict::Drop);
        assert_eq!(lock(&again).on_frame(t0), Verdict::Close);
        assert!(budgets.locked_out("a", t0).is_some());
        assert_eq!(budgets.locked_out("b", t0), None);
        // Another UAV has its own; a while later the bucket has refilled.
        assert_eq!(
            lock(&budgets.of("b", settings(), t0)).on_frame(t0),
            Verdict::Admit
        );
        let later = t0 + Duration::from_secs(5);
        let refilled = budgets.of("a", settings(), later);
        for _ in 0..5 {
            assert_eq!(lock(&refilled).on_frame(later), Verdict::Admit);
        }
    }
}
