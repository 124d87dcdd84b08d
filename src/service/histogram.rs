//! A cumulative latency histogram with fixed buckets (µs), counted since start: what
//! Prometheus's histograms are (`GET /metrics` encodes it), and unlike the window of
//! recent latencies `GET /api/metrics` takes percentiles of, it forgets nothing.

use std::sync::atomic::{AtomicU64, Ordering};

/// Upper bounds of the latency buckets, µs: 0.5 ms to 2 s, about 2.5× apart. The
/// thesis's control period is 100 ms; its MPC solves in a few ms.
pub const LATENCY_BUCKETS_US: [u64; 12] = [
    500, 1_000, 2_500, 5_000, 10_000, 25_000, 50_000, 100_000, 250_000, 500_000, 1_000_000,
    2_000_000,
];

/// Counts per bucket (plus one above the last bound), their sum and number.
#[derive(Debug)]
pub struct Histogram {
    bounds_us: &'static [u64],
    /// One per bound, and the last for values above every bound.
    counts: Vec<AtomicU64>,
    sum_us: AtomicU64,
}

/// A histogram as read at one moment, in seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct HistogramSnapshot {
    /// `(upper bound s, observations in this bucket only)`, the last bound +∞.
    pub buckets: Vec<(f64, u64)>,
    /// Sum of the observations, s.
    pub sum_secs: f64,
    /// Number of observations.
    pub count: u64,
}

impl Default for Histogram {
    /// An empty histogram on [`LATENCY_BUCKETS_US`].
    fn default() -> Self {
        Self::new(&LATENCY_BUCKETS_US)
    }
}

impl Histogram {
    /// An empty histogram on `bounds_us` (increasing).
    pub fn new(bounds_us: &'static [u64]) -> Self {
        Self {
            bounds_us,
            counts: (0..=bounds_us.len()).map(|_| AtomicU64::new(0)).collect(),
            sum_us: AtomicU64::new(0),
        }
    }

    /// Counts one observation of `us` µs (in the first bucket whose bound is ≥ it).
    pub fn observe(&self, us: u64) {
        let i = self.bounds_us.partition_point(|&b| b < us);
        self.counts[i].fetch_add(1, Ordering::Relaxed);
        self.sum_us.fetch_add(us, Ordering::Relaxed);
    }

    /// The counts so far.
    pub fn snapshot(&self) -> HistogramSnapshot {
        let buckets: Vec<(f64, u64)> = self
            .bounds_us
            .iter()
            .map(|&b| b as f64 / 1e6)
            .chain(std::iter::once(f64::INFINITY))
            .zip(self.counts.iter().map(|c| c.load(Ordering::Relaxed)))
            .collect();
        HistogramSnapshot {
            count: buckets.iter().map(|(_, n)| n).sum(),
            buckets,
            sum_secs: self.sum_us.load(Ordering::Relaxed) as f64 / 1e6,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observations_land_in_the_first_bucket_whose_bound_holds_them() {
        static BOUNDS: [u64; 3] = [10, 100, 1000];
        let h = Histogram::new(&BOUNDS);
        for us in [0, 10, 11, 100, 1000, 1001, 5_000_000] {
            h.observe(us);
        }
        let s = h.snapshot();
        assert_eq!(
            s.buckets,
            [(1e-5, 2), (1e-4, 2), (1e-3, 1), (f64::INFINITY, 2)]
        );
        assert_eq!(s.count, 7);
        assert!((s.sum_secs - 5_002_122e-6).abs() < 1e-12);
    }
}
