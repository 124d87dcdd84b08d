//! Session and UavClient in closed loop, talking JSON text through emulated one-way
//! links with random delays, each party on its own clock (the UAV's clock has an offset
//! and a drift), the UAV flying the exact nominal model. A small discrete-event loop
//! stands in for the virtual-time harness.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::Arc;

use cloudpilot_core::Nanos;
use cloudpilot_core::model::State;
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::ncs::CompensationMode;
use cloudpilot_core::ncs::messages::{FailsafeStatus, to_json};
use cloudpilot_core::ncs::planner::FeedbackPlanner;
use cloudpilot_core::ncs::session::{Session, SessionSettings, SessionStats};
use cloudpilot_core::ncs::uav_client::{UavClient, UavClientSettings};
use cloudpilot_core::trajectory::Trajectory;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const MS: Nanos = 1_000_000;

#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
enum Event {
    ServerTick,
    UavTick,
    ToServer(String),
    ToUav(String),
}

struct Scenario {
    mode: CompensationMode,
    delay_mean_secs: f64,
    delay_std_secs: f64,
    /// Uplink (server → UAV) outage, true seconds.
    uplink_outage_secs: Option<(f64, f64)>,
    duration_secs: f64,
    seed: u64,
}

struct Outcome {
    /// XY-RMSE of the true position against the trajectory after 10 s, m.
    xy_rmse_m: f64,
    stats: SessionStats,
    /// Clock-offset estimate error at the end, s.
    clock_error_secs: f64,
    /// Failsafe states the server saw, with true time.
    failsafe_seen: Vec<(f64, FailsafeStatus)>,
}

const UAV_OFFSET_SECS: f64 = 1234.5;
const UAV_DRIFT: f64 = 40e-6;

fn uav_clock(true_nanos: Nanos) -> Nanos {
    (true_nanos as f64 * (1.0 + UAV_DRIFT) + UAV_OFFSET_SECS * 1e9).round() as Nanos
}

fn true_of_uav(uav_nanos: Nanos) -> Nanos {
    ((uav_nanos as f64 - UAV_OFFSET_SECS * 1e9) / (1.0 + UAV_DRIFT)).round() as Nanos
}

fn fly(sc: &Scenario) -> Outcome {
    let mut rng = ChaCha8Rng::seed_from_u64(sc.seed);
    let delay: Normal<f64> = Normal::new(sc.delay_mean_secs, sc.delay_std_secs).unwrap();
    let params = NominalParams::default();
    let model = Arc::new(NominalModel::new(params, 0.1).unwrap());
    let traj = Trajectory::thesis_circle();
    let settings = SessionSettings {
        compensation: sc.mode,
        ..SessionSettings::default()
    };
    let mut session = Session::new(
        "uav-7",
        settings,
        params,
        model.clone(),
        Box::new(FeedbackPlanner::default()),
        traj.clone(),
        0,
    )
    .unwrap();
    let mut client = UavClient::new(UavClientSettings {
        uav_id: "uav-7".into(),
        ..UavClientSettings::default()
    })
    .unwrap();
    let mut queue: BinaryHeap<Reverse<(Nanos, u64, Event)>> = BinaryHeap::new();
    let mut order = 0u64;
    let mut push = |q: &mut BinaryHeap<_>, at: Nanos, e: Event| {
        order += 1;
        q.push(Reverse((at, order, e)));
    };
    let mut x = traj.sample(0.0);
    let mut last_uav_true: Nanos = 0;
    let mut u = cloudpilot_core::model::Input::zeros();
    let (mut se, mut n) = (0.0, 0usize);
    let mut failsafe_seen = Vec::new();
    for m in client.connect(uav_clock(0)) {
        push(
            &mut queue,
            (delay.sample(&mut rng).max(0.001) * 1e9) as Nanos,
            Event::ToServer(to_json(&m)),
        );
    }
    push(&mut queue, 0, Event::ServerTick);
    push(&mut queue, true_of_uav(uav_clock(0)), Event::UavTick);
    let end = (sc.duration_secs * 1e9) as Nanos;
    while let Some(Reverse((now, _, ev))) = queue.pop() {
        if now > end {
            break;
        }
        // Advance the plant to `now` with the command held since the last UAV tick.
        match ev {
            Event::ServerTick => {
                for h in session.on_tick(now).to_uav {
                    let secs = now as f64 / 1e9;
                    let lost = sc
                        .uplink_outage_secs
                        .is_some_and(|(a, b)| secs >= a && secs < b);
                    if !lost {
                        let at = now + (delay.sample(&mut rng).max(0.001) * 1e9) as Nanos;
                        push(&mut queue, at, Event::ToUav(to_json(&h)));
                    }
                }
                push(&mut queue, now + 100 * MS, Event::ServerTick);
            }
            Event::ToServer(text) => {
                let before = session.stats().telemetry_received;
                for reply in session.on_text(&text, now).to_uav {
                    let at = now + (delay.sample(&mut rng).max(0.001) * 1e9) as Nanos;
                    push(&mut queue, at, Event::ToUav(to_json(&reply)));
                }
                if session.stats().telemetry_received > before {
                    failsafe_seen.push((now as f64 / 1e9, session.stats().failsafe));
                }
            }
            Event::ToUav(text) => {
                let out = client.on_text(&text, uav_clock(now)).unwrap();
                assert!(out.is_empty());
            }
            Event::UavTick => {
                x = model.step_secs(&x, &u, (now - last_uav_true) as f64 / 1e9);
                last_uav_true = now;
                let tick = client.on_tick(uav_clock(now), &x);
                u = tick.uplink.command;
                for m in tick.outgoing {
                    let at = now + (delay.sample(&mut rng).max(0.001) * 1e9) as Nanos;
                    push(&mut queue, at, Event::ToServer(to_json(&m)));
                }
                if now >= 10_000 * MS {
                    let d = traj.sample(now as f64 / 1e9);
                    se += (x[0] - d[0]).powi(2) + (x[1] - d[1]).powi(2);
                    n += 1;
                }
                let next_uav = uav_clock(now) + 10 * MS;
                push(&mut queue, true_of_uav(next_uav), Event::UavTick);
            }
        }
    }
    let est = client.clock().estimate().unwrap();
    let uav_now = uav_clock(end);
    let clock_error_secs = (est.to_server_nanos(uav_now) - true_of_uav(uav_now)) as f64 / 1e9;
    let _: &State = &x;
    Outcome {
        xy_rmse_m: (se / n as f64).sqrt(),
        stats: session.stats(),
        clock_error_secs,
        failsafe_seen,
    }
}

