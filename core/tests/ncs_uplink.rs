//! The uplink compensator: which step of which horizon, and the failsafe.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use cloudpilot_core::Nanos;
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::model::{Input, State};
use cloudpilot_core::ncs::messages::{FailsafeReason, FailsafeStatus, Horizon, UavCommand};
use cloudpilot_core::ncs::uplink::{HorizonOutcome, UplinkCompensator, UplinkSettings};

const MS: Nanos = 1_000_000;

/// Horizon `seq` stamped at `stamp` whose step `i` is `[seq + i/100, −i/100]`, so the
/// command identifies both the horizon and the step.
fn horizon(seq: u64, stamp: Nanos, len: usize) -> Horizon {
    Horizon {
        seq,
        stamp_server_nanos: stamp,
        dt_secs: 0.1,
        inputs: (0..len)
            .map(|i| [seq as f64 + i as f64 / 100.0, -(i as f64) / 100.0])
            .collect(),
        predicted: Vec::new(),
        compensate_uplink: true,
    }
}

/// Default settings but no command clamp, so the test inputs pass through unchanged,
/// and a 3 s age limit, so a whole 20-step horizon can be walked.
fn comp() -> UplinkCompensator {
    UplinkCompensator::new(UplinkSettings {
        max_command_mps: 100.0,
        max_horizon_age_secs: 3.0,
        ..UplinkSettings::default()
    })
    .unwrap()
}

#[test]
fn commands_are_clamped_to_the_safety_bound() {
    let mut c = UplinkCompensator::new(UplinkSettings::default()).unwrap();
    c.on_horizon(horizon(3, 0, 20), 0);
    let out = c.step(0, Some(0), &State::zeros());
    assert_eq!(out.command, Input::new(1.0, 0.0));
}

#[test]
fn picks_floor_of_elapsed_over_dt_and_holds_within_the_step() {
    let mut c = comp();
    let stamp = 10_000 * MS;
    assert_eq!(
        c.on_horizon(horizon(1, stamp, 20), 0),
        HorizonOutcome::Accepted
    );
    let x = State::zeros();
    // (elapsed ms, expected index, expected fraction)
    for (elapsed_ms, index, fraction) in [
        (0, 0, 0.0),
        (537, 5, 0.37),
        (300, 3, 0.0), // exactly on a boundary: step 3, not 2
        (299, 2, 0.99),
        (1_234, 12, 0.34),
        (1_999, 19, 0.99),
    ] {
        let out = c.step(0, Some(stamp + elapsed_ms * MS), &x);
        let a = out.applied.expect("flying the horizon");
        assert_eq!(
            (a.horizon_seq, a.index),
            (1, index),
            "elapsed {elapsed_ms} ms"
        );
        assert!((a.fraction - fraction).abs() < 1e-9);
        // Held, not interpolated: exactly u(k+index|k).
        assert_eq!(
            out.command,
            Input::new(1.0 + index as f64 / 100.0, -(index as f64) / 100.0)
        );
        assert_eq!(out.failsafe, FailsafeStatus::Off);
    }
    // A stamp that the clock estimate places in the future: step 0.
    let out = c.step(0, Some(stamp - 20 * MS), &x);
    assert_eq!(out.applied.unwrap().index, 0);
}

