//! The truth plant itself: its settings, its errors, and the integration of the
//! library effects and the external effects under the held command, measured by the
//! mocap (see the parent module for the integration scheme).

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::external::ExternalEffect;
use super::mocap::{self, MocapFilter, MocapSettings};
use crate::model::nominal::NominalParams;
use crate::model::{Input, State};
use crate::physics::pipeline::TIME_EPS_SECS;
use crate::physics::{ContinuousDynamics, DelayLine, EffectSet, EffectsError, InputShaping, rk4};

/// Settings of the truth plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantSettings {
    /// Time constants used when the `time_constant` effect is off (default 0.3 s).
    pub nominal: NominalParams,
    /// The hidden effects (default: none).
    pub effects: EffectSet,
    /// The measurement (default: 100 Hz mocap, σ = 1 mm, IMU-aided Kalman filter).
    pub mocap: MocapSettings,
    /// Largest RK4 sub-step, s (in (0, 0.002]; default 0.002).
    #[serde(default = "default_substep")]
    pub rk4_max_substep_secs: f64,
}

fn default_substep() -> f64 {
    0.002
}

impl PlantSettings {
    /// Default settings with `effects`.
    pub fn with_effects(effects: EffectSet) -> Self {
        Self {
            effects,
            ..Self::default()
        }
    }

    /// Checks every field; [`Plant::new`] calls it.
    pub fn validate(&self) -> Result<(), PlantError> {
        let positive = |name: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(PlantError::InvalidSetting {
                    name,
                    value,
                    reason: "must be finite and > 0",
                })
            }
        };
        positive("nominal.tau_x_secs", self.nominal.tau_x_secs)?;
        positive("nominal.tau_y_secs", self.nominal.tau_y_secs)?;
        self.effects.validate()?;
        positive("mocap.rate_hz", self.mocap.rate_hz)?;
        if self.mocap.filter != MocapFilter::Exact {
            positive("mocap.pos_noise_std_m", self.mocap.pos_noise_std_m)?;
            positive("mocap.accel_noise_density", self.mocap.accel_noise_density)?;
        }
        positive("rk4_max_substep_secs", self.rk4_max_substep_secs)?;
        if self.rk4_max_substep_secs > 0.002 {
            return Err(PlantError::InvalidSetting {
                name: "rk4_max_substep_secs",
                value: self.rk4_max_substep_secs,
                reason: "must be <= 0.002",
            });
        }
        Ok(())
    }
}

impl Default for PlantSettings {
    /// Nominal 0.3 s, no effects, default mocap, 2 ms sub-steps.
    fn default() -> Self {
        Self {
            nominal: NominalParams::default(),
            effects: EffectSet::none(),
            mocap: MocapSettings::default(),
            rk4_max_substep_secs: default_substep(),
        }
    }
}

/// Bad plant settings, initial state or call arguments.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A settings field is NaN, infinite or out of range.
    #[error("invalid plant setting `{name}` = {value}: {reason}")]
    InvalidSetting {
        /// The field, as in the settings struct.
        name: &'static str,
        /// The value.
        value: f64,
        /// Why.
        reason: &'static str,
    },
    /// A bad effect parameter.
    #[error(transparent)]
    Effects(#[from] EffectsError),
    /// The initial state has a NaN or infinite component.
    #[error("initial state must be finite, got {0:?}")]
    NonFiniteState([f64; 4]),
    /// `advance` was called with a negative or non-finite step.
    #[error("step must be finite and >= 0, got {0} s")]
    InvalidStep(f64),
    /// `advance` was called with a NaN or infinite command.
    #[error("command must be finite, got {0:?}")]
    NonFiniteCommand([f64; 2]),
    /// A recording was asked for with a bad duration or sample rate.
    #[error("invalid recording argument `{name}` = {value}: must be finite and > 0")]
    InvalidRecording {
        /// The argument.
        name: &'static str,
        /// The value.
        value: f64,
    },
}

/// The truth UAV. See the module docs for the integration scheme.
#[derive(Debug, Clone)]
pub struct Plant {
    settings: PlantSettings,
    dynamics: ContinuousDynamics,
    shaping: InputShaping,
    delay: DelayLine,
    external: Vec<Arc<dyn ExternalEffect>>,
    /// The applied command the last segment was integrated with (a feedforward moves
    /// the velocity where it switches).
    applied: Input,
    state: State,
    time_secs: f64,
    mocap: mocap::Mocap,
    rng: ChaCha8Rng,
}

