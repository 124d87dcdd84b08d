//! The continuous right-hand side of the velocity loop with every library effect:
//!
//! ```text
//! p' = v,    v' = clip((K·u_applied − v)/τ, ±a_max) − c_lin·v − c_quad·v∘|v| + w   (per axis)
//!            v⁺ = v + β∘Δu_applied at each change of the applied command
//! ```
//!
//! with `u_applied` the pipeline's output ([`super::pipeline`]), `τ` the
//! `time_constant` effect's, else the nominal one, `K` the `loop_gain` (1 without it),
//! `a_max` the `acceleration_limit` (+∞ without it: the loop's own acceleration is
//! clipped, drag and wind act on the airframe outside the loop) and `β` the
//! `feedforward` fraction (0 without it). Where the clip is active the loop term does
//! not depend on `v` or `u` (zero Jacobian entries, as for a clipped command). The feedforward is the term `β·u'` of
//! `v' = (u − v)/τ + β·u'`; commands are held piecewise constant, so `u'` is a sum of
//! impulses and the term is a jump of the velocity where the applied command switches
//! ([`ContinuousDynamics::feedforward_jump`]), applied by whoever integrates across the
//! switch (the truth plant, the effects model's logged rollout). Each term is neutral when its effect
//! is absent. The coefficients are held per axis, so an effect that acts on one axis
//! only sets one entry.

use nalgebra::SMatrix;

use super::effect::Effect;
use super::rk4::FieldJacobian;
use super::set::EffectSet;
use crate::model::nominal::NominalParams;
use crate::model::{Input, InputJacobian, State, StateJacobian};

/// `∂ẋ/∂x` of the velocity loop: `ṗ = v` and a diagonal `∂v'/∂v`, so
/// `[[0, I], [0, diag(d)]]` with `d = −1/τ − c_lin − 2·c_quad·|v|` per axis (no `−1/τ`
/// where the acceleration limit clips).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopJacobian {
    dv_dv: [f64; 2],
}

impl LoopJacobian {
    /// The dense matrix.
    pub fn to_matrix(&self) -> StateJacobian {
        let mut m = StateJacobian::zeros();
        m[(0, 2)] = 1.0;
        m[(1, 3)] = 1.0;
        m[(2, 2)] = self.dv_dv[0];
        m[(3, 3)] = self.dv_dv[1];
        m
    }
}

impl LoopJacobian {
    /// `J·m` for any number of columns: `m`'s velocity rows, then them scaled by `d`.
    #[inline]
    fn product<const C: usize>(&self, m: &SMatrix<f64, 4, C>) -> SMatrix<f64, 4, C> {
        let mut out = SMatrix::<f64, 4, C>::zeros();
        for axis in 0..2 {
            let row = m.row(axis + 2);
            out.set_row(axis, &row);
            out.set_row(axis + 2, &(row * self.dv_dv[axis]));
        }
        out
    }
}

impl FieldJacobian for LoopJacobian {
    #[inline]
    fn times(&self, m: &StateJacobian) -> StateJacobian {
        self.product(m)
    }

    #[inline]
    fn times_input(&self, m: &InputJacobian) -> InputJacobian {
        self.product(m)
    }
}

/// The resolved coefficients of the right-hand side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousDynamics {
    inv_tau_per_sec: [f64; 2],
    gain: [f64; 2],
    feedforward: [f64; 2],
    lin_drag_per_sec: [f64; 2],
    quad_drag_per_m: [f64; 2],
    wind_mps2: [f64; 2],
    accel_limit_mps2: f64,
}

impl ContinuousDynamics {
    /// The velocity loop of `nominal` with `effects` (the input-pipeline effects act
    /// before it and do not appear here).
    pub fn new(nominal: &NominalParams, effects: &EffectSet) -> Self {
        let mut d = Self {
            inv_tau_per_sec: [1.0 / nominal.tau_x_secs, 1.0 / nominal.tau_y_secs],
            gain: [1.0; 2],
            feedforward: [0.0; 2],
            lin_drag_per_sec: [0.0; 2],
            quad_drag_per_m: [0.0; 2],
            wind_mps2: [0.0; 2],
            accel_limit_mps2: f64::INFINITY,
        };
        for effect in effects {
            match *effect {
                Effect::TimeConstant {
                    tau_x_secs,
                    tau_y_secs,
                } => d.inv_tau_per_sec = [1.0 / tau_x_secs, 1.0 / tau_y_secs],
                Effect::LinearDrag { c_per_sec } => d.lin_drag_per_sec = [c_per_sec; 2],
                Effect::QuadraticDrag { c_per_m } => d.quad_drag_per_m = [c_per_m; 2],
                Effect::ConstantWind { ax_mps2, ay_mps2 } => d.wind_mps2 = [ax_mps2, ay_mps2],
                Effect::LoopGain { kx, ky } => d.gain = [kx, ky],
                Effect::Feedforward { beta_x, beta_y } => d.feedforward = [beta_x, beta_y],
                Effect::AccelerationLimit { limit_mps2 } => d.accel_limit_mps2 = limit_mps2,
                Effect::InputDelay { .. }
                | Effect::InputSaturation { .. }
                | Effect::AxisCoupling { .. } => {}
            }
        }
        d
    }

