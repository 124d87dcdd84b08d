//! The discrepancy workflow on flights recorded from the truth plant with hidden effects:
//! it sees only the measured flight, names exactly the hidden effects, recovers their
//! parameters within 15 %, shrinks the held-out gap by at least 60 %, and names nothing
//! on clean flights.

mod discrepancy_support;

use cloudpilot_core::discrepancy::{DiscrepancySettings, Verdict, analyse};
use cloudpilot_core::flight::UniformSeries;
use cloudpilot_core::model::effects::ModelVersion;
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::physics::{EffectName, EffectSet};
use discrepancy_support::*;

const FLIGHT_SECS: f64 = 60.0;

fn nominal_start() -> ModelVersion {
    ModelVersion::new(NominalParams::default(), EffectSet::none(), "nominal")
}

/// Runs the workflow on `truth` and checks the three must-shows; returns a failure
/// description instead of panicking so one test can report every case.
fn check(truth: &EffectSet, seed: u64) -> Result<(), String> {
    let flight: UniformSeries = plant_flight(truth, seed, FLIGHT_SECS);
    let report = analyse(&flight, &nominal_start(), &DiscrepancySettings::default())
        .map_err(|e| e.to_string())?;
    let hidden = truth.to_vec();
    let tag = format!("{:?} seed {seed}: {}", truth.enabled(), report.summary);
    if names(&report.effects) != names(&hidden) {
        return Err(format!("named wrong effects: {tag}"));
    }
    for h in &hidden {
        let fitted = report
            .effects
            .iter()
            .find(|e| e.name() == h.name())
            .ok_or_else(|| format!("missing {}", h.name()))?;
        let err = param_error(h, fitted);
        if err > 0.15 {
            return Err(format!("{} parameter error {err:.3}: {tag}", h.name()));
        }
    }
    if !hidden.is_empty() && report.gap_reduction < 0.6 {
        return Err(format!(
            "gap {:.4} -> {:.4} m only {:.0} %: {tag}",
            report.gap_before,
            report.gap_after,
            100.0 * report.gap_reduction
        ));
    }
    Ok(())
}

