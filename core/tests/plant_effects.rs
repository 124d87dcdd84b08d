//! The truth plant's named effects against their closed forms, its integration accuracy,
//! the mocap filter's error statistics, recording and excitation.

// Test helpers outside `#[test]` fns are not covered by `allow-unwrap-in-tests`.
#![allow(clippy::unwrap_used)]

use cloudpilot_core::flight::Flight;
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::model::{Input, State};
use cloudpilot_core::physics::{Effect, EffectName, EffectSet};
use cloudpilot_core::sim::plant::{
    Excitation, ExcitationSettings, ExternalEffect, MocapSettings, Plant, PlantError,
    PlantSettings, excitation_commands, record_flight,
};

const TAU: f64 = 0.3;

fn exact_settings(effects: EffectSet) -> PlantSettings {
    PlantSettings {
        effects,
        mocap: MocapSettings::exact(),
        ..PlantSettings::default()
    }
}

/// Holds `u` for `secs` from rest and returns the true velocity.
fn steady_velocity(effects: EffectSet, u: Input, secs: f64) -> Input {
    let mut plant = Plant::new(exact_settings(effects), State::zeros(), 0).unwrap();
    for _ in 0..(secs / 0.01).round() as usize {
        plant.advance(0.01, &u).unwrap();
    }
    let x = plant.true_state();
    Input::new(x[2], x[3])
}

#[test]
fn quadratic_drag_lowers_steady_speed_by_the_closed_form_amount() {
    let c = 1.0;
    let e = EffectSet::none().with(Effect::QuadraticDrag { c_per_m: c });
    let u = Input::new(0.5, -0.3);
    let v = steady_velocity(e, u, 10.0);
    for a in 0..2 {
        // (u − v)/τ − c v|v| = 0  ⇒  cτ s² + s − |u| = 0 for the speed s.
        let speed = (-1.0 + (1.0 + 4.0 * c * TAU * u[a].abs()).sqrt()) / (2.0 * c * TAU);
        let expected = speed * u[a].signum();
        assert!(
            (v[a] - expected).abs() < 1e-9,
            "axis {a}: {} vs {expected}",
            v[a]
        );
        // The loss is substantial (≈ 0.06 m/s at 0.5 m/s), so the test can tell.
        assert!((u[a] - v[a]).abs() > 0.02);
    }
}

#[test]
fn linear_drag_steady_speed_is_u_over_one_plus_c_tau() {
    let c = 0.4;
    let e = EffectSet::none().with(Effect::LinearDrag { c_per_sec: c });
    let u = Input::new(0.5, -0.2);
    let v = steady_velocity(e, u, 10.0);
    assert!((v - u / (1.0 + c * TAU)).amax() < 1e-9, "{v}");
}

#[test]
fn constant_wind_steady_state_is_u_plus_tau_w() {
    let w = Input::new(0.05, -0.03);
    let e = EffectSet::none().with(Effect::ConstantWind {
        ax_mps2: w[0],
        ay_mps2: w[1],
    });
    let u = Input::new(0.3, 0.2);
    let v = steady_velocity(e, u, 10.0);
    assert!((v - (u + w * TAU)).amax() < 1e-9, "{v}");
}

/// An acceleration from outside the library: `base + rate·t` on the x axis, `base` on y.
#[derive(Debug)]
struct Push {
    base: Input,
    rate_x_mps3: f64,
}

impl ExternalEffect for Push {
    fn acceleration_mps2(&self, t_secs: f64, _x: &State) -> Input {
        self.base + Input::new(self.rate_x_mps3 * t_secs, 0.0)
    }
}