impl Plant {
    /// A plant at `initial_state` at time 0. `seed` drives the measurement noise only.
    ///
    /// Before the first command arrives through the delay line the velocity loop sees a
    /// zero command (hover).
    pub fn new(
        settings: PlantSettings,
        initial_state: State,
        seed: u64,
    ) -> Result<Self, PlantError> {
        settings.validate()?;
        if !initial_state.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFiniteState(initial_state.into()));
        }
        Ok(Self {
            settings,
            dynamics: ContinuousDynamics::new(&settings.nominal, &settings.effects),
            shaping: InputShaping::new(&settings.effects),
            delay: DelayLine::new(settings.effects.delay_secs()),
            external: Vec::new(),
            applied: Input::zeros(),
            state: initial_state,
            time_secs: 0.0,
            mocap: mocap::Mocap::new(settings.mocap, &initial_state, 0.0),
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// The plant with `effect` added to the library's effects (see [`ExternalEffect`]).
    pub fn with_external_effect(mut self, effect: Arc<dyn ExternalEffect>) -> Self {
        self.external.push(effect);
        self
    }

    /// The settings the plant was built with.
    pub fn settings(&self) -> &PlantSettings {
        &self.settings
    }

    /// The true state `[x, y, vx, vy]` now.
    pub fn true_state(&self) -> State {
        self.state
    }

    /// Plant time, s since `new`.
    pub fn time_secs(&self) -> f64 {
        self.time_secs
    }

    /// The measured state now: the Kalman filter's estimate (see [`mocap`]), or the true
    /// state with [`MocapSettings::exact`].
    pub fn measure(&self) -> State {
        self.mocap.estimate(self.time_secs, &self.state)
    }

    /// The filter's current velocity standard deviations `[σ_vx, σ_vy]`, m/s.
    pub fn velocity_std_mps(&self) -> [f64; 2] {
        self.mocap.velocity_std()
    }

    /// The command the velocity loop receives now, after delay, rotation and saturation.
    pub fn applied_command(&self) -> Input {
        self.applied_at(self.time_secs)
    }

    /// Advances by `dt_secs` holding `u_cmd` constant over `[t, t + dt)`.
    pub fn advance(&mut self, dt_secs: f64, u_cmd: &Input) -> Result<(), PlantError> {
        if !(dt_secs.is_finite() && dt_secs >= 0.0) {
            return Err(PlantError::InvalidStep(dt_secs));
        }
        if !u_cmd.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFiniteCommand((*u_cmd).into()));
        }
        self.delay.issue(self.time_secs, u_cmd);
        let t_end = self.time_secs + dt_secs;
        while self.time_secs < t_end - TIME_EPS_SECS {
            self.delay.prune(self.time_secs);
            let mut next = t_end;
            if let Some(s) = self.delay.next_switch_secs(self.time_secs) {
                next = next.min(s);
            }
            let tick = self.mocap.next_tick_secs();
            if let Some(s) = tick {
                next = next.min(s);
            }
            let u = self.applied_at(self.time_secs);
            if self.dynamics.has_feedforward() && u != self.applied {
                self.state = self
                    .dynamics
                    .feedforward_jump(&self.state, &self.applied, &u);
            }
            self.applied = u;
            self.integrate(next - self.time_secs, &u);
            self.time_secs = next;
            if let Some(s) = tick
                && (s - self.time_secs).abs() <= TIME_EPS_SECS
            {
                self.mocap.tick(s, &self.state, &mut self.rng);
            }
        }
        // Snap, so that the caller's t + dt is the plant time; a mocap sample that falls
        // within the snap tolerance of t_end is taken now.
        self.time_secs = t_end;
        if let Some(s) = self.mocap.next_tick_secs()
            && (s - self.time_secs).abs() <= TIME_EPS_SECS
        {
            self.mocap.tick(s, &self.state, &mut self.rng);
        }
        self.delay.prune(self.time_secs);
        Ok(())
    }

    /// `u_cmd(t − d)` (zero before the first command), rotated by θ and saturated.
    fn applied_at(&self, t_secs: f64) -> Input {
        self.shaping.apply(&self.delay.output_at(t_secs))
    }

    /// RK4 over `len_secs` from now with the applied command `u` held, in equal sub-steps
    /// ≤ `rk4_max_substep_secs`: the library's right-hand side plus the external effects.
    fn integrate(&mut self, len_secs: f64, u: &Input) {
        let (dynamics, external) = (&self.dynamics, &self.external);
        let field = |t: f64, x: &State| {
            let mut dx = dynamics.derivative(x, u);
            for e in external {
                let a = e.acceleration_mps2(t, x);
                dx[2] += a[0];
                dx[3] += a[1];
            }
            dx
        };
        self.state = rk4::integrate(
            &field,
            self.time_secs,
            &self.state,
            len_secs,
            self.settings.rk4_max_substep_secs,
        );
    }
}
