//! Naming effects: greedy forward selection over the project's candidate effects, each
//! step gated on data the candidate was not fitted on, then a backward pass.
//!
//! Each round fits every remaining candidate *jointly with the effects already chosen*
//! (so a first pick that stood in for a different effect is corrected when the right one
//! arrives) and proposes the candidate with the lowest BIC on the fit part, if
//!
//! 1. its BIC is below the current model's, and
//! 2. it lowers the residual sum of squares by at least `min_rss_reduction` of the
//!    current value.
//!
//! The BIC assumes independent residuals, and open-loop window residuals are strongly
//! correlated (each window carries its start-state error along), so on its own it accepts
//! stand-ins that fit the fit part's correlated residual and do not transfer. A proposal
//! is therefore **adopted** only if it passes the adoption check ([`super::adopt`]):
//! whole-flight out-of-fold losses, a Diebold–Mariano test against the current set, the
//! effect-size floor, and the held-out veto. The first rejection is followed by one
//! pair step ([`PairStep`]: the refused candidate together with each other one, the best
//! pair proposed under the same rules); the next rejection ends the search (a short
//! fixed sequence of tests, each at the full level); every rejected proposal is listed
//! with its reason. When nothing is adopted the verdict is "no significant discrepancy".
//!
//! The backward pass drops any adopted effect left at its neutral value (a drag fitted
//! towards 0, a delay below half a step) or whose removal (with the others refitted)
//! raises the RSS by less than `min_rss_reduction`; the pruned set is kept only if its
//! held-out gap is not larger than the starting model's.

use serde::{Deserialize, Serialize};

use crate::physics::{Effect, EffectName};

use super::adopt::{AdoptionCheck, AdoptionLayout, AdoptionSettings, Rejection};
use super::fit::{FitOutcome, FitProblem, FitSettings, fit, initial_guess};

/// Settings of the selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionSettings {
    /// Least relative RSS reduction for a candidate to be accepted (fraction, typical 0.05).
    pub min_rss_reduction: f64,
    /// Most effects named (typical 4).
    pub max_effects: usize,
    /// Candidate effects (default: the whole library).
    pub candidates: Vec<EffectName>,
    /// Minimiser settings.
    pub fit: FitSettings,
    /// The adoption check every proposal must pass.
    pub adoption: AdoptionSettings,
}

impl Default for SelectionSettings {
    fn default() -> Self {
        Self {
            min_rss_reduction: 0.05,
            max_effects: 4,
            candidates: EffectName::ALL.to_vec(),
            fit: FitSettings::default(),
            adoption: AdoptionSettings::default(),
        }
    }
}

/// One candidate's score in a round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateScore {
    /// The candidate's name.
    pub name: EffectName,
    /// The fitted effects (chosen so far + this candidate).
    pub effects: Vec<Effect>,
    /// Velocity residual sum of squares, (m/s)².
    pub rss: f64,
    /// BIC.
    pub bic: f64,
}

/// One round of the forward selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionRound {
    /// RSS of the model before this round, (m/s)².
    pub rss_before: f64,
    /// BIC before this round.
    pub bic_before: f64,
    /// Every candidate tried, best first.
    pub candidates: Vec<CandidateScore>,
    /// The accepted candidate, if any.
    pub accepted: Option<EffectName>,
    /// The adoption check of this round's proposal (`None`: nothing proposed).
    pub check: Option<AdoptionCheck>,
}

/// A candidate that was not adopted, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RejectedCandidate {
    /// The candidate's name.
    pub name: EffectName,
    /// Its parameters as fitted on the fit part (with the effects adopted before it).
    pub effect: Effect,
    /// Which test refused it.
    pub reason: Rejection,
    /// One-sided p-value of the out-of-fold test (`None`: refused on the fit part).
    pub p_value: Option<f64>,
    /// Relative reduction of the mean out-of-fold loss (`None`: refused on the fit part);
    /// for a fit-part refusal the relative RSS reduction is in `rss_reduction`.
    pub gain: Option<f64>,
    /// Relative reduction of the fit part's RSS.
    pub rss_reduction: f64,
    /// Held-out gap of the current model and of the candidate, m (`None`: not tested).
    pub held_out_m: Option<(f64, f64)>,
    /// The candidate it was proposed together with (a pair step), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub with: Option<EffectName>,
}

