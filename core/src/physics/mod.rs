//! The physics of the UAV's horizontal motion, written once: the named effects (their
//! parameters, physical bounds and CLI spec), the input pipeline, the continuous
//! right-hand side with its Jacobians, and the RK4 integrator. The truth plant
//! (`sim::plant`), the model versions (`model::effects`) and the discrepancy fitter
//! all use these; none has physics of its own.
//!
//! ```text
//! u_cmd ─▶ input_delay (u(t − d)) ─▶ axis_coupling (rotate by θ) ─▶ input_saturation (clip ±s per axis)
//!       ─▶ u_applied ─▶ v' = clip((K∘u_applied − v)/τ, ±a_max) − c_lin·v − c_quad·v∘|v| + w,   p' = v
//!                       v⁺ = v + β∘Δu_applied where u_applied switches (feedforward)
//! ```
//!
//! - [`name`]: [`EffectName`], the project-wide names.
//! - [`effect`]: the parameter table ([`ParamSpec`]: units, physical bounds, neutral and
//!   realistic values, the range of the fitter's starting grids) and [`Effect`].
//! - [`set`]: [`EffectSet`], a set of effects (one of each name), the one representation
//!   of "these effects with these parameters".
//! - [`spec`]: the CLI spec `name=a[:b],...` of an [`EffectSet`].
//! - [`pipeline`]: delay ([`DelayLine`], [`LoggedDelay`]), rotation and saturation
//!   ([`InputShaping`], with its Jacobian).
//! - [`dynamics`]: [`ContinuousDynamics`], the right-hand side and its Jacobians
//!   ([`LoopJacobian`]: `∂ẋ/∂x` in its sparse form, which the sensitivity recursion
//!   multiplies by without a dense 4×4 product).
//! - [`rk4`]: the one RK4 stepper, with and without sensitivities.
//! - [`error`]: the one error type, [`EffectsError`].
//!
//! The library uses only the state and input types and the nominal time constants
//! ([`crate::vehicle`], also reachable as `model::State`, `model::nominal::NominalParams`)
//! from the rest of the crate.

pub mod dynamics;
pub mod effect;
pub mod error;
pub mod name;
pub mod pipeline;
pub mod rk4;
pub mod set;
pub mod spec;

pub use dynamics::{ContinuousDynamics, LoopJacobian};
pub use effect::{Bounds, Effect, EffectSpec, Neutral, ParamSpec, Scaling};
pub use error::EffectsError;
pub use name::{EffectName, UnknownEffect};
pub use pipeline::{DelayLine, InputShaping, LoggedDelay};
pub use set::EffectSet;
