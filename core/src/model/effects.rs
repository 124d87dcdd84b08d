//! The nominal model plus named effects as a discrete model ([`EffectsModel`]), and the
//! saveable model version ([`ModelVersion`]): the model side of the discrepancy
//! workflow.
//!
//! The physics is the effect library's ([`crate::physics`]): the same pipeline,
//! right-hand side and RK4 as the truth plant. The map integrates one step with RK4
//! sub-steps ≤ [`MAX_SUBSTEP_SECS`] (the model is nonlinear once quadratic drag or
//! saturation is present, so there is no closed form); its Jacobians come from the RK4
//! sensitivity recursion (the exact derivative of the discrete map as computed, not a
//! finite difference).
//!
//! # Input delay
//!
//! A delayed command makes the next state depend on *past* inputs, which the
//! memoryless [`Dynamics::step`] `f(x, u)` cannot express without augmenting the
//! state. The choice here: [`Dynamics::step`] and [`Dynamics::linearize`] apply every
//! effect **except** `input_delay` (treat the delay as zero), and the delay is handled
//! where the input history is known:
//!
//! - [`EffectsModel::step_split`] integrates one step in which the command is `u_before`
//!   for the first `split_secs` and `u_after` afterwards, and
//! - [`Dynamics::simulate_logged`] rolls the model along a logged input sequence,
//!   picking the delayed commands from the log (what the prediction metrics and the
//!   discrepancy workflow use).
//!
//! - [`Dynamics::input_delay_secs`] reports it, and a live session plans from the state
//!   predicted `delay_secs` ahead over the commands already applied
//!   (`ncs::downlink::DownlinkCompensator::estimate`), so the first planned input meets
//!   the state it will act on. That is exact for a delay up to the uplink delay plus
//!   the telemetry's age; no state-augmented delayed model is needed for the MPC.
//!
//! # Feedforward
//!
//! A `feedforward` fraction moves the velocity by `β∘Δu_applied` where the applied
//! command switches, which also depends on the previous command. [`Dynamics::step`]
//! and [`Dynamics::linearize`] integrate one held command without the jump;
//! [`Dynamics::feedforward`] gives the jump's two halves, `j(u) = [0, 0, β∘u_applied]`
//! and `∂j/∂u`, so the state after a switch from `u` to `u'` is `x + j(u') − j(u)`.
//! The MPC plans through it (`crate::mpc::ilqr`: in the coordinates `z = x − j(u_prev)`
//! the map is memoryless again), the downlink compensator applies it at every switch of
//! the replayed commands, and [`Dynamics::simulate_logged`] applies it along a log (what
//! the discrepancy workflow and the prediction metrics use).

use serde::{Deserialize, Serialize};

use super::nominal::NominalParams;
use super::{Dynamics, Input, InputJacobian, Linearization, ModelError, State, logged_steps};
use crate::physics::{
    ContinuousDynamics, Effect, EffectSet, EffectsError, InputShaping, LoggedDelay, rk4,
};

/// Longest RK4 sub-step, s. At 10 ms with τ ≥ 0.1 s the local RK4 error is below
/// 1e-7 of the state change, far under any measurement noise.
pub const MAX_SUBSTEP_SECS: f64 = 0.01;

/// A saved model: nominal time constants plus named effects. This is the JSON "model
/// version" that the discrepancy workflow writes and `learn` / MPC sessions load
/// (the GP then learns only what this model leaves).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelVersion {
    /// Format marker, always [`ModelVersion::KIND`].
    pub kind: String,
    /// The nominal time constants the effects are added to.
    pub nominal: NominalParams,
    /// The named effects with their parameters.
    pub effects: EffectSet,
    /// Where the model came from (e.g. `"discrepancy: flight.csv"`), free text.
    #[serde(default)]
    pub source: String,
}

impl ModelVersion {
    /// The value of [`ModelVersion::kind`].
    pub const KIND: &'static str = "cloudpilot.model.nominal+effects.v1";

    /// A model version with the given parts.
    pub fn new(nominal: NominalParams, effects: EffectSet, source: impl Into<String>) -> Self {
        Self {
            kind: Self::KIND.to_string(),
            nominal,
            effects,
            source: source.into(),
        }
    }

