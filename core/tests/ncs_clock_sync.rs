//! Clock sync against a simulated pair of clocks: the server clock is true time, the
//! UAV clock is `true·(1 + drift) + offset`; each exchange's one-way delays are drawn
//! per direction as `floor + Exp(jitter mean)` (propagation plus queueing, the delay
//! model NTP's filter is designed for).

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use cloudpilot_core::Nanos;
use cloudpilot_core::ncs::clock_sync::*;
use cloudpilot_core::ncs::messages::ServerToUav;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Link {
    up_floor_secs: f64,
    down_floor_secs: f64,
    jitter_mean_secs: f64,
    /// If > 0: Gaussian instead of exponential jitter (the thesis's N(0.5, 0.1) links:
    /// floor = mean), truncated at 1 ms.
    gaussian_std_secs: f64,
}

impl Link {
    fn one_way(&self, rng: &mut ChaCha8Rng, floor: f64) -> f64 {
        if self.gaussian_std_secs > 0.0 {
            let n: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng);
            (floor + self.gaussian_std_secs * n).max(1e-3)
        } else {
            floor + exp(rng, self.jitter_mean_secs)
        }
    }
}

struct Clocks {
    offset_secs: f64,
    drift: f64,
}

impl Clocks {
    fn uav_nanos(&self, true_secs: f64) -> Nanos {
        ((true_secs * (1.0 + self.drift) + self.offset_secs) * 1e9).round() as Nanos
    }
    fn true_secs_of_uav(&self, uav_nanos: Nanos) -> f64 {
        (uav_nanos as f64 / 1e9 - self.offset_secs) / (1.0 + self.drift)
    }
}

fn exp(rng: &mut ChaCha8Rng, mean: f64) -> f64 {
    -mean * (1.0 - rng.random::<f64>()).ln()
}

/// Runs the client for `duration_secs` of true time with 1 ms polling; returns it.
fn run(link: &Link, clocks: &Clocks, duration_secs: f64, seed: u64) -> ClockSyncClient {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut client = ClockSyncClient::new(ClockSyncSettings::default()).unwrap();
    let mut in_flight: Vec<(f64, ServerToUav)> = Vec::new();
    let mut t = 0.0;
    while t < duration_secs {
        let now_uav = clocks.uav_nanos(t);
        in_flight.sort_by(|a, b| a.0.total_cmp(&b.0));
        while in_flight.first().is_some_and(|(at, _)| *at <= t) {
            let (at, reply) = in_flight.remove(0);
            assert_eq!(
                client.on_reply(&reply, clocks.uav_nanos(at)),
                ReplyOutcome::Accepted
            );
        }
        if let Some(req) = client.poll(now_uav) {
            let arrive = t + link.one_way(&mut rng, link.up_floor_secs);
            let send = arrive + 50e-6;
            let reply =
                clock_sync_reply(&req, (arrive * 1e9) as Nanos, (send * 1e9) as Nanos).unwrap();
            let back = send + link.one_way(&mut rng, link.down_floor_secs);
            in_flight.push((back, reply));
        }
        t += 1e-3;
    }
    client
}

/// `estimated server time − true server time` at true time `t`, seconds.
fn error_secs(client: &ClockSyncClient, clocks: &Clocks, t: f64) -> f64 {
    let server = client.to_server_nanos(clocks.uav_nanos(t)).unwrap();
    server as f64 / 1e9 - t
}

#[test]
fn needs_more_samples_before_the_first_estimate() {
    let mut c = ClockSyncClient::new(ClockSyncSettings::default()).unwrap();
    assert_eq!(
        c.state(),
        ClockSyncState::NeedsMoreSamples { have: 0, need: 4 }
    );
    assert_eq!(c.to_server_nanos(0), None);
    for i in 0..3 {
        let t0 = i * 50_000_000;
        let req = c.poll(t0).expect("burst request due");
        let reply = clock_sync_reply(&req, t0 + 1_000 + 10_000, t0 + 1_000 + 10_000).unwrap();
        assert_eq!(
            c.on_reply(&reply, t0 + 2_000 + 10_000),
            ReplyOutcome::Accepted
        );
        assert!(matches!(c.state(), ClockSyncState::NeedsMoreSamples { .. }));
    }
    let req = c.poll(200_000_000).unwrap();
    let reply = clock_sync_reply(&req, 200_001_000 + 10_000, 200_001_000 + 10_000).unwrap();
    // A duplicate of a reply is refused the second time.
    assert_eq!(c.on_reply(&reply, 200_012_000), ReplyOutcome::Accepted);
    assert_eq!(c.on_reply(&reply, 200_012_000), ReplyOutcome::Unsolicited);
    let ClockSyncState::Synced(e) = c.state() else {
        panic!("should be synced")
    };
    // offset = ((t1−t0)+(t2−t3))/2 = (11000 + (−1000))/2 = 5000 ns exactly.
    assert!((e.offset_nanos - 5_000.0).abs() < 1e-6, "{e:?}");
    // Once synced, the schedule slows to the re-sync interval.
    assert!(c.poll(200_000_000 + 100_000_000).is_none());
    assert!(c.poll(200_000_000 + 500_000_000).is_some());
}

