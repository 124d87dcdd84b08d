//! Naming effects: greedy forward selection over the project's candidate effects, scored
//! by BIC, with a stopping rule, then one backward pass.
//!
//! Each round fits every remaining candidate *jointly with the effects already chosen*
//! (so a first pick that stood in for a different effect is corrected when the right one
//! arrives) and takes the candidate with the lowest BIC. It is accepted only if
//!
//! 1. its BIC is below the current model's, and
//! 2. it lowers the residual sum of squares by at least `min_rss_reduction` of the
//!    current value.
//!
//! Rule 2 is there because the BIC assumes independent residuals, and open-loop window
//! residuals are strongly correlated (each window carries its start-state error along),
//! so on its own the BIC would accept effects that explain a fraction of a percent of
//! the noise. A real effect at a magnitude that matters for control removes a large share
//! of the residual; a spurious one removes almost none. When no candidate passes in the
//! first round the verdict is "no significant discrepancy".
//!
//! The backward pass drops any chosen effect whose removal (with the others refitted)
//! raises the RSS by less than `min_rss_reduction`.

use serde::{Deserialize, Serialize};

use crate::physics::{Effect, EffectName};

use super::fit::{FitOutcome, FitProblem, FitSettings, fit, initial_guess};

/// Settings of the selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionSettings {
    /// Least relative RSS reduction for a candidate to be accepted (fraction, typical 0.05).
    pub min_rss_reduction: f64,
    /// Most effects named (typical 4).
    pub max_effects: usize,
    /// Candidate effects (default: all seven).
    pub candidates: Vec<EffectName>,
    /// Minimiser settings.
    pub fit: FitSettings,
}

impl Default for SelectionSettings {
    fn default() -> Self {
        Self {
            min_rss_reduction: 0.05,
            max_effects: 4,
            candidates: EffectName::ALL.to_vec(),
            fit: FitSettings::default(),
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

/// Runs the forward selection and the backward pass.
pub fn select(problem: &FitProblem<'_>, settings: &SelectionSettings) -> Selection {
    let start = fit(problem, &[], &settings.fit);
    let mut current = start.clone();
    let mut rounds = Vec::new();
    let base_names = problem.base.enabled();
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
        };
        let Some(best) = round.candidates.first().cloned() else {
            rounds.push(round);
            break;
        };
        let reduction = (current.rss - best.rss) / current.rss;
        if best.bic < current.bic() && reduction >= settings.min_rss_reduction {
            round.accepted = Some(best.name);
            rounds.push(round);
            current = FitOutcome {
                n_params: best.effects.iter().map(|e| e.params().len()).sum(),
                effects: best.effects,
                rss: best.rss,
                n_residuals: current.n_residuals,
                status: current.status,
            };
        } else {
            rounds.push(round);
            break;
        }
    }
    // Backward pass: drop what the others now explain.
    let mut pruned = Vec::new();
    let mut i = 0;
    while current.effects.len() > 1 && i < current.effects.len() {
        let mut without = current.effects.clone();
        let removed = without.remove(i);
        let refit = fit(problem, &without, &settings.fit);
        if (refit.rss - current.rss) / current.rss < settings.min_rss_reduction {
            pruned.push(removed.name());
            current = refit;
        } else {
            i += 1;
        }
    }
    Selection {
        effects: current.effects,
        rounds,
        pruned,
        rss_start: start.rss,
        rss_final: current.rss,
    }
}