#[test]
fn an_external_acceleration_adds_to_the_library_right_hand_side() {
    // A constant push from outside the library flies exactly like the library's wind.
    let w = Input::new(0.05, -0.03);
    let drag = EffectSet::none().with(Effect::QuadraticDrag { c_per_m: 0.8 });
    let wind = drag.with(Effect::ConstantWind {
        ax_mps2: w[0],
        ay_mps2: w[1],
    });
    let mut library = Plant::new(exact_settings(wind), State::zeros(), 0).unwrap();
    let mut external = Plant::new(exact_settings(drag), State::zeros(), 0)
        .unwrap()
        .with_external_effect(std::sync::Arc::new(Push {
            base: w,
            rate_x_mps3: 0.0,
        }));
    for k in 0..300 {
        let u = Input::new((k as f64 * 0.05).sin() * 0.5, 0.3);
        library.advance(0.01, &u).unwrap();
        external.advance(0.01, &u).unwrap();
    }
    assert!((library.true_state() - external.true_state()).amax() < 1e-12);
    // A push growing in time sees the plant's time: from rest with no command,
    // v' = −v/τ + c·t gives v(t) = cτ(t − τ(1 − e^{−t/τ})).
    let c = 0.2;
    let mut ramp = Plant::new(exact_settings(EffectSet::none()), State::zeros(), 0)
        .unwrap()
        .with_external_effect(std::sync::Arc::new(Push {
            base: Input::zeros(),
            rate_x_mps3: c,
        }));
    for _ in 0..150 {
        ramp.advance(0.01, &Input::zeros()).unwrap();
    }
    let t = 1.5;
    let expected = c * TAU * (t - TAU * (1.0 - (-t / TAU).exp()));
    let v = ramp.true_state()[2];
    assert!((v - expected).abs() < 1e-9, "{v} vs {expected}");
}

#[test]
fn axis_coupling_rotates_the_steady_velocity_by_theta() {
    let theta = 0.15;
    let e = EffectSet::none().with(Effect::AxisCoupling { angle_rad: theta });
    let u = Input::new(0.4, 0.1);
    let v = steady_velocity(e, u, 10.0);
    let expected = Input::new(
        theta.cos() * u[0] - theta.sin() * u[1],
        theta.sin() * u[0] + theta.cos() * u[1],
    );
    assert!((v - expected).amax() < 1e-9, "{v} vs {expected}");
    let turned = v[1].atan2(v[0]) - u[1].atan2(u[0]);
    assert!((turned - theta).abs() < 1e-9);
    assert!((v.norm() - u.norm()).abs() < 1e-9);
}

#[test]
fn saturation_caps_the_steady_velocity_at_s() {
    let e = EffectSet::none().with(Effect::InputSaturation { limit_mps: 0.4 });
    let v = steady_velocity(e, Input::new(0.6, -0.5), 10.0);
    assert!((v - Input::new(0.4, -0.4)).amax() < 1e-9, "{v}");
    // Below the limit the command passes unchanged.
    let v = steady_velocity(e, Input::new(0.3, -0.1), 10.0);
    assert!((v - Input::new(0.3, -0.1)).amax() < 1e-9, "{v}");
}

#[test]
fn pipeline_rotates_before_saturating() {
    // u = (0.5, 0) rotated by 0.5 rad is (0.439, 0.240); saturating at 0.3 afterwards
    // gives (0.3, 0.240). Saturating first would give (0.3, 0) rotated = (0.263, 0.144).
    let theta: f64 = 0.5;
    let e = EffectSet::none()
        .with(Effect::AxisCoupling { angle_rad: theta })
        .with(Effect::InputSaturation { limit_mps: 0.3 });
    let v = steady_velocity(e, Input::new(0.5, 0.0), 10.0);
    assert!(
        (v - Input::new(0.3, 0.5 * theta.sin())).amax() < 1e-9,
        "{v}"
    );
}

#[test]
fn time_constant_step_reaches_63_percent_at_the_true_tau() {
    let (tx, ty) = (0.42, 0.38);
    let e = EffectSet::none().with(Effect::TimeConstant {
        tau_x_secs: tx,
        tau_y_secs: ty,
    });
    let u = Input::new(0.5, -0.4);
    for (axis, tau) in [(0, tx), (1, ty)] {
        let mut plant = Plant::new(exact_settings(e), State::zeros(), 0).unwrap();
        plant.advance(tau, &u).unwrap();
        let v = plant.true_state()[axis + 2];
        let fraction = v / u[axis];
        assert!(
            (fraction - (1.0 - (-1.0f64).exp())).abs() < 1e-9,
            "{fraction}"
        );
        // Not what the nominal 0.3 s would give.
        assert!((fraction - (1.0 - (-tau / TAU).exp())).abs() > 0.05);
    }
}

