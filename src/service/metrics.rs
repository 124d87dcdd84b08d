//! Service metrics: control ticks, tick-to-horizon latency and the flight log's
//! throughput, for `GET /api/metrics` and `cloudpilot bench --service`.
//!
//! Tick-to-horizon latency is measured per tick from the moment the tick fires (before
//! the MPC solve is handed to the blocking pool) to the moment the horizon is queued
//! for the UAV's socket writer: solve time plus any wait for a blocking thread and for
//! the session task to be scheduled. The most recent [`LATENCY_WINDOW`] ticks are kept
//! for the percentiles; the histograms (solve time, tick to horizon) and the other
//! counters since start are what `GET /metrics` exports (`super::prometheus`).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::faults::Fault;
use super::histogram::{Histogram, HistogramSnapshot};
use super::separation_alarm::SeparationMetrics;
use crate::ncs::messages::FailsafeStatus;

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
    /// Tick-to-horizon latencies since start.
    tick_to_horizon: Histogram,
    /// The control logic's own time of the ticks that sent a horizon (the MPC solve).
    solve: Histogram,
    /// Failsafes the UAVs reported entering: hold, landing.
    failsafes: [AtomicU64; 2],
    refits_adopted: AtomicU64,
    refits_rejected: AtomicU64,
    /// Open WebSockets by [`SocketKind`].
    sockets: [AtomicU64; 3],
}

/// What a WebSocket is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SocketKind {
    /// A UAV's link (`/ws/uav/{id}`).
    Uav,
    /// The live operator stream (`/ws/operator`).
    Operator,
    /// A stored flight's replay (`/ws/replay/{id}`).
    Replay,
}

impl SocketKind {
    /// Every kind, in the order of [`Totals::sockets`].
    pub const ALL: [SocketKind; 3] = [SocketKind::Uav, SocketKind::Operator, SocketKind::Replay];

    /// Its name (`GET /metrics` labels).
    pub fn name(self) -> &'static str {
        match self {
            SocketKind::Uav => "uav",
            SocketKind::Operator => "operator",
            SocketKind::Replay => "replay",
        }
    }
}

/// An open WebSocket, counted until it is dropped.
#[derive(Debug)]
pub struct OpenSocket {
    metrics: Arc<Metrics>,
    kind: SocketKind,
}

impl Drop for OpenSocket {
    fn drop(&mut self) {
        self.metrics.sockets[self.kind as usize].fetch_sub(1, Ordering::Relaxed);
    }
}

/// The counters and histograms since start (`GET /metrics`).
#[derive(Debug, Clone, PartialEq)]
pub struct Totals {
    /// Control ticks run.
    pub ticks: u64,
    /// Ticks that sent a horizon.
    pub horizons: u64,
    /// Ticks whose tick-to-horizon latency exceeded the control period.
    pub late_ticks: u64,
    /// Tick-to-horizon latency.
    pub tick_to_horizon: HistogramSnapshot,
    /// The control logic's time in ticks that sent a horizon.
    pub solve: HistogramSnapshot,
    /// Failsafes entered: hold, landing.
    pub failsafes_hold: u64,
    /// Failsafes entered: landing.
    pub failsafes_landing: u64,
    /// Live GP refits swapped in.
    pub refits_adopted: u64,
    /// Live GP refits that failed the adoption gate.
    pub refits_rejected: u64,
    /// Open WebSockets, in the order of [`SocketKind::ALL`].
    pub sockets: [u64; 3],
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
        self.tick_to_horizon.observe(us);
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

    /// Records the control logic's time of a tick that sent a horizon, µs.
    pub fn record_solve(&self, us: u64) {
        self.solve.observe(us);
    }

    /// Records a failsafe change the UAV reported (entering `hold` or `landing`).
    pub fn record_failsafe(&self, status: FailsafeStatus) {
        let i = match status {
            FailsafeStatus::Off => return,
            FailsafeStatus::Hold => 0,
            FailsafeStatus::Landing => 1,
        };
        self.failsafes[i].fetch_add(1, Ordering::Relaxed);
    }

    /// Records a finished live GP refit: adopted or rejected by the gate.
    pub fn record_refit(&self, adopted: bool) {
        let n = if adopted {
            &self.refits_adopted
        } else {
            &self.refits_rejected
        };
        n.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a WebSocket of `kind` as open until the returned guard is dropped.
    pub fn socket_opened(self: &Arc<Self>, kind: SocketKind) -> OpenSocket {
        self.sockets[kind as usize].fetch_add(1, Ordering::Relaxed);
        OpenSocket {
            metrics: Arc::clone(self),
            kind,
        }
    }

    /// The counters and histograms since start. Read in the reverse order a tick
    /// counts them (ticks, horizons, tick to horizon, solve), so that a tick finishing
    /// meanwhile never makes a later count exceed an earlier one: solves ≤ latencies
    /// ≤ horizons ≤ ticks holds in every snapshot.
    pub fn totals(&self) -> Totals {
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        Totals {
            solve: self.solve.snapshot(),
            tick_to_horizon: self.tick_to_horizon.snapshot(),
            late_ticks: load(&self.late_ticks),
            horizons: load(&self.horizons),
            ticks: load(&self.ticks),
            failsafes_hold: load(&self.failsafes[0]),
            failsafes_landing: load(&self.failsafes[1]),
            refits_adopted: load(&self.refits_adopted),
            refits_rejected: load(&self.refits_rejected),
            sockets: self.sockets.each_ref().map(load),
        }
    }

    /// Forgets the latencies kept for the percentiles (e.g. after a benchmark's
    /// warm-up); the histograms since start keep them.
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
    fn totals_count_since_start_and_sockets_while_open() {
        let m = Arc::new(Metrics::default());
        m.record_tick(Some(700), 100_000);
        m.record_tick(None, 100_000);
        m.record_solve(300);
        m.clear_latencies();
        m.record_failsafe(FailsafeStatus::Hold);
        m.record_failsafe(FailsafeStatus::Off);
        m.record_failsafe(FailsafeStatus::Landing);
        m.record_failsafe(FailsafeStatus::Hold);
        m.record_refit(true);
        m.record_refit(false);
        m.record_refit(false);
        let uav = m.socket_opened(SocketKind::Uav);
        let op = m.socket_opened(SocketKind::Operator);
        let op2 = m.socket_opened(SocketKind::Operator);
        drop(op);
        let t = m.totals();
        assert_eq!((t.ticks, t.horizons, t.late_ticks), (2, 1, 0));
        assert_eq!(t.tick_to_horizon.count, 1);
        assert!((t.tick_to_horizon.sum_secs - 700e-6).abs() < 1e-12);
        assert_eq!(t.solve.count, 1);
        assert_eq!((t.failsafes_hold, t.failsafes_landing), (2, 1));
        assert_eq!((t.refits_adopted, t.refits_rejected), (1, 2));
        assert_eq!(t.sockets, [1, 1, 0]);
        drop((uav, op2));
        assert_eq!(m.totals().sockets, [0, 0, 0]);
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
