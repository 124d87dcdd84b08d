//! cloudpilot: a cloud service that flies fleets of UAVs over the open internet with a
//! GP-MPC session per UAV and packet-based delay compensation.
//!
//! # Layout
//!
//! The control logic lives in the pure, clock-free crate [`cloudpilot_core`], re-exported
//! here as [`core`] (and its modules at the top level: [`model`], [`mpc`], [`ncs`],
//! [`sim`], [`discrepancy`], [`trajectory`]). This crate adds the parts with I/O:
//!
//! - `cli`: the subcommands' implementations, called by `main.rs`.
//! - [`service`]: the axum app (REST, WebSockets, auth, fleet registry, one session
//!   task per UAV) and its graceful shutdown.
//! - [`store`]: the SQLite flight log (flights, samples, horizons, events), its
//!   batching writer task, queries, CSV export and replay source.
//! - `viz`: live visualisation behind the `viz::VizSink` trait (rerun with the feature
//!   `rerun`, or nothing).
//! - [`uav`]: the UAV side as a client of a real server (the simulated UAV).
//!
//! See `ARCHITECTURE.md` for the whole map and the rules that keep it in shape.

pub use cloudpilot_core as core;
pub use cloudpilot_core::{discrepancy, model, mpc, ncs, sim, trajectory};

pub mod cli;
pub mod service;
pub mod store;
pub mod uav;
pub mod viz;
