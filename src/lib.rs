//! cloudpilot: a cloud service that flies fleets of UAVs over the open internet with a
//! GP-MPC session per UAV and packet-based delay compensation.
//!
//! # Layout
//!
//! The control logic lives in the pure, clock-free crate [`cloudpilot_core`], re-exported
//! here as [`core`] (and its modules at the top level: [`model`], [`mpc`], [`ncs`],
//! [`sim`], [`discrepancy`], [`trajectory`], [`figure`]). This crate adds the parts with I/O:
//!
//! - [`bench`](mod@bench): the benchmarks `cloudpilot bench` prints (the MPC next to a reference QP
//!   solver; the sessions the running service serves at 10 Hz).
//! - [`charts`]: the library's figures rendered as SVG.
//! - `cli`: the subcommands' arguments and printing, called by `main.rs`.
//! - [`service`]: the axum app (REST, WebSockets, auth, fleet registry, one session
//!   task per UAV), its graceful shutdown, and [`service::launch`]: a whole server from
//!   its settings.
//! - [`store`]: the SQLite flight log (flights, samples, horizons, events), its
//!   batching writer task, queries, CSV export and replay source.
//! - `viz`: live visualisation behind the `viz::VizSink` trait (rerun with the feature
//!   `rerun`, or nothing).
//! - [`uav`]: the UAV side as a client of a real server (the simulated UAV).
//! - [`logging`]: the process's `tracing` subscriber (`RUST_LOG`, text or JSON lines).
//! - [`demo`]: the server with a fleet of simulated UAVs; [`shutdown`]: Ctrl-C, SIGTERM or a
//!   duration.
//!
//! See `ARCHITECTURE.md` for the whole map and the rules that keep it in shape.

pub use cloudpilot_core as core;
pub use cloudpilot_core::{
    discrepancy, figure, flight, model, mpc, ncs, physics, separation, sim, trajectory,
};

pub mod bench;
pub mod charts;
pub mod cli;
pub mod demo;
pub mod logging;
pub mod service;
pub mod shutdown;
pub mod store;
pub mod uav;
pub mod viz;