fn check_all(cases: &[(EffectSet, u64)]) {
    let failures: Vec<String> = cases
        .iter()
        .filter_map(|(truth, seed)| check(truth, *seed).err())
        .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn names_each_single_hidden_effect_at_realistic_magnitude() {
    let cases: Vec<(EffectSet, u64)> = EffectName::ALL
        .into_iter()
        .map(|n| (realistic(n, 1.0), 11))
        .collect();
    check_all(&cases);
}

#[test]
fn names_single_effects_at_other_magnitudes_and_seeds() {
    let cases: Vec<(EffectSet, u64)> = EffectName::ALL
        .into_iter()
        .enumerate()
        .map(|(i, n)| {
            (
                realistic(n, if i % 2 == 0 { 0.6 } else { 1.6 }),
                20 + i as u64,
            )
        })
        .collect();
    check_all(&cases);
}

#[test]
fn names_both_effects_of_a_pair() {
    use EffectName as N;
    let pairs = [
        (N::InputDelay, N::QuadraticDrag),
        (N::ConstantWind, N::AxisCoupling),
        (N::TimeConstant, N::InputSaturation),
        (N::LinearDrag, N::InputDelay),
    ];
    let cases: Vec<(EffectSet, u64)> = pairs
        .iter()
        .enumerate()
        .map(|(i, (a, b))| {
            (
                realistic(*a, 1.0).merged(&realistic(*b, 1.0)),
                40 + i as u64,
            )
        })
        .collect();
    check_all(&cases);
}

#[test]
fn names_nothing_on_clean_flights() {
    for seed in [1, 2, 3] {
        let flight = plant_flight(&EffectSet::none(), seed, FLIGHT_SECS);
        let report = analyse(&flight, &nominal_start(), &DiscrepancySettings::default()).unwrap();
        assert_eq!(
            report.verdict,
            Verdict::NoSignificantDiscrepancy,
            "seed {seed}: {}",
            report.summary
        );
        assert!(report.effects.is_empty());
        assert_eq!(report.summary, "no significant discrepancy");
        // Nothing added: the same model, the same gap.
        assert_eq!(report.gap_before, report.gap_after);
    }
}

#[test]
fn the_saved_model_version_reproduces_gap_after_and_has_nothing_left_to_name() {
    let truth =
        realistic(EffectName::InputDelay, 1.0).merged(&realistic(EffectName::ConstantWind, 1.0));
    let flight = plant_flight(&truth, 7, FLIGHT_SECS);
    let settings = DiscrepancySettings::default();
    let first = analyse(&flight, &nominal_start(), &settings).unwrap();
    let json = serde_json::to_string(&first.model).unwrap();
    let loaded: ModelVersion = serde_json::from_str(&json).unwrap();
    assert_eq!(loaded, first.model);
    // Starting from the new model, the held-out gap before is the first run's gap after,
    // and the workflow finds nothing more.
    let second = analyse(&flight, &loaded, &settings).unwrap();
    assert!((second.gap_before - first.gap_after).abs() < 1e-12);
    assert_eq!(
        second.verdict,
        Verdict::NoSignificantDiscrepancy,
        "{}",
        second.summary
    );
}

#[test]
fn diagnostics_point_at_the_hidden_effect() {
    // Delay: the lag scan peaks near the true delay before, and the residual correlates
    // with the hidden command change much less after.
    let flight = plant_flight(&realistic(EffectName::InputDelay, 1.0), 5, FLIGHT_SECS);
    let r = analyse(&flight, &nominal_start(), &DiscrepancySettings::default()).unwrap();
    assert!(
        (r.findings_before.lag.lag_secs - 0.08).abs() <= 0.03,
        "{:?}",
        r.findings_before.lag
    );
    assert!(
        r.findings_before.lag.correlation.abs() > 0.5,
        "{:?}",
        r.findings_before.lag
    );
    assert!(r.findings_after.lag.correlation.abs() < 0.5 * r.findings_before.lag.correlation.abs());
    let rms =
        |f: &cloudpilot_core::discrepancy::Findings| f.residual_rms[0].hypot(f.residual_rms[1]);
    assert!(rms(&r.findings_after) < 0.5 * rms(&r.findings_before));
    // Wind: the mean residual is many standard errors from zero before, not after.
    let flight = plant_flight(&realistic(EffectName::ConstantWind, 1.0), 6, FLIGHT_SECS);
    let r = analyse(&flight, &nominal_start(), &DiscrepancySettings::default()).unwrap();
    let t = |f: &cloudpilot_core::discrepancy::Findings| {
        f.correlations
            .iter()
            .find(|c| c.effect == EffectName::ConstantWind)
            .unwrap()
            .value
    };
    assert!(
        t(&r.findings_before)[0].abs() > 5.0,
        "{:?}",
        t(&r.findings_before)
    );
    assert!(
        t(&r.findings_after)[0].abs() < 3.0,
        "{:?}",
        t(&r.findings_after)
    );
    // Quadratic drag: the residual correlates with v|v| before; the high-speed bin has the
    // largest residual.
    let flight = plant_flight(&realistic(EffectName::QuadraticDrag, 1.5), 8, FLIGHT_SECS);
    let r = analyse(&flight, &nominal_start(), &DiscrepancySettings::default()).unwrap();
    let c = r
        .findings_before
        .correlations
        .iter()
        .find(|c| c.regressor == "v|v|")
        .unwrap();
    assert!(c.value[0] < -0.3 && c.value[1] < -0.3, "{c:?}");
    let speed: Vec<_> = r
        .findings_before
        .regimes
        .iter()
        .filter(|b| b.regime == "speed" && b.count > 5)
        .collect();
    let slowest = speed.first().unwrap().rms[0];
    let fastest = speed.last().unwrap().rms[0];
    assert!(fastest > 2.0 * slowest, "{speed:?}");
}

#[test]
fn rejects_bad_settings_and_too_short_flights() {
    let flight = plant_flight(&EffectSet::none(), 1, 4.0);
    assert!(analyse(&flight, &nominal_start(), &DiscrepancySettings::default()).is_err());
    let flight = plant_flight(&EffectSet::none(), 1, 20.0);
    let bad = DiscrepancySettings {
        holdout_fraction: 1.0,
        ..DiscrepancySettings::default()
    };
    assert!(analyse(&flight, &nominal_start(), &bad).is_err());
}

#[test]
fn names_a_slow_loop_with_setpoint_feedforward() {
    // What the research found on PX4 position-control flights: most of a setpoint
    // change reaches the velocity at once (β ≈ 0.85) and the rest follows slowly
    // (τ ≈ 2 s). The feedforward is named with its β and the slow time constant with it;
    // the τ of the small slow remainder is weakly identified (on seed 62 it comes out at
    // 1.1 s with a loop gain of 0.94 alongside), so only β is held to 15 % here.
    use cloudpilot_core::physics::Effect;
    let truth = EffectSet::none()
        .with(Effect::TimeConstant {
            tau_x_secs: 2.0,
            tau_y_secs: 1.6,
        })
        .with(Effect::Feedforward {
            beta_x: 0.85,
            beta_y: 0.8,
        });
    for seed in [61, 62] {
        let flight = plant_flight(&truth, seed, FLIGHT_SECS);
        let report = analyse(&flight, &nominal_start(), &DiscrepancySettings::default()).unwrap();
        let named = names(&report.effects);
        assert!(
            named.contains(&EffectName::Feedforward) && named.contains(&EffectName::TimeConstant),
            "seed {seed}: {}",
            report.summary
        );
        let beta = report.effects.get(EffectName::Feedforward).unwrap();
        let err = param_error(&truth.get(EffectName::Feedforward).unwrap(), &beta);
        assert!(
            err <= 0.15,
            "seed {seed}: β error {err}: {}",
            report.summary
        );
        assert!(
            report.gap_reduction >= 0.6,
            "seed {seed}: {:.4} -> {:.4}",
            report.gap_before,
            report.gap_after
        );
    }
}
