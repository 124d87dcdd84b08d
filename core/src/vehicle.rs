//! What every layer says about the UAV: its horizontal state and input, their
//! Jacobians, and the nominal time constants of its velocity loop.
//!
//! These sit below both [`crate::model`] (which re-exports them, so `model::State` and
//! `model::nominal::NominalParams` are these types) and [`crate::physics`], so the
//! effect library and the model versions built from it do not import each other's
//! module for them.

use nalgebra::{Matrix4, Matrix4x2, Vector2, Vector4};
use serde::{Deserialize, Serialize};

/// `[x, y, vx, vy]` in m and m/s.
pub type State = Vector4<f64>;
/// `[ux, uy]`, desired velocity in m/s.
pub type Input = Vector2<f64>;
/// `∂f/∂x`.
pub type StateJacobian = Matrix4<f64>;
/// `∂f/∂u`.
pub type InputJacobian = Matrix4x2<f64>;

/// Time constants of the velocity loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NominalParams {
    /// Time constant of the x velocity loop, seconds (typical 0.2–0.5 for a micro quad).
    pub tau_x_secs: f64,
    /// Time constant of the y velocity loop, seconds.
    pub tau_y_secs: f64,
}

impl Default for NominalParams {
    /// 0.3 s on both axes: a Crazyflie-class velocity loop.
    fn default() -> Self {
        Self {
            tau_x_secs: 0.3,
            tau_y_secs: 0.3,
        }
    }
}
