//! What the UAV's state estimate looks like: a motion-capture system measuring position
//! at `rate_hz` (100 Hz) with white noise `σ_pos`, fused by a per-axis Kalman filter
//! into position and velocity.
//!
//! Two filters (plus [`MocapFilter::Exact`] for tests):
//!
//! - [`MocapFilter::ImuAided`] (default), what a real quadrotor runs (the Crazyflie's
//!   estimator fuses mocap with its IMU): the prediction is driven by the IMU's
//!   integrated acceleration between mocap samples (simulated as the true velocity and
//!   position increments plus white acceleration noise of spectral density
//!   `accel_noise_density`), and mocap corrects the drift. Because the prediction uses the
//!   measured acceleration, the velocity estimate has **no lag and no bias** from the
//!   filter itself, whatever the manoeuvre: a system-identification tool downstream sees
//!   no spurious input delay.
//! - [`MocapFilter::ConstantVelocity`]: mocap only, a constant-velocity model with white
//!   acceleration process noise of spectral density `accel_noise_density`. Its velocity
//!   estimate lags during accelerations (an alpha-beta filter's ramp lag); a larger
//!   density means less lag and more noise.
//!
//! Measured with `cargo test -p cloudpilot-core --test plant_effects mocap -- --nocapture`
//! (σ_pos = 1 mm, 100 Hz, 60 s closed-loop excitation flight; the test asserts the bounds
//! in parentheses):
//!
//! | filter                         | vel. error std | vel. bias | lag (LS fit)  | pos. rms |
//! |--------------------------------|----------------|-----------|---------------|----------|
//! | ImuAided, q = 3e-4 (default)   | ≈ 5.6 mm/s (bound < 10)  | ≈ 0.4 mm/s (bound < 2) | ≈ −0.4 ms (bound < 2) | ≈ 0.4 mm (bound < 1) |
//! | ConstantVelocity, q = 0.3      | ≈ 38 mm/s (bound < 60)   | ≈ 0.1 mm/s (bound < 3) | ≈ 15 ms (bound 5, 30) | ≈ 0.75 mm |
//!
//! The lag is the least-squares `L` in `v̂ − v ≈ −L·v'`; a velocity delayed by `L`
//! gives exactly that. A system-identification tool fed the ConstantVelocity estimate
//! would see ≈ 15 ms of extra input delay; fed the default estimate, none.

use nalgebra::{Matrix2, Vector2};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::model::State;

/// Which estimator produces the measured state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MocapFilter {
    /// No noise: the measured state is the true state at the current time.
    Exact,
    /// Mocap position only, constant-velocity Kalman filter (velocity lags accelerations).
    ConstantVelocity,
    /// Mocap position + IMU acceleration, Kalman filter (unbiased, lag-free velocity).
    ImuAided,
}

/// Settings of the simulated motion-capture measurement and its Kalman filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MocapSettings {
    /// Mocap sample rate, Hz (typical 100; > 0). The filter updates at this rate.
    pub rate_hz: f64,
    /// Standard deviation of the white position noise per axis, m (typical 0.001; > 0
    /// unless the filter is `Exact`).
    pub pos_noise_std_m: f64,
    /// Spectral density of the white acceleration noise, (m/s²)²·s = m²/s³ (> 0). For
    /// `ImuAided` it is the IMU's noise including vibration (typical 3e-4, i.e.
    /// 0.017 m/s²/√Hz) and also the filter's process noise; for `ConstantVelocity` it is
    /// the process noise that stands in for the unknown acceleration (typical 0.3; larger
    /// means less lag and more noise).
    pub accel_noise_density: f64,
    /// The estimator.
    pub filter: MocapFilter,
}

impl Default for MocapSettings {
    /// 100 Hz, σ_pos = 1 mm, IMU-aided Kalman filter.
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            pos_noise_std_m: 0.001,
            accel_noise_density: 3e-4,
            filter: MocapFilter::ImuAided,
        }
    }
}

impl MocapSettings {
    /// No noise, no filter: the measured state is the true state (for tests).
    pub fn exact() -> Self {
        Self {
            filter: MocapFilter::Exact,
            ..Self::default()
        }
    }

    /// Mocap-only constant-velocity filter with process noise 0.3 (m/s²)²·s (velocity
    /// error std ≈ 0.04 m/s, lag ≈ 15 ms: the best trade-off is poor without an IMU).
    pub fn constant_velocity() -> Self {
        Self {
            accel_noise_density: 0.3,
            filter: MocapFilter::ConstantVelocity,
            ..Self::default()
        }
    }
}

/// `∫₀^dt [s, 1]ᵀ[s, 1] ds`: covariance of `[Δp, Δv]` under unit-density white
/// acceleration over `dt`.
fn white_accel_cov(dt: f64) -> Matrix2<f64> {
    Matrix2::new(dt.powi(3) / 3.0, dt.powi(2) / 2.0, dt.powi(2) / 2.0, dt)
}

/// One axis's Kalman filter on `[p, v]`.
#[derive(Debug, Clone)]
struct AxisFilter {
    mean: Vector2<f64>,
    cov: Matrix2<f64>,
}

