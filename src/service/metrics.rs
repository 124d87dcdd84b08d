//! Service metrics: control ticks, tick-to-horizon latency and the flight log's
//! throughput, for `GET /api/metrics` and `cloudpilot bench --service`.
//!
//! Tick-to-horizon latency is measured per tick from the moment the tick fires (before
//! the MPC solve is handed to the blocking pool) to the moment the horizon is queued
//! for the UAV's socket writer: solve time plus any wait for a blocking thread and for
//! the session task to be scheduled. The most recent [`LATENCY_WINDOW`] ticks are kept.

use std::collections::VecDeque;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::faults::Fault;
use super::separation_alarm::SeparationMetrics;

/// Latencies kept for the percentiles.
pub const LATENCY_WINDOW: usize = 20_000;

/// Counters shared by every session task.
#[derive(Debug, Default)]
pub struct Metrics {
    ticks: AtomicU64,
    horizons: AtomicU64,
    late_ticks: AtomicU64,
    inbound_dropped: AtomicU64,
    latencies_us: Mutex<VecDeque<u32>>,
}

/// Percentiles of the tick-to-horizon latency, µs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct LatencySummary {
    /// Ticks the percentiles are over.
    pub count: usize,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Largest, µs.
    pub max_us: f64,
}

/// A snapshot of the metrics (`GET /api/metrics`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct MetricsSnapshot {
    /// Registered UAV sessions.
    pub sessions: usize,
    /// Control ticks run since start.
    pub ticks: u64,
    /// Ticks that produced a horizon.
    pub horizons: u64,
    /// Ticks whose tick-to-horizon latency exceeded the control period.
    pub late_ticks: u64,
    /// Tick-to-horizon latency over the most recent ticks.
    pub tick_to_horizon: LatencySummary,
    /// UAV frames dropped unread because their socket was over its inbound budget.
    pub inbound_dropped: u64,
    /// Flight-log records written to SQLite since start.
    pub log_written: u64,
    /// Flight-log records dropped because the writer's queue was full.
    pub log_dropped: u64,
    /// Flight-log records whose write failed.
    pub log_failed: u64,
    /// Faults raised since start (log writer failing or dropping, session panics).
    pub faults: u64,
    /// The most recent faults, oldest first.
    pub recent_faults: Vec<Fault>,
    /// The separation checks: alarms, holds, refused and overridden assignments, the
    /// live check's cost.
    pub separation: SeparationMetrics,
}

impl Metrics {
    /// Records one tick; `latency_us` when it sent a horizon, and whether it was late.
    pub fn record_tick(&self, latency_us: Option<u64>, period_us: u64) {
        self.ticks.fetch_add(1, Ordering::Relaxed);
        let Some(us) = latency_us else {
            return;
        };
        self.horizons.fetch_add(1, Ordering::Relaxed);
        if us > period_us {
            self.late_ticks.fetch_add(1, Ordering::Relaxed);
        }
        if let Ok(mut l) = self.latencies_us.lock() {
            if l.len() == LATENCY_WINDOW {
                l.pop_front();
            }
            l.push_back(u32::try_from(us).unwrap_or(u32::MAX));
        }
    }

    /// Counts one UAV frame dropped over its socket's inbound budget.
    pub fn record_inbound_dropped(&self) {
        self.inbound_dropped.fetch_add(1, Ordering::Relaxed);
    }

    /// Forgets the latencies kept so far (e.g. after a benchmark's warm-up).
    pub fn clear_latencies(&self) {
        if let Ok(mut l) = self.latencies_us.lock() {
            l.clear();
        }
    }

    /// Counters and latency percentiles (the log and session fields are filled in by
    /// the caller, who knows them).
    pub fn snapshot(&self) -> MetricsSnapshot {
        let mut v: Vec<u32> = self
            .latencies_us
            .lock()
            .map(|l| l.iter().copied().collect())
            .unwrap_or_default();
        v.sort_unstable();
        MetricsSnapshot {
            ticks: self.ticks.load(Ordering::Relaxed),
            horizons: self.horizons.load(Ordering::Relaxed),
            late_ticks: self.late_ticks.load(Ordering::Relaxed),
            inbound_dropped: self.inbound_dropped.load(Ordering::Relaxed),
            tick_to_horizon: summarise(&v),
            ..MetricsSnapshot::default()
        }
    }
}

/// Nearest-rank percentiles of sorted values.
fn summarise(sorted: &[u32]) -> LatencySummary {
    let Some(&max) = sorted.last() else {
        return LatencySummary::default();
    };
    let rank = |p: f64| {
        let i = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
        f64::from(sorted[i])
    };
    LatencySummary {
        count: sorted.len(),
        p50_us: rank(0.5),
        p99_us: rank(0.99),
        max_us: f64::from(max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let m = Metrics::default();
        for us in 1..=100 {
            m.record_tick(Some(us), 50);
        }
        m.record_tick(None, 50);
        let s = m.snapshot();
        assert_eq!(s.ticks, 101);
        assert_eq!(s.horizons, 100);
        assert_eq!(s.late_ticks, 50);
        assert_eq!(s.tick_to_horizon.count, 100);
        assert_eq!(s.tick_to_horizon.p50_us, 50.0);
        assert_eq!(s.tick_to_horizon.p99_us, 99.0);
        assert_eq!(s.tick_to_horizon.max_us, 100.0);
        m.clear_latencies();
        assert_eq!(m.snapshot().tick_to_horizon, LatencySummary::default());
    }

    #[test]
    fn the_window_keeps_the_most_recent() {
        let m = Metrics::default();
        for _ in 0..LATENCY_WINDOW {
            m.record_tick(Some(1_000_000), 100_000);
        }
        for _ in 0..LATENCY_WINDOW {
            m.record_tick(Some(10), 100_000);
        }
        assert_eq!(m.snapshot().tick_to_horizon.max_us, 10.0);
    }
}
