//! Model predictive control: the thesis's problem (4.1)–(4.3) solved by box-constrained
//! iLQR (box-DDP, Tassa, Mansard & Todorov 2014).
//!
//! # The problem
//!
//! At time `k`, with the (estimated) current state `x(k)` fixed, choose the input horizon
//! `U(k) = {u(k+i|k)}, i = 0..H−1` minimising
//!
//! ```text
//! J = ‖x(k+H) − x_d(k+H)‖²_P
//!   + Σ_{i=1}^{H−1} ‖x(k+i) − x_d(k+i)‖²_Q
//!   + Σ_{i=0}^{H−1} ‖u(k+i|k)‖²_R
//!   + Σ_{i=0}^{H−2} ‖u(k+i|k) − u(k+i|k−1)‖²_S
//! ```
//!
//! subject to `x(k+i+1) = f(x(k+i), u(k+i|k))` for any [`Dynamics`] `f` and the box
//! `|u_j| ≤ u_max_j` per axis. `‖e‖²_W = eᵀWe`. The thesis's sum starts at `i = 0`; that
//! term, `‖x(k) − x_d(k)‖²_Q`, does not depend on `U` and is left out of the reported cost
//! so that the reference needs exactly the `H` future points `x_d(k+1..k+H)`.
//! `u(k+i|k−1)` is the previous horizon shifted by one step: element `i+1` of the
//! horizon solved at `k−1` (§4.2). Without a previous horizon the `S` term is absent.
//!
//! # Layout
//!
//! - [`settings`]: [`MpcSettings`] (horizon, weights, bounds, solver limits) and validation.
//! - [`problem`]: [`MpcProblem`] (one solve's data), [`MpcSolution`], [`MpcStatus`], [`MpcError`].
//! - [`ilqr`]: [`MpcSolver`], the box-DDP solver with its preallocated workspace.
//! - `box_qp`: the per-stage 2-D box QP (projected Newton).
//! - [`reference`](mod@reference): building `x_d(k+1..k+H)` from a trajectory, shifting horizons.
//! - [`condensed`]: the same problem on an affine model as one dense QP in `U`
//!   (`X = Φ x(k) + Γ U`), the reference form for QP solvers and the KKT check.
//!
//! [`Dynamics`]: crate::model::Dynamics

mod box_qp;
pub mod condensed;
pub mod ilqr;
pub mod problem;
pub mod reference;
pub mod settings;

pub use condensed::{CondensedQp, ConicQp, Csc};
pub use ilqr::{MpcSolver, SolveSummary};
pub use problem::{MpcError, MpcProblem, MpcSolution, MpcStatus};
pub use reference::{fill_reference, shift_horizon};
pub use settings::MpcSettings;
