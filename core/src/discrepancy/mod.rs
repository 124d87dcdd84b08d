//! The model-discrepancy workflow: find where the model and a measured flight disagree,
//! name the missing effects, add them to the model, and show the gap shrink.
//!
//! [`analyse`] runs the whole workflow ([`workflow`]) on a measured flight (a
//! [`crate::flight::UniformSeries`] of measured states and logged commands only) and a
//! starting [`crate::model::effects::ModelVersion`]:
//!
//! 1. **Split**: the first `1 − holdout_fraction` of the flight is for finding and
//!    fitting, the rest is held out for the before/after gap.
//! 2. **Find** ([`find`]): where, by component and regime, and whether the disagreement
//!    is more than noise (whiteness, regressor correlations, lag scan).
//! 3. **Name** ([`select`], [`fit`], [`adopt`]): greedy forward selection over the
//!    candidate effects, each proposal (lowest BIC on the fit part) adopted only if it
//!    predicts out-of-fold windows better than the current model (Diebold–Mariano, an
//!    effect-size floor) and does not enlarge the held-out gap; parameters physical by
//!    construction; nothing adopted ⇒ "no significant discrepancy". Rejected candidates
//!    are listed with the test that refused them.
//! 4. **Add**: the named effects become a new model version.
//! 5. **Show**: the held-out gap ([`crate::model::evaluate::open_loop_gap`],
//!    multi-step open-loop position RMSE) before and after with the same windows, and
//!    the noise floor ([`noise`]).
//!
//! 6. **Unexplained** ([`unexplained`]): whether the adopted model's residual still
//!    depends on time, position, velocity or command (stepwise binned η² with an
//!    effective-sample-size F-test); if so the verdict is "partially explained".
//!
//! 7. **Drift** ([`drift`]): the wind refitted block by block, its trend tested; a
//!    significant slope is reported as a drift (`drift`).
//!
//! The report's text for people is [`report::text`], its figures [`figures::figures`].

pub mod adopt;
pub mod data;
pub mod drift;
pub mod error;
pub mod figures;
pub mod find;
pub mod fit;
pub mod noise;
pub mod report;
pub mod select;
pub mod unexplained;
pub mod workflow;

pub use error::DiscrepancyError;
pub use find::{FindSettings, Findings};
pub use select::{Selection, SelectionSettings};
pub use workflow::{DiscrepancyReport, DiscrepancySettings, Verdict, analyse};
