//! The downlink compensator against a simulated loop: a server sending horizons every
//! 100 ms, an uplink with delay `τu`, the UAV's uplink compensator at 100 Hz flying the
//! exact nominal model (so the server's model is exact), telemetry at 20 Hz with delay
//! `τd ~ N(0.5, 0.1)` s and optional measurement noise. At every server tick each mode's
//! `x̂(now)` is compared with the true state.
//!
//! Consecutive horizons are deliberately inconsistent (each carries its own random
//! offset, as a replanning MPC's do): that is when the input the UAV applied,
//! `u(k|k−τu)`, differs from the `u(k|k)` the thesis's rule assumes.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use cloudpilot_core::Nanos;
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::model::{Input, State};
use cloudpilot_core::ncs::downlink::*;
use cloudpilot_core::ncs::messages::Horizon;
use cloudpilot_core::ncs::uplink::{UplinkCompensator, UplinkSettings};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const MS: Nanos = 1_000_000;

#[derive(Debug, Default)]
struct Errors {
    exact: Vec<f64>,
    thesis: Vec<f64>,
    none: Vec<f64>,
    /// Rolled forward with the inputs the UAV really applied: the noise floor.
    oracle: Vec<f64>,
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
}

fn pos_err(a: &State, b: &State) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// `tau_u`: `None` → N(0.5, 0.1) s per horizon; `Some(c)` → constant `c`.
fn run(tau_u: Option<f64>, noise_pos_m: f64, noise_vel_mps: f64, seed: u64) -> Errors {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let delay: Normal<f64> = Normal::new(0.5, 0.1).unwrap();
    let params = NominalParams::default();
    let model = NominalModel::new(params, 0.1).unwrap();
    let mut down = DownlinkCompensator::new(DownlinkSettings::default(), params);
    let mut up = UplinkCompensator::new(UplinkSettings::default()).unwrap();
    let mut to_uav: Vec<(Nanos, Horizon)> = Vec::new();
    let mut to_server: Vec<(Nanos, DownlinkSample)> = Vec::new();
    let mut applied_log: Vec<(Nanos, Input)> = Vec::new();
    let mut x = State::zeros();
    let mut errors = Errors::default();
    let base = |t: f64| Input::new(0.3 * (0.6 * t).sin(), 0.3 * (0.4 * t).cos());
    for n in 0..6000i64 {
        let now = n * 10 * MS;
        // Server: take the telemetry that has arrived.
        to_server.sort_by_key(|(at, _)| *at);
        while to_server.first().is_some_and(|(at, _)| *at <= now) {
            let (_, s) = to_server.remove(0);
            down.on_sample(s, now);
        }
        if n % 10 == 0 {
            if now >= 3_000 * MS {
                let est = |mode| down.estimate(mode, &model, now).unwrap().state;
                errors
                    .exact
                    .push(pos_err(&est(CompensationMode::Exact), &x));
                errors
                    .thesis
                    .push(pos_err(&est(CompensationMode::Thesis), &x));
                errors.none.push(pos_err(&est(CompensationMode::None), &x));
                let s = down.latest().unwrap();
                let segments: Vec<InputSegment> = applied_log
                    .iter()
                    .filter(|(t, _)| *t >= s.stamp_server_nanos && *t < now)
                    .map(|(t, u)| InputSegment {
                        start_server_nanos: *t,
                        end_server_nanos: t + 10 * MS,
                        input: *u,
                    })
                    .collect();
                errors.oracle.push(pos_err(
                    &propagate(&model, &params, &s.state, &segments),
                    &x,
                ));
            }
            let k = (n / 10) as u64;
            let offset = Input::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1));
            let t = now as f64 / 1e9;
            let inputs: Vec<Input> = (0..20).map(|i| base(t + 0.1 * i as f64) + offset).collect();
            let horizon = Horizon {
                seq: k,
                stamp_server_nanos: now,
                dt_secs: 0.1,
                inputs: inputs.iter().map(|u| [u[0], u[1]]).collect(),
                predicted: Vec::new(),
                compensate_uplink: true,
            };
            down.record_sent(horizon.clone());
            let tau = tau_u.unwrap_or_else(|| delay.sample(&mut rng).max(0.05));
            to_uav.push((now + (tau * 1e9) as Nanos, horizon));
        }
        // UAV: take the horizons that have arrived, pick the input, report.
        to_uav.sort_by_key(|(at, _)| *at);
        while to_uav.first().is_some_and(|(at, _)| *at <= now) {
            let (_, h) = to_uav.remove(0);
            up.on_horizon(h, now);
        }
        let out = up.step(now, Some(now), &x);
        applied_log.push((now, out.command));
        if n % 5 == 0 {
            let noisy = x + State::new(
                noise_pos_m * rng.random_range(-1.0..1.0) * 3f64.sqrt(),
                noise_pos_m * rng.random_range(-1.0..1.0) * 3f64.sqrt(),
                noise_vel_mps * rng.random_range(-1.0..1.0) * 3f64.sqrt(),
                noise_vel_mps * rng.random_range(-1.0..1.0) * 3f64.sqrt(),
            );
            let tau_d = delay.sample(&mut rng).max(0.05);
            to_server.push((
                now + (tau_d * 1e9) as Nanos,
                DownlinkSample {
                    stamp_server_nanos: now,
                    state: noisy,
                    command: out.command,
                    applied: out.applied,
                    active_since_server_nanos: out.applied.map(|a| a.active_since_uav_nanos),
                },
            ));
        }
        x = model.step_secs(&x, &out.command, 0.01);
    }
    errors
}

