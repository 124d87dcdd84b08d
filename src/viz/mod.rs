//! Live visualisation: the program hands plain [`UavFrame`]s and [`DesiredPath`]s to a
//! [`VizSink`]; [`RerunSink`] streams them to rerun (a `.rrd` file or a running viewer),
//! [`NoViz`] discards them.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use cloudpilot::viz::{self, RerunTarget, UavFrame};
//! let target: RerunTarget = "save:flight.rrd".parse()?;
//! let sink = viz::open(Some(&target))?; // NoViz for `None`
//! sink.frame(UavFrame {
//!     uav_id: "uav1".into(),
//!     t_secs: 0.1,
//!     desired_xy: [1.0, 0.0],
//!     position_xy: [0.9, 0.1],
//!     horizon_xy: vec![[0.9, 0.1], [1.0, 0.2]],
//!     tau_u_secs: Some(0.05),
//!     tau_d_secs: None,
//!     tracking_error_m: 0.14,
//!     failsafe: false,
//! });
//! sink.shutdown()?; // flushes and closes the file
//! # Ok(()) }
//! ```
//!
//! Entity paths and timelines: see [`rerun_sink`] and `docs/rerun.md`.

mod error;
pub mod experiment_flight;
mod frame;
#[cfg(feature = "rerun")]
mod logger;
#[cfg(feature = "rerun")]
mod queue;
#[cfg(feature = "rerun")]
pub mod rerun_sink;
mod sink;
pub mod stored_flight;
mod target;

use std::sync::Arc;

pub use error::VizError;
pub use frame::{DesiredPath, UavFrame};
#[cfg(feature = "rerun")]
pub use rerun_sink::{APPLICATION_ID, RerunSettings, RerunSink, TIMELINE, rrd_bytes};
pub use sink::{MemoryViz, NoViz, VizSink};
pub use stored_flight::{StoredFlightViz, stored_flight_viz};
pub use target::{DEFAULT_CONNECT_URL, RerunTarget, RerunTargetError};

/// Opens the sink for `--rerun TARGET` with default settings, or [`NoViz`] when there is
/// no target. In a build without the `rerun` feature a target is [`VizError::NotBuilt`].
pub fn open(target: Option<&RerunTarget>) -> Result<Arc<dyn VizSink>, VizError> {
    #[cfg(feature = "rerun")]
    {
        open_with(target, RerunSettings::default())
    }
    #[cfg(not(feature = "rerun"))]
    {
        match target {
            None => Ok(Arc::new(NoViz)),
            Some(_) => Err(VizError::NotBuilt),
        }
    }
}

/// Like [`open`], with explicit settings.
#[cfg(feature = "rerun")]
pub fn open_with(
    target: Option<&RerunTarget>,
    settings: RerunSettings,
) -> Result<Arc<dyn VizSink>, VizError> {
    match target {
        None => Ok(Arc::new(NoViz)),
        Some(target) => Ok(Arc::new(RerunSink::open(target, settings)?)),
    }
}
