//! Recording flights from the plant, and the excitation used to record them for system
//! identification and GP learning.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::truth::{Plant, PlantError, PlantSettings};
use crate::flight::{Flight, FlightSample};
use crate::model::{Input, State};

/// Flies a fresh [`Plant`] from `initial_state` for `duration_secs` and records it at
/// `sample_rate_hz`.
///
/// At each sample `t_k = k / sample_rate_hz`, `k = 0 .. round(duration · rate)`, the
/// policy gets `(t_k, measured state)` and returns the velocity command, which is held
/// until `t_{k+1}`. The sample stores `t_k`, the **measured** state at `t_k` and that
/// command (the command as sent, before the plant's hidden effects). `seed` drives the
/// measurement noise; the same arguments give an identical flight.
pub fn record_flight(
    settings: &PlantSettings,
    initial_state: &State,
    commands: &mut dyn FnMut(f64, &State) -> Input,
    duration_secs: f64,
    sample_rate_hz: f64,
    seed: u64,
) -> Result<Flight, PlantError> {
    let plant = Plant::new(*settings, *initial_state, seed)?;
    record_plant_flight(plant, commands, duration_secs, sample_rate_hz)
}

/// As [`record_flight`], flying a plant the caller built (with effects outside the
/// library, [`Plant::with_external_effect`]).
pub fn record_plant_flight(
    mut plant: Plant,
    commands: &mut dyn FnMut(f64, &State) -> Input,
    duration_secs: f64,
    sample_rate_hz: f64,
) -> Result<Flight, PlantError> {
    for (name, value) in [
        ("duration_secs", duration_secs),
        ("sample_rate_hz", sample_rate_hz),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(PlantError::InvalidRecording { name, value });
        }
    }
    let n = (duration_secs * sample_rate_hz).round() as u64;
    let period = 1.0 / sample_rate_hz;
    let mut samples = Vec::with_capacity(n as usize);
    for k in 0..n {
        let t_secs = k as f64 / sample_rate_hz;
        let measured = plant.measure();
        let input = commands(t_secs, &measured);
        samples.push(FlightSample {
            t_secs,
            state: measured,
            input,
        });
        plant.advance(period, &input)?;
    }
    Ok(Flight { samples })
}

/// Flies the default closed-loop excitation ([`excitation_commands`], command limit
/// `u_max_mps`) from rest at the origin, recorded at `sample_rate_hz`, with each
/// command held for `round(sample_rate_hz / control_rate_hz)` samples — at a 10 Hz
/// control rate that is the MPC's (and the models') 0.1 s zero-order hold, which is
/// what GP learning and identification need. `seed` drives the excitation and the
/// measurement noise.
pub fn record_excitation_flight(
    settings: &PlantSettings,
    duration_secs: f64,
    sample_rate_hz: f64,
    control_rate_hz: f64,
    u_max_mps: f64,
    seed: u64,
) -> Result<Flight, PlantError> {
    if !(control_rate_hz.is_finite() && control_rate_hz > 0.0 && control_rate_hz <= sample_rate_hz)
    {
        return Err(PlantError::InvalidRecording {
            name: "control_rate_hz (must be > 0 and at most the sample rate)",
            value: control_rate_hz,
        });
    }
    let excitation = excitation_commands(seed, duration_secs, u_max_mps);
    let samples_per_command = (sample_rate_hz / control_rate_hz).round().max(1.0) as u64;
    let mut sample = 0_u64;
    let mut held = Input::zeros();
    let mut policy = |t: f64, measured: &State| {
        if sample.is_multiple_of(samples_per_command) {
            held = excitation.command(t, measured);
        }
        sample += 1;
        held
    };
    record_flight(
        settings,
        &State::zeros(),
        &mut policy,
        duration_secs,
        sample_rate_hz,
        seed,
    )
}

/// Settings of the excitation generator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExcitationSettings {
    /// Command limit per axis, m/s (the MPC's bound, 0.6). Every command is within ±this.
    pub u_max_mps: f64,
    /// Shortest segment, s (0.5).
    pub hold_min_secs: f64,
    /// Longest segment, s (2.0).
    pub hold_max_secs: f64,
    /// Probability that a segment is smooth (sinusoids) rather than a held step (0.35).
    pub smooth_probability: f64,
    /// Gain of the position controller that keeps the UAV near the origin, 1/s:
    /// `u = clip(v_ref − k·p_measured)`. `None` is open loop (`u = v_ref`), which
    /// random-walks away. Default `Some(0.25)`: stays within ~3 m.
    pub position_gain_per_sec: Option<f64>,
}

