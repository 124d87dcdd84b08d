//! Randomised (seeded, reproducible) fuzzing of the message parser and the Session and
//! UavClient state machines with arbitrary and adversarial messages at arbitrary times,
//! checking invariants after every step: no panic, every internal collection bounded,
//! no horizon sent from a stale estimate, logged stamps strictly increasing, estimates
//! and commands finite, and what the UAV sends passing the server's validation.
//!
//! CI runs a few seconds' worth. Longer on demand:
//! `CLOUDPILOT_FUZZ_CASES=20000 cargo test --release -p cloudpilot-core --test ncs_fuzz`
//! (`CLOUDPILOT_FUZZ_SEED` picks another seed; a failure names its case seed).

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::sync::Arc;

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use cloudpilot_core::Nanos;
use cloudpilot_core::model::State;
use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::ncs::CompensationMode;
use cloudpilot_core::ncs::downlink::MAX_SENT;
use cloudpilot_core::ncs::jitter_buffer::MAX_HELD;
use cloudpilot_core::ncs::messages::*;
use cloudpilot_core::ncs::planner::FeedbackPlanner;
use cloudpilot_core::ncs::session::{MAX_TRACKING, Session, SessionSettings};
use cloudpilot_core::ncs::session_events::{SessionEvent, SessionOutput};
use cloudpilot_core::ncs::uav_client::{UavClient, UavClientSettings};
use cloudpilot_core::trajectory::Trajectory;

const MS: Nanos = 1_000_000;
const SEC: Nanos = 1_000_000_000;

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn cases(default: u64) -> u64 {
    env_u64("CLOUDPILOT_FUZZ_CASES", default)
}

fn seed() -> u64 {
    env_u64("CLOUDPILOT_FUZZ_SEED", 0x5eed)
}

/// A time value: mostly near `now`, sometimes anything at all.
fn time_near(rng: &mut impl Rng, now: Nanos) -> Nanos {
    match rng.random_range(0..10) {
        0 => i64::MIN,
        1 => i64::MAX,
        2 => rng.random(),
        3 => now.saturating_add(rng.random_range(-3_600 * SEC..3_600 * SEC)),
        _ => now.saturating_add(rng.random_range(-3 * SEC..2 * SEC)),
    }
}

fn number(rng: &mut impl Rng, typical: f64) -> f64 {
    match rng.random_range(0..12) {
        0 => 1e308,
        1 => -1e308,
        2 => 0.0,
        3 => -0.0,
        4 => rng.random_range(-1e5..1e5),
        _ => rng.random_range(-typical..typical),
    }
}

fn state(rng: &mut impl Rng) -> [f64; 4] {
    [
        number(rng, 10.0),
        number(rng, 10.0),
        number(rng, 2.0),
        number(rng, 2.0),
    ]
}

fn telemetry(rng: &mut impl Rng, seq: u64, now: Nanos, sent: &[u64]) -> Telemetry {
    let offset = match rng.random_range(0..8) {
        0 => None,
        1 => Some(time_near(rng, 0)),
        _ => Some(-777 * MS),
    };
    let stamp_server = time_near(rng, now);
    let stamp_uav = stamp_server.saturating_sub(offset.unwrap_or(0));
    let applied = rng.random_bool(0.7).then(|| AppliedInput {
        horizon_seq: if !sent.is_empty() && rng.random_bool(0.8) {
            sent[rng.random_range(0..sent.len())]
        } else {
            rng.random()
        },
        index: rng.random_range(0..30),
        fraction: match rng.random_range(0..6) {
            0 => rng.random_range(-2.0..3.0),
            _ => rng.random_range(0.0..1.0),
        },
        active_since_uav_nanos: time_near(rng, stamp_uav),
    });
    Telemetry {
        seq,
        stamp_uav_nanos: stamp_uav,
        state: state(rng),
        command: [number(rng, 1.0), number(rng, 1.0)],
        applied,
        failsafe: FailsafeStatus::ALL[rng.random_range(0..3)],
        failsafe_reason: rng
            .random_bool(0.5)
            .then_some(FailsafeReason::HorizonTooOld),
        clock_offset_nanos: offset,
        clock_rtt_nanos: rng.random_bool(0.9).then(|| rng.random_range(-5..SEC)),
    }
}

