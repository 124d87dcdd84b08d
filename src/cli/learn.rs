//! `cloudpilot learn`: fit the residual GP on the first 70 % of a logged flight and
//! report, on the last 30 %, how much better nominal + GP predicts than nominal alone,
//! and which of the two is adopted (`model::learn`, `model::adoption`). `--save` writes
//! the adopted model only (without the GP when it was refused). The flight is a CSV or
//! a stretch of a PX4 log, its longest piece between gaps (`cli::flight_input`). The
//! fit is timed on this process's monotonic
//! clock.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use cloudpilot_core::model::effects::ModelVersion;
use cloudpilot_core::model::gp::SparseMethod;
use cloudpilot_core::model::gp::training::ResidualGpSettings;
use cloudpilot_core::model::learn::{AdoptedModel, LearnOutcome, TRAIN_FRACTION, learn};
use cloudpilot_core::model::nominal::NominalParams;

use super::flight_input::InputReport;

/// Arguments of `cloudpilot learn`.
#[derive(Debug, Clone, clap::Args)]
pub struct LearnArgs {
    /// Flight CSV (`t,x,y,vx,vy,ux,uy`), any sample rate; split at gaps over 0.5 s (the
    /// longest piece is used), with a warning.
    #[arg(long, required_unless_present = "ulog", conflicts_with = "ulog")]
    pub csv: Option<PathBuf>,
    /// A PX4 log: its airborne, velocity-controlled stretches (the longest by default).
    #[arg(long, value_name = "FILE.ulg")]
    pub ulog: Option<PathBuf>,
    /// Which stretch of the `--ulog`, from 1.
    #[arg(long, value_name = "N", requires = "ulog")]
    pub stretch: Option<usize>,
    /// Nominal time constant of the x velocity loop, seconds.
    #[arg(long, default_value_t = 0.3)]
    pub tau_x: f64,
    /// Learn on top of a saved model version (nominal + named effects, as
    /// `cloudpilot discrepancy --save-model` writes) instead of the nominal model: the
    /// GP then learns only what the named effects leave.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["tau_x", "tau_y"])]
    pub model: Option<PathBuf>,
    /// Nominal time constant of the y velocity loop, seconds.
    #[arg(long, default_value_t = 0.3)]
    pub tau_y: f64,
    /// Sparse approximation: `vfe` (default) or `fitc` (the thesis's).
    #[arg(long, default_value = "vfe")]
    pub method: SparseMethod,
    /// Number of inducing inputs M.
    #[arg(long, default_value_t = 40)]
    pub inducing: usize,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the adopted model as JSON to this path: nominal parameters (+ effects) + GP
    /// if the GP is adopted (predicts the held-out part better than its base by more
    /// than the noise can explain), else the base alone, with the reason on stderr.
    #[arg(long)]
    pub save: Option<PathBuf>,
}

/// Runs `cloudpilot learn`.
pub fn run(args: &LearnArgs) -> anyhow::Result<()> {
    let input = super::flight_input::read(args.csv.as_deref(), args.ulog.as_deref(), args.stretch)?;
    input.print_warnings();
    let settings = ResidualGpSettings {
        method: args.method,
        inducing: args.inducing,
        ..ResidualGpSettings::default()
    };
    let base = match &args.model {
        Some(path) => super::read_model_version(path)?,
        None => ModelVersion::nominal_only(NominalParams {
            tau_x_secs: args.tau_x,
            tau_y_secs: args.tau_y,
        }),
    };
    let started = Instant::now();
    let outcome = learn(&input.piece.flight, &base, &settings, &mut || {
        started.elapsed().as_secs_f64()
    })?;
    if let Some(path) = &args.save {
        // Only the adopted model is written: without the GP when it was refused.
        let json =
            serde_json::to_string(&outcome.adopted_spec()).context("serialising the model")?;
        std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
        if outcome.adopted == AdoptedModel::Nominal {
            eprintln!(
                "{}: the GP was not adopted ({}); written without it",
                path.display(),
                outcome.adoption.reason
            );
        }
    }
    if args.json {
        let json = FileReport {
            input: input.report(),
            outcome: &outcome,
        };
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        print_human(&outcome, args, &input);
    }
    Ok(())
}

/// The JSON of `learn --json`: what was read (`input`), the report's fields, `adopted`
/// and `adoption`.
#[derive(serde::Serialize)]
struct FileReport<'a> {
    input: InputReport,
    #[serde(flatten)]
    outcome: &'a LearnOutcome,
}

fn print_human(outcome: &LearnOutcome, args: &LearnArgs, input: &super::flight_input::FlightInput) {
    let r = &outcome.report;
    let pct = |a: f64, b: f64| 100.0 * (1.0 - b / a);
    let piece = &input.piece.info;
    println!(
        "flight {}: {:.1}–{:.1} s",
        input.label(),
        piece.from_secs,
        piece.to_secs
    );
    println!(
        "learned {} GP, M = {} (fit {:.3} s)",
        args.method, args.inducing, r.fit_secs
    );
    println!("held-out last {:.0} %:", 100.0 * (1.0 - TRAIN_FRACTION));
    println!(
        "  one-step velocity RMSE   nominal {:.4} m/s   nominal+gp {:.4} m/s   ({:+.0} %)",
        r.nominal.vel_rmse,
        r.gp.vel_rmse,
        -pct(r.nominal.vel_rmse, r.gp.vel_rmse)
    );
    println!(
        "  2 s open-loop pos RMSE   nominal {:.4} m     nominal+gp {:.4} m     ({:+.0} %)",
        r.nominal.pos_rmse_2s,
        r.gp.pos_rmse_2s,
        -pct(r.nominal.pos_rmse_2s, r.gp.pos_rmse_2s)
    );
    let h = &r.hyperparameters;
    for (name, p) in [("dx", h.dx), ("dy", h.dy), ("dvx", h.dvx), ("dvy", h.dvy)] {
        println!(
            "  {name:>3}: σ_s² {:.3e}  ℓ [{:.3}, {:.3}, {:.3}, {:.3}]  σ_n² {:.3e}",
            p.signal_variance,
            p.length_scales[0],
            p.length_scales[1],
            p.length_scales[2],
            p.length_scales[3],
            p.noise_variance
        );
    }
    let a = &outcome.adoption;
    match outcome.adopted {
        AdoptedModel::Gp => println!("adopted: nominal+gp ({})", a.reason),
        AdoptedModel::Nominal => println!("adopted: nominal, the GP is refused ({})", a.reason),
    }
    if let Some(path) = &args.save {
        let what = match outcome.adopted {
            AdoptedModel::Gp => "nominal+gp",
            AdoptedModel::Nominal => "the base model without the GP",
        };
        println!("adopted model ({what}) written to {}", path.display());
    }
}
