//! Effects outside the library: accelerations the truth plant adds to the library's
//! right-hand side (a gust model, a tether, ground effect), for experiments where the
//! plant must hold something no model version can name.

use std::fmt::Debug;

use crate::model::{Input, State};

/// An acceleration added to the velocity loop's `v'`, as a function of true time and
/// the true state. The plant integrates it with the library's right-hand side, in the
/// same RK4 pieces (split at command switches and mocap samples only), so it should be
/// smooth in time within a piece.
pub trait ExternalEffect: Debug + Send + Sync {
    /// `[a_x, a_y]`, m/s², at `t_secs` (plant time) and state `x`.
    fn acceleration_mps2(&self, t_secs: f64, x: &State) -> Input;
}
