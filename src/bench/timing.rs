//! What the benches' timings are summarised by: one nearest-rank percentile.

use std::time::Duration;

/// The nearest-rank `q` quantile of `sorted` (ascending), µs; NaN when empty.
pub(crate) fn percentile_us(sorted: &[Duration], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let idx = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[idx].as_secs_f64() * 1e6
}