    /// The plain nominal model as a version (no effects).
    pub fn nominal_only(nominal: NominalParams) -> Self {
        Self::new(nominal, EffectSet::none(), "nominal")
    }

    /// The velocity-loop time constants in effect: a `time_constant` effect's, else
    /// the nominal ones.
    pub fn effective_time_constants(&self) -> NominalParams {
        self.effects.time_constants(&self.nominal)
    }

    /// Builds the discrete model at step `dt_secs`.
    pub fn build(&self, dt_secs: f64) -> Result<EffectsModel, ModelError> {
        EffectsModel::new(self.nominal, self.effects, dt_secs)
    }
}

/// An effect set's refusal as a model error.
fn model_error(e: EffectsError) -> ModelError {
    match e {
        EffectsError::InvalidValue {
            field,
            value,
            reason,
            ..
        } => ModelError::InvalidParameter {
            name: field,
            value,
            reason,
        },
        EffectsError::Duplicate(_) => ModelError::InvalidParameter {
            name: "effects",
            value: f64::NAN,
            reason: "an effect is listed twice",
        },
        EffectsError::UnknownEffect(_)
        | EffectsError::WrongArity { .. }
        | EffectsError::BadNumber { .. } => ModelError::InvalidParameter {
            name: "effects",
            value: f64::NAN,
            reason: "not a valid effect",
        },
    }
}

/// Nominal model + named effects as a discrete map at a fixed step (see the module docs
/// for how the input delay is handled).
#[derive(Debug, Clone, PartialEq)]
pub struct EffectsModel {
    nominal: NominalParams,
    effects: EffectSet,
    dt_secs: f64,
    dynamics: ContinuousDynamics,
    shaping: InputShaping,
    delay: LoggedDelay,
}

impl EffectsModel {
    /// Builds the model. Errors if the step or a nominal time constant is not positive,
    /// an effect is listed twice or a parameter is unphysical.
    pub fn new(
        nominal: NominalParams,
        effects: impl IntoIterator<Item = Effect>,
        dt_secs: f64,
    ) -> Result<Self, ModelError> {
        super::require_positive("tau_x_secs", nominal.tau_x_secs)?;
        super::require_positive("tau_y_secs", nominal.tau_y_secs)?;
        super::require_positive("dt_secs", dt_secs)?;
        let effects = EffectSet::new(effects).map_err(model_error)?;
        Ok(Self {
            nominal,
            dynamics: ContinuousDynamics::new(&nominal, &effects),
            shaping: InputShaping::new(&effects),
            delay: LoggedDelay::new(effects.delay_secs(), dt_secs),
            effects,
            dt_secs,
        })
    }

    /// The nominal time constants.
    pub fn nominal(&self) -> NominalParams {
        self.nominal
    }

    /// The effects.
    pub fn effects(&self) -> &EffectSet {
        &self.effects
    }

    /// The input delay in seconds (0 without an `input_delay` effect).
    pub fn delay_secs(&self) -> f64 {
        self.effects.delay_secs()
    }

    /// The model as a saveable [`ModelVersion`].
    pub fn to_version(&self, source: impl Into<String>) -> ModelVersion {
        ModelVersion::new(self.nominal, self.effects, source)
    }

    /// Integrates `span_secs` with the command `u` (before rotation and saturation)
    /// held.
    fn integrate(&self, x: &State, u: &Input, span_secs: f64) -> State {
        let a = self.shaping.apply(u);
        rk4::integrate(
            &|_, s| self.dynamics.derivative(s, &a),
            0.0,
            x,
            span_secs,
            MAX_SUBSTEP_SECS,
        )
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
        let mid = self.integrate(x, u_before, split);
        self.integrate(&mid, u_after, self.dt_secs - split)
    }
}

