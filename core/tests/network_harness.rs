//! Capability tests of the network emulator (`sim::network`) and the virtual-time
//! harness (`sim::harness`), each against a closed form or an independent reference.

use cloudpilot_core::sim::event_queue::EventQueue;
use cloudpilot_core::sim::harness::{
    Ctx, Endpoint, Harness, HarnessError, Party, PartyClock, Role,
};
use cloudpilot_core::sim::network::{
    Delivery, Link, LinkSettings, LinkSettingsError, LossCause, Outage, SendOutcome,
};
use cloudpilot_core::{Nanos, nanos_to_secs, secs_to_nanos};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SEC: Nanos = 1_000_000_000;
const MS: Nanos = 1_000_000;

// ---------------------------------------------------------------------------------------
// Helpers

/// Sends `n` packets (their index) every `interval_nanos` and delivers everything.
fn run_link(settings: LinkSettings, seed: u64, n: u64, interval_nanos: Nanos) -> RunResult {
    let mut link = Link::new(settings, seed).expect("valid settings");
    let mut outcomes = Vec::new();
    for i in 0..n {
        outcomes.push(link.send(i as Nanos * interval_nanos, i));
    }
    let mut deliveries = Vec::new();
    while let Some(d) = link.pop_due(Nanos::MAX) {
        deliveries.push(d);
    }
    RunResult {
        outcomes,
        deliveries,
        link,
    }
}

struct RunResult {
    outcomes: Vec<SendOutcome>,
    deliveries: Vec<Delivery<u64>>,
    link: Link<u64>,
}