    /// The velocity loop's own acceleration on `axis` and whether the limit clips it.
    #[inline]
    fn loop_acceleration(&self, axis: usize, v: f64, a: f64) -> (f64, bool) {
        let demand = (self.gain[axis] * a - v) * self.inv_tau_per_sec[axis];
        let limit = self.accel_limit_mps2;
        if demand.abs() > limit {
            (limit.copysign(demand), true)
        } else {
            (demand, false)
        }
    }

    /// `v'` on `axis` at velocity `v` under the applied command `a`.
    #[inline]
    pub fn acceleration(&self, axis: usize, v: f64, a: f64) -> f64 {
        self.loop_acceleration(axis, v, a).0
            - self.lin_drag_per_sec[axis] * v
            - self.quad_drag_per_m[axis] * v * v.abs()
            + self.wind_mps2[axis]
    }

    /// `ẋ` at `x` under the applied command `a`.
    #[inline]
    pub fn derivative(&self, x: &State, a: &Input) -> State {
        State::new(
            x[2],
            x[3],
            self.acceleration(0, x[2], a[0]),
            self.acceleration(1, x[3], a[1]),
        )
    }

    /// `ẋ`, `∂ẋ/∂x` and `∂ẋ/∂a` at `x` under `a`.
    #[inline]
    pub fn derivative_and_jacobians(
        &self,
        x: &State,
        a: &Input,
    ) -> (State, LoopJacobian, InputJacobian) {
        let mut fa = InputJacobian::zeros();
        let mut dv_dv = [0.0; 2];
        for axis in 0..2 {
            let v = x[axis + 2];
            let clipped = self.loop_acceleration(axis, v, a[axis]).1;
            let loop_dv = if clipped {
                0.0
            } else {
                -self.inv_tau_per_sec[axis]
            };
            dv_dv[axis] =
                loop_dv - self.lin_drag_per_sec[axis] - 2.0 * self.quad_drag_per_m[axis] * v.abs();
            if !clipped {
                fa[(axis + 2, axis)] = self.gain[axis] * self.inv_tau_per_sec[axis];
            }
        }
        (self.derivative(x, a), LoopJacobian { dv_dv }, fa)
    }

    /// Whether a `feedforward` term is present (else [`Self::feedforward_jump`] is zero).
    pub fn has_feedforward(&self) -> bool {
        self.feedforward != [0.0; 2]
    }

    /// The state after the applied command switches from `from` to `to`: the velocity
    /// moves by `β∘(to − from)`, the position is continuous.
    #[inline]
    pub fn feedforward_jump(&self, x: &State, from: &Input, to: &Input) -> State {
        x + self.feedforward_offset(&(to - from))
    }

    /// `[0, 0, β∘a]`: the part of the velocity the feedforward carries under the applied
    /// command `a`, so a switch from `a` to `a'` jumps the state by the difference of
    /// the two offsets.
    #[inline]
    pub fn feedforward_offset(&self, a: &Input) -> State {
        State::new(
            0.0,
            0.0,
            self.feedforward[0] * a[0],
            self.feedforward[1] * a[1],
        )
    }

