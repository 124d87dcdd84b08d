//! Benchmarks that the `bench` subcommand prints: [`mpc`], the MPC solver next to a
//! reference QP solver; [`service`], how many UAV sessions this machine serves at 10 Hz.

pub mod mpc;
pub mod service;
