//! Criterion benches of the residual GP: `cargo bench -p cloudpilot-core --bench gp`.
//!
//! - `gp/mean_jacobian_horizon20_m50`: mean + Jacobian of all four outputs at the 20
//!   points of an MPC horizon, M = 50 (target ≤ 20 µs).
//! - `gp/fit_n2000_m50`: the full fit (k-means inducing inputs, evidence maximisation
//!   per output with restarts, posterior on all points) for N = 2000, M = 50
//!   (target ≤ 0.5 s).

use std::hint::black_box;

use cloudpilot_core::model::State;
use cloudpilot_core::model::gp::GpInput;
use cloudpilot_core::model::gp::residual::ResidualGp;
use cloudpilot_core::model::gp::training::{ResidualGpSettings, TrainingData, fit_residual_gp};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix4, Vector4};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Residual-like data: drag-shaped velocity residuals plus noise.
fn data(n: usize, seed: u64) -> TrainingData {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut d = TrainingData::default();
    for _ in 0..n {
        let x = GpInput::from_fn(|_, _| rng.random_range(-0.6..0.6));
        let noise = |rng: &mut ChaCha8Rng, s: f64| s * rng.random_range(-1.0..1.0);
        let dvx = -0.015 * x[0] * x[0].abs() + noise(&mut rng, 1e-3);
        let dvy = -0.015 * x[1] * x[1].abs() + noise(&mut rng, 1e-3);
        d.inputs.push(x);
        d.targets.push(State::new(
            0.4 * dvx + noise(&mut rng, 1e-3),
            0.4 * dvy + noise(&mut rng, 1e-3),
            dvx,
            dvy,
        ));
    }
    d
}

fn fitted(m: usize) -> ResidualGp {
    let settings = ResidualGpSettings {
        inducing: m,
        ..ResidualGpSettings::default()
    };
    fit_residual_gp(&data(600, 1), &settings)
        .expect("bench data is well posed")
        .gp
}

fn bench_predict(c: &mut Criterion) {
    let gp = fitted(50);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let horizon: Vec<GpInput> = (0..20)
        .map(|_| GpInput::from_fn(|_, _| rng.random_range(-0.6..0.6)))
        .collect();
    let mut out: Vec<(Vector4<f64>, Matrix4<f64>)> = Vec::with_capacity(20);
    c.bench_function("gp/mean_jacobian_horizon20_m50", |b| {
        b.iter(|| {
            gp.mean_and_jacobian_batch(black_box(&horizon), &mut out);
            black_box(&out);
        })
    });
}

fn bench_fit(c: &mut Criterion) {
    let d = data(2000, 3);
    let settings = ResidualGpSettings {
        inducing: 50,
        ..ResidualGpSettings::default()
    };
    let mut group = c.benchmark_group("gp");
    group.sample_size(10);
    group.bench_function("fit_n2000_m50", |b| {
        b.iter(|| {
            black_box(fit_residual_gp(black_box(&d), &settings).expect("bench data is well posed"))
        })
    });
    group.finish();
}

criterion_group!(benches, bench_predict, bench_fit);
criterion_main!(benches);
