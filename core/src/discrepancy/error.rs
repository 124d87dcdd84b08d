//! The workflow's one error type: bad input and settings (numerical outcomes are in the
//! report).

/// Errors in the workflow's input or settings.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DiscrepancyError {
    /// The flight cannot be analysed.
    #[error("invalid flight: {0}")]
    InvalidFlight(String),
    /// A setting is out of range.
    #[error("invalid setting `{name}`: {reason}")]
    InvalidSetting {
        /// The setting's field name.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// The starting model is invalid.
    #[error("invalid starting model: {0}")]
    InvalidModel(#[from] crate::model::ModelError),
}
