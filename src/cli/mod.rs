//! Implementations of the `cloudpilot` subcommands: argument handling and printing; the
//! work is in the library. `main.rs` only parses arguments.
//!
//! What several subcommands share is here: `write_figures` (a report's figures as SVG
//! files), `read_model_version` (a model-version JSON file for `--model`) and
//! `runtime` (the tokio runtime the async ones run on).

pub mod bench;
pub mod bench_operator;
pub mod bench_service;
pub mod discrepancy;
pub mod experiment;
pub mod export;
pub mod flight_input;
pub mod import;
pub mod learn;
pub mod record;
pub mod serve;
pub mod swarm;

use std::path::Path;

use anyhow::Context;

use crate::figure::Figure;
use crate::model::effects::ModelVersion;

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

/// The runtime the subcommands run the library's async functions on.
pub(crate) fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting tokio")
}

/// Reads a model version (`cloudpilot discrepancy --save-model` output).
pub(crate) fn read_model_version(path: &Path) -> anyhow::Result<ModelVersion> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let version: ModelVersion = serde_json::from_str(&text)
        .with_context(|| format!("parsing the model version {}", path.display()))?;
    anyhow::ensure!(
        version.kind == ModelVersion::KIND,
        "{} is not a model version (kind `{}`, expected `{}`)",
        path.display(),
        version.kind,
        ModelVersion::KIND
    );
    Ok(version)
}