/// The outcome of the selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// The named effects with fitted parameters (empty: no significant discrepancy).
    pub effects: Vec<Effect>,
    /// The forward rounds.
    pub rounds: Vec<SelectionRound>,
    /// Effects dropped by the backward pass.
    pub pruned: Vec<EffectName>,
    /// Candidates not adopted, in the order they were refused.
    pub rejected: Vec<RejectedCandidate>,
    /// RSS of the starting model, (m/s)².
    pub rss_start: f64,
    /// RSS of the final model, (m/s)².
    pub rss_final: f64,
}

fn score(name: EffectName, outcome: FitOutcome) -> CandidateScore {
    CandidateScore {
        name,
        bic: outcome.bic(),
        rss: outcome.rss,
        effects: outcome.effects,
    }
}

/// Whether every parameter of `effect` is at (or within a negligible distance of) its
/// neutral value: a hundredth of its typical magnitude, a delay below half a step, a
/// limit above every logged command.
fn is_neutral(effect: &Effect, problem: &FitProblem<'_>) -> bool {
    let name = effect.name();
    let dt = problem.flight.dt_secs();
    let max_input = problem
        .flight
        .inputs()
        .iter()
        .map(|u| u[0].abs().max(u[1].abs()))
        .fold(0.0, f64::max);
    // The largest loop demand |u − v|/τ of the flight under the nominal time constants.
    let tau = [problem.nominal.tau_x_secs, problem.nominal.tau_y_secs];
    let max_demand = problem
        .flight
        .states()
        .iter()
        .zip(problem.flight.inputs())
        .flat_map(|(x, u)| (0..2).map(move |a| ((u[a] - x[a + 2]) / tau[a]).abs()))
        .fold(0.0, f64::max);
    name.spec()
        .params
        .iter()
        .zip(effect.params())
        .all(|(spec, v)| match name {
            EffectName::InputDelay => v < 0.5 * dt,
            EffectName::InputSaturation => v > max_input,
            EffectName::AccelerationLimit => v > max_demand,
            _ => {
                let n = spec.neutral.value(&problem.nominal);
                (v - n).abs() < 0.01 * spec.typical.max(n.abs())
            }
        })
}

/// The pair step: when a round's best single candidate is refused, the best two-effect
/// extension made of it and one other remaining candidate is proposed once, under the
/// same fit-part rule and the same gate. Some effects only transfer together (a
/// feedforward fraction and the time constant of the rest of the response: either alone
/// is a stand-in for the pair), and a forward search that stops at the first refusal
/// never reaches them.
struct PairStep<'a, 'p> {
    problem: &'a FitProblem<'p>,
    settings: &'a SelectionSettings,
    layout: &'a AdoptionLayout,
    base_names: &'a [EffectName],
}

