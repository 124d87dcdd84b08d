//! How fast the MPC solves the standard scenario, next to an established QP solver on
//! the same nominal QP, and the fleet capacity that implies (`cloudpilot bench`).
//!
//! The scenario is the thesis's circle (radius 0.5 m, period 10 s) flown for one period
//! from rest at [`START`], off the circle, so the input bound is active for the first
//! second or so. The loop is closed on the model being solved (the first input of each
//! horizon is applied), and every solve is warm-started from the previous horizon, as in
//! flight. The GP model (nominal + sparse GP residual, M = [`GP_INDUCING`]) is fitted at
//! start-up, not timed, on a [`GP_FLIGHT_SECS`] s simulated flight of the truth plant
//! with `quadratic_drag` hidden. The flight is repeated to collect enough samples; the
//! first flight is a warm-up and not timed. Times are wall-clock per solve (`Instant`:
//! this crate is the layer that owns clocks). The live separation check's cost per tick
//! at 2,000 UAVs ([`super::separation`]) is measured in the same run, to be read next
//! to the MPC's.

use std::sync::Arc;
use std::time::{Duration, Instant};

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::DVector;
use serde::Serialize;

use crate::model::gp::GpError;
use crate::model::gp::training::{ResidualGpSettings, TrainingData, fit_residual_gp};
use crate::model::learned::LearnedModel;
use crate::model::nominal::{NominalModel, NominalParams};
use crate::model::{Dynamics, Input, ModelError, State};
use crate::mpc::{
    CondensedQp, MpcError, MpcProblem, MpcSettings, MpcSolver, MpcStatus, fill_reference,
};
use crate::physics::{EffectName, EffectSet};
use crate::sim::plant::{PlantError, PlantSettings, record_excitation_flight};
use crate::trajectory::Trajectory;

use super::separation::{LiveCheckTiming, measure_live_check};
use super::timing::percentile_us;

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The MPC refused its settings or a problem.
    #[error("mpc: {0}")]
    Mpc(#[from] MpcError),
    /// The nominal model's parameters are invalid.
    #[error("model: {0}")]
    Model(#[from] ModelError),
    /// The GP's training flight could not be recorded.
    #[error("recording the GP's training flight: {0}")]
    Plant(#[from] PlantError),
    /// The GP could not be fitted.
    #[error("fitting the GP: {0}")]
    Gp(#[from] GpError),
    /// The reference QP solver failed.
    #[error("clarabel: {0}")]
    Reference(String),
    /// The live separation check refused its settings.
    #[error("separation: {0}")]
    Separation(#[from] crate::separation::SeparationError),
}

/// Median and 99th percentile of a set of solve times.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Timing {
    /// Median solve time, µs.
    pub median_us: f64,
    /// 99th percentile solve time, µs.
    pub p99_us: f64,
}

/// The GP entry: times, or why there are none.
#[derive(Debug, Clone, Serialize)]
pub struct GpTiming {
    /// Median solve time with the GP model, µs (`null` when missing).
    pub median_us: Option<f64>,
    /// 99th percentile, µs (`null` when missing).
    pub p99_us: Option<f64>,
    /// Why the entry is missing, if it is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub missing: Option<String>,
}

/// The reference QP solver's entry.
#[derive(Debug, Clone, Serialize)]
pub struct ReferenceTiming {
    /// Name and version of the reference solver.
    pub solver: String,
    /// Median time of its setup + solve on the condensed nominal QP, µs (condensing
    /// excluded).
    pub median_us: f64,
    /// Largest `|J_mpc − J_ref| / |J_ref|` over all solves of the flight, where both
    /// objectives are evaluated on the same condensed QP.
    pub objective_rel_diff: f64,
}

/// The JSON printed by `cloudpilot bench --json`.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// The box-DDP solver on the nominal model.
    pub nominal: Timing,
    /// The box-DDP solver on the learned (nominal + GP, M = 50) model.
    pub gp: GpTiming,
    /// The reference QP solver on the same nominal QP.
    pub reference: ReferenceTiming,
    /// `0.1 s / median GP solve time` (`null` while the GP entry is missing): how many
    /// 10 Hz sessions one core could serve if the solve were all the work.
    pub sessions_per_core_10hz: Option<f64>,
    /// The live separation check's cost per tick at [`LIVE_CHECK_UAVS`] UAVs, next to
    /// the MPC's: the demo's grid and a dense fleet (every UAV on one point).
    pub live_check: Vec<LiveCheckTiming>,
}

/// The fleet size of the live check's benchmark.
pub const LIVE_CHECK_UAVS: usize = 2_000;
/// Timed ticks of the live check per layout.
const LIVE_CHECK_TICKS: usize = 200;

/// What the human-readable table adds to the JSON report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchDetails {
    /// Mean box-DDP iterations per solve on the nominal model.
    pub nominal_iterations_mean: f64,
    /// Nominal solves that did not converge.
    pub nominal_not_converged: usize,
    /// Mean iterations per solve on the GP model.
    pub gp_iterations_mean: f64,
    /// GP solves that did not converge.
    pub gp_not_converged: usize,
    /// Timed solves per model.
    pub solves_per_model: usize,
    /// Reference median / nominal MPC median.
    pub reference_median_over_nominal: f64,
    /// `0.1 s / median nominal solve time`.
    pub nominal_sessions_per_core_10hz: f64,
}

/// Where the scenario starts, at rest: `[x, y, vx, vy]`, m and m/s.
pub const START: [f64; 4] = [1.5, -1.0, 0.0, 0.0];
/// Solves per flight: one period of the circle at the MPC's 10 Hz.
const FLIGHT_STEPS: usize = 100;

/// One closed-loop flight of the scenario: the solve times, the iteration counts, and
/// (if recorded) each step's problem and solution, to re-solve with the reference solver.
struct SolvedFlight {
    times: Vec<Duration>,
    iterations: Vec<usize>,
    not_converged: usize,
    problems: Vec<RecordedStep>,
}

/// One solve of a recorded flight: the problem's data and the MPC's inputs.
struct RecordedStep {
    x0: State,
    reference: Vec<State>,
    previous: Option<Vec<Input>>,
    inputs: Vec<Input>,
}

impl RecordedStep {
    fn problem(&self) -> MpcProblem<'_> {
        let problem = MpcProblem::new(self.x0, &self.reference);
        match self.previous.as_deref() {
            Some(p) => problem.with_previous(p),
            None => problem,
        }
    }
}

