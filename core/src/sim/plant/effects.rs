//! The seven named hidden effects of the truth plant, their parameters, and the CLI spec
//! format `name=value[:value],...`.
//!
//! The names are fixed project-wide (CLI, reports, API): see [`EffectName`].
//!
//! # Pipeline
//!
//! The plant applies the effects in this order (documented once, here):
//!
//! ```text
//! u_cmd ─▶ input_delay (u(t − d)) ─▶ axis_coupling (rotate by θ) ─▶ input_saturation (clip ±s per axis)
//!       ─▶ u_applied ─▶ v' = (u_applied − v)/τ − c_lin·v − c_quad·v∘|v| + w,   p' = v
//! ```
//!
//! where `τ` is the true per-axis time constant (`time_constant`, else the nominal one).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use nalgebra::Rotation2;

use crate::model::Input;
use crate::model::nominal::NominalParams;

/// The name of one hidden effect. `Display`/`FromStr`/serde all use the snake_case name.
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
}

impl EffectName {
    /// All seven effects, in pipeline-independent canonical order.
    pub const ALL: [EffectName; 7] = [
        EffectName::TimeConstant,
        EffectName::LinearDrag,
        EffectName::QuadraticDrag,
        EffectName::ConstantWind,
        EffectName::InputDelay,
        EffectName::InputSaturation,
        EffectName::AxisCoupling,
    ];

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
        }
    }

    /// How many numbers the spec `name=a[:b]` takes.
    fn arity(self) -> usize {
        match self {
            EffectName::TimeConstant | EffectName::ConstantWind => 2,
            _ => 1,
        }
    }
}

impl fmt::Display for EffectName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An effect name that is not one of the seven.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown effect `{0}` (known: time_constant, linear_drag, quadratic_drag, constant_wind, input_delay, input_saturation, axis_coupling)"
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

/// `time_constant`: the true velocity-loop time constants.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeConstant {
    /// True x time constant, seconds (> 0).
    pub tau_x_secs: f64,
    /// True y time constant, seconds (> 0).
    pub tau_y_secs: f64,
}

/// `linear_drag`: `v' += −c·v`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinearDrag {
    /// Drag coefficient, 1/s (≥ 0; realistic 0.2–0.6).
    pub c_per_sec: f64,
}

/// `quadratic_drag`: `v' += −c·v∘|v|`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QuadraticDrag {
    /// Drag coefficient, 1/m (≥ 0; realistic 0.5–1.5).
    pub c_per_m: f64,
}

/// `constant_wind`: `v' += w`, a constant acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConstantWind {
    /// x acceleration, m/s² (realistic |w| ≤ 0.1).
    pub ax_mps2: f64,
    /// y acceleration, m/s².
    pub ay_mps2: f64,
}

/// `input_delay`: the velocity loop sees `u_cmd(t − d)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InputDelay {
    /// Delay, seconds (≥ 0; realistic 0.03–0.12).
    pub delay_secs: f64,
}

/// `input_saturation`: the applied command is clipped to `±s` per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InputSaturation {
    /// Limit, m/s (> 0; below the MPC's u_max of 0.6 to matter).
    pub limit_mps: f64,
}

/// `axis_coupling`: the command is rotated by `θ` (counter-clockwise) before the loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisCoupling {
    /// Rotation angle, radians (realistic |θ| ≤ 0.2).
    pub angle_rad: f64,
}

/// The set of hidden effects of a plant: each one off (`None`) or on with its parameters.
/// `Default` is all off (the plant is then exactly the nominal model).
///
/// Parses from / displays as the CLI spec, e.g.
/// `quadratic_drag=0.8,constant_wind=0.05:-0.03,time_constant=0.4:0.35,input_delay=0.08`.
/// A bare name (`linear_drag`) means [`Effects::realistic`] for that effect; the empty
/// string and `none` mean no effects.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Effects {
    /// True time constants (replace the nominal ones).
    pub time_constant: Option<TimeConstant>,
    /// Linear drag.
    pub linear_drag: Option<LinearDrag>,
    /// Quadratic drag.
    pub quadratic_drag: Option<QuadraticDrag>,
    /// Constant wind acceleration.
    pub constant_wind: Option<ConstantWind>,
    /// Input delay.
    pub input_delay: Option<InputDelay>,
    /// Input saturation.
    pub input_saturation: Option<InputSaturation>,
    /// Axis coupling (rotation of the command).
    pub axis_coupling: Option<AxisCoupling>,
}

