//! Fitting effect parameters to a measured flight.
//!
//! The objective is the **output error** of open-loop windows: from each window's measured
//! start state the model is driven by the logged commands, and the squared velocity
//! errors against the measurement are summed. Output error rather than one-step
//! equation error because the measured velocity is noisy: regressing `Δv` on a noisy `v`
//! biases every coefficient that multiplies `v` (errors in variables), while in output
//! error the noise enters only the start state and the compared samples.
//!
//! The minimiser is Levenberg–Marquardt with forward-difference Jacobians (at most a
//! handful of parameters, so `p + 1` simulations per iteration) in a **physical
//! parameterisation**: each parameter is a smooth map of an unconstrained number onto its
//! physical range from the effect table ([`crate::physics::ParamSpec::physical`]) — the
//! identity for a finite value (a wind), `lo + e^z` for a half-open range (drag ≥ 0,
//! τ > 0, a saturation limit > 0), a logistic onto an interval (|θ| < π/2; the delay on
//! `(0, max_delay_secs)`). So a fit can never return an unphysical parameter, and no
//! parameter is pinned to an arbitrary box edge: a parameter the data push towards its
//! physical limit approaches it (a drag towards 0) and is then dropped as neutral by the
//! selection. Parameters in which the residual is not smooth or has local minima (the
//! delay, the saturation limit, the time constants) and the drags (which start off their
//! neutral 0, where `ln` is not defined) are first placed by a 1-D grid search
//! ([`initial_guess`]); the wind and the angle start at their neutral value, where LM's
//! first step is the linear least-squares solution.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::flight::UniformSeries;
use crate::model::effects::EffectsModel;
use crate::model::evaluate::for_each_open_loop_error;
use crate::model::nominal::NominalParams;
use crate::physics::{Effect, EffectName, EffectSet};

/// How a fit ended (a numerical outcome, not an error).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitStatus {
    /// The relative cost decrease fell below the tolerance.
    Converged,
    /// The iteration limit was reached first.
    MaxIterations,
    /// No step along the damped direction lowered the cost.
    Stalled,
}

/// The result of fitting a set of effects.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOutcome {
    /// The effects with fitted parameters, in the order given.
    pub effects: Vec<Effect>,
    /// Residual sum of squares of the velocity errors, (m/s)².
    pub rss: f64,
    /// Number of residuals (2 per simulated step).
    pub n_residuals: usize,
    /// Number of fitted parameters.
    pub n_params: usize,
    /// How the minimiser ended.
    pub status: FitStatus,
}

impl FitOutcome {
    /// Bayesian information criterion under i.i.d. Gaussian residuals:
    /// `n ln(RSS/n) + p ln n`.
    pub fn bic(&self) -> f64 {
        let n = self.n_residuals.max(1) as f64;
        n * (self.rss.max(f64::MIN_POSITIVE) / n).ln() + self.n_params as f64 * n.ln()
    }
}

/// The data and window layout a fit runs on.
#[derive(Debug, Clone)]
pub struct FitProblem<'a> {
    /// The measured flight.
    pub flight: &'a UniformSeries,
    /// Nominal time constants the effects are added to.
    pub nominal: NominalParams,
    /// Effects of the starting model, held fixed (fitted effects are added to them).
    pub base: EffectSet,
    /// Window start samples (inside the fitting part of the flight).
    pub starts: Vec<usize>,
    /// Window length, steps.
    pub horizon: usize,
    /// Upper bound on a fitted input delay, s.
    pub max_delay_secs: f64,
}

impl FitProblem<'_> {
    /// The model for the base effects plus `effects`, or `None` if a parameter is invalid.
    pub fn model(&self, effects: &[Effect]) -> Option<EffectsModel> {
        let all = self.base.iter().chain(effects).copied();
        EffectsModel::new(self.nominal, all, self.flight.dt_secs()).ok()
    }

    /// Residuals of `effects` into `out`; false if the parameters are invalid.
    pub fn residuals(&self, effects: &[Effect], out: &mut Vec<f64>) -> bool {
        match self.model(effects) {
            Some(m) => {
                velocity_residuals(&m, self.flight, &self.starts, self.horizon, out);
                out.iter().all(|r| r.is_finite())
            }
            None => false,
        }
    }

    /// RSS of `effects` (infinite if the parameters are invalid).
    pub fn rss(&self, effects: &[Effect]) -> f64 {
        let mut buf = Vec::new();
        if self.residuals(effects, &mut buf) {
            buf.iter().map(|r| r * r).sum()
        } else {
            f64::INFINITY
        }
    }
}

