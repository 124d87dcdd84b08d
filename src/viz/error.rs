//! The visualisation's one error type.

/// Why a visualisation sink could not be opened or closed cleanly.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// This binary was built without the rerun SDK (cargo feature `rerun`, on by default).
    #[error(
        "this build has no rerun support (built with --no-default-features): rebuild with the default features (`cargo build --release`) to use rerun"
    )]
    NotBuilt,
    /// Invalid rerun settings (`RerunSettings`).
    #[error("invalid rerun settings: {0}")]
    Settings(String),
    /// rerun refused the target (file not creatable, URL not a proxy endpoint, ...).
    #[error("cannot open rerun stream {target}: {reason}")]
    Open {
        /// The target, as `save:…` or `connect:…`.
        target: String,
        /// rerun's reason.
        reason: String,
    },
    /// The logger thread could not be started.
    #[error("cannot start the rerun logger thread: {0}")]
    Spawn(#[source] std::io::Error),
    /// The logger thread panicked; what was queued after the panic is lost.
    #[error("the rerun logger thread panicked")]
    LoggerPanicked,
    /// rerun did not take all pending data before the flush timeout, or failed to.
    #[error("rerun did not flush all data: {0}")]
    Flush(String),
    /// Some log calls were refused by rerun (the rest of the recording is fine).
    #[error("rerun refused {count} log calls; first: {first}")]
    Log {
        /// How many calls failed.
        count: u64,
        /// The first failure's reason.
        first: String,
    },
}