/// A bad effect parameter or a bad CLI spec.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EffectsError {
    /// The name is not one of the seven.
    #[error(transparent)]
    UnknownEffect(#[from] UnknownEffect),
    /// The same effect was given twice.
    #[error("effect `{0}` given twice")]
    Duplicate(EffectName),
    /// Wrong number of `:`-separated values.
    #[error(
        "effect `{effect}` takes {expected} value(s) separated by `:`, got {found} in `{text}`"
    )]
    WrongArity {
        /// The effect.
        effect: EffectName,
        /// How many it takes.
        expected: usize,
        /// How many were given.
        found: usize,
        /// The value text.
        text: String,
    },
    /// A value is not a number.
    #[error("effect `{effect}`: `{text}` is not a number")]
    BadNumber {
        /// The effect.
        effect: EffectName,
        /// The offending text.
        text: String,
    },
    /// A value is NaN, infinite or out of range.
    #[error("effect `{effect}`: `{field}` = {value} is invalid: {reason}")]
    InvalidValue {
        /// The effect.
        effect: EffectName,
        /// The parameter's field name.
        field: &'static str,
        /// The value.
        value: f64,
        /// Why.
        reason: &'static str,
    },
}

fn check(
    effect: EffectName,
    field: &'static str,
    value: f64,
    positive: bool,
) -> Result<(), EffectsError> {
    let (ok, reason) = if !value.is_finite() {
        (false, "must be finite")
    } else if positive {
        (value > 0.0, "must be > 0")
    } else {
        (value >= 0.0, "must be >= 0")
    };
    if ok {
        Ok(())
    } else {
        Err(EffectsError::InvalidValue {
            effect,
            field,
            value,
            reason,
        })
    }
}

fn check_finite(effect: EffectName, field: &'static str, value: f64) -> Result<(), EffectsError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(EffectsError::InvalidValue {
            effect,
            field,
            value,
            reason: "must be finite",
        })
    }
}

impl Effects {
    /// No effects: the plant is the nominal model.
    pub fn none() -> Self {
        Self::default()
    }

    /// Only `name`, at its realistic magnitude.
    pub fn realistic(name: EffectName) -> Self {
        let mut e = Self::none();
        match name {
            EffectName::TimeConstant => {
                e.time_constant = Some(TimeConstant {
                    tau_x_secs: 0.42,
                    tau_y_secs: 0.38,
                })
            }
            EffectName::LinearDrag => e.linear_drag = Some(LinearDrag { c_per_sec: 0.4 }),
            EffectName::QuadraticDrag => e.quadratic_drag = Some(QuadraticDrag { c_per_m: 1.0 }),
            EffectName::ConstantWind => {
                e.constant_wind = Some(ConstantWind {
                    ax_mps2: 0.08,
                    ay_mps2: -0.05,
                })
            }
            EffectName::InputDelay => e.input_delay = Some(InputDelay { delay_secs: 0.08 }),
            EffectName::InputSaturation => {
                e.input_saturation = Some(InputSaturation { limit_mps: 0.4 })
            }
            EffectName::AxisCoupling => e.axis_coupling = Some(AxisCoupling { angle_rad: 0.15 }),
        }
        e
    }

    /// All seven effects at their realistic magnitudes.
    pub fn all_realistic() -> Self {
        EffectName::ALL
            .into_iter()
            .fold(Self::none(), |acc, name| acc.merged(&Self::realistic(name)))
    }

