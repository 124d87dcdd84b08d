//! The library's effects: the parameter table (names, units, physical bounds, neutral
//! and realistic values, the range of the fitter's starting grids) and the [`Effect`] value (one effect
//! with its parameters).
//!
//! Adding an effect: a variant of [`EffectName`] (and its name in
//! [`EffectName::as_str`]) and of [`Effect`], its row of the table below, the arms of
//! [`Effect::name`], [`Effect::params`] and [`Effect::from_params`], and its contribution
//! where it acts: the velocity loop ([`super::dynamics::ContinuousDynamics::new`], with
//! its Jacobian term) or the input pipeline ([`super::pipeline`]). The compiler points
//! at every match that needs the new arm.

use serde::{Deserialize, Serialize};

use super::error::EffectsError;
use super::name::EffectName;
use crate::model::nominal::NominalParams;

/// The physically allowed range of a parameter. NaN is never inside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Lower end (may be −∞).
    pub min: f64,
    /// Whether `min` itself is allowed.
    pub min_inclusive: bool,
    /// Upper end (may be +∞).
    pub max: f64,
    /// Whether `max` itself is allowed (+∞ included means "infinite is allowed").
    pub max_inclusive: bool,
    /// The rule in words, e.g. `"must be finite and >= 0"`.
    pub rule: &'static str,
}

impl Bounds {
    /// Any finite value.
    pub const FINITE: Bounds = Bounds {
        min: f64::NEG_INFINITY,
        min_inclusive: false,
        max: f64::INFINITY,
        max_inclusive: false,
        rule: "must be finite",
    };
    /// Finite and `>= 0`.
    pub const NON_NEGATIVE: Bounds = Bounds {
        min: 0.0,
        min_inclusive: true,
        max: f64::INFINITY,
        max_inclusive: false,
        rule: "must be finite and >= 0",
    };
    /// Finite and `> 0`.
    pub const POSITIVE: Bounds = Bounds {
        min: 0.0,
        min_inclusive: false,
        max: f64::INFINITY,
        max_inclusive: false,
        rule: "must be finite and > 0",
    };
    /// `> 0`, +∞ allowed (the neutral value of a limit).
    pub const POSITIVE_OR_INFINITE: Bounds = Bounds {
        min: 0.0,
        min_inclusive: false,
        max: f64::INFINITY,
        max_inclusive: true,
        rule: "must be > 0",
    };
    /// `|θ| < π/2`: a rotation that keeps every command within a quarter turn.
    pub const QUARTER_TURN: Bounds = Bounds {
        min: -std::f64::consts::FRAC_PI_2,
        min_inclusive: false,
        max: std::f64::consts::FRAC_PI_2,
        max_inclusive: false,
        rule: "must be in (-pi/2, pi/2)",
    };

    /// `0 <= x <= 1`: a fraction.
    pub const FRACTION: Bounds = Bounds {
        min: 0.0,
        min_inclusive: true,
        max: 1.0,
        max_inclusive: true,
        rule: "must be in [0, 1]",
    };

    /// Whether `value` is inside.
    pub fn contains(&self, value: f64) -> bool {
        let above = value > self.min || (self.min_inclusive && value == self.min);
        let below = value < self.max || (self.max_inclusive && value == self.max);
        above && below
    }
}

/// The value at which a parameter leaves the nominal model unchanged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Neutral {
    /// A fixed value (0 for a coefficient, +∞ for a limit).
    Value(f64),
    /// The nominal model's x time constant.
    NominalTauX,
    /// The nominal model's y time constant.
    NominalTauY,
}

impl Neutral {
    /// The neutral value for the nominal model `nominal`.
    pub fn value(self, nominal: &NominalParams) -> f64 {
        match self {
            Neutral::Value(v) => v,
            Neutral::NominalTauX => nominal.tau_x_secs,
            Neutral::NominalTauY => nominal.tau_y_secs,
        }
    }
}

/// How a parameter follows an effect's strength `k` ([`Effect::scaled`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scaling {
    /// `neutral + k·(value − neutral)`: coefficients, wind, delay, angle, time constants.
    FromNeutral,
    /// `value / k`: a limit, whose strength is its inverse (off, +∞, at `k = 0`).
    Reciprocal,
}

