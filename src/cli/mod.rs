//! Implementations of the `cloudpilot` subcommands: argument handling and printing; the
//! work is in the library. `main.rs` only parses arguments.
pub mod bench;
pub mod bench_service;
pub mod discrepancy;
pub mod experiment;
pub mod flight_input;
pub mod import;
pub mod learn;
pub mod record;
pub mod serve;

use std::path::Path;

use anyhow::Context;

use crate::figure::Figure;

/// Writes each figure as `<dir>/<name>.svg`, creating `dir` if missing.
pub(crate) fn write_figures(dir: &Path, figures: &[Figure]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for figure in figures {
        let path = dir.join(format!("{}.svg", figure.name));
        std::fs::write(&path, crate::charts::svg(figure))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