/// Velocity errors of `model` over open-loop windows, flattened as
/// `[e_vx, e_vy]` per step per window: the residual vector the fits minimise.
fn velocity_residuals(
    model: &EffectsModel,
    flight: &UniformSeries,
    starts: &[usize],
    horizon: usize,
    out: &mut Vec<f64>,
) {
    out.clear();
    for_each_open_loop_error(model, flight, starts, horizon, |e| {
        out.push(e[2]);
        out.push(e[3]);
    });
}

/// How a parameter's physical range is mapped onto the unconstrained line LM works on.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Transform {
    /// Any finite value; `scale` is the typical magnitude (the difference step).
    Identity { scale: f64 },
    /// `lo + e^z`: values above `lo`.
    Log { lo: f64 },
    /// `lo + (hi − lo)/(1 + e^{−z})`: values inside `(lo, hi)`.
    Logistic { lo: f64, hi: f64 },
}

impl Transform {
    /// Relative margin a starting value keeps from an open end of its range.
    const MARGIN: f64 = 1e-3;

    fn of(lo: f64, hi: f64, typical: f64) -> Transform {
        match (lo.is_finite(), hi.is_finite()) {
            (true, true) => Transform::Logistic { lo, hi },
            (true, false) => Transform::Log { lo },
            _ => Transform::Identity { scale: typical },
        }
    }

    fn to_physical(self, z: f64) -> f64 {
        match self {
            Transform::Identity { .. } => z,
            Transform::Log { lo } => lo + z.exp(),
            Transform::Logistic { lo, hi } => lo + (hi - lo) / (1.0 + (-z).exp()),
        }
    }

    /// The unconstrained value of `v`, moved inside the range first if it is on or past
    /// an end (a neutral drag of 0, an infinite limit, a delay at its cap).
    fn to_free(self, v: f64, typical: f64) -> f64 {
        match self {
            Transform::Identity { .. } => v,
            Transform::Log { lo } => {
                let above = if v.is_finite() { v - lo } else { 1e3 * typical };
                above.max(Self::MARGIN * typical).ln()
            }
            Transform::Logistic { lo, hi } => {
                let w = hi - lo;
                let v = v.clamp(lo + Self::MARGIN * w, hi - Self::MARGIN * w);
                ((v - lo) / (hi - v)).ln()
            }
        }
    }

    /// The forward-difference step in the free coordinate.
    fn step(self, z: f64) -> f64 {
        match self {
            Transform::Identity { scale } => 1e-5 * scale.max(z.abs()),
            Transform::Log { .. } | Transform::Logistic { .. } => 1e-5 * z.abs().max(1.0),
        }
    }
}

/// `(transform, typical)` of each parameter of `effect`: the map from its physical range
/// in the table, the delay's range capped at `max_delay_secs`.
fn param_info(effect: &Effect, max_delay_secs: f64) -> Vec<(Transform, f64)> {
    let name = effect.name();
    name.spec()
        .params
        .iter()
        .map(|p| {
            let (lo, mut hi) = (p.physical.min, p.physical.max);
            if name == EffectName::InputDelay {
                hi = hi.min(max_delay_secs);
            }
            (Transform::of(lo, hi, p.typical), p.typical)
        })
        .collect()
}

fn to_physical(info: &[(Transform, f64)], z: &[f64]) -> Vec<f64> {
    info.iter()
        .zip(z)
        .map(|((t, _), z)| t.to_physical(*z))
        .collect()
}

fn unflatten(template: &[Effect], theta: &[f64]) -> Vec<Effect> {
    let mut at = 0;
    template
        .iter()
        .map(|e| {
            let n = e.params().len();
            let out = e.with_params(&theta[at..at + n]);
            at += n;
            out
        })
        .collect()
}

/// Settings of the minimiser.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitSettings {
    /// Iteration limit (typical 20).
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction (1e-6).
    pub rel_tolerance: f64,
}

impl Default for FitSettings {
    fn default() -> Self {
        Self {
            max_iterations: 20,
            rel_tolerance: 1e-6,
        }
    }
}