/// One parameter of an effect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSpec {
    /// The name, as in the JSON of a model version and the fields of [`Effect`].
    pub name: &'static str,
    /// SI unit.
    pub unit: &'static str,
    /// The physically possible values; [`Effect::validate`] refuses anything else.
    pub physical: Bounds,
    /// The closed range the discrepancy fitter's starting grids cover, inside `physical`
    /// (the fit itself is bounded only by `physical`, through a smooth map onto it).
    pub search: (f64, f64),
    /// A typical magnitude (the fitter's step scale).
    pub typical: f64,
    /// The magnitude a real micro quadrotor shows ([`Effect::realistic`]).
    pub realistic: f64,
    /// The value that leaves the nominal model unchanged.
    pub neutral: Neutral,
    /// How the parameter follows the effect's strength.
    pub scaling: Scaling,
}

/// One effect in the table: what it does, and its parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EffectSpec {
    /// What it does, in one line.
    pub summary: &'static str,
    /// Its parameters, in the order of [`Effect::params`] and the CLI spec.
    pub params: &'static [ParamSpec],
}

const fn coefficient(
    name: &'static str,
    unit: &'static str,
    search_max: f64,
    typical: f64,
    realistic: f64,
) -> ParamSpec {
    ParamSpec {
        name,
        unit,
        physical: Bounds::NON_NEGATIVE,
        search: (0.0, search_max),
        typical,
        realistic,
        neutral: Neutral::Value(0.0),
        scaling: Scaling::FromNeutral,
    }
}

const fn time_constant(name: &'static str, realistic: f64, neutral: Neutral) -> ParamSpec {
    ParamSpec {
        name,
        unit: "s",
        physical: Bounds::POSITIVE,
        search: (0.02, 5.0),
        typical: 0.3,
        realistic,
        neutral,
        scaling: Scaling::FromNeutral,
    }
}

const fn wind(name: &'static str, realistic: f64) -> ParamSpec {
    ParamSpec {
        name,
        unit: "m/s^2",
        physical: Bounds::FINITE,
        search: (-5.0, 5.0),
        typical: 0.1,
        realistic,
        neutral: Neutral::Value(0.0),
        scaling: Scaling::FromNeutral,
    }
}

const fn gain(name: &'static str, realistic: f64) -> ParamSpec {
    ParamSpec {
        name,
        unit: "1",
        physical: Bounds::POSITIVE,
        search: (0.2, 3.0),
        typical: 1.0,
        realistic,
        neutral: Neutral::Value(1.0),
        scaling: Scaling::FromNeutral,
    }
}

const fn fraction(name: &'static str, realistic: f64) -> ParamSpec {
    ParamSpec {
        name,
        unit: "1",
        physical: Bounds::FRACTION,
        search: (0.0, 1.0),
        typical: 0.1,
        realistic,
        neutral: Neutral::Value(0.0),
        scaling: Scaling::FromNeutral,
    }
}