impl Default for ExcitationSettings {
    fn default() -> Self {
        Self {
            u_max_mps: 0.6,
            hold_min_secs: 0.5,
            hold_max_secs: 2.0,
            smooth_probability: 0.35,
            position_gain_per_sec: Some(0.25),
        }
    }
}

/// What the velocity reference does during one segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
enum Shape {
    /// Held constant.
    Step(Input),
    /// `amplitude ∘ sin(2π f (t − start) + phase)` per axis, plus `offset`.
    Smooth {
        offset: Input,
        amplitude: Input,
        freq_hz: Input,
        phase_rad: Input,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Segment {
    start_secs: f64,
    shape: Shape,
}

/// A random velocity reference of held steps (0.5–2 s) and smooth sinusoidal segments,
/// exciting both axes independently over the whole speed range `±u_max`, with an
/// optional position loop that keeps the UAV near the origin. Deterministic in its seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Excitation {
    settings: ExcitationSettings,
    segments: Vec<Segment>,
}

impl Excitation {
    /// Draws the segments covering `[0, duration_secs]` from `seed`. After the last
    /// segment the reference keeps the last segment's shape. A non-finite or negative
    /// duration is treated as 0 (one segment).
    pub fn new(settings: ExcitationSettings, seed: u64, duration_secs: f64) -> Self {
        let duration_secs = if duration_secs.is_finite() {
            duration_secs
        } else {
            0.0
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let u_max = settings.u_max_mps.abs();
        let hold_min = settings.hold_min_secs.max(1e-3);
        let hold_max = settings.hold_max_secs.max(hold_min);
        let mut segments = Vec::new();
        let mut t = 0.0;
        // Always cover at least one segment, even for a zero duration.
        while segments.is_empty() || t < duration_secs {
            let shape = if rng.random_bool(settings.smooth_probability.clamp(0.0, 1.0)) {
                let mut amplitude = Input::zeros();
                let mut offset = Input::zeros();
                let mut freq_hz = Input::zeros();
                let mut phase_rad = Input::zeros();
                for a in 0..2 {
                    amplitude[a] = rng.random_range(0.1..=0.6) * u_max;
                    offset[a] = rng.random_range(-1.0..=1.0) * (u_max - amplitude[a]);
                    freq_hz[a] = rng.random_range(0.2..=1.5);
                    phase_rad[a] = rng.random_range(0.0..std::f64::consts::TAU);
                }
                Shape::Smooth {
                    offset,
                    amplitude,
                    freq_hz,
                    phase_rad,
                }
            } else {
                Shape::Step(Input::new(
                    rng.random_range(-u_max..=u_max),
                    rng.random_range(-u_max..=u_max),
                ))
            };
            segments.push(Segment {
                start_secs: t,
                shape,
            });
            t += if hold_max > hold_min {
                rng.random_range(hold_min..=hold_max)
            } else {
                hold_min
            };
        }
        Self { settings, segments }
    }

    /// The velocity reference at `t_secs` (within ±u_max).
    pub fn reference(&self, t_secs: f64) -> Input {
        let i = self
            .segments
            .partition_point(|s| s.start_secs <= t_secs)
            .saturating_sub(1);
        let seg = &self.segments[i];
        match seg.shape {
            Shape::Step(u) => u,
            Shape::Smooth {
                offset,
                amplitude,
                freq_hz,
                phase_rad,
            } => {
                let tau = t_secs - seg.start_secs;
                Input::from_fn(|a, _| {
                    offset[a]
                        + amplitude[a]
                            * (std::f64::consts::TAU * freq_hz[a] * tau + phase_rad[a]).sin()
                })
            }
        }
    }

    /// The command at `t_secs` given the measured state: the reference, minus the
    /// position loop if on, clipped to ±u_max per axis.
    pub fn command(&self, t_secs: f64, measured: &State) -> Input {
        let u_max = self.settings.u_max_mps.abs();
        let mut u = self.reference(t_secs);
        if let Some(k) = self.settings.position_gain_per_sec {
            u -= Input::new(measured[0], measured[1]) * k;
        }
        u.map(|v| v.clamp(-u_max, u_max))
    }
}

/// The default closed-loop excitation with command limit `u_max_mps`.
pub fn excitation_commands(seed: u64, duration_secs: f64, u_max_mps: f64) -> Excitation {
    Excitation::new(
        ExcitationSettings {
            u_max_mps,
            ..ExcitationSettings::default()
        },
        seed,
        duration_secs,
    )
}
