//! The flight a model command reads: a flight CSV (`--csv`, any spacing) or one stretch
//! of a PX4 log (`--ulog`, `--stretch N`), split at gaps and put on a uniform step by
//! `flight::pieces`, with what was done said in warnings (printed, and in the JSON
//! reports' `input`).

use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;

use cloudpilot_core::flight::{
    DEFAULT_MAX_GAP_SECS, Flight, PieceInfo, Spacing, UniformPiece, longest_uniform_piece,
};

use crate::service::import::{csv_source, ulog_flights};
use crate::store::{FlightSource, ImportedFlight};

/// A flight read for `discrepancy` or `learn`.
#[derive(Debug, Clone)]
pub struct FlightInput {
    /// Where it came from (file, stretch, log warnings).
    pub source: FlightSource,
    /// The piece used.
    pub piece: UniformPiece,
}

/// The JSON reports' `input`: the source and the piece used.
#[derive(Debug, Clone, Serialize)]
pub struct InputReport {
    /// The file, stretch and log warnings.
    pub source: FlightSource,
    /// The piece of it used, and its warnings.
    pub piece: PieceInfo,
}

impl FlightInput {
    /// The JSON form.
    pub fn report(&self) -> InputReport {
        InputReport {
            source: self.source.clone(),
            piece: self.piece.info.clone(),
        }
    }

    /// Every warning, the source's then the piece's.
    pub fn warnings(&self) -> impl Iterator<Item = &String> {
        self.source.warnings.iter().chain(&self.piece.info.warnings)
    }

    /// Prints the warnings to stderr, one `warning:` line each.
    pub fn print_warnings(&self) {
        for w in self.warnings() {
            eprintln!("warning: {w}");
        }
    }

    /// One line naming what was read, e.g. `log.ulg stretch 2 of 3`.
    pub fn label(&self) -> String {
        match self.source.stretch {
            Some(_) => self
                .source
                .label
                .trim_start_matches("imported: ")
                .to_owned(),
            None => self.source.file.clone(),
        }
    }
}

/// Reads `--csv` or `--ulog` (with `--stretch`, 1-based; the longest by default).
pub fn read(
    csv: Option<&Path>,
    ulog: Option<&Path>,
    stretch: Option<usize>,
) -> Result<FlightInput> {
    let (source, flight) = match (csv, ulog) {
        (Some(path), None) => {
            anyhow::ensure!(stretch.is_none(), "--stretch picks a stretch of a --ulog");
            let file =
                std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
            let flight = Flight::read_csv_with(std::io::BufReader::new(file), Spacing::Increasing)
                .with_context(|| format!("reading {}", path.display()))?;
            let name = display_name(path);
            let piece = longest_uniform_piece(&flight, DEFAULT_MAX_GAP_SECS)
                .with_context(|| format!("{name}: no usable flight"))?;
            let source = csv_source(&name, &flight, piece.info.warnings.clone());
            return Ok(FlightInput { source, piece });
        }
        (None, Some(path)) => {
            let bytes =
                std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            let mut flights = ulog_flights(&bytes, &display_name(path))
                .with_context(|| format!("importing {}", path.display()))?;
            let index = match stretch {
                Some(n) => {
                    anyhow::ensure!(
                        (1..=flights.len()).contains(&n),
                        "--stretch {n}: {} has {} stretches (1 to {})",
                        path.display(),
                        flights.len(),
                        flights.len()
                    );
                    n - 1
                }
                None => longest(&flights),
            };
            let chosen = flights.swap_remove(index);
            (chosen.source, chosen.flight)
        }
        _ => anyhow::bail!("give one of --csv FILE or --ulog FILE.ulg"),
    };
    let piece = longest_uniform_piece(&flight, DEFAULT_MAX_GAP_SECS)
        .with_context(|| format!("{}: no usable flight", source.file))?;
    Ok(FlightInput { source, piece })
}

/// The index of the longest stretch (the first of equals).
fn longest(flights: &[ImportedFlight]) -> usize {
    let mut best = 0;
    for (i, f) in flights.iter().enumerate() {
        if f.flight.duration_secs() > flights[best].flight.duration_secs() {
            best = i;
        }
    }
    best
}

/// The file's name without its directories (what reports and the flight list show).
pub(crate) fn display_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}