    /// `self` with every effect that is on in `other` taken from `other`.
    pub fn merged(&self, other: &Effects) -> Self {
        Self {
            time_constant: other.time_constant.or(self.time_constant),
            linear_drag: other.linear_drag.or(self.linear_drag),
            quadratic_drag: other.quadratic_drag.or(self.quadratic_drag),
            constant_wind: other.constant_wind.or(self.constant_wind),
            input_delay: other.input_delay.or(self.input_delay),
            input_saturation: other.input_saturation.or(self.input_saturation),
            axis_coupling: other.axis_coupling.or(self.axis_coupling),
        }
    }

    /// The names of the effects that are on, in [`EffectName::ALL`] order.
    pub fn enabled(&self) -> Vec<EffectName> {
        EffectName::ALL
            .into_iter()
            .filter(|n| self.is_enabled(*n))
            .collect()
    }

    /// Whether `name` is on.
    pub fn is_enabled(&self, name: EffectName) -> bool {
        match name {
            EffectName::TimeConstant => self.time_constant.is_some(),
            EffectName::LinearDrag => self.linear_drag.is_some(),
            EffectName::QuadraticDrag => self.quadratic_drag.is_some(),
            EffectName::ConstantWind => self.constant_wind.is_some(),
            EffectName::InputDelay => self.input_delay.is_some(),
            EffectName::InputSaturation => self.input_saturation.is_some(),
            EffectName::AxisCoupling => self.axis_coupling.is_some(),
        }
    }

    /// `self` with `name` switched off.
    pub fn without(&self, name: EffectName) -> Self {
        let mut e = *self;
        match name {
            EffectName::TimeConstant => e.time_constant = None,
            EffectName::LinearDrag => e.linear_drag = None,
            EffectName::QuadraticDrag => e.quadratic_drag = None,
            EffectName::ConstantWind => e.constant_wind = None,
            EffectName::InputDelay => e.input_delay = None,
            EffectName::InputSaturation => e.input_saturation = None,
            EffectName::AxisCoupling => e.axis_coupling = None,
        }
        e
    }

    /// Every effect's strength multiplied by `k` (≥ 0), so `k = 0` is "no effect" and
    /// `k = 1` is `self`:
    /// drag coefficients, wind, delay and angle are multiplied by `k`; the time constants
    /// move away from `nominal` by `k` times their deviation (`τ_n + k(τ − τ_n)`); the
    /// saturation limit is divided by `k` (infinite, i.e. off, at `k = 0`).
    pub fn scaled(&self, k: f64, nominal: &NominalParams) -> Self {
        Self {
            time_constant: self.time_constant.map(|t| TimeConstant {
                tau_x_secs: nominal.tau_x_secs + k * (t.tau_x_secs - nominal.tau_x_secs),
                tau_y_secs: nominal.tau_y_secs + k * (t.tau_y_secs - nominal.tau_y_secs),
            }),
            linear_drag: self.linear_drag.map(|d| LinearDrag {
                c_per_sec: k * d.c_per_sec,
            }),
            quadratic_drag: self.quadratic_drag.map(|d| QuadraticDrag {
                c_per_m: k * d.c_per_m,
            }),
            constant_wind: self.constant_wind.map(|w| ConstantWind {
                ax_mps2: k * w.ax_mps2,
                ay_mps2: k * w.ay_mps2,
            }),
            input_delay: self.input_delay.map(|d| InputDelay {
                delay_secs: k * d.delay_secs,
            }),
            input_saturation: if k > 0.0 {
                self.input_saturation.map(|s| InputSaturation {
                    limit_mps: s.limit_mps / k,
                })
            } else {
                None
            },
            axis_coupling: self.axis_coupling.map(|c| AxisCoupling {
                angle_rad: k * c.angle_rad,
            }),
        }
    }

