//! Flight data: what a flight log holds, below everything that produces or reads one.
//!
//! - [`csv`]: the recorded [`Flight`] (time-stamped samples) and its CSV format
//!   `t,x,y,vx,vy,ux,uy`.
//! - [`series`]: [`UniformSeries`], samples on a uniform step: what the GP training, the
//!   prediction metrics and the discrepancy workflow read.
//! - [`pieces`]: forgiving of real logs: a flight split at gaps, its longest piece on a
//!   uniform step (resampled when its sampling is not), with warnings saying so.
//! - [`resample`]: the one resampler from any log onto a uniform step (states
//!   interpolated, inputs as time-weighted means, zero-order-hold consistent).

pub mod csv;
pub mod pieces;
pub mod resample;
pub mod series;

pub use csv::{Flight, FlightCsvError, FlightSample, Spacing};
pub use pieces::{
    DEFAULT_MAX_GAP_SECS, PieceError, PieceInfo, UniformPiece, longest_uniform_piece,
};
pub use resample::{ResampleError, resample_zoh};
pub use series::{SeriesError, UniformSeries};
