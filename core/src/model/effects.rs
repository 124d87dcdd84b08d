//! The nominal model plus named effects: the model side of the discrepancy workflow.
//!
//! The continuous dynamics are the plant's (issue 2), in the plant's pipeline order:
//!
//! ```text
//! u_cmd ─▶ input_delay (d) ─▶ axis_coupling (rotate by θ) ─▶ input_saturation (clip ±s)
//!       ─▶ v' = (u − v)/τ − c_lin·v − c_quad·v∘|v| + w,   p' = v
//! ```
//!
//! with `τ = (tau_x, tau_y)` the nominal time constants unless a `time_constant` effect
//! replaces them. Each effect is absent unless listed in [`EffectsModel::effects`].
//!
//! The map is integrated with RK4 (sub-steps ≤ [`MAX_SUBSTEP_SECS`]) — the model is
//! nonlinear once quadratic drag or saturation is present, so there is no closed form.
//! Jacobians come from the RK4 sensitivity recursion (the exact derivative of the
//! discrete map as computed, not a finite difference).
//!
//! # Input delay
//!
//! A delayed command makes the next state depend on *past* inputs, which the
//! memoryless [`Dynamics`] interface `f(x, u)` cannot express without augmenting the
//! state. The choice here: the [`Dynamics`] implementation applies every effect
//! **except** `input_delay` (treats the delay as zero), and the delay is handled where the
//! input history is known:
//!
//! - [`EffectsModel::step_split`] integrates one step in which the command is `u_before`
//!   for the first `split_secs` and `u_after` afterwards, and
//! - [`EffectsModel::simulate_logged`] rolls the model along a logged input sequence,
//!   picking the delayed commands from the log (this is what the discrepancy workflow uses).
//!
//! An MPC that uses this model through [`Dynamics`] therefore plans without the delay;
//! it should compensate a fitted delay the way it compensates the network's uplink delay
//! (plan from the state predicted `delay_secs` ahead, see [`EffectsModel::delay_secs`]).
//! A state-augmented delayed model for MPC is not written.

use nalgebra::{Matrix2, Matrix4, Matrix4x2, Vector2};
use serde::{Deserialize, Serialize};

use super::nominal::NominalParams;
use super::{Dynamics, Input, InputJacobian, Linearization, ModelError, State, StateJacobian};
use crate::sim::plant::{EffectName, Effects};

/// Longest RK4 sub-step, seconds. At 10 ms with τ ≥ 0.1 s the local RK4 error is below
/// 1e-7 of the state change, far under any measurement noise.
pub const MAX_SUBSTEP_SECS: f64 = 0.01;

/// One named effect with its parameters. Serialises as
/// `{"name": "linear_drag", "params": {"c_per_sec": 0.3}}`, the form the discrepancy
/// report and the model-version JSON use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", content = "params", rename_all = "snake_case")]
pub enum Effect {
    /// The true time constants replace the nominal ones.
    TimeConstant {
        /// x-axis velocity-loop time constant, s.
        tau_x_secs: f64,
        /// y-axis velocity-loop time constant, s.
        tau_y_secs: f64,
    },
    /// `v' += −c·v`.
    LinearDrag {
        /// `c`, 1/s (typical 0.1–0.5).
        c_per_sec: f64,
    },
    /// `v' += −c·v∘|v|` (component-wise).
    QuadraticDrag {
        /// `c`, 1/m (typical 0.3–1.0).
        c_per_m: f64,
    },
    /// `v' += w`, a constant acceleration.
    ConstantWind {
        /// `w_x`, m/s².
        ax_mps2: f64,
        /// `w_y`, m/s².
        ay_mps2: f64,
    },
    /// The command reaches the velocity loop `d` seconds late.
    InputDelay {
        /// `d`, s (≥ 0).
        delay_secs: f64,
    },
    /// The applied command is clipped to `±s` per axis.
    InputSaturation {
        /// `s`, m/s (> 0).
        limit_mps: f64,
    },
    /// The command is rotated by `θ` before the velocity loop (yaw misalignment).
    AxisCoupling {
        /// `θ`, rad, counter-clockwise.
        angle_rad: f64,
    },
}

