//! Implementations of the `cloudpilot` subcommands. `main.rs` only parses arguments.
pub mod record;
