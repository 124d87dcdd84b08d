//! Benchmarks that the `bench` subcommand prints: [`mpc`], the MPC solver next to a
//! reference QP solver; [`separation`], the live separation check's cost per tick
//! (printed with it); [`service`], how many UAV sessions this machine serves at 10 Hz;
//! [`operator_stream`], what one dashboard receives from a fleet.

pub mod mpc;
pub mod operator_stream;
pub mod separation;
pub mod service;
mod timing;
