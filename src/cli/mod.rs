//! Implementations of the `cloudpilot` subcommands. `main.rs` only parses arguments.
pub mod bench;
pub mod experiment;
pub mod learn;
pub mod discrepancy;
pub mod record;