    /// Checks every parameter that is on: finite; time constants and saturation limit
    /// > 0; drag coefficients and delay ≥ 0.
    pub fn validate(&self) -> Result<(), EffectsError> {
        use EffectName as N;
        if let Some(t) = self.time_constant {
            check(N::TimeConstant, "tau_x_secs", t.tau_x_secs, true)?;
            check(N::TimeConstant, "tau_y_secs", t.tau_y_secs, true)?;
        }
        if let Some(d) = self.linear_drag {
            check(N::LinearDrag, "c_per_sec", d.c_per_sec, false)?;
        }
        if let Some(d) = self.quadratic_drag {
            check(N::QuadraticDrag, "c_per_m", d.c_per_m, false)?;
        }
        if let Some(w) = self.constant_wind {
            check_finite(N::ConstantWind, "ax_mps2", w.ax_mps2)?;
            check_finite(N::ConstantWind, "ay_mps2", w.ay_mps2)?;
        }
        if let Some(d) = self.input_delay {
            check(N::InputDelay, "delay_secs", d.delay_secs, false)?;
        }
        if let Some(s) = self.input_saturation {
            // An infinite limit is allowed: it is what `scaled(0)` would mean.
            if s.limit_mps.is_nan() || s.limit_mps <= 0.0 {
                return Err(EffectsError::InvalidValue {
                    effect: N::InputSaturation,
                    field: "limit_mps",
                    value: s.limit_mps,
                    reason: "must be > 0",
                });
            }
        }
        if let Some(c) = self.axis_coupling {
            check_finite(N::AxisCoupling, "angle_rad", c.angle_rad)?;
        }
        Ok(())
    }

    /// The true per-axis time constants `[τ_x, τ_y]`, s: `time_constant` if on, else
    /// `nominal`'s.
    pub fn true_tau_secs(&self, nominal: &NominalParams) -> [f64; 2] {
        match self.time_constant {
            Some(t) => [t.tau_x_secs, t.tau_y_secs],
            None => [nominal.tau_x_secs, nominal.tau_y_secs],
        }
    }

    /// The input delay, s (0 when off).
    pub fn delay_secs(&self) -> f64 {
        self.input_delay.map_or(0.0, |d| d.delay_secs)
    }

    /// The memoryless part of the input pipeline: the (already delayed) command rotated
    /// by `axis_coupling`, then clipped by `input_saturation`. The plant and any model of
    /// it should call this rather than re-implement the order.
    pub fn shape_command(&self, u_delayed: &Input) -> Input {
        let rotated = match self.axis_coupling {
            Some(c) => Rotation2::new(c.angle_rad) * u_delayed,
            None => *u_delayed,
        };
        match self.input_saturation {
            Some(s) => rotated.map(|v| v.clamp(-s.limit_mps, s.limit_mps)),
            None => rotated,
        }
    }

    /// `v'` given the velocity `v` and the applied command `u_applied` (the output of
    /// [`Effects::shape_command`]): `(u − v)/τ − c_lin·v − c_quad·v∘|v| + w` per axis,
    /// with `τ` from [`Effects::true_tau_secs`].
    pub fn velocity_derivative(&self, tau_secs: &[f64; 2], v: &Input, u_applied: &Input) -> Input {
        Input::from_fn(|a, _| {
            let mut acc = (u_applied[a] - v[a]) / tau_secs[a];
            if let Some(d) = self.linear_drag {
                acc -= d.c_per_sec * v[a];
            }
            if let Some(d) = self.quadratic_drag {
                acc -= d.c_per_m * v[a] * v[a].abs();
            }
            if let Some(w) = self.constant_wind {
                acc += if a == 0 { w.ax_mps2 } else { w.ay_mps2 };
            }
            acc
        })
    }

    /// The effect's parameters as the numbers of its spec, or `None` when off.
    fn values(&self, name: EffectName) -> Option<Vec<f64>> {
        match name {
            EffectName::TimeConstant => {
                self.time_constant.map(|t| vec![t.tau_x_secs, t.tau_y_secs])
            }
            EffectName::LinearDrag => self.linear_drag.map(|d| vec![d.c_per_sec]),
            EffectName::QuadraticDrag => self.quadratic_drag.map(|d| vec![d.c_per_m]),
            EffectName::ConstantWind => self.constant_wind.map(|w| vec![w.ax_mps2, w.ay_mps2]),
            EffectName::InputDelay => self.input_delay.map(|d| vec![d.delay_secs]),
            EffectName::InputSaturation => self.input_saturation.map(|s| vec![s.limit_mps]),
            EffectName::AxisCoupling => self.axis_coupling.map(|c| vec![c.angle_rad]),
        }
    }

