//! The effects' project-wide names (CLI, reports, API, model-version JSON).
//! The parameter table of each is [`EffectName::spec`] ([`super::effect`]).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// The name of one effect. `Display`/`FromStr`/serde all use the snake_case name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EffectName {
    /// The true velocity-loop time constants differ from the nominal ones.
    TimeConstant,
    /// `v' += −c·v`.
    LinearDrag,
    /// `v' += −c·v∘|v|` (component-wise).
    QuadraticDrag,
    /// `v' += w`, a constant acceleration.
    ConstantWind,
    /// The command reaches the velocity loop `d` seconds late.
    InputDelay,
    /// The applied command is clipped to `±s` per axis.
    InputSaturation,
    /// The command is rotated by `θ` before the velocity loop (yaw misalignment).
    AxisCoupling,
    /// The velocity loop settles at `K·u` per axis: `v' = (K·u − v)/τ`.
    LoopGain,
    /// A fraction `β` of each change of the applied command reaches the velocity at
    /// once (setpoint feedforward): `v' = (u − v)/τ + β·u'`.
    Feedforward,
    /// The velocity loop's acceleration is limited to `±a_max` per axis:
    /// `v' = clip((u − v)/τ, ±a_max) + (drag, wind)`.
    AccelerationLimit,
}

impl EffectName {
    /// Every effect, in canonical order (the order of sets and specs, not the pipeline's).
    pub const ALL: [EffectName; 10] = [
        EffectName::TimeConstant,
        EffectName::LinearDrag,
        EffectName::QuadraticDrag,
        EffectName::ConstantWind,
        EffectName::InputDelay,
        EffectName::InputSaturation,
        EffectName::AxisCoupling,
        EffectName::LoopGain,
        EffectName::Feedforward,
        EffectName::AccelerationLimit,
    ];

    /// Number of effects.
    pub const COUNT: usize = Self::ALL.len();

    /// Position in [`EffectName::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The exact project-wide name, e.g. `"quadratic_drag"`.
    pub fn as_str(self) -> &'static str {
        match self {
            EffectName::TimeConstant => "time_constant",
            EffectName::LinearDrag => "linear_drag",
            EffectName::QuadraticDrag => "quadratic_drag",
            EffectName::ConstantWind => "constant_wind",
            EffectName::InputDelay => "input_delay",
            EffectName::InputSaturation => "input_saturation",
            EffectName::AxisCoupling => "axis_coupling",
            EffectName::LoopGain => "loop_gain",
            EffectName::Feedforward => "feedforward",
            EffectName::AccelerationLimit => "acceleration_limit",
        }
    }
}

impl fmt::Display for EffectName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An effect name that is not one of the library's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown effect `{0}` (known: time_constant, linear_drag, quadratic_drag, constant_wind, input_delay, input_saturation, axis_coupling, loop_gain, feedforward, acceleration_limit)"
)]
pub struct UnknownEffect(pub String);

impl FromStr for EffectName {
    type Err = UnknownEffect;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        EffectName::ALL
            .into_iter()
            .find(|e| e.as_str() == s)
            .ok_or_else(|| UnknownEffect(s.to_string()))
    }
}
