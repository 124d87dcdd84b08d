//! Experiment 1 with the real MPC, the truth plant's hidden effects and the GP trained
//! on a previous flight: the thesis's ordering a > b > c, averaged over seeds 1–5.

#![allow(clippy::unwrap_used)]

use cloudpilot_core::sim::experiment::thesis::{ThesisSettings, exp1};

#[test]
fn exp1_ordering_a_b_c_and_gp_halves_the_uncompensated_error() {
    let settings = ThesisSettings::default();
    let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
    let seeds = 1..=5u64;
    let n = seeds.clone().count() as f64;
    for seed in seeds {
        let out = exp1(&settings, seed, &mut |_| {}).unwrap();
        eprintln!(
            "seed {seed}: a {:.4} b {:.4} c {:.4} (train {:?})",
            out.a.rmse.xy_rmse, out.b.rmse.xy_rmse, out.c.rmse.xy_rmse, out.training
        );
        a += out.a.rmse.xy_rmse / n;
        b += out.b.rmse.xy_rmse / n;
        c += out.c.rmse.xy_rmse / n;
    }
    eprintln!("mean: a {a:.4} b {b:.4} c {c:.4}");
    assert!(a > b, "a {a} b {b}");
    assert!(b > c, "b {b} c {c}");
    assert!(c / a <= 0.5, "c/a = {}", c / a);
}
