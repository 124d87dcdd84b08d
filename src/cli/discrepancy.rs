//! `cloudpilot discrepancy`: run the model-discrepancy workflow on a flight CSV or a
//! stretch of a PX4 log (`cli::flight_input`: split at gaps, resampled when not uniform,
//! with warnings on stderr and in the JSON's `input`), print
//! the report (`discrepancy::report::text` or JSON), optionally save the new model
//! version and write the report's figures (`discrepancy::figures`) as SVG.
//!
//! `--flight ID --db PATH` analyses a stored flight instead, exactly as
//! `POST /api/flights/{id}/discrepancy` does ([`crate::service::discrepancy`]).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;

use cloudpilot_core::discrepancy::{
    DiscrepancyReport, DiscrepancySettings, analyse, figures, report,
};
use cloudpilot_core::flight::UniformSeries;
use cloudpilot_core::model::effects::ModelVersion;
use cloudpilot_core::model::nominal::NominalParams;

use super::flight_input::{self, InputReport};
use crate::service::discrepancy::{StoredFlightReport, analyse_stored_flight};
use crate::store::Store;

/// Arguments of `cloudpilot discrepancy`.
#[derive(Debug, Clone, Args)]
pub struct DiscrepancyArgs {
    /// Flight CSV (`t,x,y,vx,vy,ux,uy`): split at gaps over 0.5 s (the longest piece is
    /// used) and resampled when its sampling is not uniform, with a warning.
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present_any = ["flight", "ulog"],
        conflicts_with_all = ["flight", "ulog"]
    )]
    pub csv: Option<PathBuf>,
    /// A PX4 log: its airborne, velocity-controlled stretches (the longest by default).
    #[arg(long, value_name = "FILE.ulg", conflicts_with = "flight")]
    pub ulog: Option<PathBuf>,
    /// Which stretch of the `--ulog`, from 1.
    #[arg(long, value_name = "N", requires = "ulog")]
    pub stretch: Option<usize>,
    /// A stored flight's id (with `--db`): its longest stretch without a 0.5 s gap,
    /// resampled onto its mean step.
    #[arg(long, value_name = "ID", requires = "db")]
    pub flight: Option<i64>,
    /// The flight log the `--flight` is in.
    #[arg(long, value_name = "PATH", requires = "flight")]
    pub db: Option<PathBuf>,
    /// Nominal x time constant of the starting model, s.
    #[arg(long, value_name = "S", default_value_t = 0.3)]
    pub tau_x: f64,
    /// Nominal y time constant of the starting model, s.
    #[arg(long, value_name = "S", default_value_t = 0.3)]
    pub tau_y: f64,
    /// Start from a saved model version (JSON) instead of the nominal time constants.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["tau_x", "tau_y"])]
    pub model: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write SVG plots into this directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    /// Save the new model version (starting model + adopted effects) as JSON; nothing is
    /// written when no effect was adopted (the reason goes to stderr).
    #[arg(long, value_name = "FILE")]
    pub save_model: Option<PathBuf>,
}

/// The subcommand.
pub fn run(args: &DiscrepancyArgs) -> Result<()> {
    let start = match &args.model {
        Some(path) => super::read_model_version(path)?,
        None => ModelVersion::nominal_only(NominalParams {
            tau_x_secs: args.tau_x,
            tau_y_secs: args.tau_y,
        }),
    };
    let (label, measured, report, json) = match (&args.csv, &args.ulog, args.flight, &args.db) {
        (None, None, Some(id), Some(db)) => {
            let (measured, stored) = stored_flight_report(db, id, start.clone())?;
            let json = serde_json::to_string_pretty(&stored)?;
            let label = format!(
                "{} flight {id} ({:.1}–{:.1} s)",
                db.display(),
                stored.analysed.from_secs,
                stored.analysed.to_secs
            );
            (label, measured, stored.report, json)
        }
        (csv, ulog, None, _) if csv.is_some() != ulog.is_some() => {
            let input = flight_input::read(csv.as_deref(), ulog.as_deref(), args.stretch)?;
            input.print_warnings();
            let measured = input.piece.series.clone();
            let mut report = analyse(&measured, &start, &DiscrepancySettings::default())?;
            let (label, source) = match (csv, ulog) {
                (Some(csv), _) => (
                    csv.display().to_string(),
                    format!("cloudpilot discrepancy --csv {}", csv.display()),
                ),
                _ => (
                    input.label(),
                    format!("cloudpilot discrepancy --ulog {}", input.label()),
                ),
            };
            report.model.source = source;
            let json = serde_json::to_string_pretty(&FileReport {
                input: input.report(),
                report: &report,
            })?;
            (label, measured, report, json)
        }
        _ => anyhow::bail!("give --csv FILE, --ulog FILE.ulg or --flight ID --db PATH"),
    };
    if let Some(path) = &args.save_model {
        if report.selection.effects.is_empty() {
            // Only an adopted model is saved: the starting model is already the user's.
            let why: Vec<String> = report
                .selection
                .rejected
                .iter()
                .map(|c| format!("{} ({})", c.name, c.reason.describe()))
                .collect();
            eprintln!(
                "not saving {}: no effect was adopted{}",
                path.display(),
                if why.is_empty() {
                    String::new()
                } else {
                    format!("; rejected: {}", why.join(", "))
                }
            );
        } else {
            let json = serde_json::to_string_pretty(&report.model)?;
            std::fs::write(path, json + "\n")
                .with_context(|| format!("writing {}", path.display()))?;
        }
    }
    if let Some(dir) = &args.plot {
        let figures =
            figures::figures(&report, &measured, &start, &DiscrepancySettings::default())?;
        super::write_figures(dir, &figures)?;
    }
    let out = if args.json {
        json + "\n"
    } else {
        report::text(&report, &measured, &label)
    };
    // `write_all` rather than `print!`, so a closed pipe (`| head`) is an error, not a panic.
    use std::io::Write as _;
    std::io::stdout()
        .lock()
        .write_all(out.as_bytes())
        .context("writing the report to stdout")?;
    Ok(())
}

/// The JSON of a file's report: what was read (`input`) and the report's fields.
#[derive(serde::Serialize)]
struct FileReport<'a> {
    input: InputReport,
    #[serde(flatten)]
    report: &'a DiscrepancyReport,
}

/// Opens the flight log and runs the workflow on a stored flight.
fn stored_flight_report(
    db: &Path,
    flight_id: i64,
    start: ModelVersion,
) -> Result<(UniformSeries, StoredFlightReport)> {
    anyhow::ensure!(db.exists(), "no flight log at {}", db.display());
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting tokio")?;
    runtime.block_on(async {
        let store = Store::open(db)
            .await
            .with_context(|| format!("opening {}", db.display()))?;
        let result = analyse_stored_flight(&store, flight_id, start)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"));
        store.close().await;
        result
    })
}