fn fly(
    model: &dyn Dynamics,
    settings: &MpcSettings,
    record: bool,
) -> Result<SolvedFlight, BenchError> {
    let mut solver = MpcSolver::new(settings.clone())?;
    let traj = Trajectory::thesis_circle();
    let mut reference = vec![State::zeros(); settings.horizon_steps];
    let mut prev: Vec<Input> = vec![Input::zeros(); settings.horizon_steps];
    let mut have_prev = false;
    let mut x = State::from(START);
    let mut flight = SolvedFlight {
        times: Vec::with_capacity(FLIGHT_STEPS),
        iterations: Vec::with_capacity(FLIGHT_STEPS),
        not_converged: 0,
        problems: Vec::new(),
    };
    for step in 0..FLIGHT_STEPS {
        let t_secs = step as f64 * settings.dt_secs;
        fill_reference(&traj, t_secs, settings.dt_secs, &mut reference);
        let mut problem = MpcProblem::new(x, &reference);
        if have_prev {
            problem = problem.with_previous(&prev);
        }
        let started = Instant::now();
        let summary = solver.solve_in_place(model, &problem)?;
        flight.times.push(started.elapsed());
        flight.iterations.push(summary.iterations);
        if summary.status != MpcStatus::Converged {
            flight.not_converged += 1;
        }
        if record {
            flight.problems.push(RecordedStep {
                x0: x,
                reference: reference.clone(),
                previous: have_prev.then(|| prev.clone()),
                inputs: solver.inputs().to_vec(),
            });
        }
        // The solved model is the plant: apply the first input.
        x = model.step(&x, &solver.inputs()[0]);
        prev.copy_from_slice(solver.inputs());
        have_prev = true;
    }
    Ok(flight)
}

/// The solves of `flights` (at least one) timed flights, pooled.
fn timed_flights(
    model: &dyn Dynamics,
    settings: &MpcSettings,
    flights: usize,
) -> Result<SolvedFlight, BenchError> {
    let mut all = SolvedFlight {
        times: Vec::new(),
        iterations: Vec::new(),
        not_converged: 0,
        problems: Vec::new(),
    };
    for _ in 0..flights.max(1) {
        let f = fly(model, settings, false)?;
        all.times.extend(f.times);
        all.iterations.extend(f.iterations);
        all.not_converged += f.not_converged;
    }
    Ok(all)
}

impl SolvedFlight {
    fn mean_iterations(&self) -> f64 {
        self.iterations.iter().sum::<usize>() as f64 / self.iterations.len().max(1) as f64
    }
}

/// The scenario in words (trajectory, start, MPC horizon, step and input bound).
pub fn scenario() -> String {
    let s = MpcSettings::default();
    format!(
        "{}, from rest at ({}, {}) m; H = {}, dt = {} s, |u| <= {} m/s",
        Trajectory::thesis_circle(),
        START[0],
        START[1],
        s.horizon_steps,
        s.dt_secs,
        s.u_max_mps[0]
    )
}

fn timing(times: &mut [Duration]) -> Timing {
    times.sort_unstable();
    Timing {
        median_us: percentile_us(times, 0.5),
        p99_us: percentile_us(times, 0.99),
    }
}