/// A text frame: a valid message, a mutation of one, or junk.
fn mutate(rng: &mut impl Rng, text: String) -> String {
    let mut bytes = text.into_bytes();
    match rng.random_range(0..8) {
        0 if !bytes.is_empty() => {
            let cut = rng.random_range(0..bytes.len());
            bytes.truncate(cut);
        }
        1 if !bytes.is_empty() => {
            for _ in 0..rng.random_range(1..4) {
                let at = rng.random_range(0..bytes.len());
                bytes[at] = rng.random();
            }
        }
        2 => {
            bytes = (0..rng.random_range(0..64)).map(|_| rng.random()).collect();
        }
        3 => {
            let s = String::from_utf8_lossy(&bytes).replace("0.", "1e400");
            bytes = s.into_bytes();
        }
        _ => {}
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

#[test]
fn the_parsers_never_panic_and_what_they_accept_round_trips() {
    let limits = MessageLimits::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed());
    for _ in 0..cases(3_000) {
        let t = telemetry(&mut rng, 1, 5 * SEC, &[0, 1]);
        let up = match rng.random_range(0..3) {
            0 => UavToServer::Telemetry(t),
            1 => UavToServer::ClockSyncRequest {
                seq: rng.random(),
                t0_uav_nanos: rng.random(),
            },
            _ => UavToServer::Hello {
                uav_id: "u".repeat(rng.random_range(0..80)),
                protocol_version: rng.random_range(0..3),
                inner_loop_hz: number(&mut rng, 200.0),
                telemetry_hz: number(&mut rng, 50.0),
            },
        };
        let text = mutate(&mut rng, to_json(&up));
        if let Ok(msg) = parse_uav_message(&text, &limits) {
            msg.validate(&limits).unwrap();
            assert_eq!(parse_uav_message(&to_json(&msg), &limits).unwrap(), msg);
        }
        let down = ServerToUav::Horizon(Horizon {
            seq: rng.random(),
            stamp_server_nanos: rng.random(),
            dt_secs: number(&mut rng, 0.2),
            inputs: (0..rng.random_range(0..300))
                .map(|_| [number(&mut rng, 1.0), number(&mut rng, 1.0)])
                .collect(),
            predicted: Vec::new(),
            compensate_uplink: rng.random(),
        });
        let text = mutate(&mut rng, to_json(&down));
        if let Ok(msg) = parse_server_message(&text, &limits) {
            msg.validate(&limits).unwrap();
            assert_eq!(parse_server_message(&to_json(&msg), &limits).unwrap(), msg);
        }
    }
}

fn new_session(rng: &mut impl Rng) -> Session {
    let p = NominalParams::default();
    Session::new(
        "u",
        SessionSettings {
            compensation: CompensationMode::ALL[rng.random_range(0..3)],
            ..SessionSettings::default()
        },
        p,
        Arc::new(NominalModel::new(p, 0.1).unwrap()),
        Box::new(FeedbackPlanner::default()),
        Trajectory::thesis_circle(),
        0,
    )
    .unwrap()
}

/// The invariants a harness tracks across the calls of one session.
#[derive(Default)]
struct Watch {
    /// Server time of the last telemetry the session took (no error, not implausible).
    last_accepted: Option<Nanos>,
    /// Last logged stamp on this connection.
    last_logged: Option<Nanos>,
    horizons: u64,
    logged: u64,
}

impl Watch {
    fn events(&mut self, events: &[SessionEvent], case: u64) {
        for e in events {
            if let SessionEvent::Sample(s) = e {
                assert!(
                    self.last_logged.is_none_or(|l| s.stamp_server_nanos > l),
                    "case {case}: logged stamps go back: {:?} then {}",
                    self.last_logged,
                    s.stamp_server_nanos
                );
                self.last_logged = Some(s.stamp_server_nanos);
                self.logged += 1;
                assert!(s.state.iter().chain(&s.input).all(|v| v.is_finite()));
            }
        }
    }
}

/// Neither refused nor flagged as implausible.
fn took_telemetry(out: &SessionOutput) -> bool {
    let refused = out
        .to_uav
        .iter()
        .any(|m| matches!(m, ServerToUav::Error { .. }));
    let flagged = out
        .events
        .iter()
        .any(|e| matches!(e, SessionEvent::Implausible { .. }));
    !refused && !flagged
}

fn check_sizes(s: &Session, case: u64) {
    let z = s.sizes();
    assert!(
        z.sent_horizons <= MAX_SENT && z.held_for_log <= MAX_HELD && z.tracking <= MAX_TRACKING,
        "case {case}: {z:?}"
    );
}

#[test]
fn the_session_keeps_its_invariants_under_arbitrary_messages_and_times() {
    let mut master = ChaCha8Rng::seed_from_u64(seed() ^ 1);
    let steps = 400;
    let (mut horizons, mut logged) = (0, 0);
    for _ in 0..cases(60) {
        let case: u64 = master.random();
        let mut rng = ChaCha8Rng::seed_from_u64(case);
        let mut s = new_session(&mut rng);
        let mut w = Watch::default();
        let mut now: Nanos = rng.random_range(0..10 * SEC);
        let mut sent: Vec<u64> = Vec::new();
        let mut seq = 0;
        for _ in 0..steps {
            now = match rng.random_range(0..50) {
                0 => now.saturating_add(rng.random_range(0..30 * SEC)),
                1 => now.saturating_sub(rng.random_range(0..SEC)),
                _ => now.saturating_add(rng.random_range(0..60 * MS)),
            };
            match rng.random_range(0..20) {
                0 => {
                    let uav_id = if rng.random_bool(0.9) { "u" } else { "v" };
                    let hello = UavToServer::Hello {
                        uav_id: uav_id.into(),
                        protocol_version: PROTOCOL_VERSION,
                        inner_loop_hz: 100.0,
                        telemetry_hz: 20.0,
                    };
                    w.events(&s.on_message(hello, now).events, case);
                }
                1 => {
                    w.events(&s.on_disconnect().events, case);
                    w.last_accepted = None;
                    w.last_logged = None;
                }
                2 => {
                    let t = telemetry(&mut rng, seq, now, &sent);
                    let text = mutate(&mut rng, to_json(&UavToServer::Telemetry(t)));
                    let out = s.on_text(&text, now);
                    if took_telemetry(&out) && text.contains("\"telemetry\"") {
                        w.last_accepted = Some(now);
                    }
                    w.events(&out.events, case);
                }
                3..=10 => {
                    seq += 1;
                    let t = telemetry(&mut rng, seq, now, &sent);
                    let out = s.on_message(UavToServer::Telemetry(t), now);
                    if took_telemetry(&out) {
                        w.last_accepted = Some(now);
                    }
                    w.events(&out.events, case);
                }
                _ => {
                    let out = s.on_tick(now);
                    if let Some(h) = out.horizon() {
                        w.horizons += 1;
                        let fresh = w.last_accepted.is_some_and(|t| {
                            now.saturating_sub(t) <= 2 * SEC && now >= t.saturating_sub(SEC)
                        });
                        assert!(fresh, "case {case}: horizon from a stale estimate");
                        assert!(h.inputs.iter().flatten().all(|v| v.is_finite()));
                        sent.push(h.seq);
                        let e = s.last_estimate().unwrap();
                        assert!(e.state.iter().all(|v| v.is_finite()), "case {case}");
                    }
                    w.events(&out.events, case);
                }
            }
            check_sizes(&s, case);
        }
        horizons += w.horizons;
        logged += w.logged;
    }
    // The sequences reach the interesting states, not only the refusals.
    eprintln!("horizons sent {horizons}, samples logged {logged}");
    assert!(horizons > 0 && logged > 0);
}

#[test]
fn the_uav_client_keeps_its_invariants_under_arbitrary_server_messages() {
    let limits = MessageLimits::default();
    let mut master = ChaCha8Rng::seed_from_u64(seed() ^ 2);
    let mut flying = 0;
    for _ in 0..cases(60) {
        let case: u64 = master.random();
        let mut rng = ChaCha8Rng::seed_from_u64(case);
        let settings = UavClientSettings::default();
        let max_command = settings.uplink.max_command_mps;
        let mut c = UavClient::new(settings).unwrap();
        let offset: Nanos = rng.random_range(-5 * SEC..5 * SEC);
        let mut now: Nanos = rng.random_range(0..SEC);
        let mut pending: Vec<UavToServer> = c.connect(now);
        let x = State::new(1.0, -2.0, 0.1, 0.0);
        for _ in 0..600 {
            now = match rng.random_range(0..100) {
                0 => now.saturating_add(rng.random_range(0..20 * SEC)),
                _ => now.saturating_add(10 * MS),
            };
            let server_now = now.saturating_add(offset);
            // Answer what the client sent, honestly or not.
            for m in pending.drain(..) {
                let reply = match m {
                    UavToServer::Hello { uav_id, .. } => ServerToUav::Welcome {
                        uav_id,
                        protocol_version: PROTOCOL_VERSION,
                        mpc_dt_secs: 0.1,
                        server_nanos: time_near(&mut rng, server_now),
                    },
                    UavToServer::ClockSyncRequest { seq, t0_uav_nanos } => {
                        let (t1, t2) = if rng.random_bool(0.8) {
                            (server_now - 20 * MS, server_now - 20 * MS)
                        } else {
                            (time_near(&mut rng, server_now), rng.random())
                        };
                        ServerToUav::ClockSyncReply {
                            seq,
                            t0_uav_nanos,
                            t1_server_nanos: t1,
                            t2_server_nanos: t2,
                        }
                    }
                    UavToServer::Telemetry(t) => {
                        t.validate_as_sent(&limits, case);
                        continue;
                    }
                };
                let _ = c.on_text(&to_json(&reply), now.saturating_add(20 * MS));
            }
            if rng.random_bool(0.15) {
                let h = ServerToUav::Horizon(Horizon {
                    seq: rng.random_range(0..50),
                    stamp_server_nanos: time_near(&mut rng, server_now),
                    dt_secs: 0.1,
                    inputs: (0..rng.random_range(1..30))
                        .map(|_| [number(&mut rng, 1.0), number(&mut rng, 1.0)])
                        .collect(),
                    predicted: Vec::new(),
                    compensate_uplink: rng.random_bool(0.7),
                });
                let text = mutate(&mut rng, to_json(&h));
                let _ = c.on_text(&text, now);
            }
            if rng.random_bool(0.02) {
                let command = [UavCommand::Hold, UavCommand::Land, UavCommand::Resume]
                    [rng.random_range(0..3)];
                c.on_message(ServerToUav::Command { command }, now);
            }
            let tick = c.on_tick(now, &x);
            let u = tick.uplink.command;
            flying += u64::from(tick.uplink.applied.is_some());
            assert!(
                u.iter().all(|v| v.is_finite() && v.abs() <= max_command),
                "case {case}: command {u:?}"
            );
            // A horizon in use is never ahead of the synced clock beyond the window.
            if let (Some(h), Some(now_server)) =
                (c.uplink().active_horizon(), c.clock().to_server_nanos(now))
            {
                let ahead = h.stamp_server_nanos.saturating_sub(now_server);
                assert!(
                    ahead <= (limits.max_stamp_ahead_secs * 1e9) as Nanos,
                    "case {case}: flying a horizon {ahead} ns ahead"
                );
            }
            pending.extend(tick.outgoing);
        }
    }
    eprintln!("ticks flying a horizon: {flying}");
    assert!(flying > 0);
}

trait AsSent {
    fn validate_as_sent(&self, limits: &MessageLimits, case: u64);
}

impl AsSent for Telemetry {
    /// What the UAV sends passes the server's validation (bar the numbers the test's
    /// measured state would not produce).
    fn validate_as_sent(&self, limits: &MessageLimits, case: u64) {
        let msg = UavToServer::Telemetry(self.clone());
        assert!(
            msg.validate(limits).is_ok(),
            "case {case}: the client sent {:?}",
            msg.validate(limits)
        );
    }
}