#[test]
fn newest_by_stamp_wins_over_last_to_arrive() {
    let mut c = comp();
    let x = State::zeros();
    // Sent at 0, 100, 200 ms; arrive in the order 2, 0, 1, 2 (duplicate).
    assert_eq!(
        c.on_horizon(horizon(2, 200 * MS, 20), 500 * MS),
        HorizonOutcome::Accepted
    );
    assert_eq!(
        c.on_horizon(horizon(0, 0, 20), 510 * MS),
        HorizonOutcome::Older
    );
    assert_eq!(
        c.on_horizon(horizon(1, 100 * MS, 20), 520 * MS),
        HorizonOutcome::Older
    );
    assert_eq!(
        c.on_horizon(horizon(2, 200 * MS, 20), 530 * MS),
        HorizonOutcome::Duplicate
    );
    let out = c.step(540 * MS, Some(540 * MS), &x);
    let a = out.applied.unwrap();
    assert_eq!((a.horizon_seq, a.index), (2, 3)); // (540 − 200)/100 = 3.4
    assert_eq!(a.active_since_uav_nanos, 500 * MS);
    assert_eq!(c.horizon_counts(), (4, 3));
    // A newer one replaces it.
    assert_eq!(
        c.on_horizon(horizon(3, 300 * MS, 20), 600 * MS),
        HorizonOutcome::Accepted
    );
    let a = c.step(600 * MS, Some(600 * MS), &x).applied.unwrap();
    assert_eq!((a.horizon_seq, a.index), (3, 3));
}

#[test]
fn first_input_mode_applies_u0_of_the_newest() {
    let mut c = comp();
    let mut h = horizon(4, 0, 20);
    h.compensate_uplink = false;
    c.on_horizon(h, 0);
    let out = c.step(0, Some(730 * MS), &State::zeros());
    assert_eq!(out.applied.unwrap().index, 0);
    assert_eq!(out.command, Input::new(4.0, 0.0));
}

#[test]
fn failsafe_reasons_before_and_at_the_end_of_a_horizon() {
    let mut c = comp();
    let x = State::new(1.0, 2.0, 0.0, 0.0);
    let out = c.step(0, Some(0), &x);
    assert_eq!(
        (out.failsafe, out.failsafe_reason),
        (FailsafeStatus::Hold, Some(FailsafeReason::NoHorizon))
    );
    c.on_horizon(horizon(1, 0, 3), 0);
    let out = c.step(0, None, &x);
    assert_eq!(out.failsafe_reason, Some(FailsafeReason::ClockNotSynced));
    assert_eq!(c.step(0, Some(299 * MS), &x).failsafe, FailsafeStatus::Off);
    let out = c.step(0, Some(300 * MS), &x);
    assert_eq!(
        (out.failsafe, out.failsafe_reason),
        (FailsafeStatus::Hold, Some(FailsafeReason::HorizonExhausted))
    );
    assert!(out.applied.is_none());
}

