//! Networked control: the thesis's Sections 2.2–2.4 and 4.2 as pure state machines.
//!
//! - [`messages`]: the wire protocol (serde JSON), shared by the simulator and the service.
//! - [`clock_sync`]: NTP-style four-timestamp clock sync with a minimum-delay filter and
//!   drift fit, UAV side; the server only stamps.
//! - [`uplink`]: the UAV's uplink compensator, `u(k|k−τu)` from the newest horizon, and
//!   the failsafe.
//! - [`downlink`]: the server's downlink compensator, `x̂(k) = f^{τd}(x(k−τd))`, in the
//!   thesis's mode and in an exact mode that replays the inputs the UAV applied.
//! - [`planner`]: the trait the session plans with, and a simple feedback planner.
//! - [`jitter_buffer`]: puts reordered telemetry back in stamp order for the log.
//! - [`learning`]: online GP learning's data window and refit schedule (the fit runs
//!   wherever the caller puts it).
//! - [`session`]: the server-side per-UAV state machine; [`session_events`]: what its
//!   calls produce (messages, log samples, horizons sent, failsafe changes).
//! - [`uav_client`]: the UAV-side state machine.
//!
//! Nothing here owns a clock: every call takes `now_nanos` of the caller's own clock.

pub mod clock_sync;
pub mod downlink;
pub mod jitter_buffer;
pub mod learning;
pub mod messages;
pub mod planner;
pub mod session;
pub mod session_events;
pub mod uav_client;
pub mod uplink;

pub use downlink::CompensationMode;