/// The table, in [`EffectName::ALL`] order.
const SPECS: [EffectSpec; EffectName::COUNT] = [
    EffectSpec {
        summary: "the true velocity-loop time constants replace the nominal ones",
        params: &[
            time_constant("tau_x_secs", 0.42, Neutral::NominalTauX),
            time_constant("tau_y_secs", 0.38, Neutral::NominalTauY),
        ],
    },
    EffectSpec {
        summary: "v' += -c v",
        params: &[coefficient("c_per_sec", "1/s", 5.0, 0.3, 0.4)],
    },
    EffectSpec {
        summary: "v' += -c v|v| per axis",
        params: &[coefficient("c_per_m", "1/m", 10.0, 0.5, 1.0)],
    },
    EffectSpec {
        summary: "v' += w, a constant acceleration",
        params: &[wind("ax_mps2", 0.08), wind("ay_mps2", -0.05)],
    },
    EffectSpec {
        summary: "the command reaches the velocity loop d seconds late",
        params: &[ParamSpec {
            name: "delay_secs",
            unit: "s",
            physical: Bounds::NON_NEGATIVE,
            search: (0.0, 1.0),
            typical: 0.05,
            realistic: 0.08,
            neutral: Neutral::Value(0.0),
            scaling: Scaling::FromNeutral,
        }],
    },
    EffectSpec {
        summary: "the applied command is clipped to +-s per axis",
        params: &[ParamSpec {
            name: "limit_mps",
            unit: "m/s",
            physical: Bounds::POSITIVE_OR_INFINITE,
            search: (0.01, 10.0),
            typical: 0.1,
            realistic: 0.4,
            neutral: Neutral::Value(f64::INFINITY),
            scaling: Scaling::Reciprocal,
        }],
    },
    EffectSpec {
        summary: "the command is rotated by theta (counter-clockwise) before the loop",
        params: &[ParamSpec {
            name: "angle_rad",
            unit: "rad",
            physical: Bounds::QUARTER_TURN,
            search: (-1.5, 1.5),
            typical: 0.1,
            realistic: 0.15,
            neutral: Neutral::Value(0.0),
            scaling: Scaling::FromNeutral,
        }],
    },
    EffectSpec {
        summary: "the velocity loop settles at K u per axis: v' = (K u - v)/tau",
        params: &[gain("kx", 0.85), gain("ky", 0.9)],
    },
    EffectSpec {
        summary: "a fraction beta of each change of the applied command reaches v at once: v' = (u - v)/tau + beta u'",
        params: &[fraction("beta_x", 0.5), fraction("beta_y", 0.4)],
    },
    EffectSpec {
        summary: "the velocity loop's acceleration is clipped to +-a per axis: v' = clip((u - v)/tau, +-a) (drag and wind act outside the loop)",
        params: &[ParamSpec {
            name: "limit_mps2",
            unit: "m/s^2",
            physical: Bounds::POSITIVE_OR_INFINITE,
            search: (0.05, 20.0),
            typical: 1.0,
            realistic: 1.0,
            neutral: Neutral::Value(f64::INFINITY),
            scaling: Scaling::Reciprocal,
        }],
    },
];

/// The table's side of [`EffectName`] (the names themselves are in [`super::name`]).
impl EffectName {
    /// The effect's row of the parameter table.
    pub fn spec(self) -> &'static EffectSpec {
        &SPECS[self.index()]
    }

    /// How many numbers the effect has (and its spec `name=a[:b]` takes).
    pub fn arity(self) -> usize {
        self.spec().params.len()
    }
}

/// One named effect with its parameters. Serialises as
/// `{"name": "linear_drag", "params": {"c_per_sec": 0.3}}`, the form the discrepancy
/// report and the model-version JSON use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", content = "params", rename_all = "snake_case")]
pub enum Effect {
    /// The true time constants replace the nominal ones.
    TimeConstant {
        /// x-axis velocity-loop time constant, s (> 0).
        tau_x_secs: f64,
        /// y-axis velocity-loop time constant, s (> 0).
        tau_y_secs: f64,
    },
    /// `v' += −c·v`.
    LinearDrag {
        /// `c`, 1/s (≥ 0; realistic 0.2–0.6).
        c_per_sec: f64,
    },
    /// `v' += −c·v∘|v|` (component-wise).
    QuadraticDrag {
        /// `c`, 1/m (≥ 0; realistic 0.5–1.5).
        c_per_m: f64,
    },
    /// `v' += w`, a constant acceleration.
    ConstantWind {
        /// `w_x`, m/s² (realistic |w| ≤ 0.1).
        ax_mps2: f64,
        /// `w_y`, m/s².
        ay_mps2: f64,
    },
    /// The command reaches the velocity loop `d` seconds late.
    InputDelay {
        /// `d`, s (≥ 0; realistic 0.03–0.12).
        delay_secs: f64,
    },
    /// The applied command is clipped to `±s` per axis.
    InputSaturation {
        /// `s`, m/s (> 0; +∞ is no saturation; below the MPC's u_max of 0.6 to matter).
        limit_mps: f64,
    },
    /// The command is rotated by `θ` before the velocity loop (yaw misalignment).
    AxisCoupling {
        /// `θ`, rad, counter-clockwise (|θ| < π/2; realistic |θ| ≤ 0.2).
        angle_rad: f64,
    },
    /// `v' = (K·u − v)/τ` per axis: the loop settles at `K·u` (an integrator-free loop,
    /// thrust limits, drag inside the loop).
    LoopGain {
        /// `K_x` (> 0; 1 is the nominal loop).
        kx: f64,
        /// `K_y` (> 0).
        ky: f64,
    },
    /// `v' = (u − v)/τ + β·u'` per axis (setpoint feedforward, the transfer function
    /// `(1 + βτs)/(1 + τs)`): with commands held over steps, each change `Δu` of the
    /// applied command moves the velocity by `β·Δu` at once.
    Feedforward {
        /// `β_x` (in [0, 1]; 0 is no feedforward, 1 full).
        beta_x: f64,
        /// `β_y` (in [0, 1]).
        beta_y: f64,
    },
    /// The velocity loop's acceleration `(K·u − v)/τ` is clipped to `±a` per axis (a
    /// tilt or thrust limit, PX4's `MPC_ACC_HOR`); drag and wind act outside the loop.
    AccelerationLimit {
        /// `a`, m/s² (> 0; +∞ is no limit).
        limit_mps2: f64,
    },
}