/// Horizons every 100 ms with a 0.45 s uplink delay, an outage from 5 s to 20 s of send
/// time, and a plant (the exact nominal model at the 10 ms inner-loop step) flying the
/// commands: the failsafe must engage when the newest horizon gets too old, hold the
/// position, land after `land_after_secs`, and recover on the first fresh horizon.
#[test]
fn failsafe_engages_on_an_outage_holds_lands_and_recovers() {
    let settings = UplinkSettings {
        land_after_secs: 8.0,
        ..UplinkSettings::default()
    };
    let mut c = UplinkCompensator::new(settings).unwrap();
    let plant = NominalModel::new(NominalParams::default(), 0.1).unwrap();
    let delay = 450 * MS;
    let mut x = State::zeros();
    let (mut engaged_at, mut landing_at, mut recovered_at) = (None, None, None);
    let mut hold_point = None;
    let mut max_hold_dev: f64 = 0.0;
    let mut flying = false;
    for tick in 0..3000 {
        let now = tick * 10 * MS;
        // Horizon k is sent at k·100 ms (constant 0.4 m/s in x) and arrives 450 ms later.
        if now >= delay && (now - delay) % (100 * MS) == 0 {
            let sent = now - delay;
            let in_outage = (5_000 * MS..20_000 * MS).contains(&sent);
            if !in_outage {
                let mut h = horizon((sent / (100 * MS)) as u64, sent, 20);
                h.inputs = vec![[0.4, 0.0]; 20];
                c.on_horizon(h, now);
            }
        }
        let out = c.step(now, Some(now), &x);
        match out.failsafe {
            FailsafeStatus::Off => {
                flying = true;
                if engaged_at.is_some() && recovered_at.is_none() {
                    recovered_at = Some(now);
                }
            }
            // Before the first horizon arrives it holds too (reason `no_horizon`).
            FailsafeStatus::Hold | FailsafeStatus::Landing if flying => {
                if engaged_at.is_none() {
                    engaged_at = Some(now);
                    hold_point = Some((x[0], x[1]));
                    assert_eq!(out.failsafe_reason, Some(FailsafeReason::HorizonTooOld));
                }
                if out.failsafe == FailsafeStatus::Landing && landing_at.is_none() {
                    landing_at = Some(now);
                }
                if now - engaged_at.unwrap() > 4_000 * MS {
                    let (hx, hy) = hold_point.unwrap();
                    max_hold_dev =
                        max_hold_dev.max(((x[0] - hx).powi(2) + (x[1] - hy).powi(2)).sqrt());
                }
            }
            _ => assert_eq!(out.failsafe_reason, Some(FailsafeReason::NoHorizon)),
        }
        x = plant.step_secs(&x, &out.command, 0.01);
    }
    // Last horizon before the outage was sent at 4.9 s; too old 1.5 s later (+ one tick).
    let engaged_at = engaged_at.expect("failsafe engaged");
    assert!(
        (6_400 * MS..=6_410 * MS).contains(&engaged_at),
        "engaged at {engaged_at}"
    );
    assert_eq!(landing_at, Some(engaged_at + 8_000 * MS));
    // The first horizon after the outage (sent at 20 s) arrives at 20.45 s.
    assert_eq!(recovered_at, Some(20_450 * MS));
    // Holding: back within 2 cm of where it was when the failsafe began (it had 0.4 m/s).
    assert!(max_hold_dev < 0.02, "hold deviation {max_hold_dev}");
}

#[test]
fn commanded_land_overrides_until_resume() {
    let mut c = comp();
    c.on_horizon(horizon(1, 0, 20), 0);
    let x = State::zeros();
    c.on_command(UavCommand::Land);
    let out = c.step(0, Some(100 * MS), &x);
    assert_eq!(
        (out.failsafe, out.failsafe_reason),
        (FailsafeStatus::Landing, Some(FailsafeReason::Commanded))
    );
    c.on_command(UavCommand::Resume);
    assert_eq!(c.step(0, Some(100 * MS), &x).failsafe, FailsafeStatus::Off);
}

#[test]
fn without_uplink_compensation_the_fraction_saturates_at_one_and_is_accepted() {
    let mut c = comp();
    let stamp = 10_000 * MS;
    let mut h = horizon(1, stamp, 20);
    h.compensate_uplink = false;
    assert_eq!(c.on_horizon(h, 0), HorizonOutcome::Accepted);
    let x = State::zeros();
    for (elapsed_ms, fraction) in [(-5, 0.0), (0, 0.0), (40, 0.4), (250, 1.0), (1_400, 1.0)] {
        let a = c
            .step(0, Some(stamp + elapsed_ms * MS), &x)
            .applied
            .unwrap();
        assert_eq!(a.index, 0, "inputs[0] is held");
        assert!(
            (a.fraction - fraction).abs() < 1e-9,
            "{elapsed_ms} ms: {}",
            a.fraction
        );
        // What the UAV reports passes the server's validation.
        let t = cloudpilot_core::ncs::messages::UavToServer::Telemetry(
            cloudpilot_core::ncs::messages::Telemetry {
                seq: 0,
                stamp_uav_nanos: 0,
                state: [0.0; 4],
                command: [1.0, 0.0],
                applied: Some(a),
                failsafe: FailsafeStatus::Off,
                failsafe_reason: None,
                clock_offset_nanos: None,
                clock_rtt_nanos: None,
            },
        );
        assert!(
            t.validate(&cloudpilot_core::ncs::messages::MessageLimits::default())
                .is_ok()
        );
    }
}