fn mean_std(samples: &[f64]) -> (f64, f64) {
    let n = samples.len() as f64;
    let mean = samples.iter().sum::<f64>() / n;
    let var = samples.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

fn delays_secs(deliveries: &[Delivery<u64>]) -> Vec<f64> {
    deliveries
        .iter()
        .map(|d| nanos_to_secs(d.delay_nanos()))
        .collect()
}

fn std_normal_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// Standard normal CDF by composite Simpson integration of the pdf from -12 (an
/// independent reference; std has no erf).
fn std_normal_cdf(x: f64) -> f64 {
    let a = -12.0;
    let n = 20_000;
    let h = (x - a) / n as f64;
    let mut sum = std_normal_pdf(a) + std_normal_pdf(x);
    for i in 1..n {
        let w = if i % 2 == 1 { 4.0 } else { 2.0 };
        sum += w * std_normal_pdf(a + i as f64 * h);
    }
    sum * h / 3.0
}

/// Independent count of RFC 4737 reordered packets in a delivery sequence.
fn count_reordered(send_indices: &[u64]) -> u64 {
    let mut max_seen: Option<u64> = None;
    let mut reordered = 0;
    for &i in send_indices {
        match max_seen {
            Some(m) if i < m => reordered += 1,
            _ => max_seen = Some(i),
        }
    }
    reordered
}

// ---------------------------------------------------------------------------------------
// Network emulator

#[test]
fn thesis_delay_has_the_thesis_mean_and_std() {
    let n = 20_000;
    let run = run_link(LinkSettings::thesis(), 11, n, 10 * MS);
    assert_eq!(run.deliveries.len() as u64, n);
    let (mean, std) = mean_std(&delays_secs(&run.deliveries));
    // 4 standard errors: sigma/sqrt(n) for the mean, sigma/sqrt(2n) for the std.
    println!("thesis link, {n} packets: delay mean {mean:.5} s, std {std:.5} s");
    let se_mean = 0.1 / (n as f64).sqrt();
    let se_std = 0.1 / (2.0 * n as f64).sqrt();
    assert!((mean - 0.5).abs() < 4.0 * se_mean, "mean {mean}");
    assert!((std - 0.1).abs() < 4.0 * se_std, "std {std}");
    // The link's own summary agrees with the independent computation.
    let stats = run.link.stats();
    assert!((stats.delay_mean_secs().expect("samples") - mean).abs() < 1e-12);
    assert!((stats.delay_std_secs().expect("samples") - std).abs() < 1e-12);
    assert_eq!(stats.delay_samples_nanos.len() as u64, n);
}

#[test]
fn small_mean_delay_is_a_truncated_normal_never_negative() {
    let (mu, sigma) = (0.05, 0.1);
    let n = 20_000;
    let run = run_link(LinkSettings::normal(mu, sigma), 3, n, 10 * MS);
    let delays = delays_secs(&run.deliveries);
    assert!(delays.iter().all(|&d| d >= 0.0), "a delay was negative");

    // Closed form of N(mu, sigma^2) truncated to [0, inf): alpha = -mu/sigma,
    // lambda = phi(alpha) / (1 - Phi(alpha)); mean = mu + sigma*lambda,
    // var = sigma^2 (1 + alpha*lambda - lambda^2).
    let alpha = -mu / sigma;
    let lambda = std_normal_pdf(alpha) / (1.0 - std_normal_cdf(alpha));
    let mean_ref = mu + sigma * lambda;
    let std_ref = sigma * (1.0 + alpha * lambda - lambda * lambda).sqrt();
    let (mean, std) = mean_std(&delays);
    println!(
        "N(0.05, 0.1) truncated: mean {mean:.5} (closed form {mean_ref:.5}), std {std:.5} ({std_ref:.5})"
    );
    let se_mean = std_ref / (n as f64).sqrt();
    assert!(mean_ref > mu + 0.03, "truncation shifts the mean up");
    assert!(
        (mean - mean_ref).abs() < 4.0 * se_mean,
        "mean {mean} vs {mean_ref}"
    );
    // sigma/sqrt(2n) is the normal-theory standard error; the truncated law's is of the
    // same order, so 6 of them is a safe band.
    assert!(
        (std - std_ref).abs() < 6.0 * std_ref / (2.0 * n as f64).sqrt(),
        "std {std} vs {std_ref}"
    );
}

#[test]
fn jitter_adds_a_uniform_and_the_floor_holds() {
    let n = 20_000;
    // Constant 0.2 s + U[0, 0.1): uniform on [0.2, 0.3).
    let settings = LinkSettings {
        jitter_secs: 0.1,
        ..LinkSettings::constant(0.2)
    };
    let delays = delays_secs(&run_link(settings, 5, n, 10 * MS).deliveries);
    assert!(delays.iter().all(|&d| (0.2..=0.3).contains(&d)));
    let (mean, std) = mean_std(&delays);
    let std_ref = 0.1 / 12f64.sqrt();
    assert!(
        (mean - 0.25).abs() < 4.0 * std_ref / (n as f64).sqrt(),
        "mean {mean}"
    );
    assert!((std - std_ref).abs() < 0.002, "std {std}");

    // N(0.1, 0.1) truncated at 0, floored at 0.15 s: the fraction at the floor is
    // P(D < 0.15 | D >= 0) = (Phi(0.5) - Phi(-1)) / (1 - Phi(-1)).
    let settings = LinkSettings {
        min_delay_secs: 0.15,
        ..LinkSettings::normal(0.1, 0.1)
    };
    let deliveries = run_link(settings, 6, n, 10 * MS).deliveries;
    let floor_nanos = secs_to_nanos(0.15);
    assert!(deliveries.iter().all(|d| d.delay_nanos() >= floor_nanos));
    let at_floor = deliveries
        .iter()
        .filter(|d| d.delay_nanos() == floor_nanos)
        .count() as f64;
    let p = (std_normal_cdf(0.5) - std_normal_cdf(-1.0)) / (1.0 - std_normal_cdf(-1.0));
    let binomial_sd = (n as f64 * p * (1.0 - p)).sqrt();
    assert!(
        (at_floor - n as f64 * p).abs() < 4.0 * binomial_sd,
        "{at_floor} at the floor, expected {}",
        n as f64 * p
    );
}

#[test]
fn reordering_happens_when_std_is_large_relative_to_the_send_interval() {
    let run = run_link(LinkSettings::thesis(), 21, 5_000, 10 * MS);
    let order: Vec<u64> = run.deliveries.iter().map(|d| d.send_index).collect();
    let reordered = run.link.stats().reordered;
    println!("thesis link, 10 ms spacing: {reordered} of 5000 reordered");
    assert_eq!(reordered, count_reordered(&order));
    // sigma = 100 ms against a 10 ms interval: most packets are overtaken.
    assert!(reordered > 2_500, "only {reordered} reordered");
    // Deliveries come in arrival order.
    assert!(
        run.deliveries
            .windows(2)
            .all(|w| w[0].arrival_true_nanos <= w[1].arrival_true_nanos)
    );
}

#[test]
fn nothing_reorders_with_zero_std_even_with_equal_arrivals() {
    // Constant delay: send order is kept, including among packets sent at the same time.
    let mut link = Link::new(LinkSettings::constant(0.5), 1).expect("valid");
    for i in 0..1_000u64 {
        link.send((i / 3) as Nanos * MS, i); // three packets per instant
    }
    let delivered = link.deliver_due(Nanos::MAX);
    assert_eq!(delivered, (0..1_000).collect::<Vec<_>>());
    assert_eq!(link.stats().reordered, 0);
    assert!(
        link.stats()
            .delay_samples_nanos
            .iter()
            .all(|&d| d == SEC / 2)
    );
}

#[test]
fn loss_rate_is_within_binomial_tolerance() {
    let n = 20_000u64;
    let p = 0.2;
    let settings = LinkSettings {
        loss_probability: p,
        ..LinkSettings::thesis()
    };
    let run = run_link(settings, 8, n, 10 * MS);
    let stats = run.link.stats();
    println!("loss 0.2: {} of {n} lost", stats.lost_random);
    let expected = n as f64 * p;
    let sd = (n as f64 * p * (1.0 - p)).sqrt();
    assert!(
        (stats.lost_random as f64 - expected).abs() < 4.0 * sd,
        "lost {}",
        stats.lost_random
    );
    assert_eq!(stats.lost_outage, 0);
    assert_eq!(stats.delivered + stats.lost(), n);
    assert_eq!(stats.in_flight(), 0);
    let lost_outcomes = run
        .outcomes
        .iter()
        .filter(|o| **o == SendOutcome::Lost(LossCause::Random))
        .count() as u64;
    assert_eq!(lost_outcomes, stats.lost_random);
}

#[test]
fn outages_drop_exactly_the_packets_sent_inside_them() {
    let base = LinkSettings {
        loss_probability: 0.1,
        ..LinkSettings::thesis()
    };
    let outages = vec![
        Outage {
            start_secs: 2.0,
            end_secs: 3.0,
        },
        Outage {
            start_secs: 5.55,
            end_secs: 5.6,
        },
    ];
    let with = LinkSettings {
        outages: outages.clone(),
        ..base.clone()
    };
    let n = 1_000;
    let interval = 10 * MS;
    let clear = run_link(base, 42, n, interval);
    let dark = run_link(with, 42, n, interval);

    let inside = |t: Nanos| {
        outages
            .iter()
            .any(|o| secs_to_nanos(o.start_secs) <= t && t < secs_to_nanos(o.end_secs))
    };
    let sent_inside = (0..n).filter(|&i| inside(i as Nanos * interval)).count() as u64;
    assert_eq!(sent_inside, 100 + 5); // [2, 3) and [5.55, 5.6) at 10 ms spacing
    assert_eq!(dark.link.stats().lost_outage, sent_inside);

    let key = |d: &Delivery<u64>| (d.send_index, d.sent_true_nanos, d.arrival_true_nanos);
    let expected: Vec<_> = clear
        .deliveries
        .iter()
        .filter(|d| !inside(d.sent_true_nanos))
        .map(key)
        .collect();
    let got: Vec<_> = dark.deliveries.iter().map(key).collect();
    assert_eq!(got, expected);
    for (i, outcome) in dark.outcomes.iter().enumerate() {
        if inside(i as Nanos * interval) {
            assert_eq!(*outcome, SendOutcome::Lost(LossCause::Outage));
        }
    }
}

#[test]
fn same_seed_same_deliveries_different_seed_different() {
    let settings = LinkSettings {
        loss_probability: 0.05,
        jitter_secs: 0.02,
        ..LinkSettings::thesis()
    };
    let trace = |seed| {
        run_link(settings.clone(), seed, 2_000, 10 * MS)
            .deliveries
            .iter()
            .map(|d| (d.packet, d.arrival_true_nanos))
            .collect::<Vec<_>>()
    };
    assert_eq!(trace(9), trace(9));
    assert_ne!(trace(9), trace(10));
}

#[test]
fn perfect_link_delivers_instantly_and_nothing_is_due_early() {
    let mut link = Link::new(LinkSettings::perfect(), 0).expect("valid");
    assert_eq!(
        link.send(123, 'a'),
        SendOutcome::Scheduled {
            arrival_true_nanos: 123
        }
    );
    assert_eq!(link.deliver_due(122), Vec::<char>::new());
    assert_eq!(link.next_delivery_nanos(), Some(123));
    assert_eq!(link.deliver_due(123), vec!['a']);
    assert_eq!(link.next_delivery_nanos(), None);

    // On a random link, pop_due never hands out a packet before its arrival time.
    let mut link = Link::new(LinkSettings::thesis(), 4).expect("valid");
    for i in 0..200 {
        link.send(i * 10 * MS, i);
    }
    let mut now = 0;
    while link.in_flight_len() > 0 {
        now += 7 * MS;
        while let Some(d) = link.pop_due(now) {
            assert!(d.arrival_true_nanos <= now);
        }
        if let Some(next) = link.next_delivery_nanos() {
            assert!(next > now);
        }
    }
    assert_eq!(link.stats().delivered, 200);
}

#[test]
fn bad_link_settings_are_rejected() {
    assert!(LinkSettings::perfect().validate().is_ok());
    assert!(LinkSettings::thesis().validate().is_ok());
    assert_eq!(LinkSettings::default(), LinkSettings::perfect());
    let reject = |s: LinkSettings| Link::<u8>::new(s, 0).err();
    assert!(matches!(
        reject(LinkSettings::normal(-0.1, 0.1)),
        Some(LinkSettingsError::NotFiniteNonNegative {
            field: "delay_mean_secs",
            ..
        })
    ));
    assert!(matches!(
        reject(LinkSettings::normal(0.5, f64::NAN)),
        Some(LinkSettingsError::NotFiniteNonNegative {
            field: "delay_std_secs",
            ..
        })
    ));
    for loss in [1.5, -0.1, f64::NAN] {
        let s = LinkSettings {
            loss_probability: loss,
            ..LinkSettings::perfect()
        };
        assert!(matches!(
            reject(s),
            Some(LinkSettingsError::LossProbability { .. })
        ));
    }
    let s = LinkSettings {
        outages: vec![Outage {
            start_secs: 3.0,
            end_secs: 3.0,
        }],
        ..LinkSettings::perfect()
    };
    assert!(matches!(
        reject(s),
        Some(LinkSettingsError::Outage { index: 0, .. })
    ));
}

// ---------------------------------------------------------------------------------------
// Clocks and the event queue

#[test]
fn clock_matches_its_closed_form() {
    let clock = PartyClock::new(5 * SEC, 100.0).expect("valid");
    // 1 s of true time is 1 s + 100 us on a +100 ppm clock.
    assert_eq!(clock.local_from_true(SEC), 5 * SEC + SEC + 100_000);
    assert_eq!(clock.true_from_local(5 * SEC + SEC + 100_000), SEC);
    assert_eq!(clock.local_from_true(0), 5 * SEC);
    let slow = PartyClock::new(-2 * SEC, -250.0).expect("valid");
    assert_eq!(
        slow.local_from_true(4 * SEC),
        -2 * SEC + 4 * SEC - 1_000_000
    );
    // Against floating point for arbitrary times (exact up to the floor).
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..1_000 {
        let t: Nanos = rng.random_range(-1_000 * SEC..1_000 * SEC);
        let reference = -2e9 + (t as f64 * (1.0 - 250e-6)).floor();
        assert!((slow.local_from_true(t) as f64 - reference).abs() <= 1.0);
    }
}

#[test]
fn clock_conversions_are_exact_inverses() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for drift_ppm in [-10_000.0, -73.25, 0.0, 0.001, 100.0, 10_000.0] {
        let clock = PartyClock::new(-1_234_567_891, drift_ppm).expect("valid");
        for _ in 0..2_000 {
            let t: Nanos = rng.random_range(-500 * SEC..500 * SEC);
            let l: Nanos = rng.random_range(-500 * SEC..500 * SEC);
            // Galois connection: local(t) >= l  <=>  t >= true_from_local(l).
            assert_eq!(
                clock.local_from_true(t) >= l,
                t >= clock.true_from_local(l),
                "drift {drift_ppm}, t {t}, l {l}"
            );
            // The exact round trips.
            if drift_ppm >= 0.0 {
                assert_eq!(clock.true_from_local(clock.local_from_true(t)), t);
            }
            if drift_ppm <= 0.0 {
                assert_eq!(clock.local_from_true(clock.true_from_local(l)), l);
            }
            // Monotone.
            assert!(clock.local_from_true(t + 1) >= clock.local_from_true(t));
        }
    }
}

