//! Detectability limits: the smallest magnitude of each library effect that the
//! discrepancy workflow names correctly (that effect alone, its parameters within 15 %)
//! on 60 s flights of the truth plant at the default noise (100 Hz mocap, IMU-aided
//! Kalman filter, closed-loop excitation up to ±0.6 m/s).
//!
//! The sweep prints the table of docs/discrepancy.md:
//!
//! ```text
//! cargo test --release -p cloudpilot-core --test discrepancy_detectability -- --ignored --nocapture
//! ```
//!
//! The other tests pin the new effects' limits: named on every seed above the limit,
//! nothing adopted at zero.

mod discrepancy_support;

use cloudpilot_core::discrepancy::{DiscrepancyReport, DiscrepancySettings, Verdict, analyse};
use cloudpilot_core::model::effects::ModelVersion;
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::physics::{Effect, EffectName, EffectSet};
use discrepancy_support::{names, param_error, plant_flight};

const FLIGHT_SECS: f64 = 60.0;
const SEEDS: [u64; 3] = [1, 2, 3];

/// The effect `name` at magnitude `m`, in the unit [`magnitude_label`] gives.
fn at_magnitude(name: EffectName, m: f64) -> Effect {
    let nominal = NominalParams::default();
    match name {
        // τ = nominal·(1 + m) on both axes.
        EffectName::TimeConstant => Effect::TimeConstant {
            tau_x_secs: nominal.tau_x_secs * (1.0 + m),
            tau_y_secs: nominal.tau_y_secs * (1.0 + m),
        },
        EffectName::LinearDrag => Effect::LinearDrag { c_per_sec: m },
        EffectName::QuadraticDrag => Effect::QuadraticDrag { c_per_m: m },
        EffectName::ConstantWind => Effect::ConstantWind {
            ax_mps2: m,
            ay_mps2: -m,
        },
        EffectName::InputDelay => Effect::InputDelay { delay_secs: m },
        // The limit is 0.6 m/s (the excitation's largest command) minus m.
        EffectName::InputSaturation => Effect::InputSaturation { limit_mps: 0.6 - m },
        EffectName::AxisCoupling => Effect::AxisCoupling { angle_rad: m },
        EffectName::LoopGain => Effect::LoopGain {
            kx: 1.0 - m,
            ky: 1.0 - m,
        },
        EffectName::Feedforward => Effect::Feedforward {
            beta_x: m,
            beta_y: m,
        },
        // The strength of a limit is its inverse: a = 1/m (no limit at m = 0).
        EffectName::AccelerationLimit => Effect::AccelerationLimit {
            limit_mps2: 1.0 / m,
        },
    }
}

/// What the table's magnitude is for `name`.
fn magnitude_label(name: EffectName) -> &'static str {
    match name {
        EffectName::TimeConstant => "tau/tau_nominal - 1",
        EffectName::LinearDrag => "c, 1/s",
        EffectName::QuadraticDrag => "c, 1/m",
        EffectName::ConstantWind => "|w| per axis, m/s^2",
        EffectName::InputDelay => "d, s",
        EffectName::InputSaturation => "0.6 m/s - s",
        EffectName::AxisCoupling => "theta, rad",
        EffectName::LoopGain => "1 - K",
        EffectName::Feedforward => "beta",
        EffectName::AccelerationLimit => "1/a, s^2/m",
    }
}

/// The magnitudes swept for `name`, smallest first.
fn magnitudes(name: EffectName) -> &'static [f64] {
    match name {
        EffectName::TimeConstant => &[0.005, 0.01, 0.02, 0.05, 0.1],
        EffectName::LinearDrag => &[0.005, 0.01, 0.02, 0.05, 0.1],
        EffectName::QuadraticDrag => &[0.01, 0.02, 0.05, 0.1, 0.2],
        EffectName::ConstantWind => &[0.002, 0.005, 0.01, 0.02, 0.05],
        EffectName::InputDelay => &[0.005, 0.01, 0.02, 0.05],
        EffectName::InputSaturation => &[0.02, 0.05, 0.1, 0.2],
        EffectName::AxisCoupling => &[0.002, 0.005, 0.01, 0.02, 0.05],
        EffectName::LoopGain => &[0.0025, 0.005, 0.01, 0.02, 0.05],
        EffectName::Feedforward => &[0.005, 0.01, 0.02, 0.05, 0.1],
        EffectName::AccelerationLimit => &[0.2, 0.3, 0.35, 0.4, 0.5, 1.0],
    }
}