impl AxisFilter {
    fn predict(&mut self, dt: f64, increment: Vector2<f64>, q: &Matrix2<f64>) {
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        self.mean = f * self.mean + increment;
        self.cov = f * self.cov * f.transpose() + q;
    }

    fn update(&mut self, z: f64, r: f64) {
        let s = self.cov[(0, 0)] + r;
        let gain = self.cov.column(0) / s;
        self.mean += gain * (z - self.mean[0]);
        // Joseph form keeps the covariance symmetric positive definite.
        let i_kh = Matrix2::identity() - Matrix2::new(gain[0], 0.0, gain[1], 0.0);
        self.cov = i_kh * self.cov * i_kh.transpose() + gain * gain.transpose() * r;
    }
}

/// The running mocap + filter. Owned by the plant, which calls [`Mocap::tick`] exactly at
/// each sample time with the true state.
#[derive(Debug, Clone)]
pub(crate) struct Mocap {
    settings: MocapSettings,
    axes: [AxisFilter; 2],
    /// Index of the next sample; its time is `next_index / rate_hz`.
    next_index: u64,
    last_tick_secs: f64,
    last_true: State,
    /// Cholesky factor of the increment noise covariance for one period.
    noise_chol: Matrix2<f64>,
    q: Matrix2<f64>,
}

impl Mocap {
    pub(crate) fn new(settings: MocapSettings, initial: &State, t_secs: f64) -> Self {
        let period = 1.0 / settings.rate_hz;
        let q = white_accel_cov(period) * settings.accel_noise_density;
        let noise_chol = q.cholesky().map(|c| c.l()).unwrap_or_else(Matrix2::zeros);
        // Start converged-ish at the truth: position known to σ_pos, velocity to 1 cm/s.
        let cov0 = Matrix2::new(settings.pos_noise_std_m.powi(2), 0.0, 0.0, 1e-4);
        let axes = [0, 1].map(|a| AxisFilter {
            mean: Vector2::new(initial[a], initial[a + 2]),
            cov: cov0,
        });
        Self {
            settings,
            axes,
            next_index: (t_secs * settings.rate_hz).floor() as u64 + 1,
            last_tick_secs: t_secs,
            last_true: *initial,
            noise_chol,
            q,
        }
    }

    /// The time of the next mocap sample, or `None` when the filter is `Exact`.
    pub(crate) fn next_tick_secs(&self) -> Option<f64> {
        match self.settings.filter {
            MocapFilter::Exact => None,
            _ => Some(self.next_index as f64 / self.settings.rate_hz),
        }
    }

    /// One mocap sample at `t_secs` (= `next_tick_secs()`) of `true_state`.
    pub(crate) fn tick(&mut self, t_secs: f64, true_state: &State, rng: &mut ChaCha8Rng) {
        let dt = t_secs - self.last_tick_secs;
        for a in 0..2 {
            let increment = match self.settings.filter {
                MocapFilter::ImuAided => {
                    // IMU pre-integration: the true increments due to acceleration plus
                    // white-acceleration noise with exactly the filter's covariance.
                    let p0 = self.last_true[a];
                    let v0 = self.last_true[a + 2];
                    let true_inc =
                        Vector2::new(true_state[a] - p0 - v0 * dt, true_state[a + 2] - v0);
                    let w = Vector2::new(
                        StandardNormal.sample(&mut *rng),
                        StandardNormal.sample(&mut *rng),
                    );
                    true_inc + self.noise_chol * w
                }
                _ => Vector2::zeros(),
            };
            let q = if (dt * self.settings.rate_hz - 1.0).abs() < 1e-6 {
                self.q
            } else {
                white_accel_cov(dt) * self.settings.accel_noise_density
            };
            self.axes[a].predict(dt, increment, &q);
            let n: f64 = StandardNormal.sample(&mut *rng);
            let z = true_state[a] + self.settings.pos_noise_std_m * n;
            self.axes[a].update(z, self.settings.pos_noise_std_m.powi(2));
        }
        self.last_tick_secs = t_secs;
        self.last_true = *true_state;
        self.next_index += 1;
    }

    /// The estimate at `t_secs` (≥ the last sample): the last filtered estimate moved
    /// forward at constant velocity; the true state when the filter is `Exact`.
    pub(crate) fn estimate(&self, t_secs: f64, true_state: &State) -> State {
        if self.settings.filter == MocapFilter::Exact {
            return *true_state;
        }
        let ahead = (t_secs - self.last_tick_secs).max(0.0);
        let [x, y] = &self.axes;
        State::new(
            x.mean[0] + x.mean[1] * ahead,
            y.mean[0] + y.mean[1] * ahead,
            x.mean[1],
            y.mean[1],
        )
    }

    /// The filter's velocity standard deviations `[σ_vx, σ_vy]`, m/s (0 when `Exact`).
    pub(crate) fn velocity_std(&self) -> [f64; 2] {
        if self.settings.filter == MocapFilter::Exact {
            return [0.0; 2];
        }
        self.axes.clone().map(|a| a.cov[(1, 1)].sqrt())
    }
}