/// Closed-form step response of the first-order loop (from rest, step `u` at `t0`).
fn first_order_step(u: f64, tau: f64, t0: f64, t: f64) -> (f64, f64) {
    if t <= t0 {
        return (0.0, 0.0);
    }
    let s = t - t0;
    let decay = (-s / tau).exp();
    (u * (s - tau * (1.0 - decay)), u * (1.0 - decay))
}

#[test]
fn input_delay_matches_the_closed_form_shifted_by_d() {
    // d is not a multiple of the 10 ms step, so the switch falls inside a step and
    // inside an RK4 sub-step.
    let d = 0.083;
    let t0 = 0.2;
    let e = EffectSet::none().with(Effect::InputDelay { delay_secs: d });
    let u = Input::new(0.5, -0.25);
    let mut plant = Plant::new(exact_settings(e), State::zeros(), 0).unwrap();
    let mut worst = 0.0f64;
    for k in 0..150 {
        let cmd = if k < 20 { Input::zeros() } else { u };
        plant.advance(0.01, &cmd).unwrap();
        let t_now = plant.time_secs();
        let x = plant.true_state();
        for a in 0..2 {
            let (p, v) = first_order_step(u[a], TAU, t0 + d, t_now);
            worst = worst.max((x[a] - p).abs()).max((x[a + 2] - v).abs());
        }
    }
    assert!(worst < 1e-9, "worst deviation {worst}");
}

#[test]
fn input_delay_shifts_a_response_by_exactly_d() {
    // With drag and wind (no closed form): the delayed plant at t equals the undelayed
    // plant at t − d, for a command sequence with several steps.
    let d = 0.08;
    let base = EffectSet::none()
        .with(Effect::QuadraticDrag { c_per_m: 1.0 })
        .with(Effect::AxisCoupling { angle_rad: 0.1 });
    let delayed_effects = base.with(Effect::InputDelay { delay_secs: d });
    let cmd = |k: usize| match k {
        0..20 => Input::zeros(),
        20..100 => Input::new(0.5, 0.2),
        100..130 => Input::new(-0.3, 0.6),
        _ => Input::new(0.1, -0.4),
    };
    let mut plain = Plant::new(exact_settings(base), State::zeros(), 0).unwrap();
    let mut delayed = Plant::new(exact_settings(delayed_effects), State::zeros(), 0).unwrap();
    let mut plain_states = vec![plain.true_state()];
    let mut delayed_states = vec![delayed.true_state()];
    for k in 0..250 {
        plain.advance(0.01, &cmd(k)).unwrap();
        delayed.advance(0.01, &cmd(k)).unwrap();
        plain_states.push(plain.true_state());
        delayed_states.push(delayed.true_state());
    }
    let shift = 8; // d / 10 ms
    let worst = (shift..delayed_states.len())
        .map(|k| (delayed_states[k] - plain_states[k - shift]).amax())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "worst {worst}");
    // And the delay is visible: unshifted, the two differ a lot.
    assert!((delayed_states[40] - plain_states[40]).amax() > 1e-2);
}

#[test]
fn advancing_in_pieces_equals_advancing_at_once() {
    // The delay line must carry across calls: 10 × 10 ms = 1 × 100 ms for a held command.
    let e = EffectSet::all_realistic();
    let mut a = Plant::new(exact_settings(e), State::zeros(), 0).unwrap();
    let mut b = Plant::new(exact_settings(e), State::zeros(), 0).unwrap();
    for u in [Input::new(0.5, 0.1), Input::new(-0.2, 0.6), Input::zeros()] {
        a.advance(0.1, &u).unwrap();
        for _ in 0..10 {
            b.advance(0.01, &u).unwrap();
        }
        // Equal up to RK4 truncation (the pieces split the sub-steps differently); a
        // delay line lost between calls would be off by ~1e-2.
        assert!((a.true_state() - b.true_state()).amax() < 1e-10);
    }
    assert!((a.time_secs() - 0.3).abs() < 1e-12);
}

