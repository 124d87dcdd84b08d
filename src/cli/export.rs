//! `cloudpilot export`: a stored flight as a rerun recording (`.rrd`), the same file
//! `GET /api/flights/{id}/export.rrd` answers (`service::flight_export`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use crate::service::flight_export::flight_rrd;
use crate::store::Store;
use crate::viz::RerunTarget;

/// Arguments of `cloudpilot export`.
#[derive(Debug, Clone, Args)]
pub struct ExportArgs {
    /// The flight's id (as `GET /api/flights` lists it).
    #[arg(long, value_name = "ID")]
    pub flight: i64,
    /// The flight log database.
    #[arg(long, value_name = "PATH", default_value = "cloudpilot.db")]
    pub db: PathBuf,
    /// The recording to write (must end in `.rrd`; replaced if it exists).
    #[arg(long, value_name = "OUT.rrd")]
    pub rrd: PathBuf,
}

/// The subcommand.
pub fn run(args: &ExportArgs) -> Result<()> {
    // The viewer recognises recordings by the extension: the same rule as `--rerun save:`.
    format!("save:{}", args.rrd.display()).parse::<RerunTarget>()?;
    if !args.db.exists() {
        anyhow::bail!("no flight log at {}", args.db.display());
    }
    let bytes = super::runtime()?.block_on(async {
        let store = Store::open(&args.db)
            .await
            .with_context(|| format!("opening {}", args.db.display()))?;
        let result = flight_rrd(&store, args.flight)
            .await
            .with_context(|| format!("exporting flight {}", args.flight));
        store.close().await;
        result
    })?;
    std::fs::write(&args.rrd, &bytes).with_context(|| format!("writing {}", args.rrd.display()))?;
    println!(
        "flight {} written to {} ({} bytes)",
        args.flight,
        args.rrd.display(),
        bytes.len()
    );
    Ok(())
}
