//! A party's own clock: a constant offset and a constant rate error against true time.

use serde::{Deserialize, Serialize};

use crate::Nanos;

/// Parts per billion in one part per million.
const PPB_PER_PPM: f64 = 1e3;
/// One billion, the denominator of the clock rate `(1e9 + drift_ppb) / 1e9`.
const BILLION: i128 = 1_000_000_000;
/// Largest accepted |drift|, in ppm: far beyond any real oscillator (±1 %), and it keeps
/// the rate strictly positive so the clock never stops or runs backwards.
pub const MAX_ABS_DRIFT_PPM: f64 = 1e4;

/// Why a [`PartyClock`] was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ClockError {
    /// The drift was not finite or its magnitude exceeded [`MAX_ABS_DRIFT_PPM`].
    #[error("clock drift must be finite with |drift| <= {MAX_ABS_DRIFT_PPM} ppm, got {drift_ppm}")]
    InvalidDrift {
        /// The rejected drift, in ppm.
        drift_ppm: f64,
    },
}

/// The clock of one party (the server or a UAV) as a function of true (simulation) time.
///
/// The clock reads
///
/// `local_nanos = offset_nanos + floor(true_nanos * (1 + drift_ppm * 1e-6))`
///
/// with the drift quantised to 1 ppb (0.001 ppm) so that the arithmetic is exact integer
/// arithmetic (in `i128`): conversions are deterministic and [`Self::true_from_local`]
/// is the exact inverse of [`Self::local_from_true`] (see its docs for the precise
/// statement). A drift of +100 ppm means the party's clock gains 100 µs per true second.
///
/// The harness uses this to give each party its own notion of time: a party reads only
/// its local clock, and a wakeup it asks for at a local time happens at the true time at
/// which its clock first shows that reading.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PartyClock {
    /// What the clock reads at true time 0, in nanoseconds (local minus true at t = 0).
    /// Typical: anything; an internet host can be seconds off before sync.
    pub offset_nanos: Nanos,
    /// Rate error in parts per million: the clock advances `1 + drift_ppm * 1e-6` local
    /// nanoseconds per true nanosecond. Typical crystal oscillators: ±10..100 ppm.
    /// Quantised to 0.001 ppm; must satisfy |drift_ppm| <= [`MAX_ABS_DRIFT_PPM`].
    pub drift_ppm: f64,
}

impl PartyClock {
    /// A clock that reads true time exactly (offset 0, no drift). Same as `default()`.
    pub fn ideal() -> Self {
        Self::default()
    }

    /// A clock with the given offset (ns) and drift (ppm), validated.
    pub fn new(offset_nanos: Nanos, drift_ppm: f64) -> Result<Self, ClockError> {
        let clock = Self {
            offset_nanos,
            drift_ppm,
        };
        clock.validate()?;
        Ok(clock)
    }

    /// Checks the drift is finite and within [`MAX_ABS_DRIFT_PPM`].
    pub fn validate(&self) -> Result<(), ClockError> {
        if self.drift_ppm.is_finite() && self.drift_ppm.abs() <= MAX_ABS_DRIFT_PPM {
            Ok(())
        } else {
            Err(ClockError::InvalidDrift {
                drift_ppm: self.drift_ppm,
            })
        }
    }

    /// The rate numerator over [`BILLION`]: `1e9 + drift_ppb`. Positive for any drift that
    /// passes validation; an unvalidated, absurd drift is clamped so the rate stays >= 1 ppb.
    fn rate_ppb(&self) -> i128 {
        let drift_ppb = (self.drift_ppm * PPB_PER_PPM).round();
        let drift_ppb = if drift_ppb.is_finite() {
            drift_ppb as i128
        } else {
            0
        };
        (BILLION + drift_ppb).max(1)
    }

    /// The party's clock reading at `true_nanos`:
    /// `offset_nanos + floor(true_nanos * rate)` (saturating at the `i64` range).
    pub fn local_from_true(&self, true_nanos: Nanos) -> Nanos {
        let scaled = (true_nanos as i128 * self.rate_ppb()).div_euclid(BILLION);
        saturate(scaled + self.offset_nanos as i128)
    }

    /// The first true nanosecond at which the clock reads at least `local_nanos`:
    /// `ceil((local_nanos - offset_nanos) / rate)`.
    ///
    /// This is the exact inverse of [`Self::local_from_true`] in the sense of a Galois
    /// connection: for all `t` and `l`,
    /// `local_from_true(t) >= l` if and only if `t >= true_from_local(l)`.
    /// Consequently `true_from_local(local_from_true(t)) == t` whenever the clock runs at
    /// least as fast as true time (drift >= 0; every true nanosecond has its own reading),
    /// and `local_from_true(true_from_local(l)) == l` whenever it runs at most as fast
    /// (drift <= 0; every local reading occurs). A fast clock skips some readings; a
    /// wakeup at a skipped reading happens at the first true time past it.
    pub fn true_from_local(&self, local_nanos: Nanos) -> Nanos {
        let since_offset = local_nanos as i128 - self.offset_nanos as i128;
        let numerator = since_offset * BILLION;
        let rate = self.rate_ppb();
        // ceil(a / b) for b > 0, exact for negative a too.
        saturate(-((-numerator).div_euclid(rate)))
    }
}

fn saturate(value: i128) -> Nanos {
    value.clamp(Nanos::MIN as i128, Nanos::MAX as i128) as Nanos
}