    /// Switches `name` on with the spec numbers `v` (length already checked).
    fn set(&mut self, name: EffectName, v: &[f64]) {
        match name {
            EffectName::TimeConstant => {
                self.time_constant = Some(TimeConstant {
                    tau_x_secs: v[0],
                    tau_y_secs: v[1],
                })
            }
            EffectName::LinearDrag => self.linear_drag = Some(LinearDrag { c_per_sec: v[0] }),
            EffectName::QuadraticDrag => {
                self.quadratic_drag = Some(QuadraticDrag { c_per_m: v[0] })
            }
            EffectName::ConstantWind => {
                self.constant_wind = Some(ConstantWind {
                    ax_mps2: v[0],
                    ay_mps2: v[1],
                })
            }
            EffectName::InputDelay => self.input_delay = Some(InputDelay { delay_secs: v[0] }),
            EffectName::InputSaturation => {
                self.input_saturation = Some(InputSaturation { limit_mps: v[0] })
            }
            EffectName::AxisCoupling => self.axis_coupling = Some(AxisCoupling { angle_rad: v[0] }),
        }
    }
}

impl fmt::Display for Effects {
    /// The CLI spec (`none` when no effect is on); parses back to an equal value.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for name in EffectName::ALL {
            if let Some(values) = self.values(name) {
                if !first {
                    f.write_str(",")?;
                }
                first = false;
                write!(f, "{name}=")?;
                for (i, v) in values.iter().enumerate() {
                    if i > 0 {
                        f.write_str(":")?;
                    }
                    write!(f, "{v}")?;
                }
            }
        }
        if first {
            f.write_str("none")?;
        }
        Ok(())
    }
}

impl FromStr for Effects {
    type Err = EffectsError;

    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let spec = spec.trim();
        let mut effects = Effects::none();
        if spec.is_empty() || spec == "none" {
            return Ok(effects);
        }
        for item in spec.split(',').map(str::trim) {
            let (name_text, value_text) = match item.split_once('=') {
                Some((n, v)) => (n.trim(), Some(v.trim())),
                None => (item, None),
            };
            let name: EffectName = name_text.parse()?;
            if effects.is_enabled(name) {
                return Err(EffectsError::Duplicate(name));
            }
            match value_text {
                None => effects = effects.merged(&Effects::realistic(name)),
                Some(text) => {
                    let parts: Vec<&str> = text.split(':').map(str::trim).collect();
                    if parts.len() != name.arity() {
                        return Err(EffectsError::WrongArity {
                            effect: name,
                            expected: name.arity(),
                            found: parts.len(),
                            text: text.to_string(),
                        });
                    }
                    let values = parts
                        .iter()
                        .map(|p| {
                            p.parse::<f64>().map_err(|_| EffectsError::BadNumber {
                                effect: name,
                                text: (*p).to_string(),
                            })
                        })
                        .collect::<Result<Vec<f64>, _>>()?;
                    effects.set(name, &values);
                }
            }
        }
        effects.validate()?;
        Ok(effects)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_display_fromstr_and_serde() {
        let expected = [
            "time_constant",
            "linear_drag",
            "quadratic_drag",
            "constant_wind",
            "input_delay",
            "input_saturation",
            "axis_coupling",
        ];
        for (name, text) in EffectName::ALL.into_iter().zip(expected) {
            assert_eq!(name.to_string(), text);
            assert_eq!(text.parse::<EffectName>().unwrap(), name);
            assert_eq!(serde_json::to_string(&name).unwrap(), format!("\"{text}\""));
            assert_eq!(
                serde_json::from_str::<EffectName>(&format!("\"{text}\"")).unwrap(),
                name
            );
        }
        assert!("QuadraticDrag".parse::<EffectName>().is_err());
    }

