//! The thesis's nominal model (3.1)–(3.4): a point mass whose velocity follows the
//! commanded velocity with a first-order lag per axis,
//!
//! ```text
//! p' = v,    v' = (u − v) / τ        (per axis, τ = tau_x_secs or tau_y_secs)
//! ```
//!
//! discretised exactly under a zero-order hold on `u`. With `a = exp(−dt/τ)`:
//!
//! ```text
//! v(k+1) = a·v + (1 − a)·u
//! p(k+1) = p + τ(1 − a)·v + (dt − τ(1 − a))·u
//! ```
//!
//! which is `expm([[A_c, B_c], [0, 0]]·dt)` written out; no Euler approximation.

use serde::{Deserialize, Serialize};

use super::{Dynamics, Input, InputJacobian, Linearization, ModelError, State, StateJacobian};
pub use crate::vehicle::NominalParams;

/// The exact-ZOH discretisation of the first-order velocity model at a fixed step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NominalModel {
    params: NominalParams,
    dt_secs: f64,
    a: StateJacobian,
    b: InputJacobian,
}

impl NominalModel {
    /// Builds the model at step `dt_secs`. Errors if a time constant or the step is not
    /// finite and positive.
    pub fn new(params: NominalParams, dt_secs: f64) -> Result<Self, ModelError> {
        super::require_positive("tau_x_secs", params.tau_x_secs)?;
        super::require_positive("tau_y_secs", params.tau_y_secs)?;
        super::require_positive("dt_secs", dt_secs)?;
        let (a, b) = zoh_matrices(&params, dt_secs);
        Ok(Self {
            params,
            dt_secs,
            a,
            b,
        })
    }

    /// The time constants.
    pub fn params(&self) -> NominalParams {
        self.params
    }

    /// `A_d`.
    pub fn a(&self) -> &StateJacobian {
        &self.a
    }

    /// `B_d`.
    pub fn b(&self) -> &InputJacobian {
        &self.b
    }

    /// One exact step of arbitrary length `dt_secs` (≥ 0), e.g. the fractional part of a
    /// delay. Does not change the model's own step.
    pub fn step_secs(&self, x: &State, u: &Input, dt_secs: f64) -> State {
        let (a, b) = zoh_matrices(&self.params, dt_secs.max(0.0));
        a * x + b * u
    }
}

/// `(A_d, B_d)` for step `dt_secs`.
pub fn zoh_matrices(params: &NominalParams, dt_secs: f64) -> (StateJacobian, InputJacobian) {
    let mut a = StateJacobian::identity();
    let mut b = InputJacobian::zeros();
    for (axis, tau) in [params.tau_x_secs, params.tau_y_secs]
        .into_iter()
        .enumerate()
    {
        let decay = (-dt_secs / tau).exp();
        // τ(1 − a), written with exp_m1 so it stays accurate when dt ≪ τ.
        let pos_from_vel = -tau * (-dt_secs / tau).exp_m1();
        a[(axis, axis + 2)] = pos_from_vel;
        a[(axis + 2, axis + 2)] = decay;
        b[(axis, axis)] = dt_secs - pos_from_vel;
        b[(axis + 2, axis)] = 1.0 - decay;
    }
    (a, b)
}

impl Dynamics for NominalModel {
    fn dt_secs(&self) -> f64 {
        self.dt_secs
    }

    fn step(&self, x: &State, u: &Input) -> State {
        self.a * x + self.b * u
    }

    fn linearize(&self, x: &State, u: &Input) -> Linearization {
        Linearization {
            next: self.step(x, u),
            a: self.a,
            b: self.b,
        }
    }

    fn name(&self) -> String {
        "nominal".to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector4;

    /// The continuous-time linear model integrated with fine RK4: the reference for ZOH.
    fn rk4_linear(params: &NominalParams, x: &State, u: &Input, dt: f64, substeps: usize) -> State {
        let deriv = |s: &State| {
            Vector4::new(
                s[2],
                s[3],
                (u[0] - s[2]) / params.tau_x_secs,
                (u[1] - s[3]) / params.tau_y_secs,
            )
        };
        let h = dt / substeps as f64;
        let mut s = *x;
        for _ in 0..substeps {
            let k1 = deriv(&s);
            let k2 = deriv(&(s + k1 * (h / 2.0)));
            let k3 = deriv(&(s + k2 * (h / 2.0)));
            let k4 = deriv(&(s + k3 * h));
            s += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        s
    }

    #[test]
    fn zoh_matches_fine_rk4_to_1e_9() {
        let params = NominalParams {
            tau_x_secs: 0.27,
            tau_y_secs: 0.41,
        };
        let model = NominalModel::new(params, 0.1).unwrap();
        let cases = [
            (State::new(0.0, 0.0, 0.0, 0.0), Input::new(0.6, -0.6)),
            (State::new(1.3, -0.7, 0.45, -0.2), Input::new(-0.3, 0.5)),
            (State::new(-2.0, 4.0, -1.2, 0.9), Input::new(0.0, 0.0)),
        ];
        for (x, u) in cases {
            let exact = model.step(&x, &u);
            let reference = rk4_linear(&params, &x, &u, 0.1, 2000);
            assert!((exact - reference).amax() < 1e-9, "{exact} vs {reference}");
        }
    }

    #[test]
    fn step_secs_composes_like_the_flow() {
        let model = NominalModel::new(NominalParams::default(), 0.1).unwrap();
        let x = State::new(0.2, 0.1, 0.3, -0.4);
        let u = Input::new(0.5, 0.2);
        let two_halves = model.step_secs(&model.step_secs(&x, &u, 0.05), &u, 0.05);
        assert!((two_halves - model.step(&x, &u)).amax() < 1e-14);
        assert_eq!(model.step_secs(&x, &u, 0.0), x);
    }

    #[test]
    fn jacobians_match_central_differences() {
        let model = NominalModel::new(
            NominalParams {
                tau_x_secs: 0.2,
                tau_y_secs: 0.5,
            },
            0.1,
        )
        .unwrap();
        let x = State::new(0.1, 0.2, 0.3, 0.4);
        let u = Input::new(-0.1, 0.25);
        let lin = model.linearize(&x, &u);
        let h = 1e-6;
        for j in 0..4 {
            let mut e = State::zeros();
            e[j] = h;
            let col = (model.step(&(x + e), &u) - model.step(&(x - e), &u)) / (2.0 * h);
            assert!((col - lin.a.column(j)).amax() < 1e-8);
        }
        for j in 0..2 {
            let mut e = Input::zeros();
            e[j] = h;
            let col = (model.step(&x, &(u + e)) - model.step(&x, &(u - e))) / (2.0 * h);
            assert!((col - lin.b.column(j)).amax() < 1e-8);
        }
    }

    #[test]
    fn steady_state_velocity_equals_command() {
        let model = NominalModel::new(NominalParams::default(), 0.1).unwrap();
        let u = Input::new(0.4, -0.2);
        let mut x = State::zeros();
        for _ in 0..200 {
            x = model.step(&x, &u);
        }
        assert!((x[2] - 0.4).abs() < 1e-12 && (x[3] + 0.2).abs() < 1e-12);
    }

    #[test]
    fn rejects_invalid_parameters() {
        for bad in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            let p = NominalParams {
                tau_x_secs: bad,
                tau_y_secs: 0.3,
            };
            assert!(matches!(
                NominalModel::new(p, 0.1),
                Err(ModelError::InvalidParameter {
                    name: "tau_x_secs",
                    ..
                })
            ));
        }
        assert!(NominalModel::new(NominalParams::default(), f64::NAN).is_err());
    }
}