fn scenario(mode: CompensationMode, seed: u64) -> Scenario {
    Scenario {
        mode,
        delay_mean_secs: 0.5,
        delay_std_secs: 0.1,
        uplink_outage_secs: None,
        duration_secs: 40.0,
        seed,
    }
}

#[test]
fn compensation_beats_none_under_thesis_delays() {
    for seed in [1, 2] {
        let none = fly(&scenario(CompensationMode::None, seed));
        let thesis = fly(&scenario(CompensationMode::Thesis, seed));
        let exact = fly(&scenario(CompensationMode::Exact, seed));
        eprintln!(
            "seed {seed}: XY-RMSE none {:.4} thesis {:.4} exact {:.4} m; clock error {:.1} ms; τu {:?} τd {:?}",
            none.xy_rmse_m,
            thesis.xy_rmse_m,
            exact.xy_rmse_m,
            exact.clock_error_secs * 1e3,
            exact.stats.tau_u_secs,
            exact.stats.tau_d_secs,
        );
        assert!(thesis.xy_rmse_m < 0.5 * none.xy_rmse_m);
        assert!(exact.xy_rmse_m < 0.5 * none.xy_rmse_m);
        // The session's delay estimates see the N(0.5, 0.1) links (through the clock
        // estimate, whose error is part of them).
        let tu = exact.stats.tau_u_secs.unwrap();
        let td = exact.stats.tau_d_secs.unwrap();
        assert!(
            (tu - 0.5).abs() < 0.06 && (td - 0.5).abs() < 0.06,
            "τu {tu} τd {td}"
        );
        assert_eq!(exact.stats.messages_refused, 0);
    }
}

#[test]
fn clean_link_tracks_closely_and_syncs_the_clock() {
    let sc = Scenario {
        delay_mean_secs: 0.02,
        delay_std_secs: 0.002,
        ..scenario(CompensationMode::Exact, 3)
    };
    let out = fly(&sc);
    eprintln!(
        "clean: XY-RMSE {:.4} m, clock error {:.3} ms",
        out.xy_rmse_m,
        out.clock_error_secs * 1e3
    );
    assert!(out.clock_error_secs.abs() < 1e-3);
    assert!(out.xy_rmse_m < 0.05);
    assert_eq!(out.stats.failsafe, FailsafeStatus::Off);
}

#[test]
fn uplink_outage_engages_the_failsafe_and_the_loop_recovers() {
    let sc = Scenario {
        uplink_outage_secs: Some((20.0, 24.0)),
        ..scenario(CompensationMode::Exact, 4)
    };
    let out = fly(&sc);
    let during: Vec<_> = out
        .failsafe_seen
        .iter()
        .filter(|(t, _)| (22.5..24.0).contains(t))
        .collect();
    assert!(
        !during.is_empty() && during.iter().all(|(_, f)| *f == FailsafeStatus::Hold),
        "{during:?}"
    );
    let after: Vec<_> = out
        .failsafe_seen
        .iter()
        .filter(|(t, _)| *t > 27.0)
        .collect();
    assert!(!after.is_empty() && after.iter().all(|(_, f)| *f == FailsafeStatus::Off));
}
