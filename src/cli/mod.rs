//! Implementations of the `cloudpilot` subcommands. `main.rs` only parses arguments.
pub mod bench;
pub mod bench_service;
pub mod discrepancy;
pub mod experiment;
pub mod learn;
pub mod record;
pub mod serve;
