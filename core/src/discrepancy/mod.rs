//! Model-discrepancy workflow (being written).
pub mod data;
pub mod predict;

/// Errors in the workflow's input or settings.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DiscrepancyError {
    /// The flight cannot be analysed.
    #[error("invalid flight: {0}")]
    InvalidFlight(String),
}