    /// The feedforward fractions `β` per axis (0 without a `feedforward` effect).
    pub fn feedforward_fractions(&self) -> [f64; 2] {
        self.feedforward
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::name::EffectName;

    #[test]
    fn jacobians_match_central_differences() {
        let nominal = NominalParams::default();
        let d = ContinuousDynamics::new(&nominal, &EffectSet::all_realistic());
        let x = State::new(0.1, -0.2, 0.45, -0.3);
        let a = Input::new(0.3, 0.2);
        let (f, jx, fa) = d.derivative_and_jacobians(&x, &a);
        assert_eq!(f, d.derivative(&x, &a));
        let fx = jx.to_matrix();
        // The structured products are the dense ones.
        let m = StateJacobian::from_fn(|i, j| (i * 4 + j) as f64 - 7.5);
        assert_eq!(jx.times(&m), fx * m);
        let p = InputJacobian::from_fn(|i, j| (i * 2 + j) as f64 + 0.5);
        assert_eq!(jx.times_input(&p), fx * p);
        let h = 1e-6;
        for j in 0..4 {
            let mut e = State::zeros();
            e[j] = h;
            let col = (d.derivative(&(x + e), &a) - d.derivative(&(x - e), &a)) / (2.0 * h);
            assert!((col - fx.column(j)).amax() < 1e-8, "x col {j}");
        }
        for j in 0..2 {
            let mut e = Input::zeros();
            e[j] = h;
            let col = (d.derivative(&x, &(a + e)) - d.derivative(&x, &(a - e))) / (2.0 * h);
            assert!((col - fa.column(j)).amax() < 1e-8, "a col {j}");
        }
    }

    #[test]
    fn absent_effects_leave_the_nominal_first_order_loop() {
        let nominal = NominalParams {
            tau_x_secs: 0.25,
            tau_y_secs: 0.5,
        };
        let input_only = EffectSet::realistic(EffectName::InputDelay)
            .merged(&EffectSet::realistic(EffectName::AxisCoupling));
        let d = ContinuousDynamics::new(&nominal, &input_only);
        let f = d.derivative(&State::new(1.0, 2.0, 0.2, -0.1), &Input::new(0.4, 0.3));
        assert!((f - State::new(0.2, -0.1, 0.8, 0.8)).amax() < 1e-15);
        assert!(!d.has_feedforward());
        let x = State::new(1.0, 2.0, 0.2, -0.1);
        assert_eq!(
            d.feedforward_jump(&x, &Input::zeros(), &Input::new(1.0, 1.0)),
            x
        );
    }

    #[test]
    fn gain_scales_the_command_and_feedforward_jumps_by_a_fraction_of_its_change() {
        let nominal = NominalParams {
            tau_x_secs: 0.25,
            tau_y_secs: 0.5,
        };
        let set = EffectSet::none()
            .with(Effect::LoopGain { kx: 0.8, ky: 1.2 })
            .with(Effect::Feedforward {
                beta_x: 0.5,
                beta_y: 0.25,
            });
        let d = ContinuousDynamics::new(&nominal, &set);
        let x = State::new(1.0, 2.0, 0.2, -0.1);
        let f = d.derivative(&x, &Input::new(0.4, 0.3));
        // (0.8·0.4 − 0.2)/0.25 and (1.2·0.3 + 0.1)/0.5.
        assert!((f - State::new(0.2, -0.1, 0.48, 0.92)).amax() < 1e-15);
        let jumped = d.feedforward_jump(&x, &Input::new(0.4, 0.3), &Input::new(0.0, 0.7));
        assert!((jumped - State::new(1.0, 2.0, 0.0, 0.0)).amax() < 1e-15);
    }

    #[test]
    fn an_acceleration_limit_clips_the_loop_but_not_drag_or_wind() {
        let nominal = NominalParams::default();
        let set = EffectSet::none()
            .with(Effect::AccelerationLimit { limit_mps2: 1.0 })
            .with(Effect::LinearDrag { c_per_sec: 0.5 })
            .with(Effect::ConstantWind {
                ax_mps2: 0.1,
                ay_mps2: 0.0,
            });
        let d = ContinuousDynamics::new(&nominal, &set);
        // x: demand (0.6 − 0.2)/0.3 = 1.33 is clipped to 1; y: (0.1 − 0)/0.3 = 0.33 is not.
        let x = State::new(0.0, 0.0, 0.2, 0.0);
        let a = Input::new(0.6, 0.1);
        let f = d.derivative(&x, &a);
        assert!((f[2] - (1.0 - 0.5 * 0.2 + 0.1)).abs() < 1e-15);
        assert!((f[3] - 0.1 / 0.3).abs() < 1e-15);
        let (_, jx, fa) = d.derivative_and_jacobians(&x, &a);
        let h = 1e-6;
        for j in 0..4 {
            let mut e = State::zeros();
            e[j] = h;
            let col = (d.derivative(&(x + e), &a) - d.derivative(&(x - e), &a)) / (2.0 * h);
            assert!((col - jx.to_matrix().column(j)).amax() < 1e-8, "x col {j}");
        }
        for j in 0..2 {
            let mut e = Input::zeros();
            e[j] = h;
            let col = (d.derivative(&x, &(a + e)) - d.derivative(&x, &(a - e))) / (2.0 * h);
            assert!((col - fa.column(j)).amax() < 1e-8, "a col {j}");
        }
        assert_eq!(fa[(2, 0)], 0.0);
        assert!((jx.to_matrix()[(2, 2)] + 0.5).abs() < 1e-15);
    }
}