#[test]
fn rk4_halving_the_substep_changes_a_2s_flight_by_less_than_1e_9() {
    let fly = |substep: f64| {
        let settings = PlantSettings {
            rk4_max_substep_secs: substep,
            ..exact_settings(EffectSet::all_realistic())
        };
        let exc = excitation_commands(7, 2.0, 0.6);
        let mut plant = Plant::new(settings, State::new(0.3, -0.2, 0.1, 0.0), 0).unwrap();
        for k in 0..200 {
            let t = k as f64 * 0.01;
            let u = exc.command(t, &plant.measure());
            plant.advance(0.01, &u).unwrap();
        }
        plant.true_state()
    };
    let coarse = fly(0.002);
    let fine = fly(0.001);
    let diff = (coarse - fine).amax();
    println!("RK4 2 ms vs 1 ms on a 2 s flight, all effects: max |diff| = {diff:e}");
    assert!(diff < 1e-9, "diff {diff}");
    assert!(
        coarse.amax() > 0.05,
        "the flight must actually move: {coarse}"
    );
}

#[test]
fn effects_switch_off_to_the_nominal_model() {
    use cloudpilot_core::model::Dynamics;
    use cloudpilot_core::model::nominal::NominalModel;
    let nominal = NominalModel::new(NominalParams::default(), 0.1).unwrap();
    let mut plant = Plant::new(exact_settings(EffectSet::none()), State::zeros(), 0).unwrap();
    let mut x = State::zeros();
    for u in [
        Input::new(0.5, -0.2),
        Input::new(0.0, 0.6),
        Input::new(-0.6, 0.0),
    ] {
        plant.advance(0.1, &u).unwrap();
        x = nominal.step(&x, &u);
        assert!((plant.true_state() - x).amax() < 1e-9);
    }
}

struct MocapStats {
    bias: [f64; 2],
    std: [f64; 2],
    lag_secs: [f64; 2],
    pos_rms: [f64; 2],
}

/// Flies the closed-loop excitation for `secs` at 100 Hz and compares the filter's
/// estimate with the truth at every sample. The lag is the least-squares `L` in
/// `error ≈ −L · acceleration` (a pure delay L of the velocity gives exactly this).
fn mocap_stats(mocap: MocapSettings, secs: f64) -> MocapStats {
    let settings = PlantSettings {
        mocap,
        ..PlantSettings::default()
    };
    let exc = excitation_commands(3, secs, 0.6);
    let mut plant = Plant::new(settings, State::zeros(), 11).unwrap();
    let n = (secs * 100.0) as usize;
    let (mut truth, mut meas) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for k in 0..n {
        let m = plant.measure();
        truth.push(plant.true_state());
        meas.push(m);
        let u = exc.command(k as f64 * 0.01, &m);
        plant.advance(0.01, &u).unwrap();
    }
    let skip = 100; // let the filter settle
    let mut stats = MocapStats {
        bias: [0.0; 2],
        std: [0.0; 2],
        lag_secs: [0.0; 2],
        pos_rms: [0.0; 2],
    };
    for a in 0..2 {
        let err: Vec<f64> = (skip..n - 1)
            .map(|k| meas[k][a + 2] - truth[k][a + 2])
            .collect();
        let acc: Vec<f64> = (skip..n - 1)
            .map(|k| (truth[k + 1][a + 2] - truth[k - 1][a + 2]) / 0.02)
            .collect();
        let m = err.len() as f64;
        let mean = err.iter().sum::<f64>() / m;
        stats.bias[a] = mean;
        stats.std[a] = (err.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / m).sqrt();
        stats.lag_secs[a] = -err.iter().zip(&acc).map(|(e, g)| e * g).sum::<f64>()
            / acc.iter().map(|g| g * g).sum::<f64>();
        let perr: Vec<f64> = (skip..n - 1).map(|k| meas[k][a] - truth[k][a]).collect();
        stats.pos_rms[a] = (perr.iter().map(|e| e * e).sum::<f64>() / m).sqrt();
    }
    println!(
        "mocap {:?}: vel bias {:?} m/s, vel std {:?} m/s, lag {:?} s, pos rms {:?} m",
        mocap.filter, stats.bias, stats.std, stats.lag_secs, stats.pos_rms
    );
    stats
}