#[test]
fn exact_mode_recovers_the_true_state_when_the_model_is_exact() {
    // Constant (fractional) uplink delay, varying downlink delay, no noise: the exact
    // mode replays precisely what the UAV flew.
    let e = run(Some(0.437), 0.0, 0.0, 1);
    let worst = e.exact.iter().cloned().fold(0.0, f64::max);
    assert!(worst < 1e-9, "exact mode max error {worst:e} m");
    // With noise: exactly the noise floor (the oracle with the true input log).
    let e = run(Some(0.437), 0.002, 0.01, 2);
    let (exact, oracle) = (rms(&e.exact), rms(&e.oracle));
    eprintln!(
        "const τu, noisy: exact {exact:.5} oracle {oracle:.5} thesis {:.5} none {:.5}",
        rms(&e.thesis),
        rms(&e.none)
    );
    assert!(
        (exact - oracle).abs() < 1e-9,
        "exact {exact} vs noise floor {oracle}"
    );
    assert!(rms(&e.thesis) > 2.0 * exact);
}

#[test]
fn thesis_mode_is_worse_than_exact_when_tau_u_varies() {
    for seed in 1..=3 {
        let e = run(None, 0.0, 0.0, seed);
        let (exact, thesis, none) = (rms(&e.exact), rms(&e.thesis), rms(&e.none));
        eprintln!(
            "seed {seed}: position RMSE exact {exact:.5} thesis {thesis:.5} none {none:.5} m"
        );
        assert!(
            exact < 0.75 * thesis,
            "seed {seed}: exact {exact} thesis {thesis}"
        );
        assert!(thesis < none);
    }
}

#[test]
fn input_schedule_thesis_rule_is_first_input_of_each_sent_horizon() {
    let params = NominalParams::default();
    let mut down = DownlinkCompensator::new(DownlinkSettings::default(), params);
    for k in 0..5u64 {
        down.record_sent(Horizon {
            seq: k,
            stamp_server_nanos: k as Nanos * 100 * MS,
            dt_secs: 0.1,
            inputs: (0..20).map(|i| [k as f64, i as f64]).collect(),
            predicted: Vec::new(),
            compensate_uplink: true,
        });
    }
    let sample = DownlinkSample {
        stamp_server_nanos: 150 * MS,
        state: State::zeros(),
        command: Input::new(9.0, 9.0),
        applied: None,
        active_since_server_nanos: None,
    };
    let s = down.input_schedule(CompensationMode::Thesis, &sample, 420 * MS);
    let got: Vec<(Nanos, Nanos, f64, f64)> = s
        .iter()
        .map(|g| {
            (
                g.start_server_nanos / MS,
                g.end_server_nanos / MS,
                g.input[0],
                g.input[1],
            )
        })
        .collect();
    // From 150 ms: horizon 1 step 0 (held since 100 ms, until 200), then u(k|k) of 2, 3, 4.
    assert_eq!(
        got,
        vec![
            (150, 200, 1.0, 0.0),
            (200, 300, 2.0, 0.0),
            (300, 400, 3.0, 0.0),
            (400, 420, 4.0, 0.0)
        ]
    );
}
