//! Experiment 2 with the real MPC: two UAVs 0.5 m apart on the same circle, links
//! N(0.5, 0.1) and N(0.3, 0.05) s. Compensation + GP must at least halve the separation
//! error of the uncompensated flight.

#![allow(clippy::unwrap_used)]

use cloudpilot_core::sim::experiment::thesis::{ThesisSettings, exp2};

#[test]
fn exp2_compensation_with_gp_halves_the_separation_error() {
    let out = exp2(&ThesisSettings::default(), 1, &mut |_| {}).unwrap();
    eprintln!("without {:?}\nwith {:?}", out.without, out.with);
    assert_eq!(out.without.uavs.len(), 2);
    assert!(
        out.with.separation_rmse <= 0.5 * out.without.separation_rmse,
        "{out:?}"
    );
    // Each UAV tracks better too.
    for (w, wo) in out.with.uavs.iter().zip(&out.without.uavs) {
        assert!(w.xy_rmse < wo.xy_rmse, "{w:?} vs {wo:?}");
    }
}
