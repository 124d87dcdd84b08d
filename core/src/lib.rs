//! The pure, clock-free control core of cloudpilot.
//!
//! Nothing in this crate owns a clock, a socket, a thread, a database or a logger:
//! time comes in as an argument (`now_nanos`, `dt_secs`) and randomness as a seeded
//! RNG. The same code therefore runs inside the virtual-time simulator and inside the
//! live service (the `cloudpilot` crate), and the compiler enforces the boundary: this
//! crate does not depend on tokio, axum, sqlx or rerun.
//!
//! # Layout
//!
//! - [`vehicle`]: the state and input types and the nominal time constants, below
//!   everything else.
//! - [`model`]: the dynamics trait, the nominal first-order velocity model with exact
//!   zero-order-hold discretisation, the effects model, the sparse GP residual and the
//!   learned model `f = f_n + effects + g`, and their evaluation against a flight.
//! - [`trajectory`]: desired trajectories (hover, circle, lemniscate, waypoints),
//!   their validation (finite, geofence, speed limit) and sampling as `x_d(t)`.
//! - [`sim`]: the truth plant with named hidden effects, the emulated network link,
//!   the discrete-event virtual-time harness, networked experiments.
//! - [`flight`]: flight logs (the CSV format), uniform series and the resampler.
//! - [`physics`]: the effect library: named effects, input pipeline, right-hand side,
//!   RK4, used by the plant, the model versions and the discrepancy fitter.
//! - [`figure`]: figures as plain data (title, axes, named series), rendered by the shell.
//! - [`separation`]: keeping the fleet apart (assignment check, live check of the
//!   predicted horizons, alarms, resolution).
//! - [`stats`]: distribution tails, descriptive statistics, the whiteness test and the
//!   paired adoption gate.
//! - [`ulog`], [`import`]: PX4 ULog files read from bytes, and flight stretches taken
//!   from them.
//! - `mpc`, `ncs`, `discrepancy`: see `ARCHITECTURE.md` for what each holds.

pub mod discrepancy;
pub mod figure;
pub mod flight;
pub mod import;
pub mod model;
pub mod mpc;
pub mod ncs;
pub mod physics;
pub mod separation;
pub mod sim;
pub mod stats;
pub mod trajectory;
pub mod ulog;
pub mod vehicle;

/// Nanoseconds on some party's clock. Which clock is always said by the name of the
/// variable (`server_nanos`, `uav_nanos`, `true_nanos`).
pub type Nanos = i64;

/// Nanoseconds per second, for conversions at the edges.
pub const NANOS_PER_SEC: f64 = 1e9;

/// Converts seconds to nanoseconds, rounding to the nearest nanosecond.
pub fn secs_to_nanos(secs: f64) -> Nanos {
    (secs * NANOS_PER_SEC).round() as Nanos
}

/// Converts nanoseconds to seconds.
pub fn nanos_to_secs(nanos: Nanos) -> f64 {
    nanos as f64 / NANOS_PER_SEC
}
