//! The truth UAV: the effect library's physics ([`crate::physics`]: the hidden effects,
//! the input pipeline, the right-hand side, RK4) plus effects outside the library
//! ([`external`]), measured like a motion-capture system with a Kalman filter.
//!
//! - [`external`]: the hook for accelerations the library does not have.
//! - [`mocap`]: the measurement (mocap noise + Kalman filter at 100 Hz).
//! - [`record`]: recording a [`crate::flight::Flight`] from the plant under a
//!   command policy, and the excitation generator for identification and GP learning.
//!
//! Integration: [`Plant::advance`] holds the command piecewise constant. The interval is
//! split at every instant where the applied command changes (the delayed command changes
//! exactly at `t_cmd + d`) and at every mocap sample, and each piece is integrated with
//! equal RK4 sub-steps of at most `rk4_max_substep_secs`. Within a piece the right-hand
//! side is smooth (up to `v|v|` at `v = 0`), so RK4 is accurate to ~1e-12 at 2 ms.
//! Where the applied command switches, a `feedforward` effect moves the velocity by
//! `β∘Δu` first (the impulse of its `β·u'` term).

pub mod external;
pub mod mocap;
pub mod record;
mod truth;

pub use external::ExternalEffect;
pub use mocap::{MocapFilter, MocapSettings};
pub use record::{
    Excitation, ExcitationSettings, excitation_commands, record_excitation_flight, record_flight,
    record_plant_flight,
};
pub use truth::{Plant, PlantError, PlantSettings};