impl EffectsModel {
    /// [`Dynamics::simulate_logged`] with the feedforward jumps: the measured state at
    /// `start` is taken before that step's command switch (a controller samples, then
    /// commands), so every switch from the applied command of step `start − 1` on moves
    /// the velocity by `β∘Δu_applied`.
    fn simulate_logged_with_feedforward(
        &self,
        x0: &State,
        inputs: &[Input],
        start: usize,
        steps: usize,
    ) -> Vec<State> {
        let mut out = Vec::with_capacity(steps);
        let split = self.delay.split_secs();
        let range = logged_steps(inputs.len(), start, steps);
        let mut applied = if range.start == 0 || inputs.is_empty() {
            Input::zeros()
        } else {
            self.shaping
                .apply(&self.delay.commands(inputs, range.start - 1).1)
        };
        let mut x = *x0;
        for k in range {
            let (before, after) = self.delay.commands(inputs, k);
            if split > 0.0 {
                let a = self.shaping.apply(&before);
                x = self.dynamics.feedforward_jump(&x, &applied, &a);
                x = self.integrate(&x, &before, split);
                applied = a;
            }
            let a = self.shaping.apply(&after);
            x = self.dynamics.feedforward_jump(&x, &applied, &a);
            x = self.integrate(&x, &after, self.dt_secs - split);
            applied = a;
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
        self.integrate(x, u, self.dt_secs)
    }

    fn input_delay_secs(&self) -> f64 {
        self.delay_secs()
    }

    fn feedforward(&self, u: &Input) -> Option<(State, InputJacobian)> {
        if !self.dynamics.has_feedforward() {
            return None;
        }
        let (a, da_du) = self.shaping.apply_with_jacobian(u);
        let beta = self.dynamics.feedforward_fractions();
        let mut jac = InputJacobian::zeros();
        for axis in 0..2 {
            for col in 0..2 {
                jac[(axis + 2, col)] = beta[axis] * da_du[(axis, col)];
            }
        }
        Some((self.dynamics.feedforward_offset(&a), jac))
    }

    fn linearize(&self, x: &State, u: &Input) -> Linearization {
        let (a, da_du) = self.shaping.apply_with_jacobian(u);
        let (next, jx, ja) = rk4::integrate_with_sensitivity(
            &|s| self.dynamics.derivative_and_jacobians(s, &a),
            x,
            self.dt_secs,
            MAX_SUBSTEP_SECS,
        );
        Linearization {
            next,
            a: jx,
            b: ja * da_du,
        }
    }

    /// The logged rollout with the input delay: the delayed commands are read from the
    /// log ([`LoggedDelay`]), zero before its start, as the plant's before its first
    /// command.
    fn simulate_logged(
        &self,
        x0: &State,
        inputs: &[Input],
        start: usize,
        steps: usize,
    ) -> Vec<State> {
        if self.dynamics.has_feedforward() {
            return self.simulate_logged_with_feedforward(x0, inputs, start, steps);
        }
        let mut out = Vec::with_capacity(steps);
        let split = self.delay.split_secs();
        let mut x = *x0;
        for k in logged_steps(inputs.len(), start, steps) {
            let (before, after) = self.delay.commands(inputs, k);
            x = if split > 0.0 {
                self.step_split(&x, &before, &after, split)
            } else {
                self.integrate(&x, &after, self.dt_secs)
            };
            out.push(x);
        }
        out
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
    use crate::physics::EffectName;
    use nalgebra::Vector2;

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
            Effect::LoopGain { kx: 0.9, ky: 1.1 },
            Effect::Feedforward {
                beta_x: 0.4,
                beta_y: 0.6,
            },
            Effect::AccelerationLimit { limit_mps2: 2.0 },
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
        let v = ModelVersion::new(
            NominalParams::default(),
            EffectSet::new(all_effects()).unwrap(),
            "test",
        );
        let json = serde_json::to_string(&v).unwrap();
        assert!(json.contains(r#"{"name":"linear_drag","params":{"c_per_sec":0.3}}"#));
        for name in EffectName::ALL {
            assert!(json.contains(&format!("\"{name}\"")), "{name}");
        }
        let back: ModelVersion = serde_json::from_str(&json).unwrap();
        assert_eq!(back, v);
        assert_eq!(back.build(0.1).unwrap().effects().len(), EffectName::COUNT);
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
        assert_eq!(EffectSet::new(all.clone()).unwrap().to_vec(), all);
    }
}
