//! Benchmarks that measure the running system (the CLI prints them):
//! [`service`], how many UAV sessions this machine serves at 10 Hz.

pub mod service;
