//! `cloudpilot import`: stores a real flight log in a flight log database, every
//! airborne, velocity-controlled stretch of a PX4 log (or a flight CSV) as a flight
//! with its source (`service::import`), and prints what was stored.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use crate::service::import::{ImportKind, StoredImport, import_bytes};
use crate::store::Store;

use super::flight_input::display_name;

/// Arguments of `cloudpilot import`.
#[derive(Debug, Clone, Args)]
pub struct ImportArgs {
    /// A PX4 log: each airborne, velocity-controlled stretch becomes a flight.
    #[arg(
        long,
        value_name = "FILE.ulg",
        required_unless_present = "csv",
        conflicts_with = "csv"
    )]
    pub ulog: Option<PathBuf>,
    /// A flight CSV (`t,x,y,vx,vy,ux,uy`, any spacing): one flight.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// The flight log database (created if missing).
    #[arg(long, value_name = "PATH", default_value = "cloudpilot.db")]
    pub db: PathBuf,
    /// Print the stored flights as JSON (`[{"flight_id", "source"}]`).
    #[arg(long)]
    pub json: bool,
}

/// The subcommand.
pub fn run(args: &ImportArgs) -> Result<()> {
    let (kind, path) = match (&args.ulog, &args.csv) {
        (Some(p), None) => (ImportKind::Ulog, p),
        (None, Some(p)) => (ImportKind::Csv, p),
        _ => anyhow::bail!("give one of --ulog FILE.ulg or --csv FILE"),
    };
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting tokio")?;
    let stored = runtime.block_on(async {
        let store = Store::open(&args.db)
            .await
            .with_context(|| format!("opening {}", args.db.display()))?;
        let result = import_bytes(&store, kind, bytes, display_name(path))
            .await
            .with_context(|| format!("importing {}", path.display()));
        store.close().await;
        result
    })?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&stored)?);
        return Ok(());
    }
    for StoredImport {
        flight_id: id,
        source,
    } in &stored
    {
        println!(
            "flight {id}: {} ({:.1} s, max speed {:.2} m/s)",
            source.label, source.duration_secs, source.max_speed_mps
        );
        for w in &source.warnings {
            println!("  warning: {w}");
        }
    }
    println!("{} flights stored in {}", stored.len(), args.db.display());
    Ok(())
}
