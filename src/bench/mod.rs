//! Benchmarks that the `bench` subcommand prints: [`mpc`], the MPC solver next to a
//! reference QP solver; [`service`], how many UAV sessions this machine serves at 10 Hz;
//! [`operator_stream`], what one dashboard receives from a fleet.

pub mod mpc;
pub mod operator_stream;
pub mod service;