#[test]
fn bad_clocks_are_rejected() {
    assert!(PartyClock::new(0, f64::NAN).is_err());
    assert!(PartyClock::new(0, 2e4).is_err());
    assert!(PartyClock::new(0, -1e4).is_ok());
    assert_eq!(PartyClock::ideal(), PartyClock::default());
}

#[test]
fn event_queue_pops_in_time_order_with_fifo_ties() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut queue = EventQueue::new();
    let mut pushed = Vec::new();
    for id in 0..5_000u32 {
        let t: Nanos = rng.random_range(0..50); // many ties
        queue.push(t, id);
        pushed.push((t, id));
    }
    // Reference: a stable sort by time keeps insertion order among ties.
    pushed.sort_by_key(|&(t, _)| t);
    let popped: Vec<_> = std::iter::from_fn(|| queue.pop()).collect();
    assert_eq!(popped, pushed);

    // Interleaved pushes and pops keep the same rule.
    let mut queue = EventQueue::new();
    queue.push(10, "a");
    queue.push(5, "b");
    assert_eq!(queue.pop(), Some((5, "b")));
    queue.push(10, "c");
    queue.push(7, "d");
    assert_eq!(queue.pop_due(6), None);
    assert_eq!(queue.len(), 3);
    let rest: Vec<_> = std::iter::from_fn(|| queue.pop()).collect();
    assert_eq!(rest, vec![(7, "d"), (10, "a"), (10, "c")]);
    assert!(queue.is_empty());
}

