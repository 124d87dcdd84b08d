//! The confusion table of the discrepancy workflow: every single effect at three
//! magnitudes (0.6× (saturation 0.8×), 1×, 1.6× the plant's realistic value) and two seeds, every pair of
//! effects at 1×, and clean flights; 60 s plant flights each. Ignored in the default run
//! (≈ 70 analyses); run it with
//!
//! ```text
//! cargo test --release -p cloudpilot-core --test discrepancy_confusion -- --ignored --nocapture
//! ```
//!
//! It prints the table and asserts every case is named exactly, within 15 % and with a
//! gap reduction of at least 60 %.

mod discrepancy_support;

use cloudpilot_core::discrepancy::{DiscrepancySettings, analyse};
use cloudpilot_core::model::effects::ModelVersion;
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::physics::{EffectName, EffectSet};
use discrepancy_support::*;

struct Outcome {
    named: Vec<EffectName>,
    exact: bool,
    worst_param_error: f64,
    gap_reduction: f64,
}

fn run(truth: &EffectSet, seed: u64) -> Outcome {
    let flight = plant_flight(truth, seed, 60.0);
    let start = ModelVersion::new(NominalParams::default(), EffectSet::none(), "nominal");
    let r = analyse(&flight, &start, &DiscrepancySettings::default()).expect("valid flight");
    let hidden = truth.to_vec();
    let named = names(&r.effects);
    let exact = named == names(&hidden);
    let worst_param_error = hidden
        .iter()
        .map(|h| {
            r.effects
                .iter()
                .find(|e| e.name() == h.name())
                .map_or(f64::INFINITY, |f| param_error(h, f))
        })
        .fold(0.0, f64::max);
    Outcome {
        named,
        exact,
        worst_param_error,
        gap_reduction: r.gap_reduction,
    }
}

fn short(n: EffectName) -> &'static str {
    match n {
        EffectName::TimeConstant => "tau",
        EffectName::LinearDrag => "lin",
        EffectName::QuadraticDrag => "quad",
        EffectName::ConstantWind => "wind",
        EffectName::InputDelay => "delay",
        EffectName::InputSaturation => "sat",
        EffectName::AxisCoupling => "coupl",
        EffectName::LoopGain => "gain",
        EffectName::Feedforward => "ff",
        EffectName::AccelerationLimit => "acc",
    }
}

#[test]
#[ignore]
fn confusion_table() {
    let mut failures = Vec::new();
    let mut header = format!("{:<20}", "hidden \\ named");
    for n in EffectName::ALL {
        header += &format!("{:>7}", short(n));
    }
    header += &format!(
        "{:>8}{:>7}{:>10}{:>10}",
        "nothing", "exact", "max err", "min gap-"
    );
    println!("{header}");
    let mut row = |label: String, cases: Vec<(EffectSet, u64)>| {
        let outcomes: Vec<(Outcome, &EffectSet, u64)> =
            cases.iter().map(|(t, s)| (run(t, *s), t, *s)).collect();
        let mut line = format!("{label:<20}");
        for n in EffectName::ALL {
            let c = outcomes
                .iter()
                .filter(|(o, _, _)| o.named.contains(&n))
                .count();
            line += &format!("{c:>7}");
        }
        let nothing = outcomes
            .iter()
            .filter(|(o, _, _)| o.named.is_empty())
            .count();
        let exact = outcomes.iter().filter(|(o, _, _)| o.exact).count();
        let err = outcomes
            .iter()
            .map(|(o, _, _)| o.worst_param_error)
            .fold(0.0, f64::max);
        let gap = outcomes
            .iter()
            .map(|(o, _, _)| o.gap_reduction)
            .fold(f64::INFINITY, f64::min);
        line += &format!(
            "{nothing:>8}{:>7}{:>9.1}%{:>9.0}%",
            format!("{exact}/{}", outcomes.len()),
            100.0 * err,
            100.0 * gap
        );
        println!("{line}");
        for (o, t, s) in &outcomes {
            let hidden = !t.enabled().is_empty();
            if !o.exact || o.worst_param_error > 0.15 || (hidden && o.gap_reduction < 0.6) {
                failures.push(format!(
                    "{:?} seed {s}: named {:?}, param err {:.3}, gap -{:.0} %",
                    t.enabled(),
                    o.named,
                    o.worst_param_error,
                    100.0 * o.gap_reduction
                ));
            }
        }
    };
    for n in EffectName::ALL {
        // 0.6× of the saturation would put its limit (0.4 / 0.6 m/s) above the command
        // range, i.e. no hidden effect at all; it gets 0.8× (0.5 m/s) instead.
        let low = if n == EffectName::InputSaturation {
            0.8
        } else {
            0.6
        };
        let cases = [low, 1.0, 1.6]
            .iter()
            .flat_map(|k| [1u64, 2].map(|s| (realistic(n, *k), s)))
            .collect();
        row(format!("{} x6", n.as_str()), cases);
    }
    let mut pairs = Vec::new();
    for (i, a) in EffectName::ALL.iter().enumerate() {
        for b in &EffectName::ALL[i + 1..] {
            pairs.push((
                realistic(*a, 1.0).merged(&realistic(*b, 1.0)),
                3 + pairs.len() as u64,
            ));
        }
    }
    row(format!("pairs x{}", pairs.len()), pairs);
    row(
        "none x6".to_string(),
        (1..=6).map(|s| (EffectSet::none(), s)).collect(),
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