/// Fits every parameter of `init` jointly, starting from the given values (moved inside
/// their physical range if they are on or past an end).
pub fn fit(problem: &FitProblem<'_>, init: &[Effect], settings: &FitSettings) -> FitOutcome {
    let info: Vec<(Transform, f64)> = init
        .iter()
        .flat_map(|e| param_info(e, problem.max_delay_secs))
        .collect();
    let mut z: Vec<f64> = init
        .iter()
        .flat_map(|e| e.params())
        .zip(&info)
        .map(|(v, (t, typical))| t.to_free(v, *typical))
        .collect();
    let effects_at = |z: &[f64]| unflatten(init, &to_physical(&info, z));
    let p = z.len();
    let mut r = Vec::new();
    let ok = problem.residuals(&effects_at(&z), &mut r);
    let n = r.len();
    let mut cost: f64 = if ok {
        r.iter().map(|v| v * v).sum()
    } else {
        f64::INFINITY
    };
    let mut status = FitStatus::MaxIterations;
    if p == 0 || !cost.is_finite() {
        return FitOutcome {
            effects: effects_at(&z),
            rss: cost,
            n_residuals: n,
            n_params: p,
            status: if p == 0 {
                FitStatus::Converged
            } else {
                FitStatus::Stalled
            },
        };
    }
    let mut lambda = 1e-3;
    let mut rp = Vec::new();
    for _ in 0..settings.max_iterations {
        // Forward-difference Jacobian in the free coordinates.
        let mut jac = DMatrix::<f64>::zeros(n, p);
        for i in 0..p {
            let h = info[i].0.step(z[i]);
            let mut zp = z.clone();
            zp[i] += h;
            if !problem.residuals(&effects_at(&zp), &mut rp) || rp.len() != n {
                continue;
            }
            for row in 0..n {
                jac[(row, i)] = (rp[row] - r[row]) / h;
            }
        }
        let rv = DVector::from_column_slice(&r);
        let jtj = jac.transpose() * &jac;
        let jtr = jac.transpose() * rv;
        let mut accepted = false;
        for _ in 0..12 {
            let mut a = jtj.clone();
            for i in 0..p {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-12);
            }
            let Some(delta) = a.cholesky().map(|c| c.solve(&(-&jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let trial: Vec<f64> = z.iter().zip(delta.iter()).map(|(t, d)| t + d).collect();
            let mut rt = Vec::new();
            if problem.residuals(&effects_at(&trial), &mut rt) && rt.len() == n {
                let c: f64 = rt.iter().map(|v| v * v).sum();
                if c < cost {
                    let decrease = (cost - c) / cost;
                    z = trial;
                    r = rt;
                    cost = c;
                    lambda = (lambda / 3.0).max(1e-9);
                    accepted = true;
                    if decrease < settings.rel_tolerance {
                        status = FitStatus::Converged;
                    }
                    break;
                }
            }
            lambda *= 4.0;
        }
        if !accepted {
            status = FitStatus::Stalled;
            break;
        }
        if status == FitStatus::Converged {
            break;
        }
    }
    FitOutcome {
        effects: effects_at(&z),
        rss: cost,
        n_residuals: n,
        n_params: p,
        status,
    }
}

/// A starting value for a new candidate `name` added to `current`: a 1-D grid search
/// for the delay, the saturation limit, the time constants, the drags, the loop gain and
/// the feedforward fraction; neutral otherwise.
pub fn initial_guess(problem: &FitProblem<'_>, current: &[Effect], name: EffectName) -> Effect {
    let neutral = Effect::neutral(name, &problem.nominal);
    let grid: Vec<Effect> = match neutral {
        Effect::InputDelay { .. } => {
            let dt = problem.flight.dt_secs();
            let steps = (problem.max_delay_secs / dt).floor() as usize;
            // Every other sample up to 0.1 s, then coarser: delays are found to one step
            // by the grid and refined by LM.
            let stride = (0.02 / dt).round().max(1.0) as usize;
            (1..=steps)
                .step_by(stride)
                .map(|i| Effect::InputDelay {
                    delay_secs: i as f64 * dt,
                })
                .collect()
        }
        Effect::InputSaturation { .. } => {
            let mut mags: Vec<f64> = problem
                .flight
                .inputs()
                .iter()
                .flat_map(|u| [u[0].abs(), u[1].abs()])
                .collect();
            mags.sort_by(f64::total_cmp);
            let q = |f: f64| mags[((mags.len() - 1) as f64 * f) as usize];
            [0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 0.98]
                .iter()
                .map(|&f| Effect::InputSaturation {
                    limit_mps: q(f).max(0.01),
                })
                .collect()
        }
        Effect::TimeConstant {
            tau_x_secs,
            tau_y_secs,
        } => [0.5, 0.7, 0.85, 1.0, 1.2, 1.45, 1.8, 2.3]
            .iter()
            .map(|&f| Effect::TimeConstant {
                tau_x_secs: tau_x_secs * f,
                tau_y_secs: tau_y_secs * f,
            })
            .collect(),
        // A gain below or above one; the grid is equal on both axes, LM separates them.
        Effect::LoopGain { .. } => [0.6, 0.75, 0.9, 1.1, 1.3, 1.6]
            .iter()
            .map(|&k| Effect::LoopGain { kx: k, ky: k })
            .collect(),
        // The feedforward fraction starts off its neutral 0, the end of its range.
        Effect::Feedforward { .. } => [0.05, 0.2, 0.4, 0.6, 0.8, 0.95]
            .iter()
            .map(|&b| Effect::Feedforward {
                beta_x: b,
                beta_y: b,
            })
            .collect(),
        // The limit at quantiles of the loop's logged demand |u − v|/τ (τ in force), as
        // the saturation's at quantiles of the logged commands.
        Effect::AccelerationLimit { .. } => {
            let taus = problem
                .base
                .merged(&EffectSet::new(current.iter().copied()).unwrap_or_default())
                .time_constants(&problem.nominal);
            let tau = [taus.tau_x_secs, taus.tau_y_secs];
            let flight = problem.flight;
            let mut demands: Vec<f64> = flight
                .states()
                .iter()
                .zip(flight.inputs())
                .flat_map(|(x, u)| (0..2).map(move |a| ((u[a] - x[a + 2]) / tau[a]).abs()))
                .collect();
            demands.sort_by(f64::total_cmp);
            let q = |f: f64| demands[((demands.len() - 1) as f64 * f) as usize];
            [0.5, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99]
                .iter()
                .map(|&f| Effect::AccelerationLimit {
                    limit_mps2: q(f).max(0.05),
                })
                .collect()
        }
        // The drags start off their neutral 0 (where the log map is not defined): a
        // grid over the table's search box.
        Effect::LinearDrag { .. } | Effect::QuadraticDrag { .. } => {
            let (lo, hi) = name.spec().params[0].search;
            let typical = name.spec().params[0].typical;
            [0.01, 0.03, 0.1, 0.3, 1.0, 3.0]
                .iter()
                .map(|f| neutral.with_params(&[(f * typical).clamp(lo.max(1e-6), hi)]))
                .collect()
        }
        other => return other,
    };
    let mut best = (f64::INFINITY, neutral);
    for cand in grid {
        let mut effects = current.to_vec();
        effects.push(cand);
        let rss = problem.rss(&effects);
        if rss < best.0 {
            best = (rss, cand);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::evaluate::window_starts;
    use crate::model::{Input, State};
    use crate::physics::rk4;

    /// 20 s at 100 Hz of a velocity loop that speeds up with `+0.5·v|v|`: what a
    /// quadratic drag fit would explain with c = −0.5, an unphysical value.
    fn pushed_flight() -> UniformSeries {
        let dt = 0.01;
        let tau = NominalParams::default().tau_x_secs;
        let mut x = State::zeros();
        let (mut states, mut inputs) = (Vec::new(), Vec::new());
        for k in 0..2000 {
            let t = k as f64 * dt;
            let u = Input::new(0.5 * (0.9 * t).sin(), 0.4 * (0.6 * t).cos());
            states.push(x);
            inputs.push(u);
            let field = |_: f64, s: &State| {
                let acc = |a: usize| (u[a] - s[a + 2]) / tau + 0.5 * s[a + 2] * s[a + 2].abs();
                State::new(s[2], s[3], acc(0), acc(1))
            };
            x = rk4::integrate(&field, t, &x, dt, 0.002);
        }
        UniformSeries::new(dt, states, inputs).unwrap()
    }

    #[test]
    fn a_fit_never_leaves_the_physical_range() {
        let flight = pushed_flight();
        let problem = FitProblem {
            flight: &flight,
            nominal: NominalParams::default(),
            base: EffectSet::none(),
            starts: window_starts(0..flight.len(), 100, 100),
            horizon: 100,
            max_delay_secs: 0.3,
        };
        // The data pull the drag below zero: more drag is worse than none.
        let none = problem.rss(&[Effect::QuadraticDrag { c_per_m: 0.0 }]);
        assert!(problem.rss(&[Effect::QuadraticDrag { c_per_m: 0.1 }]) > none);
        let out = fit(
            &problem,
            &[Effect::QuadraticDrag { c_per_m: 0.3 }],
            &FitSettings::default(),
        );
        let Effect::QuadraticDrag { c_per_m } = out.effects[0] else {
            panic!("{:?}", out.effects)
        };
        assert!((0.0..1e-6).contains(&c_per_m), "fitted c = {c_per_m}");
        out.effects[0].validate().unwrap();
    }
}
