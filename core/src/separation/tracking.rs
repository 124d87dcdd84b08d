//! A UAV's recent tracking error as a margin: the rolling percentile (95th by default)
//! of `|p − p_d|` over a time window (30 s by default). Pure: every sample carries its
//! server time, and the window is measured from the newest one.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::{Nanos, secs_to_nanos};

use super::SeparationError;

/// Settings of a [`TrackingErrorTracker`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackingErrorSettings {
    /// The window, s. Default 30.
    pub window_secs: f64,
    /// The percentile, in (0, 1]. Default 0.95.
    pub percentile: f64,
    /// The margin of a UAV with no sample in the window yet, m. Default 0.2 (about twice
    /// the thesis's uncompensated tracking RMSE).
    pub unknown_error_m: f64,
}

impl Default for TrackingErrorSettings {
    fn default() -> Self {
        Self {
            window_secs: 30.0,
            percentile: 0.95,
            unknown_error_m: 0.2,
        }
    }
}

impl TrackingErrorSettings {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), SeparationError> {
        let invalid = |field, value, reason| {
            Err(SeparationError::InvalidSetting {
                field,
                value,
                reason,
            })
        };
        if !(self.window_secs.is_finite() && self.window_secs > 0.0) {
            return invalid("window_secs", self.window_secs, "must be finite and > 0");
        }
        if !(self.percentile > 0.0 && self.percentile <= 1.0) {
            return invalid("percentile", self.percentile, "must be in (0, 1]");
        }
        if !(self.unknown_error_m.is_finite() && self.unknown_error_m >= 0.0) {
            return invalid(
                "unknown_error_m",
                self.unknown_error_m,
                "must be finite and ≥ 0",
            );
        }
        Ok(())
    }
}

/// The rolling percentile of one UAV's tracking error. Samples are kept in time order
/// and, separately, sorted by value, so a query is O(1) and a sample O(window).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingErrorTracker {
    settings: TrackingErrorSettings,
    window_nanos: Nanos,
    by_time: VecDeque<(Nanos, f64)>,
    by_value: Vec<f64>,
}

impl TrackingErrorTracker {
    /// An empty tracker.
    pub fn new(settings: TrackingErrorSettings) -> Result<Self, SeparationError> {
        settings.validate()?;
        Ok(Self {
            window_nanos: secs_to_nanos(settings.window_secs),
            settings,
            by_time: VecDeque::new(),
            by_value: Vec::new(),
        })
    }

    /// Adds the tracking error `error_m` measured at `stamp_server_nanos` and drops what
    /// has left the window. A sample older than the window is ignored; a negative or
    /// non-finite error is refused and changes nothing.
    pub fn push(&mut self, stamp_server_nanos: Nanos, error_m: f64) -> Result<(), SeparationError> {
        if !(error_m.is_finite() && error_m >= 0.0) {
            return Err(SeparationError::InvalidSample {
                field: "error_m",
                value: error_m,
                reason: "a tracking error must be finite and ≥ 0",
            });
        }
        let newest = self
            .by_time
            .back()
            .map_or(stamp_server_nanos, |(t, _)| (*t).max(stamp_server_nanos));
        if stamp_server_nanos < newest - self.window_nanos {
            return Ok(());
        }
        // Telemetry can arrive out of order: insert by time (almost always at the back).
        let at = self
            .by_time
            .iter()
            .rposition(|(t, _)| *t <= stamp_server_nanos)
            .map_or(0, |i| i + 1);
        self.by_time.insert(at, (stamp_server_nanos, error_m));
        let v = self.by_value.partition_point(|x| *x < error_m);
        self.by_value.insert(v, error_m);
        self.expire(newest);
        Ok(())
    }

    /// Drops the samples older than the window ending at `now_server_nanos` (call it
    /// when no telemetry comes, so old errors do not stay forever).
    pub fn expire(&mut self, now_server_nanos: Nanos) {
        let from = now_server_nanos - self.window_nanos;
        while let Some((t, e)) = self.by_time.front().copied() {
            if t >= from {
                break;
            }
            self.by_time.pop_front();
            let v = self.by_value.partition_point(|x| *x < e);
            self.by_value.remove(v);
        }
    }