impl PairStep<'_, '_> {
    /// The new current set, its out-of-fold losses and held-out gap, if the pair is
    /// adopted; its round and any refusal are recorded either way.
    fn run(
        &self,
        (current, current_oof, current_held_out): (&FitOutcome, &[f64], f64),
        refused: &CandidateScore,
        rounds: &mut Vec<SelectionRound>,
        rejected: &mut Vec<RejectedCandidate>,
    ) -> Option<(FitOutcome, Vec<f64>, f64)> {
        let (problem, settings) = (self.problem, self.settings);
        let first = *refused.effects.last()?;
        let mut candidates: Vec<CandidateScore> = settings
            .candidates
            .iter()
            .filter(|name| {
                **name != refused.name
                    && !self.base_names.contains(name)
                    && !current.effects.iter().any(|e| e.name() == **name)
            })
            .map(|&name| {
                let mut with_first = current.effects.clone();
                with_first.push(first);
                let guess = initial_guess(problem, &with_first, name);
                with_first.push(guess);
                score(name, fit(problem, &with_first, &settings.fit))
            })
            .collect();
        candidates.sort_by(|a, b| a.bic.total_cmp(&b.bic));
        let mut round = SelectionRound {
            rss_before: current.rss,
            bic_before: current.bic(),
            candidates,
            accepted: None,
            check: None,
        };
        let best = round.candidates.first().cloned()?;
        let reduction = (current.rss - best.rss) / current.rss;
        let partner = *best.effects.last()?;
        let refusal = |reason, check: Option<&AdoptionCheck>| RejectedCandidate {
            name: best.name,
            effect: partner,
            reason,
            p_value: check.map(|c| c.out_of_fold.p_value),
            gain: check.map(|c| c.gain),
            rss_reduction: reduction,
            held_out_m: check.map(|c| (c.held_out_current_m, c.held_out_candidate_m)),
            with: Some(refused.name),
        };
        if !(best.bic < current.bic() && reduction >= settings.min_rss_reduction) {
            rejected.push(refusal(Rejection::InSample, None));
            rounds.push(round);
            return None;
        }
        let candidate_oof = self
            .layout
            .out_of_fold_losses(problem, &best.effects, &settings.fit);
        let candidate_held_out = problem.model(&best.effects).map_or(f64::INFINITY, |m| {
            self.layout.held_out_gap_m(&m, problem.flight)
        });
        let check = self.layout.check(
            current_oof,
            &candidate_oof,
            current_held_out,
            candidate_held_out,
        );
        round.check = Some(check.clone());
        if let Some(reason) = check.rejection {
            rejected.push(refusal(reason, Some(&check)));
            rounds.push(round);
            return None;
        }
        round.accepted = Some(best.name);
        rounds.push(round);
        let adopted = FitOutcome {
            n_params: best.effects.iter().map(|e| e.params().len()).sum(),
            effects: best.effects,
            rss: best.rss,
            n_residuals: current.n_residuals,
            status: current.status,
        };
        Some((adopted, candidate_oof, candidate_held_out))
    }
}

