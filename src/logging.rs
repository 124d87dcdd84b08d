//! The log: one `tracing` subscriber for the whole process, filtered by `RUST_LOG`
//! (default `info`), written to stderr as text or as JSON lines (`--log-format`).
//! Every `warn!`/`error!` of the service lands here, among them the internal errors
//! whose request id the 500 answer carries.

use tracing::Subscriber;
use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::MakeWriter;

/// How log lines are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LogFormat {
    /// One human-readable line per event.
    #[default]
    Text,
    /// One JSON object per line (`timestamp`, `level`, `target`, `fields`, `spans`).
    Json,
}

/// Why the log could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum LoggingError {
    /// `RUST_LOG` is not a valid filter.
    #[error("RUST_LOG `{value}` is not a valid filter: {source}")]
    Filter {
        /// The value given.
        value: String,
        /// Why it does not parse.
        source: tracing_subscriber::filter::ParseError,
    },
    /// A global subscriber was installed before.
    #[error("a log subscriber is already installed")]
    AlreadySet,
}

/// The filter of `RUST_LOG`; `info` when it is unset or empty.
pub fn filter_from_env() -> Result<EnvFilter, LoggingError> {
    match std::env::var("RUST_LOG") {
        Ok(value) if !value.trim().is_empty() => parse_filter(&value),
        _ => Ok(EnvFilter::new("info")),
    }
}

/// A filter in `RUST_LOG` syntax (e.g. `info,cloudpilot::store=debug`).
pub fn parse_filter(value: &str) -> Result<EnvFilter, LoggingError> {
    EnvFilter::try_new(value).map_err(|source| LoggingError::Filter {
        value: value.to_owned(),
        source,
    })
}

/// A subscriber writing `format` lines that pass `filter` to `writer`.
pub fn subscriber<W>(
    format: LogFormat,
    filter: EnvFilter,
    writer: W,
) -> Box<dyn Subscriber + Send + Sync>
where
    W: for<'a> MakeWriter<'a> + Send + Sync + 'static,
{
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(writer);
    match format {
        LogFormat::Text => Box::new(builder.with_ansi(false).finish()),
        LogFormat::Json => Box::new(builder.json().finish()),
    }
}

/// Installs the process's subscriber: `format` lines on stderr, filtered by `RUST_LOG`.
pub fn init(format: LogFormat) -> Result<(), LoggingError> {
    let filter = filter_from_env()?;
    tracing::subscriber::set_global_default(subscriber(format, filter, std::io::stderr))
        .map_err(|_| LoggingError::AlreadySet)?;
    Ok(())
}