    /// Samples in the window.
    pub fn len(&self) -> usize {
        self.by_time.len()
    }

    /// No sample in the window.
    pub fn is_empty(&self) -> bool {
        self.by_time.is_empty()
    }

    /// The percentile of the errors in the window (nearest rank: the smallest error at
    /// least that fraction of the samples do not exceed), m; `None` when empty.
    pub fn percentile_m(&self) -> Option<f64> {
        let n = self.by_value.len();
        if n == 0 {
            return None;
        }
        let rank = ((self.settings.percentile * n as f64).ceil() as usize).clamp(1, n);
        self.by_value.get(rank - 1).copied()
    }

    /// The margin for the separation checks: the percentile, or the settings'
    /// `unknown_error_m` with no sample in the window.
    pub fn margin_m(&self) -> f64 {
        self.percentile_m().unwrap_or(self.settings.unknown_error_m)
    }

    /// Forgets every sample (e.g. after a long outage).
    pub fn clear(&mut self) {
        self.by_time.clear();
        self.by_value.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The reference: sort the samples in the window, take the nearest rank.
    fn reference(samples: &[(Nanos, f64)], now: Nanos, window: Nanos, p: f64) -> Option<f64> {
        let mut v: Vec<f64> = samples
            .iter()
            .filter(|(t, _)| *t >= now - window && *t <= now)
            .map(|(_, e)| *e)
            .collect();
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            return None;
        }
        let rank = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
        Some(v[rank - 1])
    }

    #[test]
    fn the_rolling_percentile_matches_sorting_the_window() {
        let settings = TrackingErrorSettings::default();
        let window = secs_to_nanos(settings.window_secs);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut tracker = TrackingErrorTracker::new(settings).unwrap();
        let mut pushed = Vec::new();
        let mut t: Nanos = 0;
        for i in 0..6000 {
            // 20 Hz telemetry with jitter; one sample in ten arrives up to 0.3 s late.
            t += 50_000_000 + rng.random_range(-5_000_000..5_000_000);
            let stamp = if i % 10 == 3 {
                t - rng.random_range(0..300_000_000)
            } else {
                t
            };
            let e = rng.random_range(0.0..0.2) + if i % 97 == 0 { 1.0 } else { 0.0 };
            tracker.push(stamp, e).unwrap();
            pushed.push((stamp, e));
            let newest = pushed.iter().map(|(s, _)| *s).max().unwrap();
            assert_eq!(
                tracker.percentile_m(),
                reference(&pushed, newest, window, 0.95),
                "sample {i}"
            );
        }
        // 30 s at 20 Hz.
        assert!((590..=610).contains(&tracker.len()), "{}", tracker.len());
    }

    #[test]
    fn old_errors_expire_and_bad_errors_are_refused() {
        let mut tracker = TrackingErrorTracker::new(TrackingErrorSettings::default()).unwrap();
        assert_eq!(tracker.margin_m(), 0.2);
        for i in 0..20 {
            tracker.push(i * 100_000_000, 0.01 * i as f64).unwrap();
        }
        // Nearest rank of 95 % of 20 samples is the 19th: 0.18.
        assert!((tracker.percentile_m().unwrap() - 0.18).abs() < 1e-12);
        assert!(tracker.push(0, f64::NAN).is_err());
        assert!(tracker.push(0, -0.1).is_err());
        assert_eq!(tracker.len(), 20);
        tracker.expire(secs_to_nanos(31.85));
        assert_eq!(tracker.len(), 1);
        assert_eq!(tracker.percentile_m(), Some(0.19));
        tracker.expire(secs_to_nanos(60.0));
        assert!(tracker.is_empty());
        assert_eq!(tracker.margin_m(), 0.2);
    }
}