impl Effect {
    /// The effect's project name.
    pub fn name(&self) -> EffectName {
        match self {
            Effect::TimeConstant { .. } => EffectName::TimeConstant,
            Effect::LinearDrag { .. } => EffectName::LinearDrag,
            Effect::QuadraticDrag { .. } => EffectName::QuadraticDrag,
            Effect::ConstantWind { .. } => EffectName::ConstantWind,
            Effect::InputDelay { .. } => EffectName::InputDelay,
            Effect::InputSaturation { .. } => EffectName::InputSaturation,
            Effect::AxisCoupling { .. } => EffectName::AxisCoupling,
        }
    }

    /// The parameters as a flat vector, in declaration order (for fitting).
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
        }
    }

    /// The parameter names, matching [`Effect::params`] and the JSON keys.
    pub fn param_names(&self) -> &'static [&'static str] {
        match self {
            Effect::TimeConstant { .. } => &["tau_x_secs", "tau_y_secs"],
            Effect::LinearDrag { .. } => &["c_per_sec"],
            Effect::QuadraticDrag { .. } => &["c_per_m"],
            Effect::ConstantWind { .. } => &["ax_mps2", "ay_mps2"],
            Effect::InputDelay { .. } => &["delay_secs"],
            Effect::InputSaturation { .. } => &["limit_mps"],
            Effect::AxisCoupling { .. } => &["angle_rad"],
        }
    }

    /// The same effect with new parameters (`params` in [`Effect::params`] order; missing
    /// entries are taken as 0).
    pub fn with_params(&self, params: &[f64]) -> Effect {
        let p = |i: usize| params.get(i).copied().unwrap_or(0.0);
        match self {
            Effect::TimeConstant { .. } => Effect::TimeConstant {
                tau_x_secs: p(0),
                tau_y_secs: p(1),
            },
            Effect::LinearDrag { .. } => Effect::LinearDrag { c_per_sec: p(0) },
            Effect::QuadraticDrag { .. } => Effect::QuadraticDrag { c_per_m: p(0) },
            Effect::ConstantWind { .. } => Effect::ConstantWind {
                ax_mps2: p(0),
                ay_mps2: p(1),
            },
            Effect::InputDelay { .. } => Effect::InputDelay { delay_secs: p(0) },
            Effect::InputSaturation { .. } => Effect::InputSaturation { limit_mps: p(0) },
            Effect::AxisCoupling { .. } => Effect::AxisCoupling { angle_rad: p(0) },
        }
    }

    /// The effect named `name` with neutral parameters (no change to the nominal
    /// model: saturation gets an infinite limit, the time constants are `nominal`'s).
    pub fn neutral(name: EffectName, nominal: &NominalParams) -> Effect {
        match name {
            EffectName::TimeConstant => Effect::TimeConstant {
                tau_x_secs: nominal.tau_x_secs,
                tau_y_secs: nominal.tau_y_secs,
            },
            EffectName::LinearDrag => Effect::LinearDrag { c_per_sec: 0.0 },
            EffectName::QuadraticDrag => Effect::QuadraticDrag { c_per_m: 0.0 },
            EffectName::ConstantWind => Effect::ConstantWind {
                ax_mps2: 0.0,
                ay_mps2: 0.0,
            },
            EffectName::InputDelay => Effect::InputDelay { delay_secs: 0.0 },
            EffectName::InputSaturation => Effect::InputSaturation {
                limit_mps: f64::INFINITY,
            },
            EffectName::AxisCoupling => Effect::AxisCoupling { angle_rad: 0.0 },
        }
    }

    /// The effects that are on in the plant's [`Effects`], as a list.
    pub fn from_plant(effects: &Effects) -> Vec<Effect> {
        let mut out = Vec::new();
        if let Some(t) = effects.time_constant {
            out.push(Effect::TimeConstant {
                tau_x_secs: t.tau_x_secs,
                tau_y_secs: t.tau_y_secs,
            });
        }
        if let Some(d) = effects.linear_drag {
            out.push(Effect::LinearDrag {
                c_per_sec: d.c_per_sec,
            });
        }
        if let Some(d) = effects.quadratic_drag {
            out.push(Effect::QuadraticDrag { c_per_m: d.c_per_m });
        }
        if let Some(w) = effects.constant_wind {
            out.push(Effect::ConstantWind {
                ax_mps2: w.ax_mps2,
                ay_mps2: w.ay_mps2,
            });
        }
        if let Some(d) = effects.input_delay {
            out.push(Effect::InputDelay {
                delay_secs: d.delay_secs,
            });
        }
        if let Some(s) = effects.input_saturation {
            out.push(Effect::InputSaturation {
                limit_mps: s.limit_mps,
            });
        }
        if let Some(c) = effects.axis_coupling {
            out.push(Effect::AxisCoupling {
                angle_rad: c.angle_rad,
            });
        }
        out
    }

    /// A list of effects as the plant's [`Effects`] (a later duplicate wins).
    pub fn to_plant(effects: &[Effect]) -> Effects {
        use crate::sim::plant as p;
        let mut out = Effects::none();
        for e in effects {
            match *e {
                Effect::TimeConstant {
                    tau_x_secs,
                    tau_y_secs,
                } => {
                    out.time_constant = Some(p::TimeConstant {
                        tau_x_secs,
                        tau_y_secs,
                    })
                }
                Effect::LinearDrag { c_per_sec } => {
                    out.linear_drag = Some(p::LinearDrag { c_per_sec })
                }
                Effect::QuadraticDrag { c_per_m } => {
                    out.quadratic_drag = Some(p::QuadraticDrag { c_per_m })
                }
                Effect::ConstantWind { ax_mps2, ay_mps2 } => {
                    out.constant_wind = Some(p::ConstantWind { ax_mps2, ay_mps2 })
                }
                Effect::InputDelay { delay_secs } => {
                    out.input_delay = Some(p::InputDelay { delay_secs })
                }
                Effect::InputSaturation { limit_mps } => {
                    out.input_saturation = Some(p::InputSaturation { limit_mps })
                }
                Effect::AxisCoupling { angle_rad } => {
                    out.axis_coupling = Some(p::AxisCoupling { angle_rad })
                }
            }
        }
        out
    }

    fn validate(&self) -> Result<(), ModelError> {
        let finite = |name: &'static str, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(ModelError::InvalidParameter {
                    name,
                    value,
                    reason: "must be finite",
                })
            }
        };
        match *self {
            Effect::TimeConstant {
                tau_x_secs,
                tau_y_secs,
            } => {
                super::require_positive("tau_x_secs", tau_x_secs)?;
                super::require_positive("tau_y_secs", tau_y_secs)?;
            }
            Effect::LinearDrag { c_per_sec } => finite("c_per_sec", c_per_sec)?,
            Effect::QuadraticDrag { c_per_m } => finite("c_per_m", c_per_m)?,
            Effect::ConstantWind { ax_mps2, ay_mps2 } => {
                finite("ax_mps2", ax_mps2)?;
                finite("ay_mps2", ay_mps2)?;
            }
            Effect::InputDelay { delay_secs } => {
                if !(delay_secs.is_finite() && delay_secs >= 0.0) {
                    return Err(ModelError::InvalidParameter {
                        name: "delay_secs",
                        value: delay_secs,
                        reason: "must be finite and >= 0",
                    });
                }
            }
            Effect::InputSaturation { limit_mps } => {
                // An infinite limit is the neutral "no saturation".
                if limit_mps.is_nan() || limit_mps <= 0.0 {
                    return Err(ModelError::InvalidParameter {
                        name: "limit_mps",
                        value: limit_mps,
                        reason: "must be > 0",
                    });
                }
            }
            Effect::AxisCoupling { angle_rad } => finite("angle_rad", angle_rad)?,
        }
        Ok(())
    }
}