#[test]
fn mocap_imu_aided_velocity_is_unbiased_and_lag_free() {
    let s = mocap_stats(MocapSettings::default(), 60.0);
    for a in 0..2 {
        assert!(s.std[a] < 0.010, "velocity error std {}", s.std[a]);
        assert!(s.std[a] > 0.002, "noise must be present: {}", s.std[a]);
        assert!(s.bias[a].abs() < 0.002, "velocity bias {}", s.bias[a]);
        assert!(s.lag_secs[a].abs() < 0.002, "lag {} s", s.lag_secs[a]);
        assert!(s.pos_rms[a] < 0.001, "position rms {}", s.pos_rms[a]);
    }
}

#[test]
fn mocap_constant_velocity_filter_has_the_documented_lag() {
    let s = mocap_stats(MocapSettings::constant_velocity(), 60.0);
    for a in 0..2 {
        assert!(s.std[a] < 0.06, "velocity error std {}", s.std[a]);
        assert!(s.bias[a].abs() < 0.003, "velocity bias {}", s.bias[a]);
        assert!(
            s.lag_secs[a] > 0.005 && s.lag_secs[a] < 0.03,
            "lag {} s",
            s.lag_secs[a]
        );
    }
}

#[test]
fn exact_mocap_measures_the_true_state() {
    let mut plant = Plant::new(
        exact_settings(EffectSet::all_realistic()),
        State::new(1.0, 2.0, 0.1, 0.0),
        0,
    )
    .unwrap();
    plant.advance(0.237, &Input::new(0.3, 0.3)).unwrap();
    assert_eq!(plant.measure(), plant.true_state());
}

#[test]
fn same_seed_gives_an_identical_flight() {
    let settings = PlantSettings::with_effects(EffectSet::all_realistic());
    let exc = excitation_commands(5, 10.0, 0.6);
    let fly = |seed| {
        record_flight(
            &settings,
            &State::zeros(),
            &mut |t, x| exc.command(t, x),
            10.0,
            50.0,
            seed,
        )
        .unwrap()
    };
    let a = fly(1);
    assert_eq!(a.samples.len(), 500);
    assert_eq!(a, fly(1));
    assert_ne!(a, fly(2));
    assert!((a.sample_period_secs().unwrap() - 0.02).abs() < 1e-15);
    // The recorded u is the command sent at that sample.
    for s in &a.samples {
        assert_eq!(s.input, exc.command(s.t_secs, &s.state));
    }
}

#[test]
fn recorded_flight_round_trips_through_csv() {
    let settings = PlantSettings::with_effects("quadratic_drag,input_delay".parse().unwrap());
    let exc = excitation_commands(9, 5.0, 0.6);
    let flight = record_flight(
        &settings,
        &State::zeros(),
        &mut |t, x| exc.command(t, x),
        5.0,
        100.0,
        4,
    )
    .unwrap();
    let mut buf = Vec::new();
    flight.write_csv(&mut buf).unwrap();
    let back = Flight::read_csv(buf.as_slice()).unwrap();
    assert_eq!(back, flight);
}

