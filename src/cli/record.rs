//! `cloudpilot record`: fly the truth plant with hidden effects through an excitation
//! sequence (or a trajectory-free hover) and write the measured flight as flight CSV.

use std::path::PathBuf;

use anyhow::Context;

use crate::model::nominal::NominalParams;
use crate::physics::EffectSet;
use crate::sim::plant::{PlantSettings, record_excitation_flight};

/// Arguments of `cloudpilot record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Where to write the flight CSV (`t,x,y,vx,vy,ux,uy`).
    #[arg(long)]
    pub out: PathBuf,
    /// Hidden effects of the truth plant, e.g. `quadratic_drag=0.8,constant_wind=0.05:-0.03`;
    /// a bare name takes its realistic magnitude; `none` for a clean plant.
    #[arg(long, default_value = "none")]
    pub effects: EffectSet,
    /// Flight duration, seconds.
    #[arg(long, default_value_t = 120.0)]
    pub duration: f64,
    /// Sample rate of the recording, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Rate at which the excitation command changes, Hz; it is held in between, as the
    /// UAV holds each input of an MPC horizon (10 Hz, the MPC rate). Models with a
    /// 0.1 s zero-order hold cannot explain commands that change faster than that.
    #[arg(long, default_value_t = 10.0)]
    pub control_rate: f64,
    /// Seed of the excitation sequence and the measurement noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Time constant of the x velocity loop when `time_constant` is not hidden, s.
    #[arg(long, default_value_t = NominalParams::default().tau_x_secs)]
    pub tau_x: f64,
    /// Time constant of the y velocity loop when `time_constant` is not hidden, s.
    #[arg(long, default_value_t = NominalParams::default().tau_y_secs)]
    pub tau_y: f64,
}

/// Records the flight and writes it; prints one summary line.
pub fn run(args: &RecordArgs) -> anyhow::Result<()> {
    let settings = PlantSettings {
        nominal: NominalParams {
            tau_x_secs: args.tau_x,
            tau_y_secs: args.tau_y,
        },
        ..PlantSettings::with_effects(args.effects)
    };
    anyhow::ensure!(
        args.control_rate.is_finite() && args.control_rate > 0.0 && args.control_rate <= args.rate,
        "--control-rate must be > 0 and at most --rate"
    );
    let flight = record_excitation_flight(
        &settings,
        args.duration,
        args.rate,
        args.control_rate,
        0.6,
        args.seed,
    )
    .context("recording the flight")?;
    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    flight
        .write_csv(std::io::BufWriter::new(file))
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "recorded {} samples ({:.1} s at {} Hz, effects: {}) to {}",
        flight.samples.len(),
        args.duration,
        args.rate,
        args.effects,
        args.out.display()
    );
    Ok(())
}