/// A saved model: nominal time constants plus named effects. This is the JSON "model
/// version" that the discrepancy workflow writes and `learn` / MPC sessions load
/// (the GP then learns only what this model leaves).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelVersion {
    /// Format marker, always [`ModelVersion::KIND`].
    pub kind: String,
    /// The nominal time constants the effects are added to.
    pub nominal: NominalParams,
    /// The named effects with their parameters (at most one of each name).
    pub effects: Vec<Effect>,
    /// Where the model came from (e.g. `"discrepancy: flight.csv"`), free text.
    #[serde(default)]
    pub source: String,
}

impl ModelVersion {
    /// The value of [`ModelVersion::kind`].
    pub const KIND: &'static str = "cloudpilot.model.nominal+effects.v1";

    /// A model version with the given parts.
    pub fn new(nominal: NominalParams, effects: Vec<Effect>, source: impl Into<String>) -> Self {
        Self {
            kind: Self::KIND.to_string(),
            nominal,
            effects,
            source: source.into(),
        }
    }

    /// The plain nominal model as a version (no effects).
    pub fn nominal_only(nominal: NominalParams) -> Self {
        Self::new(nominal, vec![], "nominal")
    }

    /// The velocity-loop time constants in effect: a `time_constant` effect's, else
    /// the nominal ones.
    pub fn effective_time_constants(&self) -> NominalParams {
        self.effects
            .iter()
            .find_map(|e| match *e {
                Effect::TimeConstant {
                    tau_x_secs,
                    tau_y_secs,
                } => Some(NominalParams {
                    tau_x_secs,
                    tau_y_secs,
                }),
                _ => None,
            })
            .unwrap_or(self.nominal)
    }

