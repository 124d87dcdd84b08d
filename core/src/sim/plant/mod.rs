//! The truth UAV: the first-order velocity loop with the named hidden effects, integrated
//! with RK4 sub-steps, measured like a motion-capture system with a Kalman filter.
//!
//! - [`effects`]: the seven named effects, their parameters, the pipeline order and the
//!   CLI spec parser.
//! - [`mocap`]: the measurement (mocap noise + Kalman filter at 100 Hz).
//! - [`record`]: recording a [`crate::flight::Flight`] from the plant under a
//!   command policy, and the excitation generator for identification and GP learning.
//!
//! Integration: [`Plant::advance`] holds the command piecewise constant. The interval is
//! split at every instant where the applied command changes (the delayed command changes
//! exactly at `t_cmd + d`) and at every mocap sample, and each piece is integrated with
//! equal RK4 sub-steps of at most `rk4_max_substep_secs`. Within a piece the right-hand
//! side is smooth (up to `v|v|` at `v = 0`), so RK4 is accurate to ~1e-12 at 2 ms.

pub mod effects;
pub mod mocap;
pub mod record;

use std::collections::VecDeque;

use nalgebra::Vector4;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::model::nominal::NominalParams;
use crate::model::{Input, State};

pub use effects::{
    AxisCoupling, ConstantWind, EffectName, Effects, EffectsError, InputDelay, InputSaturation,
    LinearDrag, QuadraticDrag, TimeConstant, UnknownEffect,
};
pub use mocap::{MocapFilter, MocapSettings};
pub use record::{
    Excitation, ExcitationSettings, excitation_commands, record_excitation_flight, record_flight,
};

/// Times closer than this are the same instant (absorbs rounding in `t + dt` sums).
const TIME_EPS_SECS: f64 = 1e-9;

/// Settings of the truth plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantSettings {
    /// Time constants used when the `time_constant` effect is off (default 0.3 s).
    pub nominal: NominalParams,
    /// The hidden effects (default: none).
    pub effects: Effects,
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
    pub fn with_effects(effects: Effects) -> Self {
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
            effects: Effects::none(),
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

/// The truth UAV. See the module docs for the pipeline and the integration scheme.
#[derive(Debug, Clone)]
pub struct Plant {
    settings: PlantSettings,
    /// True per-axis time constants, s.
    tau_secs: [f64; 2],
    delay_secs: f64,
    state: State,
    time_secs: f64,
    /// Commands `(issue time, u_cmd)` that are still, or will become, the delayed command.
    /// The front is the one in force (once `t ≥ front.0 + d`). Only used with a delay.
    history: VecDeque<(f64, Input)>,
    /// The command given to the last `advance` (what the loop sees without delay).
    last_cmd: Input,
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
        let tau_secs = settings.effects.true_tau_secs(&settings.nominal);
        Ok(Self {
            settings,
            tau_secs,
            delay_secs: settings.effects.delay_secs(),
            state: initial_state,
            time_secs: 0.0,
            history: VecDeque::new(),
            last_cmd: Input::zeros(),
            mocap: mocap::Mocap::new(settings.mocap, &initial_state, 0.0),
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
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
        self.last_cmd = *u_cmd;
        if self.delay_secs > 0.0 {
            self.history.push_back((self.time_secs, *u_cmd));
        }
        let t_end = self.time_secs + dt_secs;
        while self.time_secs < t_end - TIME_EPS_SECS {
            self.prune_history();
            let mut next = t_end;
            if let Some(s) = self.next_switch_secs() {
                next = next.min(s);
            }
            let tick = self.mocap.next_tick_secs();
            if let Some(s) = tick {
                next = next.min(s);
            }
            let u = self.applied_at(self.time_secs);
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
        self.prune_history();
        Ok(())
    }

    /// Drops commands that have been superseded at the current time.
    fn prune_history(&mut self) {
        let now = self.time_secs + TIME_EPS_SECS;
        while self.history.len() >= 2 && self.history[1].0 + self.delay_secs <= now {
            self.history.pop_front();
        }
    }

    /// The next instant after now at which the delayed command changes.
    fn next_switch_secs(&self) -> Option<f64> {
        let now = self.time_secs + TIME_EPS_SECS;
        self.history
            .iter()
            .map(|(t, _)| t + self.delay_secs)
            .find(|s| *s > now)
    }

    /// `u_cmd(t − d)` (zero before the first command), rotated by θ and saturated.
    fn applied_at(&self, t_secs: f64) -> Input {
        let delayed = if self.delay_secs > 0.0 {
            self.history
                .iter()
                .rev()
                .find(|(t, _)| t + self.delay_secs <= t_secs + TIME_EPS_SECS)
                .map_or(Input::zeros(), |(_, u)| *u)
        } else {
            self.last_cmd
        };
        self.settings.effects.shape_command(&delayed)
    }

    /// `x'` under the applied command `u` (already delayed, rotated and saturated).
    fn derivative(&self, x: &State, u: &Input) -> State {
        let acc =
            self.settings
                .effects
                .velocity_derivative(&self.tau_secs, &Input::new(x[2], x[3]), u);
        Vector4::new(x[2], x[3], acc[0], acc[1])
    }

    /// RK4 over `len_secs` with `u` held, in equal sub-steps ≤ `rk4_max_substep_secs`.
    fn integrate(&mut self, len_secs: f64, u: &Input) {
        if len_secs <= 0.0 {
            return;
        }
        let n = (len_secs / self.settings.rk4_max_substep_secs)
            .ceil()
            .max(1.0);
        let h = len_secs / n;
        let mut x = self.state;
        for _ in 0..n as u64 {
            let k1 = self.derivative(&x, u);
            let k2 = self.derivative(&(x + k1 * (h / 2.0)), u);
            let k3 = self.derivative(&(x + k2 * (h / 2.0)), u);
            let k4 = self.derivative(&(x + k3 * h), u);
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        self.state = x;
    }
}