// ---------------------------------------------------------------------------------------
// Harness

/// A ping carries its number and the server's local send stamp.
#[derive(Debug, Clone, Copy)]
struct Ping {
    n: usize,
    server_local_nanos: Nanos,
}

/// Pings every `period_local` of its own clock; records the local RTT of each pong.
struct Pinger {
    period_local: Nanos,
    next_local: Nanos,
    sent: Vec<(Nanos, Nanos)>, // (local, true) send times
    rtts_local: Vec<Nanos>,
}

impl Party for Pinger {
    type In = usize;
    type Out = Ping;
    fn next_wakeup_local(&self) -> Option<Nanos> {
        Some(self.next_local)
    }
    fn on_wakeup(&mut self, ctx: &mut Ctx<'_, Ping>) {
        ctx.send(Ping {
            n: self.sent.len(),
            server_local_nanos: ctx.local_nanos(),
        });
        self.sent.push((ctx.local_nanos(), ctx.true_nanos()));
        self.next_local += self.period_local;
    }
    fn on_message(&mut self, n: usize, ctx: &mut Ctx<'_, Ping>) {
        self.rtts_local.push(ctx.local_nanos() - self.sent[n].0);
    }
}

/// Answers each ping at once; records (local receive time, ping).
#[derive(Default)]
struct Ponger {
    received: Vec<(Nanos, Ping)>,
}