    /// Builds the discrete model at step `dt_secs`.
    pub fn build(&self, dt_secs: f64) -> Result<EffectsModel, ModelError> {
        EffectsModel::new(self.nominal, self.effects.clone(), dt_secs)
    }
}

/// The resolved continuous-time parameters, all effects applied (neutral when absent).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Continuous {
    inv_tau: Vector2<f64>,
    lin_drag: f64,
    quad_drag: f64,
    wind: Vector2<f64>,
    delay_secs: f64,
    limit_mps: f64,
    rotation: Matrix2<f64>,
}

impl Continuous {
    fn resolve(nominal: &NominalParams, effects: &[Effect]) -> Self {
        let mut c = Continuous {
            inv_tau: Vector2::new(1.0 / nominal.tau_x_secs, 1.0 / nominal.tau_y_secs),
            lin_drag: 0.0,
            quad_drag: 0.0,
            wind: Vector2::zeros(),
            delay_secs: 0.0,
            limit_mps: f64::INFINITY,
            rotation: Matrix2::identity(),
        };
        for effect in effects {
            match *effect {
                Effect::TimeConstant {
                    tau_x_secs,
                    tau_y_secs,
                } => c.inv_tau = Vector2::new(1.0 / tau_x_secs, 1.0 / tau_y_secs),
                Effect::LinearDrag { c_per_sec } => c.lin_drag = c_per_sec,
                Effect::QuadraticDrag { c_per_m } => c.quad_drag = c_per_m,
                Effect::ConstantWind { ax_mps2, ay_mps2 } => {
                    c.wind = Vector2::new(ax_mps2, ay_mps2)
                }
                Effect::InputDelay { delay_secs } => c.delay_secs = delay_secs,
                Effect::InputSaturation { limit_mps } => c.limit_mps = limit_mps,
                Effect::AxisCoupling { angle_rad } => {
                    let (s, co) = angle_rad.sin_cos();
                    c.rotation = Matrix2::new(co, -s, s, co);
                }
            }
        }
        c
    }

    /// The command after rotation and saturation, and `∂applied/∂u_cmd`.
    fn applied(&self, u: &Input) -> (Vector2<f64>, Matrix2<f64>) {
        let rotated = self.rotation * u;
        let mut jac = self.rotation;
        let mut out = rotated;
        for axis in 0..2 {
            if rotated[axis].abs() > self.limit_mps {
                out[axis] = self.limit_mps.copysign(rotated[axis]);
                jac[(axis, 0)] = 0.0;
                jac[(axis, 1)] = 0.0;
            }
        }
        (out, jac)
    }

    /// `ẋ` for the applied command `a` (already rotated and clipped).
    fn deriv(&self, x: &State, a: &Vector2<f64>) -> State {
        let v = Vector2::new(x[2], x[3]);
        let acc = (a - v).component_mul(&self.inv_tau)
            - v * self.lin_drag
            - v.component_mul(&v.abs()) * self.quad_drag
            + self.wind;
        State::new(v[0], v[1], acc[0], acc[1])
    }

    /// `∂ẋ/∂x` and `∂ẋ/∂a`.
    fn deriv_jac(&self, x: &State) -> (StateJacobian, Matrix4x2<f64>) {
        let mut fx = Matrix4::zeros();
        let mut fa = Matrix4x2::zeros();
        fx[(0, 2)] = 1.0;
        fx[(1, 3)] = 1.0;
        for axis in 0..2 {
            let v = x[axis + 2];
            fx[(axis + 2, axis + 2)] =
                -self.inv_tau[axis] - self.lin_drag - 2.0 * self.quad_drag * v.abs();
            fa[(axis + 2, axis)] = self.inv_tau[axis];
        }
        (fx, fa)
    }

