//! The UAV side of the link, as clients of a real server: [`sim`], a simulated UAV
//! (truth plant + the core's `UavClient` + emulated network delays) over a real
//! WebSocket, used by `cloudpilot uav`, the demo, the service benchmark and the tests,
//! and [`swarm`], many of them flown in shards (`cloudpilot swarm`, the benchmark's
//! load generator).

pub mod sim;
pub mod swarm;