impl Party for Ponger {
    type In = Ping;
    type Out = usize;
    fn next_wakeup_local(&self) -> Option<Nanos> {
        None
    }
    fn on_wakeup(&mut self, _ctx: &mut Ctx<'_, usize>) {}
    fn on_message(&mut self, ping: Ping, ctx: &mut Ctx<'_, usize>) {
        self.received.push((ctx.local_nanos(), ping));
        ctx.send(ping.n);
    }
}

#[test]
fn ping_pong_measures_the_closed_form_round_trip_on_drifting_clocks() {
    let (off_s, drift_s) = (-3 * SEC, 80.0);
    let (off_u, drift_u) = (7 * SEC + 123, -120.0);
    let (up_secs, down_secs) = (0.4, 0.25);
    let server = Endpoint {
        party: Pinger {
            period_local: SEC,
            next_local: 0,
            sent: vec![],
            rtts_local: vec![],
        },
        clock: PartyClock::new(off_s, drift_s).expect("valid"),
        outgoing: Link::new(LinkSettings::constant(up_secs), 1).expect("valid"),
    };
    let uav = Endpoint {
        party: Ponger::default(),
        clock: PartyClock::new(off_u, drift_u).expect("valid"),
        outgoing: Link::new(LinkSettings::constant(down_secs), 2).expect("valid"),
    };
    let mut harness = Harness::new(server, uav).expect("valid clocks");
    harness.run_until(30 * SEC).expect("no stall");

    let (ds, du) = (drift_s * 1e-6, drift_u * 1e-6);
    let pinger = harness.server();
    let ponger = harness.uav();
    assert!(pinger.rtts_local.len() >= 25);
    // RTT on the server's clock: (up + down) * (1 + ds), up to the clock's 1 ns floor.
    let rtt_ref = (up_secs + down_secs) * 1e9 * (1.0 + ds);
    for &rtt in &pinger.rtts_local {
        assert!(
            (rtt as f64 - rtt_ref).abs() <= 1.0,
            "rtt {rtt} vs {rtt_ref}"
        );
    }
    // Pings leave every local second of the server: true t0 = (k*1s - off_s) / (1 + ds).
    for (k, &(local, true_nanos)) in pinger.sent.iter().enumerate() {
        assert_eq!(local, k as Nanos * SEC);
        let t_ref = (k as f64 * 1e9 - off_s as f64) / (1.0 + ds);
        assert!((true_nanos as f64 - t_ref).abs() <= 1.0);
    }
    // Apparent one-way delay (UAV receive stamp minus server send stamp), what clock
    // sync sees: (off_u - off_s) + t0 (du - ds) + up (1 + du).
    for &(recv_local, ping) in &ponger.received {
        let t0 = nanos_to_secs(pinger.sent[ping.n].1) * 1e9;
        let apparent = (recv_local - ping.server_local_nanos) as f64;
        let reference = (off_u - off_s) as f64 + t0 * (du - ds) + up_secs * 1e9 * (1.0 + du);
        assert!(
            (apparent - reference).abs() <= 2.0,
            "{apparent} vs {reference}"
        );
    }
    // Ping spacing on the UAV's clock: 1 s * (1 + du) / (1 + ds).
    let spacing_ref = 1e9 * (1.0 + du) / (1.0 + ds);
    for w in ponger.received.windows(2) {
        let spacing = (w[1].0 - w[0].0) as f64;
        assert!((spacing - spacing_ref).abs() <= 2.0);
    }
    let stats = harness.stats();
    assert_eq!(stats.uav_messages, ponger.received.len() as u64);
    assert_eq!(stats.server_messages, pinger.rtts_local.len() as u64);
    assert_eq!(stats.server_wakeups, pinger.sent.len() as u64);
    assert_eq!(
        stats.events,
        stats.server_wakeups + stats.uav_wakeups + stats.server_messages + stats.uav_messages
    );
}

/// Wakes every `period_local` of its clock from `start_local`; records (true, local).
struct Metronome {
    start_local: Nanos,
    period_local: Nanos,
    ticks: Vec<(Nanos, Nanos)>,
}

impl Party for Metronome {
    type In = ();
    type Out = ();
    fn next_wakeup_local(&self) -> Option<Nanos> {
        Some(self.start_local + self.ticks.len() as Nanos * self.period_local)
    }
    fn on_wakeup(&mut self, ctx: &mut Ctx<'_, ()>) {
        self.ticks.push((ctx.true_nanos(), ctx.local_nanos()));
    }
    fn on_message(&mut self, _msg: (), _ctx: &mut Ctx<'_, ()>) {}
}

/// Does nothing; the other end of a one-party test.
struct Idle;

impl Party for Idle {
    type In = ();
    type Out = ();
    fn next_wakeup_local(&self) -> Option<Nanos> {
        None
    }
    fn on_wakeup(&mut self, _ctx: &mut Ctx<'_, ()>) {}
    fn on_message(&mut self, _msg: (), _ctx: &mut Ctx<'_, ()>) {}
}

fn perfect_link() -> Link<()> {
    Link::new(LinkSettings::perfect(), 0).expect("valid")
}

#[test]
fn periodic_local_wakeups_happen_at_the_closed_form_true_times_under_drift() {
    for (offset_nanos, drift_ppm) in [(1_234_567_891, 250.0), (-987_654_321, -333.333)] {
        let clock = PartyClock::new(offset_nanos, drift_ppm).expect("valid");
        let start_local = offset_nanos + 5 * MS + 17; // first tick a bit after true 0
        let period_local = 10 * MS; // the 100 Hz inner loop
        let uav = Endpoint {
            party: Metronome {
                start_local,
                period_local,
                ticks: vec![],
            },
            clock,
            outgoing: perfect_link(),
        };
        let server = Endpoint {
            party: Idle,
            clock: PartyClock::ideal(),
            outgoing: perfect_link(),
        };
        let end = 20 * SEC;
        let mut harness = Harness::new(server, uav).expect("valid");
        harness.run_until(end).expect("no stall");

        let d = drift_ppm * 1e-6;
        let ticks = &harness.uav().ticks;
        let t_ref =
            |k: usize| (start_local + k as Nanos * period_local - offset_nanos) as f64 / (1.0 + d);
        for (k, &(true_nanos, local_nanos)) in ticks.iter().enumerate() {
            assert!(
                (true_nanos as f64 - t_ref(k)).abs() <= 1.0,
                "tick {k}: true {true_nanos} vs {}",
                t_ref(k)
            );
            let wanted = start_local + k as Nanos * period_local;
            assert!((wanted..=wanted + 1).contains(&local_nanos));
        }
        // Exactly the ticks due by the end ran.
        let due = (0..).take_while(|&k| t_ref(k).ceil() <= end as f64).count();
        assert_eq!(ticks.len(), due);
        assert_eq!(harness.stats().uav_wakeups, due as u64);
        // Over 20 s the drift shifts the tick count by the closed-form amount.
        assert!((due as f64 - (end as f64 * (1.0 + d) - 5e6) / 1e7).abs() <= 1.0);
    }
}

/// Sends a burst of numbered messages on its first wakeup.
struct Burst(u32);

impl Party for Burst {
    type In = u32;
    type Out = u32;
    fn next_wakeup_local(&self) -> Option<Nanos> {
        (self.0 == 0).then_some(0)
    }
    fn on_wakeup(&mut self, ctx: &mut Ctx<'_, u32>) {
        for i in 0..5 {
            ctx.send(i);
        }
        self.0 = 5;
    }
    fn on_message(&mut self, _msg: u32, _ctx: &mut Ctx<'_, u32>) {}
}

/// Records what arrives, and after each message sets a wakeup 100 ms of its clock later.
#[derive(Default)]
struct Echo {
    got: Vec<(Nanos, u32)>,
    wake_local: Option<Nanos>,
    woke: Vec<Nanos>,
}

impl Party for Echo {
    type In = u32;
    type Out = u32;
    fn next_wakeup_local(&self) -> Option<Nanos> {
        self.wake_local
    }
    fn on_wakeup(&mut self, ctx: &mut Ctx<'_, u32>) {
        self.woke.push(ctx.true_nanos());
        self.wake_local = None;
    }
    fn on_message(&mut self, msg: u32, ctx: &mut Ctx<'_, u32>) {
        self.got.push((ctx.true_nanos(), msg));
        self.wake_local = Some(ctx.local_nanos() + 100 * MS);
    }
}

#[test]
fn simultaneous_messages_arrive_in_send_order_and_messages_move_wakeups() {
    let server = Endpoint {
        party: Burst(0),
        clock: PartyClock::ideal(),
        outgoing: Link::new(LinkSettings::constant(0.5), 0).expect("valid"),
    };
    let uav = Endpoint {
        party: Echo::default(),
        clock: PartyClock::new(0, 1_000.0).expect("valid"), // 0.1 % fast
        outgoing: Link::new(LinkSettings::perfect(), 0).expect("valid"),
    };
    let mut harness = Harness::new(server, uav).expect("valid");
    harness.run_until(2 * SEC).expect("no stall");
    let echo = harness.uav();
    assert_eq!(
        echo.got,
        (0..5).map(|i| (SEC / 2, i)).collect::<Vec<_>>(),
        "FIFO among equal arrival times"
    );
    // Each message superseded the previous wakeup; only the last one fires, 100 ms of
    // the UAV's clock after 0.5 s: local 0.5005 s + 0.1 s = true 0.6006 s / 1.001.
    let expected_true = (600_500_000.0f64 / 1.001).ceil() as Nanos;
    assert_eq!(echo.woke, vec![expected_true]);
    assert_eq!(harness.stats().uav_wakeups, 1);

    // A wakeup set from outside takes effect once the harness is told to re-read it.
    harness.uav_mut().wake_local = Some(3_003_000_000); // local 3.003 s = true 3 s
    harness.refresh_wakeups();
    harness.run_until(4 * SEC).expect("no stall");
    assert_eq!(harness.uav().woke, vec![expected_true, 3 * SEC]);
}

/// Asks for the same wakeup forever: a bug the harness must report, not spin on.
struct Stuck;

impl Party for Stuck {
    type In = ();
    type Out = ();
    fn next_wakeup_local(&self) -> Option<Nanos> {
        Some(0)
    }
    fn on_wakeup(&mut self, _ctx: &mut Ctx<'_, ()>) {}
    fn on_message(&mut self, _msg: (), _ctx: &mut Ctx<'_, ()>) {}
}

#[test]
fn a_party_that_does_not_advance_its_wakeup_is_reported() {
    let server = Endpoint {
        party: Stuck,
        clock: PartyClock::ideal(),
        outgoing: perfect_link(),
    };
    let uav = Endpoint {
        party: Idle,
        clock: PartyClock::ideal(),
        outgoing: perfect_link(),
    };
    let mut harness = Harness::new(server, uav).expect("valid");
    assert_eq!(
        harness.run_until(SEC),
        Err(HarnessError::WakeupStalled {
            role: Role::Server,
            fired_local_nanos: 0,
            requested_local_nanos: 0
        })
    );
}

#[test]
fn harness_rejects_bad_clocks_and_runs_reproducibly_over_random_links() {
    let make = |uplink_seed, drift_ppm| {
        let server = Endpoint {
            party: Pinger {
                period_local: 100 * MS,
                next_local: 0,
                sent: vec![],
                rtts_local: vec![],
            },
            clock: PartyClock {
                offset_nanos: 0,
                drift_ppm,
            },
            outgoing: Link::new(
                LinkSettings {
                    loss_probability: 0.1,
                    ..LinkSettings::thesis()
                },
                uplink_seed,
            )
            .expect("valid"),
        };
        let uav = Endpoint {
            party: Ponger::default(),
            clock: PartyClock::new(SEC, 20.0).expect("valid"),
            outgoing: Link::new(LinkSettings::normal(0.3, 0.05), 99).expect("valid"),
        };
        Harness::new(server, uav)
    };
    assert!(matches!(
        make(1, f64::INFINITY),
        Err(HarnessError::Clock {
            role: Role::Server,
            ..
        })
    ));
    let run = |seed| {
        let mut harness = make(seed, 30.0).expect("valid");
        harness.run_until(60 * SEC).expect("no stall");
        // Deliveries match the links' own counts.
        assert_eq!(
            harness.stats().uav_messages,
            harness.uplink().stats().delivered
        );
        assert_eq!(
            harness.stats().server_messages,
            harness.downlink().stats().delivered
        );
        assert!(harness.uplink().stats().lost_random > 0);
        assert!(harness.uplink().stats().reordered > 0);
        harness.server().rtts_local.clone()
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}