    /// One RK4 step on plain arrays: this is the inner loop of every fit, so it avoids
    /// the generic matrix code (which is slow in unoptimised test builds).
    fn rk4(&self, x: &State, a: &Vector2<f64>, h: f64) -> State {
        let (ix, iy) = (self.inv_tau[0], self.inv_tau[1]);
        let (ax, ay) = (a[0], a[1]);
        let (cl, cq, wx, wy) = (self.lin_drag, self.quad_drag, self.wind[0], self.wind[1]);
        let acc = |vx: f64, vy: f64| {
            (
                (ax - vx) * ix - cl * vx - cq * vx * vx.abs() + wx,
                (ay - vy) * iy - cl * vy - cq * vy * vy.abs() + wy,
            )
        };
        let (vx0, vy0) = (x[2], x[3]);
        let (a1x, a1y) = acc(vx0, vy0);
        let (vx1, vy1) = (vx0 + 0.5 * h * a1x, vy0 + 0.5 * h * a1y);
        let (a2x, a2y) = acc(vx1, vy1);
        let (vx2, vy2) = (vx0 + 0.5 * h * a2x, vy0 + 0.5 * h * a2y);
        let (a3x, a3y) = acc(vx2, vy2);
        let (vx3, vy3) = (vx0 + h * a3x, vy0 + h * a3y);
        let (a4x, a4y) = acc(vx3, vy3);
        let s6 = h / 6.0;
        State::new(
            x[0] + s6 * (vx0 + 2.0 * (vx1 + vx2) + vx3),
            x[1] + s6 * (vy0 + 2.0 * (vy1 + vy2) + vy3),
            vx0 + s6 * (a1x + 2.0 * (a2x + a3x) + a4x),
            vy0 + s6 * (a1y + 2.0 * (a2y + a3y) + a4y),
        )
    }

    /// RK4 step with its sensitivities `∂x⁺/∂x` and `∂x⁺/∂a` (the chain rule through
    /// the four stages).
    fn rk4_sens(
        &self,
        x: &State,
        a: &Vector2<f64>,
        h: f64,
    ) -> (State, StateJacobian, Matrix4x2<f64>) {
        let eye = StateJacobian::identity();
        let k1 = self.deriv(x, a);
        let (fx1, fa) = self.deriv_jac(x);
        let k1x = fx1;
        let k1a = fa;
        let x2 = x + k1 * (h / 2.0);
        let k2 = self.deriv(&x2, a);
        let (fx2, _) = self.deriv_jac(&x2);
        let k2x = fx2 * (eye + k1x * (h / 2.0));
        let k2a = fx2 * k1a * (h / 2.0) + fa;
        let x3 = x + k2 * (h / 2.0);
        let k3 = self.deriv(&x3, a);
        let (fx3, _) = self.deriv_jac(&x3);
        let k3x = fx3 * (eye + k2x * (h / 2.0));
        let k3a = fx3 * k2a * (h / 2.0) + fa;
        let x4 = x + k3 * h;
        let k4 = self.deriv(&x4, a);
        let (fx4, _) = self.deriv_jac(&x4);
        let k4x = fx4 * (eye + k3x * h);
        let k4a = fx4 * k3a * h + fa;
        let next = x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
        let jx = eye + (k1x + (k2x + k3x) * 2.0 + k4x) * (h / 6.0);
        let ja = (k1a + (k2a + k3a) * 2.0 + k4a) * (h / 6.0);
        (next, jx, ja)
    }

    /// Integrates `span_secs` with the command `u` held, in equal RK4 sub-steps.
    fn integrate(&self, x: &State, u: &Input, span_secs: f64) -> State {
        if span_secs <= 0.0 {
            return *x;
        }
        let (a, _) = self.applied(u);
        let n = substeps(span_secs);
        let h = span_secs / n as f64;
        let mut s = *x;
        for _ in 0..n {
            s = self.rk4(&s, &a, h);
        }
        s
    }
}

