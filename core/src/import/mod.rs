//! Flights from other tools' logs, as the project's [`Flight`](crate::flight::Flight).
//!
//! - [`px4`]: airborne, velocity-controlled stretches of a PX4 ULog (parsed by
//!   [`crate::ulog`]), in the project's frame, resampled onto a uniform grid.

pub mod px4;