fn nominal_start() -> ModelVersion {
    ModelVersion::new(NominalParams::default(), EffectSet::none(), "nominal")
}

fn analysed(truth: &EffectSet, seed: u64) -> DiscrepancyReport {
    let flight = plant_flight(truth, seed, FLIGHT_SECS);
    analyse(&flight, &nominal_start(), &DiscrepancySettings::default())
        .expect("a recorded flight analyses")
}

/// Whether the workflow named `truth` alone with its parameters within 15 %.
fn named_correctly(truth: &Effect, report: &DiscrepancyReport) -> bool {
    names(&report.effects) == vec![truth.name()]
        && report
            .effects
            .get(truth.name())
            .is_some_and(|fitted| param_error(truth, &fitted) <= 0.15)
}

/// The names the report adopted, for the table.
fn adopted(report: &DiscrepancyReport) -> String {
    let n: Vec<&str> = report.effects.iter().map(|e| e.name().as_str()).collect();
    if n.is_empty() {
        "-".to_string()
    } else {
        n.join("+")
    }
}

#[test]
#[ignore = "the sweep behind docs/discrepancy.md's table (about 170 analyses)"]
fn detectability_table() {
    println!("| effect | magnitude | swept | smallest named on 3/3 seeds | below it |");
    println!("|---|---|---|---|---|");
    for name in EffectName::ALL {
        let mut rows = Vec::new();
        for &m in magnitudes(name) {
            let truth = at_magnitude(name, m);
            let reports: Vec<DiscrepancyReport> = SEEDS
                .iter()
                .map(|&s| analysed(&EffectSet::none().with(truth), s))
                .collect();
            let hits = reports
                .iter()
                .filter(|r| named_correctly(&truth, r))
                .count();
            let what: Vec<String> = reports.iter().map(adopted).collect();
            rows.push((m, hits, what.join(" / ")));
        }
        // The limit: every magnitude from it on is named on every seed.
        let limit = (0..rows.len())
            .find(|&i| rows[i..].iter().all(|(_, h, _)| *h == SEEDS.len()))
            .map(|i| rows[i].0);
        let below = limit
            .and_then(|l| rows.iter().rev().find(|(m, _, _)| *m < l))
            .map_or("-".to_string(), |(m, h, what)| {
                format!("{m}: {h}/3 ({what})")
            });
        let swept: Vec<String> = rows.iter().map(|(m, _, _)| m.to_string()).collect();
        println!(
            "| {name} | {} | {} | {} | {below} |",
            magnitude_label(name),
            swept.join(", "),
            limit.map_or("not within the sweep".to_string(), |l| l.to_string()),
        );
    }
}

/// Named on every seed at `m`, and at `m = 0` (the clean flight) nothing adopted.
fn check_limit(name: EffectName, m: f64) {
    let truth = at_magnitude(name, m);
    for seed in SEEDS {
        let report = analysed(&EffectSet::none().with(truth), seed);
        assert!(
            named_correctly(&truth, &report),
            "{name} at {m}, seed {seed}: {} ({:?})",
            report.summary,
            report.effects
        );
        // Neutral parameters are the clean flight: nothing is named there.
        let clean = analysed(&EffectSet::none().with(at_magnitude(name, 0.0)), seed);
        assert_eq!(
            clean.verdict,
            Verdict::NoSignificantDiscrepancy,
            "{name} at 0, seed {seed}: {}",
            clean.summary
        );
        assert!(clean.effects.is_empty() && clean.unexplained.is_none());
    }
}

#[test]
fn a_loop_gain_above_its_limit_is_named_and_nothing_at_zero() {
    check_limit(EffectName::LoopGain, 0.02);
}

#[test]
fn a_feedforward_above_its_limit_is_named_and_nothing_at_zero() {
    check_limit(EffectName::Feedforward, 0.05);
}

#[test]
fn an_acceleration_limit_at_its_limit_is_named_and_nothing_at_zero() {
    // 1/a = 0.5 s²/m: a = 2 m/s², what the excitation's loop demand |u − v|/τ exceeds
    // on its larger command changes.
    check_limit(EffectName::AccelerationLimit, 0.5);
}