#[test]
fn closed_loop_excitation_stays_near_the_origin_and_excites_both_axes() {
    let secs = 300.0;
    let exc = excitation_commands(21, secs, 0.6);
    let flight = record_flight(
        &PlantSettings::with_effects(EffectSet::realistic(EffectName::QuadraticDrag)),
        &State::zeros(),
        &mut |t, x| exc.command(t, x),
        secs,
        10.0,
        0,
    )
    .unwrap();
    let max_radius = flight
        .samples
        .iter()
        .map(|s| s.state.fixed_rows::<2>(0).norm())
        .fold(0.0, f64::max);
    println!("closed-loop excitation: max radius {max_radius} m");
    assert!(max_radius < 4.0, "max radius {max_radius} m");
    for a in 0..2 {
        let u: Vec<f64> = flight.samples.iter().map(|s| s.input[a]).collect();
        assert!(u.iter().all(|v| v.abs() <= 0.6));
        let mean = u.iter().sum::<f64>() / u.len() as f64;
        let std = (u.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / u.len() as f64).sqrt();
        assert!(std > 0.2, "axis {a} command std {std}");
        // A range of speeds: each third of [0, 0.6) m/s holds ≥ 5 % of the samples (measured:
        // ≈ 55 %, 35 %, 10.5 %; quadratic drag caps the speed at ≈ 0.53 m/s).
        let speeds: Vec<f64> = flight
            .samples
            .iter()
            .map(|s| s.state[a + 2].abs())
            .collect();
        for band in 0..3 {
            let lo = 0.2 * band as f64;
            let share = speeds
                .iter()
                .filter(|v| **v >= lo && **v < lo + 0.2)
                .count() as f64
                / speeds.len() as f64;
            println!("axis {a} speed band {band}: {share}");
            assert!(share > 0.05, "axis {a} band {band}: {share}");
        }
    }
}

#[test]
fn open_loop_excitation_is_bounded_and_changes_every_half_to_two_seconds() {
    let exc = Excitation::new(
        ExcitationSettings {
            position_gain_per_sec: None,
            smooth_probability: 0.0,
            ..ExcitationSettings::default()
        },
        1,
        60.0,
    );
    let far = State::new(100.0, -100.0, 0.0, 0.0);
    let mut last = exc.command(0.0, &far);
    let mut last_change = 0.0;
    let mut changes = 0;
    for k in 1..6000 {
        let t = k as f64 * 0.01;
        let u = exc.command(t, &far);
        assert!(u.amax() <= 0.6);
        assert_eq!(u, exc.reference(t), "open loop ignores the position");
        if u != last {
            let held = t - last_change;
            assert!((0.5 - 0.011..=2.0 + 0.011).contains(&held), "held {held}");
            last_change = t;
            changes += 1;
        }
        last = u;
    }
    assert!(changes >= 30, "{changes}");
}

#[test]
fn rejects_bad_settings_and_arguments() {
    let mut s = exact_settings(EffectSet::none());
    s.rk4_max_substep_secs = 0.003;
    assert!(matches!(
        Plant::new(s, State::zeros(), 0),
        Err(PlantError::InvalidSetting {
            name: "rk4_max_substep_secs",
            ..
        })
    ));
    let s = exact_settings(EffectSet::none().with(Effect::ConstantWind {
        ax_mps2: f64::NAN,
        ay_mps2: 0.0,
    }));
    assert!(matches!(
        Plant::new(s, State::zeros(), 0),
        Err(PlantError::Effects(_))
    ));
    let mut plant = Plant::new(PlantSettings::default(), State::zeros(), 0).unwrap();
    assert!(matches!(
        plant.advance(-0.1, &Input::zeros()),
        Err(PlantError::InvalidStep(_))
    ));
    assert!(matches!(
        plant.advance(0.1, &Input::new(f64::NAN, 0.0)),
        Err(PlantError::NonFiniteCommand(_))
    ));
    assert!(
        Plant::new(
            PlantSettings::default(),
            State::new(f64::NAN, 0.0, 0.0, 0.0),
            0
        )
        .is_err()
    );
}

#[test]
fn loop_gain_step_settles_at_k_u_with_the_first_order_closed_form() {
    let (kx, ky) = (0.8, 1.15);
    let e = EffectSet::none().with(Effect::LoopGain { kx, ky });
    let u = Input::new(0.5, -0.4);
    let mut plant = Plant::new(exact_settings(e), State::zeros(), 0).unwrap();
    let mut worst = 0.0f64;
    for _ in 0..200 {
        plant.advance(0.01, &u).unwrap();
        let x = plant.true_state();
        for (a, k) in [(0, kx), (1, ky)] {
            let (p, v) = first_order_step(k * u[a], TAU, 0.0, plant.time_secs());
            worst = worst.max((x[a] - p).abs()).max((x[a + 2] - v).abs());
        }
    }
    assert!(worst < 1e-9, "worst deviation {worst}");
    let v = steady_velocity(e, u, 5.0);
    assert!((v[0] - kx * u[0]).abs() < 1e-6 && (v[1] - ky * u[1]).abs() < 1e-6);
}

