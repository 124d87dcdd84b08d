//! Simulation of everything that is not the cloud server: the truth UAV and the network.
//!
//! - [`plant`]: the truth UAV with the named hidden effects and motion-capture noise.
//! - [`network`]: an emulated one-way link (delay, jitter, reordering, loss, outages).
//! - [`harness`]: the discrete-event virtual-time loop with a drifting clock per party.
//! - [`event_queue`]: the time-ordered, FIFO-on-ties queue the harness and the links
//!   schedule on.
//! - [`experiment`]: networked flights (Session + UavClient + plant through the links)
//!   and the thesis's Experiments 1 and 2.

pub mod event_queue;
pub mod experiment;
pub mod harness;
pub mod network;
pub mod plant;
