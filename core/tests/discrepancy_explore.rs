mod discrepancy_support;
use cloudpilot_core::discrepancy::{DiscrepancySettings, analyse};
use cloudpilot_core::model::effects::ModelVersion;
use cloudpilot_core::model::nominal::NominalParams;
use discrepancy_support::*;

#[test]
fn explore() {
    let start = ModelVersion::new(NominalParams::default(), vec![], "nominal");
    let mut cases: Vec<Vec<cloudpilot_core::model::effects::Effect>> = vec![vec![]];
    for s in single_effects() {
        cases.push(vec![s[0]]);
    }
    for c in cases {
        let f = synthetic_flight(&c, 1, 60.0, 0.001, 0.01);
        let r = analyse(&f, &start, &DiscrepancySettings::default()).unwrap();
        println!(
            "truth {:?}\n  -> {} | gap {:.4} -> {:.4} floor {:.4} rounds {:?}",
            c,
            r.summary,
            r.gap_before,
            r.gap_after,
            r.noise_floor,
            r.selection
                .rounds
                .iter()
                .map(|x| x
                    .candidates
                    .iter()
                    .map(|c| format!("{}:{:.4}", c.name, c.rss))
                    .collect::<Vec<_>>())
                .collect::<Vec<_>>()
        );
    }
}