fn substeps(span_secs: f64) -> usize {
    ((span_secs / MAX_SUBSTEP_SECS).ceil() as usize).max(1)
}

/// Nominal model + named effects as a discrete map at a fixed step (see the module docs
/// for the pipeline and for how the input delay is handled).
#[derive(Debug, Clone, PartialEq)]
pub struct EffectsModel {
    nominal: NominalParams,
    effects: Vec<Effect>,
    dt_secs: f64,
    cont: Continuous,
}

impl EffectsModel {
    /// Builds the model. Errors if a parameter is invalid, the step is not positive, or
    /// an effect is listed twice.
    pub fn new(
        nominal: NominalParams,
        effects: Vec<Effect>,
        dt_secs: f64,
    ) -> Result<Self, ModelError> {
        super::require_positive("tau_x_secs", nominal.tau_x_secs)?;
        super::require_positive("tau_y_secs", nominal.tau_y_secs)?;
        super::require_positive("dt_secs", dt_secs)?;
        for (i, e) in effects.iter().enumerate() {
            e.validate()?;
            if effects[..i].iter().any(|o| o.name() == e.name()) {
                return Err(ModelError::InvalidParameter {
                    name: "effects",
                    value: i as f64,
                    reason: "an effect is listed twice",
                });
            }
        }
        let cont = Continuous::resolve(&nominal, &effects);
        Ok(Self {
            nominal,
            effects,
            dt_secs,
            cont,
        })
    }

    /// The nominal time constants.
    pub fn nominal(&self) -> NominalParams {
        self.nominal
    }

    /// The effects, as given.
    pub fn effects(&self) -> &[Effect] {
        &self.effects
    }

    /// The input delay in seconds (0 without an `input_delay` effect).
    pub fn delay_secs(&self) -> f64 {
        self.cont.delay_secs
    }

    /// The model as a saveable [`ModelVersion`].
    pub fn to_version(&self, source: impl Into<String>) -> ModelVersion {
        ModelVersion::new(self.nominal, self.effects.clone(), source)
    }

    /// One step of length `dt_secs` in which the command entering the pipeline (after the
    /// delay) is `u_before` for the first `split_secs` and `u_after` for the rest.
    pub fn step_split(
        &self,
        x: &State,
        u_before: &Input,
        u_after: &Input,
        split_secs: f64,
    ) -> State {
        let split = split_secs.clamp(0.0, self.dt_secs);
        let mid = self.cont.integrate(x, u_before, split);
        self.cont.integrate(&mid, u_after, self.dt_secs - split)
    }

    /// Rolls the model for `steps` steps from `x0` at sample `start` of a logged input
    /// sequence (`inputs[k]` held over `[k·dt, (k+1)·dt)`), applying the input delay by
    /// reading earlier commands from the log. Before the start of the log the command is
    /// taken as zero (hover), as the plant does before its first command. Returns `x(start+1)..=x(start+steps)`, shorter if the
    /// log ends first.
    pub fn simulate_logged(
        &self,
        x0: &State,
        inputs: &[Input],
        start: usize,
        steps: usize,
    ) -> Vec<State> {
        let mut out = Vec::with_capacity(steps);
        if inputs.is_empty() {
            return out;
        }
        // d = m·dt + f: over step k the delayed command is u[k−m−1] for the first f
        // seconds and u[k−m] for the rest.
        let ratio = self.cont.delay_secs / self.dt_secs;
        let m = ratio.floor();
        let frac_secs = (ratio - m) * self.dt_secs;
        let m = m as usize;
        let at = |k: usize, back: usize| {
            if back > k {
                Input::zeros()
            } else {
                inputs[(k - back).min(inputs.len() - 1)]
            }
        };
        let mut x = *x0;
        for k in start..(start + steps).min(inputs.len()) {
            x = if frac_secs > 0.0 {
                self.step_split(&x, &at(k, m + 1), &at(k, m), frac_secs)
            } else {
                self.cont.integrate(&x, &at(k, m), self.dt_secs)
            };
            out.push(x);
        }
        out
    }
}

impl Dynamics for EffectsModel {
    fn dt_secs(&self) -> f64 {
        self.dt_secs
    }

    /// One step with every effect except `input_delay` (see the module docs).
    fn step(&self, x: &State, u: &Input) -> State {
        self.cont.integrate(x, u, self.dt_secs)
    }