/// Runs the gated forward selection and the backward pass; `held_out` are the gap
/// windows (of `gap_horizon` steps) of the held-out part.
pub fn select(
    problem: &FitProblem<'_>,
    held_out: Vec<usize>,
    gap_horizon: usize,
    settings: &SelectionSettings,
) -> Selection {
    let layout = AdoptionLayout::new(
        problem.flight,
        problem.horizon,
        held_out,
        gap_horizon,
        &settings.adoption,
    );
    let held_out_of = |effects: &[Effect]| {
        problem
            .model(effects)
            .map_or(f64::INFINITY, |m| layout.held_out_gap_m(&m, problem.flight))
    };
    let start = fit(problem, &[], &settings.fit);
    let held_out_start = held_out_of(&[]);
    let mut current = start.clone();
    let mut current_oof = layout.out_of_fold_losses(problem, &[], &settings.fit);
    let mut current_held_out = held_out_start;
    let mut rounds = Vec::new();
    let mut rejected = Vec::new();
    let base_names = problem.base.enabled();
    let mut pair_tried = false;
    while current.effects.len() < settings.max_effects {
        let mut candidates: Vec<CandidateScore> = settings
            .candidates
            .iter()
            .filter(|name| {
                !base_names.contains(name) && !current.effects.iter().any(|e| e.name() == **name)
            })
            .map(|&name| {
                let guess = initial_guess(problem, &current.effects, name);
                let mut init = current.effects.clone();
                init.push(guess);
                score(name, fit(problem, &init, &settings.fit))
            })
            .collect();
        candidates.sort_by(|a, b| a.bic.total_cmp(&b.bic));
        let mut round = SelectionRound {
            rss_before: current.rss,
            bic_before: current.bic(),
            candidates,
            accepted: None,
            check: None,
        };
        let Some(best) = round.candidates.first().cloned() else {
            rounds.push(round);
            break;
        };
        let reduction = (current.rss - best.rss) / current.rss;
        let new_effect = best.effects.last().copied();
        if !(best.bic < current.bic() && reduction >= settings.min_rss_reduction) {
            if let Some(effect) = new_effect {
                rejected.push(RejectedCandidate {
                    name: best.name,
                    effect,
                    reason: Rejection::InSample,
                    p_value: None,
                    gain: None,
                    rss_reduction: reduction,
                    held_out_m: None,
                    with: None,
                });
            }
            rounds.push(round);
            if pair_tried || current.effects.len() + 2 > settings.max_effects {
                break;
            }
            pair_tried = true;
            let ctx = PairStep {
                problem,
                settings,
                layout: &layout,
                base_names: &base_names,
            };
            match ctx.run(
                (&current, &current_oof, current_held_out),
                &best,
                &mut rounds,
                &mut rejected,
            ) {
                Some(next) => {
                    (current, current_oof, current_held_out) = next;
                    continue;
                }
                None => break,
            }
        }
        let candidate_oof = layout.out_of_fold_losses(problem, &best.effects, &settings.fit);
        let candidate_held_out = held_out_of(&best.effects);
        let check = layout.check(
            &current_oof,
            &candidate_oof,
            current_held_out,
            candidate_held_out,
        );
        round.check = Some(check.clone());
        if let Some(reason) = check.rejection {
            if let Some(effect) = new_effect {
                rejected.push(RejectedCandidate {
                    name: best.name,
                    effect,
                    reason,
                    p_value: Some(check.out_of_fold.p_value),
                    gain: Some(check.gain),
                    rss_reduction: reduction,
                    held_out_m: Some((check.held_out_current_m, check.held_out_candidate_m)),
                    with: None,
                });
            }
            rounds.push(round);
            if pair_tried || current.effects.len() + 2 > settings.max_effects {
                break;
            }
            pair_tried = true;
            let ctx = PairStep {
                problem,
                settings,
                layout: &layout,
                base_names: &base_names,
            };
            match ctx.run(
                (&current, &current_oof, current_held_out),
                &best,
                &mut rounds,
                &mut rejected,
            ) {
                Some(next) => {
                    (current, current_oof, current_held_out) = next;
                    continue;
                }
                None => break,
            }
        }
        round.accepted = Some(best.name);
        rounds.push(round);
        current = FitOutcome {
            n_params: best.effects.iter().map(|e| e.params().len()).sum(),
            effects: best.effects,
            rss: best.rss,
            n_residuals: current.n_residuals,
            status: current.status,
        };
        current_oof = candidate_oof;
        current_held_out = candidate_held_out;
    }
    // Backward pass: drop what sits at its neutral value or what the others now explain.
    let adopted = current.clone();
    let mut pruned = Vec::new();
    let mut i = 0;
    while !current.effects.is_empty() && i < current.effects.len() {
        let neutral = is_neutral(&current.effects[i], problem);
        if !neutral && current.effects.len() == 1 {
            break;
        }
        let mut without = current.effects.clone();
        let removed = without.remove(i);
        let refit = fit(problem, &without, &settings.fit);
        if neutral || (refit.rss - current.rss) / current.rss < settings.min_rss_reduction {
            pruned.push(removed.name());
            current = refit;
        } else {
            i += 1;
        }
    }
    let pruned_held_out = held_out_of(&current.effects);
    if !pruned.is_empty()
        && !matches!(
            pruned_held_out.partial_cmp(&held_out_start),
            Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
        )
    {
        pruned.clear();
        current = adopted;
    }
    Selection {
        effects: current.effects,
        rounds,
        pruned,
        rejected,
        rss_start: start.rss,
        rss_final: current.rss,
    }
}
