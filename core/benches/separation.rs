//! Criterion benches of the separation checks.
//!
//! `live check`: one tick of [`LiveChecker::check`] over a fleet of 100, 500 and 2,000
//! UAVs at a fixed density (one UAV per 16 m², a box that grows with the fleet), each
//! with a predicted horizon as the MPC gives it (H = 20 steps of 0.1 s, up to the
//! 0.6 m/s speed limit, turning), stamped somewhere in the last 100 ms (sessions do not
//! tick in step, so horizons are interpolated), margins 0–0.15 m. `live tick` adds the
//! alarms and the resolver, as the service runs them each tick. `assignment check`:
//! a new circle against 2,000 assigned circles and hovers at the same density.
//!
//! `cargo bench -p cloudpilot-core --bench separation`

use std::hint::black_box;

use cloudpilot_core::Nanos;
use cloudpilot_core::separation::SeparationSettings;
use cloudpilot_core::separation::alarm::AlarmBook;
use cloudpilot_core::separation::assignment::{Assigned, check_assignment};
use cloudpilot_core::separation::live::{HorizonView, LiveChecker};
use cloudpilot_core::separation::resolution::Resolver;
use cloudpilot_core::trajectory::Trajectory;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const NOW: Nanos = 1_000_000_000_000;
const AREA_PER_UAV_M2: f64 = 16.0;

struct Horizon {
    id: String,
    t0: Nanos,
    positions: Vec<[f64; 2]>,
    margin_m: f64,
}

fn fleet(n: usize, seed: u64) -> Vec<Horizon> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let half = 0.5 * (n as f64 * AREA_PER_UAV_M2).sqrt();
    (0..n)
        .map(|i| {
            let mut p = [rng.random_range(-half..half), rng.random_range(-half..half)];
            let speed = rng.random_range(0.0..0.6);
            let mut heading: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let turn = rng.random_range(-0.5..0.5);
            let mut positions = vec![p];
            for _ in 0..20 {
                heading += turn * 0.1;
                p = [
                    p[0] + speed * heading.cos() * 0.1,
                    p[1] + speed * heading.sin() * 0.1,
                ];
                positions.push(p);
            }
            Horizon {
                id: format!("uav-{i}"),
                t0: NOW - rng.random_range(0..100_000_000),
                positions,
                margin_m: rng.random_range(0.0..0.15),
            }
        })
        .collect()
}

fn views(fleet: &[Horizon]) -> Vec<HorizonView<'_>> {
    fleet
        .iter()
        .enumerate()
        .map(|(i, h)| HorizonView {
            uav_id: &h.id,
            t0_server_nanos: h.t0,
            dt_secs: 0.1,
            positions_m: &h.positions,
            margin_m: h.margin_m,
            priority: (i % 3) as i32,
        })
        .collect()
}

fn bench_live(c: &mut Criterion) {
    let settings = SeparationSettings::default();
    let mut group = c.benchmark_group("live check");
    for n in [100, 500, 2000] {
        let fleet = fleet(n, 7);
        let v = views(&fleet);
        let mut checker = LiveChecker::new(settings).expect("default settings are valid");
        let report = checker.check(NOW, &v);
        eprintln!(
            "{n} UAVs: {} pairs compared, {} near, {} predicted losses",
            report.compared,
            report.pairs.len(),
            report.losses().count()
        );
        group.bench_with_input(BenchmarkId::from_parameter(n), &v, |b, v| {
            b.iter(|| black_box(checker.check(NOW, black_box(v))));
        });
    }
    group.finish();

    let fleet = fleet(2000, 7);
    let v = views(&fleet);
    let mut checker = LiveChecker::new(settings).expect("default settings are valid");
    let mut alarms = AlarmBook::new(&settings).expect("default settings are valid");
    let mut resolver = Resolver::new();
    c.bench_function("live tick with alarms and resolution/2000", |b| {
        b.iter(|| {
            let report = checker.check(NOW, &v);
            let events = alarms.update(NOW, &v, &report);
            black_box(resolver.update(NOW, &events, &v))
        });
    });
}

fn bench_assignment(c: &mut Criterion) {
    let settings = SeparationSettings::default();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let half = 0.5 * (2000.0 * AREA_PER_UAV_M2).sqrt();
    let trajectories: Vec<Trajectory> = (0..2000)
        .map(|i| {
            let (x, y) = (rng.random_range(-half..half), rng.random_range(-half..half));
            if i % 4 == 0 {
                Trajectory::Hover { x_m: x, y_m: y }
            } else {
                Trajectory::Circle {
                    center_x_m: x,
                    center_y_m: y,
                    radius_m: 0.5,
                    period_secs: [10.0, 12.0, 15.0][i % 3],
                    phase_rad: rng.random_range(0.0..std::f64::consts::TAU),
                }
            }
        })
        .collect();
    let ids: Vec<String> = (0..2000).map(|i| format!("uav-{i}")).collect();
    let others: Vec<Assigned<'_>> = trajectories
        .iter()
        .zip(&ids)
        .map(|(t, id)| Assigned {
            uav_id: id,
            trajectory: t,
            start_server_nanos: NOW - 5_000_000_000,
            margin_m: 0.1,
        })
        .collect();
    let new_trajectory = Trajectory::thesis_circle();
    let new = Assigned {
        uav_id: "new",
        trajectory: &new_trajectory,
        start_server_nanos: NOW,
        margin_m: 0.1,
    };
    c.bench_function("assignment check/2000", |b| {
        b.iter(|| black_box(check_assignment(&new, black_box(&others), NOW, &settings)));
    });
}

criterion_group!(benches, bench_live, bench_assignment);
criterion_main!(benches);
