//! The discrepancy workflow in the open world: the truth plant holds effects outside the
//! library (`sim::plant::external`). The workflow must say what is unexplained and what
//! it depends on, must not name a library effect that does not belong, and must keep
//! saying nothing on a clean flight.

mod discrepancy_support;

use std::sync::Arc;

use cloudpilot_core::discrepancy::unexplained::Variable;
use cloudpilot_core::discrepancy::{DiscrepancyReport, DiscrepancySettings, Verdict, analyse};
use cloudpilot_core::flight::UniformSeries;
use cloudpilot_core::model::effects::ModelVersion;
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::model::{Input, State};
use cloudpilot_core::physics::{Effect, EffectName, EffectSet};
use cloudpilot_core::sim::plant::{
    ExternalEffect, Plant, PlantSettings, excitation_commands, record_plant_flight,
};
use discrepancy_support::{RATE_HZ, names, plant_flight};

const FLIGHT_SECS: f64 = 60.0;

/// A wind that grows steadily during the flight: `a_x = rate · t`.
#[derive(Debug)]
struct DriftingWind {
    rate_mps3: f64,
}

impl ExternalEffect for DriftingWind {
    fn acceleration_mps2(&self, t_secs: f64, _x: &State) -> Input {
        Input::new(self.rate_mps3 * t_secs, 0.0)
    }
}

/// A wind field that pushes back towards the y = 0 line: `a_y = −k · y`.
#[derive(Debug)]
struct WindField {
    k_per_sec2: f64,
}

impl ExternalEffect for WindField {
    fn acceleration_mps2(&self, _t_secs: f64, x: &State) -> Input {
        Input::new(0.0, -self.k_per_sec2 * x[1])
    }
}

fn open_world_flight(effect: Arc<dyn ExternalEffect>, seed: u64) -> UniformSeries {
    let plant = Plant::new(
        PlantSettings::with_effects(EffectSet::none()),
        State::zeros(),
        seed.wrapping_add(1000),
    )
    .expect("valid plant settings")
    .with_external_effect(effect);
    let excitation = excitation_commands(seed, FLIGHT_SECS, 0.6);
    let flight = record_plant_flight(
        plant,
        &mut |t, x| excitation.command(t, x),
        FLIGHT_SECS,
        RATE_HZ,
    )
    .expect("valid recording settings");
    UniformSeries::from_flight(&flight).expect("recorded flights are uniform")
}

fn run(flight: &UniformSeries) -> DiscrepancyReport {
    let start = ModelVersion::new(NominalParams::default(), EffectSet::none(), "nominal");
    analyse(flight, &start, &DiscrepancySettings::default()).expect("a 60 s flight is analysable")
}

#[test]
fn a_drifting_wind_is_unexplained_and_depends_on_time() {
    for seed in [1, 2] {
        let report = run(&open_world_flight(
            Arc::new(DriftingWind { rate_mps3: 0.002 }),
            seed,
        ));
        let tag = format!("seed {seed}: {}", report.summary);
        assert_eq!(report.verdict, Verdict::PartiallyExplained, "{tag}");
        let u = report.unexplained.as_ref().unwrap();
        assert_eq!(u.depends_on.first(), Some(&Variable::Time), "{tag}");
        assert!(u.per_axis.vx.time > u.per_axis.vy.time, "{tag}");
        // A constant wind is the drift's mean, a partial but true part of it; nothing
        // else belongs.
        assert!(
            names(&report.effects)
                .iter()
                .all(|n| *n == EffectName::ConstantWind),
            "{tag}"
        );
        assert!(report.gap_after <= report.gap_before, "{tag}");
        // The windowed refits see the trend itself.
        let drift = report
            .drift
            .as_ref()
            .unwrap_or_else(|| panic!("no drift: {tag}"));
        assert!(drift.p_value[0] < 0.01, "{tag}: {drift:?}");
        assert!(
            (drift.rate_mps3[0] / 0.002 - 1.0).abs() < 0.3,
            "{tag}: {drift:?}"
        );
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["verdict"], "partially_explained");
        assert_eq!(json["unexplained"]["depends_on"][0], "time");
    }
}

#[test]
fn a_wind_field_is_unexplained_and_depends_on_position() {
    for seed in [1, 2, 3] {
        let report = run(&open_world_flight(
            Arc::new(WindField { k_per_sec2: 0.4 }),
            seed,
        ));
        let tag = format!("seed {seed}: {}", report.summary);
        assert_eq!(report.verdict, Verdict::PartiallyExplained, "{tag}");
        let u = report.unexplained.as_ref().unwrap();
        assert_eq!(u.depends_on.first(), Some(&Variable::Position), "{tag}");
        assert!(u.per_axis.vy.position > u.per_axis.vx.position, "{tag}");
        // A field is no library effect. What may be adopted is a slightly different time
        // constant on the field's axis: a spring-like field shortens the loop's response,
        // and the gate adopts a stand-in only where it predicts out-of-fold windows
        // better. It must stay a small correction that leaves position unexplained.
        for e in &report.effects {
            let Effect::TimeConstant {
                tau_x_secs,
                tau_y_secs,
            } = *e
            else {
                panic!("falsely named {e:?}: {tag}");
            };
            let nominal = NominalParams::default();
            assert!((tau_x_secs / nominal.tau_x_secs - 1.0).abs() < 0.1, "{tag}");
            assert!((tau_y_secs / nominal.tau_y_secs - 1.0).abs() < 0.1, "{tag}");
        }
        assert!(report.gap_after <= report.gap_before, "{tag}");
    }
}

#[test]
fn a_clean_flight_has_nothing_unexplained() {
    for seed in [1, 2, 3] {
        let report = run(&plant_flight(&EffectSet::none(), seed, FLIGHT_SECS));
        assert_eq!(
            report.verdict,
            Verdict::NoSignificantDiscrepancy,
            "seed {seed}: {}",
            report.summary
        );
        assert!(report.unexplained.is_none());
        assert!(report.drift.is_none(), "seed {seed}: {:?}", report.drift);
    }
}