/// Closed-form step response of `(1 + βτs)/(1 + τs)` from rest, step `u` at `t0`:
/// `v = u(1 − (1 − β)e^{−s/τ})`, `p = u(s − (1 − β)τ(1 − e^{−s/τ}))`.
fn feedforward_step(u: f64, beta: f64, tau: f64, t0: f64, t: f64) -> (f64, f64) {
    if t < t0 {
        return (0.0, 0.0);
    }
    let s = t - t0;
    let decay = (-s / tau).exp();
    (
        u * (s - (1.0 - beta) * tau * (1.0 - decay)),
        u * (1.0 - (1.0 - beta) * decay),
    )
}

#[test]
fn feedforward_step_matches_the_closed_form_through_a_delay() {
    // The delayed switch falls inside a 10 ms step; the jump happens exactly there.
    let (bx, by) = (0.6, 0.25);
    let d = 0.083;
    let t0 = 0.2;
    let e = EffectSet::none()
        .with(Effect::Feedforward {
            beta_x: bx,
            beta_y: by,
        })
        .with(Effect::InputDelay { delay_secs: d });
    let u = Input::new(0.5, -0.25);
    let mut plant = Plant::new(exact_settings(e), State::zeros(), 0).unwrap();
    let mut worst = 0.0f64;
    for k in 0..150 {
        let cmd = if k < 20 { Input::zeros() } else { u };
        plant.advance(0.01, &cmd).unwrap();
        let x = plant.true_state();
        for (a, b) in [(0, bx), (1, by)] {
            let (p, v) = feedforward_step(u[a], b, TAU, t0 + d, plant.time_secs());
            worst = worst.max((x[a] - p).abs()).max((x[a + 2] - v).abs());
        }
    }
    assert!(worst < 1e-9, "worst deviation {worst}");
}

#[test]
fn the_effects_model_rolls_out_the_plant_with_gain_feedforward_and_delay() {
    use cloudpilot_core::model::Dynamics;
    use cloudpilot_core::model::effects::EffectsModel;
    let effects = EffectSet::none()
        .with(Effect::LoopGain { kx: 0.85, ky: 1.1 })
        .with(Effect::Feedforward {
            beta_x: 0.5,
            beta_y: 0.3,
        })
        .with(Effect::InputDelay { delay_secs: 0.035 })
        .with(Effect::QuadraticDrag { c_per_m: 0.6 });
    let dt = 0.01;
    let inputs: Vec<Input> = (0..300)
        .map(|k| Input::new(0.5 * ((k / 37) as f64).sin(), 0.4 * ((k / 23) as f64).cos()))
        .collect();
    let mut plant = Plant::new(exact_settings(effects), State::zeros(), 0).unwrap();
    let mut states = vec![plant.true_state()];
    for u in &inputs {
        plant.advance(dt, u).unwrap();
        states.push(plant.true_state());
    }
    let model = EffectsModel::new(NominalParams::default(), effects, dt).unwrap();
    // From any logged state, the model driven by the log follows the plant.
    for start in [0, 1, 57, 200] {
        let sim = model.simulate_logged(&states[start], &inputs, start, 60);
        let worst = sim
            .iter()
            .enumerate()
            .map(|(i, x)| (x - states[start + i + 1]).amax())
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "start {start}: worst {worst}");
    }
    // Without the feedforward the rollout is visibly off.
    let without = EffectsModel::new(
        NominalParams::default(),
        effects.without(EffectName::Feedforward),
        dt,
    )
    .unwrap();
    let sim = without.simulate_logged(&states[57], &inputs, 57, 60);
    assert!((sim[59] - states[117]).amax() > 1e-2);
}