impl Effect {
    /// The effect's name.
    pub fn name(&self) -> EffectName {
        match self {
            Effect::TimeConstant { .. } => EffectName::TimeConstant,
            Effect::LinearDrag { .. } => EffectName::LinearDrag,
            Effect::QuadraticDrag { .. } => EffectName::QuadraticDrag,
            Effect::ConstantWind { .. } => EffectName::ConstantWind,
            Effect::InputDelay { .. } => EffectName::InputDelay,
            Effect::InputSaturation { .. } => EffectName::InputSaturation,
            Effect::AxisCoupling { .. } => EffectName::AxisCoupling,
            Effect::LoopGain { .. } => EffectName::LoopGain,
            Effect::Feedforward { .. } => EffectName::Feedforward,
            Effect::AccelerationLimit { .. } => EffectName::AccelerationLimit,
        }
    }

    /// The parameters as a flat vector, in table order (for fitting and the spec).
    pub fn params(&self) -> Vec<f64> {
        match *self {
            Effect::TimeConstant {
                tau_x_secs,
                tau_y_secs,
            } => vec![tau_x_secs, tau_y_secs],
            Effect::LinearDrag { c_per_sec } => vec![c_per_sec],
            Effect::QuadraticDrag { c_per_m } => vec![c_per_m],
            Effect::ConstantWind { ax_mps2, ay_mps2 } => vec![ax_mps2, ay_mps2],
            Effect::InputDelay { delay_secs } => vec![delay_secs],
            Effect::InputSaturation { limit_mps } => vec![limit_mps],
            Effect::AxisCoupling { angle_rad } => vec![angle_rad],
            Effect::LoopGain { kx, ky } => vec![kx, ky],
            Effect::Feedforward { beta_x, beta_y } => vec![beta_x, beta_y],
            Effect::AccelerationLimit { limit_mps2 } => vec![limit_mps2],
        }
    }

    /// The effect `name` with `params` in table order; missing entries are taken as 0.
    pub fn from_params(name: EffectName, params: &[f64]) -> Effect {
        let p = |i: usize| params.get(i).copied().unwrap_or(0.0);
        match name {
            EffectName::TimeConstant => Effect::TimeConstant {
                tau_x_secs: p(0),
                tau_y_secs: p(1),
            },
            EffectName::LinearDrag => Effect::LinearDrag { c_per_sec: p(0) },
            EffectName::QuadraticDrag => Effect::QuadraticDrag { c_per_m: p(0) },
            EffectName::ConstantWind => Effect::ConstantWind {
                ax_mps2: p(0),
                ay_mps2: p(1),
            },
            EffectName::InputDelay => Effect::InputDelay { delay_secs: p(0) },
            EffectName::InputSaturation => Effect::InputSaturation { limit_mps: p(0) },
            EffectName::AxisCoupling => Effect::AxisCoupling { angle_rad: p(0) },
            EffectName::LoopGain => Effect::LoopGain { kx: p(0), ky: p(1) },
            EffectName::Feedforward => Effect::Feedforward {
                beta_x: p(0),
                beta_y: p(1),
            },
            EffectName::AccelerationLimit => Effect::AccelerationLimit { limit_mps2: p(0) },
        }
    }