#[test]
fn inconsistent_replies_are_refused() {
    let mut c = ClockSyncClient::new(ClockSyncSettings::default()).unwrap();
    let req = c.poll(1_000).unwrap();
    let reply = clock_sync_reply(&req, 5_000, 4_000).unwrap(); // t2 < t1
    assert_eq!(c.on_reply(&reply, 9_000), ReplyOutcome::Inconsistent);
    let forged = ServerToUav::ClockSyncReply {
        seq: 99,
        t0_uav_nanos: 1_000,
        t1_server_nanos: 2,
        t2_server_nanos: 3,
    };
    assert_eq!(c.on_reply(&forged, 9_000), ReplyOutcome::Unsolicited);
}

#[test]
fn offset_within_1ms_under_symmetric_jittery_delays() {
    let link = Link {
        up_floor_secs: 0.040,
        down_floor_secs: 0.040,
        jitter_mean_secs: 0.010,
        gaussian_std_secs: 0.0,
    };
    let clocks = Clocks {
        offset_secs: -3.7,
        drift: 0.0,
    };
    for seed in 1..=10 {
        let client = run(&link, &clocks, 60.0, seed);
        let err = error_secs(&client, &clocks, 60.0);
        assert!(err.abs() < 1e-3, "seed {seed}: error {:.3} ms", err * 1e3);
        // (A single exchange is off by (q_up − q_down)/2, std ≈ 7 ms here.)
    }
}

#[test]
fn constant_asymmetry_bounds_the_error_by_half_of_it() {
    // 30 ms more on the way up than down: no two-way method can see this; the error
    // must be within asymmetry/2 = 15 ms, and it is close to exactly that.
    let link = Link {
        up_floor_secs: 0.050,
        down_floor_secs: 0.020,
        jitter_mean_secs: 0.005,
        gaussian_std_secs: 0.0,
    };
    let clocks = Clocks {
        offset_secs: 12.0,
        drift: 0.0,
    };
    let client = run(&link, &clocks, 40.0, 7);
    let err = error_secs(&client, &clocks, 40.0);
    assert!(err.abs() <= 0.015 + 1e-3, "error {:.3} ms", err * 1e3);
    assert!(
        (err - 0.015).abs() < 2e-3,
        "error {:.3} ms, expected ≈ +15 ms",
        err * 1e3
    );
}

#[test]
fn drift_is_tracked() {
    // 50 ppm: 3 ms per minute, so a drift-free estimate would be off by several ms.
    let link = Link {
        up_floor_secs: 0.030,
        down_floor_secs: 0.030,
        jitter_mean_secs: 0.008,
        gaussian_std_secs: 0.0,
    };
    let clocks = Clocks {
        offset_secs: 0.8,
        drift: 50e-6,
    };
    let client = run(&link, &clocks, 120.0, 3);
    let e = *client.estimate().unwrap();
    assert!(e.drift_fitted);
    // d(server − uav)/d(uav) = −drift/(1 + drift).
    assert!(
        (e.drift_ppm() + 50.0).abs() < 5.0,
        "drift {:.2} ppm",
        e.drift_ppm()
    );
    // Now, and extrapolated 10 s past the last exchange, within 1 ms.
    for t in [120.0, 130.0] {
        let err = error_secs(&client, &clocks, t);
        assert!(err.abs() < 1e-3, "t = {t}: error {:.3} ms", err * 1e3);
    }
    // The inverse mapping agrees.
    let uav = clocks.uav_nanos(100.0);
    let back = client
        .to_uav_nanos(client.to_server_nanos(uav).unwrap())
        .unwrap();
    assert!((back - uav).abs() <= 1);
    let _ = clocks.true_secs_of_uav(uav);
}

#[test]
fn gaussian_delays_of_the_thesis_are_averaged_not_min_picked() {
    // N(0.5, 0.1) s each way: a single exchange is off by N(0, 71 ms), and the
    // minimum-delay sample is no better (for iid Gaussians the sum and the difference
    // of the two delays are independent). The estimator must fall back to averaging.
    let link = Link {
        up_floor_secs: 0.5,
        down_floor_secs: 0.5,
        jitter_mean_secs: 0.0,
        gaussian_std_secs: 0.1,
    };
    let clocks = Clocks {
        offset_secs: 5.0,
        drift: 20e-6,
    };
    for seed in 1..=5 {
        let client = run(&link, &clocks, 90.0, seed);
        let err = error_secs(&client, &clocks, 90.0);
        assert!(err.abs() < 0.015, "seed {seed}: error {:.1} ms", err * 1e3);
    }
}