/// Solves the condensed QP with Clarabel (default settings, quiet). Returns `U`.
fn clarabel_solve(qp: &CondensedQp) -> Result<DVector<f64>, BenchError> {
    let c = qp.conic_form();
    let n = c.n;
    let p = CscMatrix::new(n, n, c.p.colptr, c.p.rowval, c.p.nzval);
    let a = CscMatrix::new(2 * n, n, c.a.colptr, c.a.rowval, c.a.nzval);
    let b = c.b;
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .map_err(|e| BenchError::Reference(format!("settings: {e}")))?;
    let cones = [SupportedConeT::NonnegativeConeT(2 * n)];
    let mut solver = DefaultSolver::new(&p, qp.gradient.as_slice(), &a, &b, &cones, settings)
        .map_err(|e| BenchError::Reference(format!("setup: {e}")))?;
    solver.solve();
    if solver.solution.status != SolverStatus::Solved {
        return Err(BenchError::Reference(format!(
            "ended with {:?}",
            solver.solution.status
        )));
    }
    Ok(DVector::from_vec(solver.solution.x.clone()))
}

/// Number of inducing inputs of the benchmarked GP.
pub const GP_INDUCING: usize = 50;
/// Length of the simulated training flight, s.
pub const GP_FLIGHT_SECS: f64 = 120.0;

/// Fits the residual GP (M = 50) on a simulated flight of the truth plant with
/// `quadratic_drag` hidden, recorded at 100 Hz with the excitation commands changing at
/// the 10 Hz control rate and held in between (the models' 0.1 s zero-order hold).
fn fit_gp_model(nominal: NominalModel) -> Result<LearnedModel, BenchError> {
    let plant = PlantSettings::with_effects(EffectSet::realistic(EffectName::QuadraticDrag));
    let flight = record_excitation_flight(&plant, GP_FLIGHT_SECS, 100.0, 10.0, 0.6, 3)?;
    let data = TrainingData::from_flight(&flight, &nominal)?;
    let fit = fit_residual_gp(
        &data,
        &ResidualGpSettings {
            inducing: GP_INDUCING,
            ..ResidualGpSettings::default()
        },
    )?;
    Ok(LearnedModel::new(Arc::new(nominal), Some(fit.gp)))
}

/// Runs the benchmark with `flights` timed flights per model (at least one).
pub fn measure(flights: usize) -> Result<(BenchReport, BenchDetails), BenchError> {
    let settings = MpcSettings::default();
    let nominal = NominalModel::new(NominalParams::default(), settings.dt_secs)?;

    // Nominal: one untimed warm-up flight (recorded for the reference), then the timed ones.
    let reference_flight = fly(&nominal, &settings, true)?;
    let mut nominal_runs = timed_flights(&nominal, &settings, flights)?;
    let solves_per_model = nominal_runs.times.len();
    let nominal_timing = timing(&mut nominal_runs.times);

    // Reference QP solver on the same problems (the states of the recorded flight).
    let mut ref_times = Vec::new();
    let mut worst_rel = 0.0f64;
    for _ in 0..flights.max(1).div_ceil(4) {
        for step in &reference_flight.problems {
            let qp = CondensedQp::build(&nominal, &settings, &step.problem())?;
            let started = Instant::now();
            clarabel_solve(&qp)?;
            ref_times.push(started.elapsed());
        }
    }
    for step in &reference_flight.problems {
        let qp = CondensedQp::build(&nominal, &settings, &step.problem())?;
        let j_ref = qp.objective(&clarabel_solve(&qp)?);
        let j_mpc = qp.objective(&CondensedQp::stack(&step.inputs));
        worst_rel = worst_rel.max((j_mpc - j_ref).abs() / j_ref.abs().max(f64::MIN_POSITIVE));
    }
    let reference_timing = timing(&mut ref_times);

    // GP: fitted once (untimed), one untimed warm-up flight, then the timed ones.
    let learned = fit_gp_model(nominal)?;
    fly(&learned, &settings, false)?;
    let mut gp_runs = timed_flights(&learned, &settings, flights)?;
    let gp_timing = timing(&mut gp_runs.times);
    let gp = GpTiming {
        median_us: Some(gp_timing.median_us),
        p99_us: Some(gp_timing.p99_us),
        missing: None,
    };
    let sessions = gp.median_us.map(|m| 0.1 / (m * 1e-6));
    let report = BenchReport {
        nominal: nominal_timing,
        gp,
        reference: ReferenceTiming {
            solver: "clarabel 0.11 (interior point, condensed QP)".to_string(),
            median_us: reference_timing.median_us,
            objective_rel_diff: worst_rel,
        },
        sessions_per_core_10hz: sessions,
        live_check: vec![
            measure_live_check("grid", LIVE_CHECK_UAVS, LIVE_CHECK_TICKS)?,
            measure_live_check("dense", LIVE_CHECK_UAVS, LIVE_CHECK_TICKS)?,
        ],
    };
    let details = BenchDetails {
        nominal_iterations_mean: nominal_runs.mean_iterations(),
        nominal_not_converged: nominal_runs.not_converged,
        gp_iterations_mean: gp_runs.mean_iterations(),
        gp_not_converged: gp_runs.not_converged,
        solves_per_model,
        reference_median_over_nominal: reference_timing.median_us / nominal_timing.median_us,
        nominal_sessions_per_core_10hz: 0.1 / (nominal_timing.median_us * 1e-6),
    };
    Ok((report, details))
}