    fn linearize(&self, x: &State, u: &Input) -> Linearization {
        let (a, da_du) = self.cont.applied(u);
        let n = substeps(self.dt_secs);
        let h = self.dt_secs / n as f64;
        let mut s = *x;
        let mut jx = StateJacobian::identity();
        let mut ja = Matrix4x2::zeros();
        for _ in 0..n {
            let (next, sx, sa) = self.cont.rk4_sens(&s, &a, h);
            jx = sx * jx;
            ja = sx * ja + sa;
            s = next;
        }
        let b: InputJacobian = ja * da_du;
        Linearization { next: s, a: jx, b }
    }

    fn name(&self) -> String {
        if self.effects.is_empty() {
            "nominal".to_string()
        } else {
            let names: Vec<&str> = self.effects.iter().map(|e| e.name().as_str()).collect();
            format!("nominal+{}", names.join("+"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::nominal::NominalModel;

    fn all_effects() -> Vec<Effect> {
        vec![
            Effect::TimeConstant {
                tau_x_secs: 0.25,
                tau_y_secs: 0.4,
            },
            Effect::LinearDrag { c_per_sec: 0.3 },
            Effect::QuadraticDrag { c_per_m: 0.7 },
            Effect::ConstantWind {
                ax_mps2: 0.2,
                ay_mps2: -0.1,
            },
            Effect::InputDelay { delay_secs: 0.07 },
            Effect::InputSaturation { limit_mps: 0.45 },
            Effect::AxisCoupling { angle_rad: 0.2 },
        ]
    }

    #[test]
    fn without_effects_matches_the_exact_zoh_nominal_model() {
        let p = NominalParams {
            tau_x_secs: 0.27,
            tau_y_secs: 0.41,
        };
        let nominal = NominalModel::new(p, 0.1).unwrap();
        let model = EffectsModel::new(p, vec![], 0.1).unwrap();
        let x = State::new(0.3, -0.2, 0.5, -0.4);
        let u = Input::new(-0.6, 0.6);
        // RK4 at 10 ms sub-steps against the closed form: local error O((h/τ)^5).
        assert!((model.step(&x, &u) - nominal.step(&x, &u)).amax() < 1e-7);
        let lin = model.linearize(&x, &u);
        assert!((lin.a - nominal.a()).amax() < 1e-7);
        assert!((lin.b - nominal.b()).amax() < 1e-7);
    }

    #[test]
    fn steady_states_match_closed_forms() {
        let p = NominalParams::default();
        let u = Input::new(0.5, 0.0);
        let settle = |effects: Vec<Effect>| {
            let m = EffectsModel::new(p, effects, 0.05).unwrap();
            let mut x = State::zeros();
            for _ in 0..400 {
                x = m.step(&x, &u);
            }
            Vector2::new(x[2], x[3])
        };
        // Linear drag: v = u / (1 + c τ).
        let v = settle(vec![Effect::LinearDrag { c_per_sec: 0.4 }]);
        assert!((v[0] - 0.5 / (1.0 + 0.4 * 0.3)).abs() < 1e-9);
        // Quadratic drag: c τ v² + v − u = 0.
        let v = settle(vec![Effect::QuadraticDrag { c_per_m: 0.8 }]);
        let ct = 0.8 * 0.3;
        let expect = (-1.0 + (1.0 + 4.0 * ct * 0.5_f64).sqrt()) / (2.0 * ct);
        assert!((v[0] - expect).abs() < 1e-9);
        // Wind: v = u + w τ.
        let v = settle(vec![Effect::ConstantWind {
            ax_mps2: 0.2,
            ay_mps2: -0.1,
        }]);
        assert!((v - Vector2::new(0.56, -0.03)).amax() < 1e-9);
        // Coupling rotates the steady velocity by θ.
        let v = settle(vec![Effect::AxisCoupling { angle_rad: 0.3 }]);
        assert!((v[1].atan2(v[0]) - 0.3).abs() < 1e-9 && (v.norm() - 0.5).abs() < 1e-9);
        // Saturation caps it.
        let v = settle(vec![Effect::InputSaturation { limit_mps: 0.35 }]);
        assert!((v[0] - 0.35).abs() < 1e-9);
    }

    #[test]
    fn input_delay_shifts_a_step_response_by_d() {
        let p = NominalParams::default();
        let dt = 0.01;
        let plain = EffectsModel::new(p, vec![], dt).unwrap();
        let delayed =
            EffectsModel::new(p, vec![Effect::InputDelay { delay_secs: 0.125 }], dt).unwrap();
        let mut inputs = vec![Input::zeros(); 20];
        inputs.extend(vec![Input::new(0.5, -0.3); 200]);
        let a = plain.simulate_logged(&State::zeros(), &inputs, 0, inputs.len());
        let b = delayed.simulate_logged(&State::zeros(), &inputs, 0, inputs.len());
        // The delayed response at t equals the undelayed one at t − 0.125 s; 0.125 s is
        // 12.5 steps, so compare with the closed form at the half-step instead.
        let nominal = NominalModel::new(p, dt).unwrap();
        for (k, bk) in b.iter().enumerate().skip(40) {
            // b[k] is the state at (k+1)·dt; the step began at 20·dt + 0.125 s.
            let t_since = (k + 1) as f64 * dt - 0.2 - 0.125;
            let expect = nominal.step_secs(&State::zeros(), &inputs[30], t_since);
            assert!((bk - expect).amax() < 1e-7, "k={k}");
        }
        assert!((a[40] - b[40]).amax() > 1e-3);
    }

    #[test]
    fn jacobians_match_central_differences_with_all_effects() {
        let model = EffectsModel::new(NominalParams::default(), all_effects(), 0.1).unwrap();
        let x = State::new(0.1, 0.2, 0.35, -0.4);
        // Inside the saturation limit on both axes so the map is differentiable here.
        let u = Input::new(0.2, -0.25);
        let lin = model.linearize(&x, &u);
        assert!((lin.next - model.step(&x, &u)).amax() < 1e-15);
        let h = 1e-6;
        for j in 0..4 {
            let mut e = State::zeros();
            e[j] = h;
            let col = (model.step(&(x + e), &u) - model.step(&(x - e), &u)) / (2.0 * h);
            assert!((col - lin.a.column(j)).amax() < 1e-7, "a col {j}");
        }
        for j in 0..2 {
            let mut e = Input::zeros();
            e[j] = h;
            let col = (model.step(&x, &(u + e)) - model.step(&x, &(u - e))) / (2.0 * h);
            assert!((col - lin.b.column(j)).amax() < 1e-7, "b col {j}");
        }
        // Beyond the limit the command has no effect on the clipped (x) axis.
        let lin = model.linearize(&x, &Input::new(0.59, 0.0));
        assert!(lin.b.row(0).amax() < 1e-15 && lin.b.row(2).amax() < 1e-15);
        assert!(lin.b.row(3).amax() > 1e-3);
    }

    #[test]
    fn model_version_round_trips_through_json_with_project_names() {
        let v = ModelVersion::new(NominalParams::default(), all_effects(), "test");
        let json = serde_json::to_string(&v).unwrap();
        assert!(json.contains(r#"{"name":"linear_drag","params":{"c_per_sec":0.3}}"#));
        for name in EffectName::ALL {
            assert!(json.contains(&format!("\"{name}\"")), "{name}");
        }
        let back: ModelVersion = serde_json::from_str(&json).unwrap();
        assert_eq!(back, v);
        assert_eq!(back.build(0.1).unwrap().effects().len(), 7);
    }

    #[test]
    fn rejects_invalid_and_duplicate_effects() {
        let p = NominalParams::default();
        let dup = vec![
            Effect::LinearDrag { c_per_sec: 0.1 },
            Effect::LinearDrag { c_per_sec: 0.2 },
        ];
        assert!(EffectsModel::new(p, dup, 0.1).is_err());
        assert!(EffectsModel::new(p, vec![Effect::InputDelay { delay_secs: -0.1 }], 0.1).is_err());
        assert!(
            EffectsModel::new(p, vec![Effect::InputSaturation { limit_mps: 0.0 }], 0.1).is_err()
        );
        for name in EffectName::ALL {
            let e = Effect::neutral(name, &p);
            assert_eq!(e.name(), name);
            assert_eq!(e.with_params(&e.params()), e);
        }
        let all = all_effects();
        assert_eq!(Effect::from_plant(&Effect::to_plant(&all)), all);
    }
}
