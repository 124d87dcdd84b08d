//! Synthetic measured flights for the discrepancy tests: a truth model with hidden
//! effects driven by a random excitation, observed with measurement noise. The workflow
//! only ever sees the resulting `MeasuredFlight`.
#![allow(dead_code)]

use cloudpilot_core::discrepancy::MeasuredFlight;
use cloudpilot_core::model::effects::{Effect, EffectsModel};
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::model::{Input, State};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Sample step of the synthetic flights, s (100 Hz like the mocap).
pub const DT_SECS: f64 = 0.01;

/// Piecewise-constant random commands in ±0.6 m/s per axis, each held 0.2–1.5 s.
pub fn excitation(rng: &mut ChaCha8Rng, n: usize) -> Vec<Input> {
    let mut out = Vec::with_capacity(n);
    let mut hold = [0usize; 2];
    let mut u = Input::zeros();
    while out.len() < n {
        for axis in 0..2 {
            if hold[axis] == 0 {
                u[axis] = rng.random_range(-0.6..0.6);
                hold[axis] = (rng.random_range(0.2..1.5) / DT_SECS) as usize;
            }
            hold[axis] -= 1;
        }
        out.push(u);
    }
    out
}

/// A flight of `duration_secs` of the truth (nominal 0.3 s + `effects`) seen through
/// white noise of `sigma_pos_m` / `sigma_vel_mps`.
pub fn synthetic_flight(
    effects: &[Effect],
    seed: u64,
    duration_secs: f64,
    sigma_pos_m: f64,
    sigma_vel_mps: f64,
) -> MeasuredFlight {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = (duration_secs / DT_SECS) as usize;
    let inputs = excitation(&mut rng, n);
    let truth = EffectsModel::new(NominalParams::default(), effects.to_vec(), DT_SECS)
        .expect("test effects are valid");
    let mut states = vec![State::zeros()];
    states.extend(truth.simulate_logged(&State::zeros(), &inputs, 0, n - 1));
    let np = Normal::new(0.0, sigma_pos_m).expect("sigma >= 0");
    let nv = Normal::new(0.0, sigma_vel_mps).expect("sigma >= 0");
    for s in &mut states {
        s[0] += np.sample(&mut rng);
        s[1] += np.sample(&mut rng);
        s[2] += nv.sample(&mut rng);
        s[3] += nv.sample(&mut rng);
    }
    MeasuredFlight::new(DT_SECS, states, inputs).expect("synthetic flight is valid")
}

/// The realistic single-effect cases: (effect, a second magnitude).
pub fn single_effects() -> Vec<[Effect; 2]> {
    vec![
        [
            Effect::TimeConstant {
                tau_x_secs: 0.42,
                tau_y_secs: 0.38,
            },
            Effect::TimeConstant {
                tau_x_secs: 0.22,
                tau_y_secs: 0.24,
            },
        ],
        [
            Effect::LinearDrag { coeff_per_sec: 0.4 },
            Effect::LinearDrag { coeff_per_sec: 0.8 },
        ],
        [
            Effect::QuadraticDrag { coeff_per_m: 0.8 },
            Effect::QuadraticDrag { coeff_per_m: 1.5 },
        ],
        [
            Effect::ConstantWind {
                accel_x_mps2: 0.15,
                accel_y_mps2: -0.1,
            },
            Effect::ConstantWind {
                accel_x_mps2: -0.3,
                accel_y_mps2: 0.25,
            },
        ],
        [
            Effect::InputDelay { delay_secs: 0.08 },
            Effect::InputDelay { delay_secs: 0.15 },
        ],
        [
            Effect::InputSaturation { limit_mps: 0.45 },
            Effect::InputSaturation { limit_mps: 0.35 },
        ],
        [
            Effect::AxisCoupling { angle_rad: 0.15 },
            Effect::AxisCoupling { angle_rad: -0.3 },
        ],
    ]
}

/// Largest relative parameter error of `fitted` against `truth` (same effect kind).
pub fn param_error(truth: &Effect, fitted: &Effect) -> f64 {
    let t = truth.params();
    let f = fitted.params();
    let scale = t.iter().map(|v| v.abs()).fold(0.0, f64::max);
    t.iter()
        .zip(&f)
        .map(|(a, b)| (a - b).abs() / scale)
        .fold(0.0, f64::max)
}
