//! Benchmarks that the `bench` subcommand prints: [`mpc`], the MPC solver next to a
//! reference QP solver.

pub mod mpc;
