//! Statistics shared by the discrepancy workflow and the learners: distribution tails,
//! descriptive statistics, the whiteness test of a residual, and the paired test that
//! decides whether a candidate model is adopted.
//!
//! - [`distributions`] holds the normal, Student's t and Fisher's F upper tails,
//! - [`descriptive`] the mean, correlation and autocorrelation,
//! - [`whiteness`] the Ljung–Box test,
//! - [`paired`] the Diebold–Mariano adoption gate on per-window losses.

pub mod descriptive;
pub mod distributions;
pub mod paired;
pub mod whiteness;

pub use descriptive::{autocorrelation, correlation, mean};
pub use distributions::{f_upper_tail, normal_upper_tail, student_t_upper_tail};
pub use paired::{GateOutcome, GateSettings, paired_gate};
pub use whiteness::{LjungBox, ljung_box};