    /// The parameter names, matching [`Effect::params`] and the JSON keys.
    pub fn param_names(&self) -> Vec<&'static str> {
        self.name().spec().params.iter().map(|p| p.name).collect()
    }

    /// The same effect with new parameters ([`Effect::from_params`]).
    pub fn with_params(&self, params: &[f64]) -> Effect {
        Effect::from_params(self.name(), params)
    }

    /// The effect `name` with neutral parameters (no change to the nominal model:
    /// saturation gets an infinite limit, the time constants are `nominal`'s).
    pub fn neutral(name: EffectName, nominal: &NominalParams) -> Effect {
        let values: Vec<f64> = name
            .spec()
            .params
            .iter()
            .map(|p| p.neutral.value(nominal))
            .collect();
        Effect::from_params(name, &values)
    }

    /// The effect `name` at the magnitude a real micro quadrotor shows.
    pub fn realistic(name: EffectName) -> Effect {
        let values: Vec<f64> = name.spec().params.iter().map(|p| p.realistic).collect();
        Effect::from_params(name, &values)
    }

    /// Checks every parameter against its physical range.
    pub fn validate(&self) -> Result<(), EffectsError> {
        let name = self.name();
        for (spec, value) in name.spec().params.iter().zip(self.params()) {
            if !spec.physical.contains(value) {
                return Err(EffectsError::InvalidValue {
                    effect: name,
                    field: spec.name,
                    value,
                    reason: spec.physical.rule,
                });
            }
        }
        Ok(())
    }

    /// The effect at strength `k` (≥ 0): `k = 0` is no effect, `k = 1` is `self`. Each
    /// parameter follows its [`Scaling`]; `None` when a parameter reaches an infinite
    /// neutral value (a saturation at `k = 0`), which means the effect is off.
    pub fn scaled(&self, k: f64, nominal: &NominalParams) -> Option<Effect> {
        let specs = self.name().spec().params;
        let mut values = Vec::with_capacity(specs.len());
        for (spec, v) in specs.iter().zip(self.params()) {
            let scaled = match spec.scaling {
                Scaling::FromNeutral => {
                    let n = spec.neutral.value(nominal);
                    n + k * (v - n)
                }
                Scaling::Reciprocal if k > 0.0 => v / k,
                Scaling::Reciprocal => return None,
            };
            values.push(scaled);
        }
        Some(self.with_params(&values))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_consistent_with_the_names_and_the_physics() {
        let nominal = NominalParams::default();
        for (i, name) in EffectName::ALL.into_iter().enumerate() {
            assert_eq!(name.index(), i);
            let spec = name.spec();
            let realistic = Effect::realistic(name);
            assert_eq!(realistic.name(), name);
            assert_eq!(realistic.param_names().len(), name.arity());
            realistic.validate().unwrap();
            Effect::neutral(name, &nominal).validate().unwrap();
            for p in spec.params {
                // The fitter's box is closed and inside the physical range, so a clamped
                // fit is always physical.
                assert!(p.search.0 < p.search.1, "{}", p.name);
                assert!(
                    p.physical.contains(p.search.0) && p.physical.contains(p.search.1),
                    "{}: search box {:?} leaves {:?}",
                    p.name,
                    p.search,
                    p.physical
                );
                assert!(p.search.0 <= p.realistic && p.realistic <= p.search.1);
                assert!(p.typical > 0.0);
            }
        }
    }

    #[test]
    fn physical_bounds_refuse_unphysical_parameters() {
        for bad in [
            Effect::LinearDrag { c_per_sec: -0.1 },
            Effect::QuadraticDrag { c_per_m: -5.85 },
            Effect::TimeConstant {
                tau_x_secs: 0.3,
                tau_y_secs: 0.0,
            },
            Effect::InputDelay { delay_secs: -0.01 },
            Effect::InputSaturation { limit_mps: 0.0 },
            Effect::AccelerationLimit { limit_mps2: 0.0 },
            Effect::AccelerationLimit { limit_mps2: -1.0 },
            Effect::AxisCoupling { angle_rad: 1.6 },
            Effect::LoopGain { kx: 0.0, ky: 1.0 },
            Effect::Feedforward {
                beta_x: 0.5,
                beta_y: 1.2,
            },
            Effect::Feedforward {
                beta_x: -0.1,
                beta_y: 0.0,
            },
            Effect::ConstantWind {
                ax_mps2: f64::INFINITY,
                ay_mps2: 0.0,
            },
            Effect::LinearDrag {
                c_per_sec: f64::NAN,
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        let err = Effect::QuadraticDrag { c_per_m: -5.85 }
            .validate()
            .unwrap_err()
            .to_string();
        assert!(err.contains("c_per_m") && err.contains(">= 0"), "{err}");
        Effect::InputSaturation {
            limit_mps: f64::INFINITY,
        }
        .validate()
        .unwrap();
    }
}