    #[test]
    fn parses_the_cli_spec() {
        let e: Effects =
            "quadratic_drag=0.8,constant_wind=0.05:-0.03,time_constant=0.4:0.35,input_delay=0.08"
                .parse()
                .unwrap();
        assert_eq!(e.quadratic_drag, Some(QuadraticDrag { c_per_m: 0.8 }));
        assert_eq!(
            e.constant_wind,
            Some(ConstantWind {
                ax_mps2: 0.05,
                ay_mps2: -0.03
            })
        );
        assert_eq!(
            e.time_constant,
            Some(TimeConstant {
                tau_x_secs: 0.4,
                tau_y_secs: 0.35
            })
        );
        assert_eq!(e.input_delay, Some(InputDelay { delay_secs: 0.08 }));
        assert_eq!(e.linear_drag, None);
        assert_eq!(e.enabled().len(), 4);
        // Display is the same spec and parses back to the same value.
        assert_eq!(e.to_string().parse::<Effects>().unwrap(), e);
        assert_eq!(
            Effects::all_realistic()
                .to_string()
                .parse::<Effects>()
                .unwrap(),
            Effects::all_realistic()
        );
    }

    #[test]
    fn bare_name_means_realistic_and_empty_means_none() {
        let e: Effects = "linear_drag, axis_coupling".parse().unwrap();
        assert_eq!(e.linear_drag, Some(LinearDrag { c_per_sec: 0.4 }));
        assert_eq!(e.axis_coupling, Some(AxisCoupling { angle_rad: 0.15 }));
        assert_eq!("".parse::<Effects>().unwrap(), Effects::none());
        assert_eq!("none".parse::<Effects>().unwrap(), Effects::none());
        assert_eq!(Effects::none().to_string(), "none");
    }

    #[test]
    fn rejects_bad_specs_with_the_reason() {
        assert!(matches!(
            "quadratic_dreg=0.8".parse::<Effects>(),
            Err(EffectsError::UnknownEffect(UnknownEffect(n))) if n == "quadratic_dreg"
        ));
        assert!(matches!(
            "linear_drag=abc".parse::<Effects>(),
            Err(EffectsError::BadNumber { effect: EffectName::LinearDrag, text }) if text == "abc"
        ));
        assert!(matches!(
            "linear_drag=NaN".parse::<Effects>(),
            Err(EffectsError::InvalidValue {
                effect: EffectName::LinearDrag,
                ..
            })
        ));
        assert!(matches!(
            "input_delay=-0.1".parse::<Effects>(),
            Err(EffectsError::InvalidValue {
                field: "delay_secs",
                ..
            })
        ));
        assert!(matches!(
            "constant_wind=0.1".parse::<Effects>(),
            Err(EffectsError::WrongArity {
                expected: 2,
                found: 1,
                ..
            })
        ));
        assert!(matches!(
            "time_constant=0.3:0".parse::<Effects>(),
            Err(EffectsError::InvalidValue {
                field: "tau_y_secs",
                ..
            })
        ));
        assert!(matches!(
            "input_delay=0.1,input_delay=0.2".parse::<Effects>(),
            Err(EffectsError::Duplicate(EffectName::InputDelay))
        ));
        let msg = "foo=1".parse::<Effects>().unwrap_err().to_string();
        assert!(msg.contains("unknown effect `foo`"), "{msg}");
    }

    #[test]
    fn scaled_is_linear_in_strength() {
        let nominal = NominalParams::default();
        let e = Effects::all_realistic();
        let half = e.scaled(0.5, &nominal);
        assert_eq!(half.quadratic_drag.unwrap().c_per_m, 0.5);
        assert_eq!(half.input_delay.unwrap().delay_secs, 0.04);
        assert!((half.time_constant.unwrap().tau_x_secs - 0.36).abs() < 1e-15);
        assert_eq!(half.input_saturation.unwrap().limit_mps, 0.8);
        assert_eq!(e.scaled(1.0, &nominal), e);
        let zero = e.scaled(0.0, &nominal);
        assert_eq!(zero.input_saturation, None);
        assert_eq!(zero.linear_drag.unwrap().c_per_sec, 0.0);
    }
}
