//! The live check against independent references: one pair of horizons against dense
//! sampling of the same piecewise-linear motion, the grid against the brute-force
//! O(N²) comparison of every pair on random fleets; and the alarm and resolution state
//! machines on scripted sequences.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::collections::BTreeMap;

use cloudpilot_core::separation::alarm::{AlarmBook, AlarmEvent, PairKey};
use cloudpilot_core::separation::live::{
    HorizonView, LiveChecker, PredictedApproach, predict_pair,
};
use cloudpilot_core::separation::resolution::{Resolution, Resolver, yielder};
use cloudpilot_core::separation::{SeparationError, SeparationSettings};
use cloudpilot_core::{Nanos, nanos_to_secs, secs_to_nanos};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const NOW: Nanos = 5_000_000_000_000;

/// A horizon: its id, stamp, step, positions, margin and priority (owned; views borrow).
#[derive(Debug, Clone)]
struct Horizon {
    id: String,
    t0: Nanos,
    dt_secs: f64,
    positions: Vec<[f64; 2]>,
    margin_m: f64,
    priority: i32,
}

impl Horizon {
    fn view(&self) -> HorizonView<'_> {
        HorizonView {
            uav_id: &self.id,
            t0_server_nanos: self.t0,
            dt_secs: self.dt_secs,
            positions_m: &self.positions,
            margin_m: self.margin_m,
            priority: self.priority,
        }
    }
}

fn views(h: &[Horizon]) -> Vec<HorizonView<'_>> {
    h.iter().map(Horizon::view).collect()
}

/// A random horizon near `centre`: speed up to `max_speed`, turning.
fn random_horizon(rng: &mut ChaCha8Rng, id: usize, centre: [f64; 2], max_speed: f64) -> Horizon {
    let (dt_secs, steps) = match rng.random_range(0..3) {
        0 => (0.05, 40),
        _ => (0.1, 20),
    };
    let t0 = NOW - rng.random_range(0..150_000_000) + rng.random_range(0..50_000_000);
    let mut p = centre;
    let speed = rng.random_range(0.0..max_speed);
    let mut heading: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let turn = rng.random_range(-0.5..0.5);
    let mut positions = vec![p];
    for _ in 0..steps {
        heading += turn * dt_secs;
        p = [
            p[0] + speed * heading.cos() * dt_secs,
            p[1] + speed * heading.sin() * dt_secs,
        ];
        positions.push(p);
    }
    Horizon {
        id: format!("uav-{id:04}"),
        t0,
        dt_secs,
        positions,
        margin_m: rng.random_range(0.0..0.15),
        priority: 0,
    }
}

/// Linear interpolation written out independently of the crate's.
fn lerp_at(h: &Horizon, t: Nanos) -> [f64; 2] {
    let u = nanos_to_secs(t - h.t0) / h.dt_secs;
    let last = h.positions.len() - 1;
    if u <= 0.0 {
        return h.positions[0];
    }
    if u >= last as f64 {
        return h.positions[last];
    }
    let i = u as usize;
    let f = u - i as f64;
    let (a, b) = (h.positions[i], h.positions[i + 1]);
    [a[0] * (1.0 - f) + b[0] * f, a[1] * (1.0 - f) + b[1] * f]
}

/// Dense sampling of the overlap: `(min distance, first time below required)`.
fn dense_reference(
    a: &Horizon,
    b: &Horizon,
    from: Nanos,
    required: f64,
) -> Option<(f64, Option<Nanos>)> {
    let end = |h: &Horizon| h.t0 + secs_to_nanos(h.dt_secs * (h.positions.len() - 1) as f64);
    let start = from.max(a.t0).max(b.t0);
    let stop = end(a).min(end(b));
    if stop < start {
        return None;
    }
    let n = 200_000;
    let (mut best, mut first) = (f64::INFINITY, None);
    for k in 0..=n {
        let t = start + (stop - start) * k / n;
        let (pa, pb) = (lerp_at(a, t), lerp_at(b, t));
        let d = (pa[0] - pb[0]).hypot(pa[1] - pb[1]);
        best = best.min(d);
        if first.is_none() && d < required {
            first = Some(t);
        }
    }
    Some((best, first))
}

#[test]
fn one_pair_matches_dense_sampling_of_the_same_motion() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let settings = SeparationSettings::default();
    let mut losses = 0;
    for case in 0..300 {
        let a = random_horizon(&mut rng, 0, [0.0, 0.0], 1.0);
        let centre = [rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5)];
        let b = random_horizon(&mut rng, 1, centre, 1.0);
        let required = settings.required_m(a.margin_m, b.margin_m);
        let got = predict_pair(&a.view(), &b.view(), NOW, &settings);
        let Some((d_ref, first_ref)) = dense_reference(&a, &b, NOW, required) else {
            assert!(got.is_none(), "case {case}");
            continue;
        };
        // Dense sampling at ≤ 20 µs steps of motion ≤ 2 m/s: within 4e-5 m.
        let tol_m = 4e-5;
        if d_ref >= required + settings.near_band_m + tol_m {
            assert!(got.is_none(), "case {case}: {got:?} vs {d_ref}");
            continue;
        }
        if d_ref < required + settings.near_band_m - tol_m {
            let got = got.unwrap_or_else(|| panic!("case {case}: missed, ref {d_ref}"));
            assert!(got.min_distance_m <= d_ref + 1e-9 && got.min_distance_m > d_ref - tol_m);
            let gap = (got.a_at_m[0] - got.b_at_m[0]).hypot(got.a_at_m[1] - got.b_at_m[1]);
            assert!((gap - got.min_distance_m).abs() < 1e-9, "case {case}");
            assert_eq!(got.required_m, required);
            if d_ref < required - tol_m {
                losses += 1;
                let (t, t_ref) = (got.first_loss_server_nanos.unwrap(), first_ref.unwrap());
                assert!((t - t_ref).abs() < 100_000, "case {case}: {t} vs {t_ref}");
            } else if d_ref > required + tol_m {
                assert!(!got.is_loss(), "case {case}");
            }
        }
    }
    assert!(losses > 30, "the cases must exercise losses ({losses})");
}

/// Every pair within `required + band`, found by comparing all pairs.
fn brute_force(
    h: &[HorizonView<'_>],
    settings: &SeparationSettings,
) -> BTreeMap<(usize, usize), PredictedApproach> {
    let mut out = BTreeMap::new();
    for i in 0..h.len() {
        if h[i].validate().is_err() {
            continue;
        }
        for j in i + 1..h.len() {
            if h[j].validate().is_err() {
                continue;
            }
            if let Some(p) = predict_pair(&h[i], &h[j], NOW, settings) {
                out.insert((i, j), p);
            }
        }
    }
    out
}

/// `n` random UAVs at `area_per_uav_m2` density, a few of them fast.
fn random_fleet(rng: &mut ChaCha8Rng, n: usize, area_per_uav_m2: f64) -> Vec<Horizon> {
    let half = 0.5 * (n as f64 * area_per_uav_m2).sqrt();
    (0..n)
        .map(|i| {
            let centre = [rng.random_range(-half..half), rng.random_range(-half..half)];
            let max_speed = if i % 50 == 7 { 2.0 } else { 0.6 };
            random_horizon(rng, i, centre, max_speed)
        })
        .collect()
}

#[test]
fn the_grid_finds_the_same_pairs_as_comparing_all_pairs() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    // Every neighbouring pair examined in one check (the bound is tested on its own:
    // these fleets, one fast UAV widening every cell, reach the default).
    let settings = SeparationSettings {
        max_pairs_per_check: usize::MAX,
        ..SeparationSettings::default()
    };
    let mut checker = LiveChecker::new(settings).unwrap();
    for (n, area) in [(400, 4.0), (300, 1.0), (500, 25.0), (2, 1.0), (1, 1.0)] {
        let mut fleet = random_fleet(&mut rng, n, area);
        if n > 10 {
            // Unusable horizons are skipped and named; the others are still checked.
            fleet[3].positions[5][0] = f64::NAN;
            fleet[9].dt_secs = 0.0;
        }
        let v = views(&fleet);
        let report = checker.check(NOW, &v);
        let reference = brute_force(&v, &settings);
        let got: BTreeMap<(usize, usize), PredictedApproach> = report
            .pairs
            .iter()
            .map(|p| ((p.a, p.b), p.approach))
            .collect();
        assert_eq!(got.len(), report.pairs.len(), "a pair was reported twice");
        assert_eq!(report.window, None);
        assert_eq!(got, reference, "fleet of {n} at {area} m² per UAV");
        if n > 10 {
            let skipped: Vec<usize> = report.skipped.iter().map(|s| s.0).collect();
            assert_eq!(skipped, [3, 9]);
            assert!(matches!(
                &report.skipped[0].1,
                SeparationError::InvalidInput { uav_id, field: "positions_m", .. } if uav_id == "uav-0003"
            ));
            assert!(
                report.losses().count() > 0,
                "fleet of {n}: no loss exercised"
            );
        }
        assert!(report.compared <= n * (n - 1) / 2);
    }
}

#[test]
fn compared_pairs_grow_linearly_with_the_fleet_at_a_fixed_density() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut checker = LiveChecker::new(SeparationSettings::default()).unwrap();
    let per_uav = |n: usize, rng: &mut ChaCha8Rng, checker: &mut LiveChecker| {
        let fleet = random_fleet(rng, n, 16.0);
        checker.check(NOW, &views(&fleet)).compared as f64 / n as f64
    };
    let small = per_uav(250, &mut rng, &mut checker);
    let large = per_uav(4000, &mut rng, &mut checker);
    eprintln!("compared pairs per UAV: {small:.2} at 250, {large:.2} at 4000");
    // O(N²) would be 16× more per UAV; edge effects make the small fleet sparser.
    assert!(
        small > 0.05,
        "the small fleet must have near pairs: {small}"
    );
    assert!(large < 1.5 * small, "{small} vs {large}");
}

/// Two hovering UAVs `d` apart (stationary horizons), stamped at `t0`.
fn hover_pair(d: f64, t0: Nanos) -> Vec<Horizon> {
    let hover = |id: &str, p: [f64; 2]| Horizon {
        id: id.to_string(),
        t0,
        dt_secs: 0.1,
        positions: vec![p; 21],
        margin_m: 0.0,
        priority: 0,
    };
    vec![hover("b", [d, 0.0]), hover("a", [0.0, 0.0])]
}

#[test]
fn an_alarm_is_raised_once_and_clears_only_after_the_pair_stays_clear() {
    let settings = SeparationSettings::default(); // 0.5 m, band 0.1 m, clear after 2 s
    let mut checker = LiveChecker::new(settings).unwrap();
    let mut alarms = AlarmBook::new(&settings).unwrap();
    let tick = 100_000_000;
    // Distances per tick: a loss, the band, clear for 1 s, the band again, clear.
    let mut script: Vec<f64> = vec![1.0, 0.45, 0.40, 0.45];
    script.extend([0.55; 5]);
    script.extend([0.7; 10]);
    script.push(0.58);
    script.extend([0.7; 25]);
    script.push(0.3);
    let mut events = Vec::new();
    for (k, d) in script.iter().enumerate() {
        let now = NOW + k as Nanos * tick;
        let fleet = hover_pair(*d, now);
        let v = views(&fleet);
        let report = checker.check(now, &v);
        for e in alarms.update(now, &v, &report) {
            events.push((k, e));
        }
        assert_eq!(
            alarms.is_alarmed("a"),
            (1..=39).contains(&k) || k == 45,
            "tick {k}"
        );
    }
    let raised: Vec<usize> = events
        .iter()
        .filter(|(_, e)| matches!(e, AlarmEvent::Raised { .. }))
        .map(|(k, _)| *k)
        .collect();
    let cleared: Vec<usize> = events
        .iter()
        .filter(|(_, e)| matches!(e, AlarmEvent::Cleared { .. }))
        .map(|(k, _)| *k)
        .collect();
    // Clear from tick 20 (after the 0.58 m at 19): 2 s later is tick 40.
    assert_eq!(raised, [1, 45]);
    assert_eq!(cleared, [40]);
    let AlarmEvent::Raised { pair, approach } = &events[0].1 else {
        panic!("{events:?}");
    };
    assert_eq!(pair, &PairKey::new("a", "b").0);
    // The key puts `a` first: its position comes first.
    assert_eq!(approach.a_at_m, [0.0, 0.0]);
    assert!((approach.min_distance_m - 0.45).abs() < 1e-12);
    assert_eq!(approach.first_loss_server_nanos, Some(NOW + tick));
}

#[test]
fn a_pair_flying_at_the_limit_does_not_flap() {
    let settings = SeparationSettings::default();
    let mut checker = LiveChecker::new(settings).unwrap();
    let mut alarms = AlarmBook::new(&settings).unwrap();
    let mut events = Vec::new();
    for k in 0..200 {
        let now = NOW + k * 100_000_000;
        let d = if k % 2 == 0 { 0.49 } else { 0.51 };
        let fleet = hover_pair(d, now);
        let v = views(&fleet);
        let report = checker.check(now, &v);
        events.extend(alarms.update(now, &v, &report));
    }
    assert_eq!(events.len(), 1, "{events:?}");
    assert!(matches!(events[0], AlarmEvent::Raised { .. }));
    // A UAV that leaves clears its alarms at once.
    let gone = alarms.remove_uav("b");
    assert!(matches!(&gone[..], [AlarmEvent::Cleared { .. }]));
    assert!(!alarms.is_alarmed("a"));
}

/// A UAV flying at `v` from `p`, stamped at `t0`.
fn flying(id: &str, p: [f64; 2], v: [f64; 2], t0: Nanos, priority: i32) -> Horizon {
    Horizon {
        id: id.to_string(),
        t0,
        dt_secs: 0.1,
        positions: (0..=20)
            .map(|i| [p[0] + v[0] * 0.1 * i as f64, p[1] + v[1] * 0.1 * i as f64])
            .collect(),
        margin_m: 0.05,
        priority,
    }
}

#[test]
fn the_lower_priority_uav_holds_until_every_alarm_it_holds_for_clears() {
    let settings = SeparationSettings::default();
    let mut checker = LiveChecker::new(settings).unwrap();
    let mut alarms = AlarmBook::new(&settings).unwrap();
    let mut resolver = Resolver::new();
    // Crossing at the origin in ~2 s: "lead" along x (priority 2), "wing" along y
    // (priority 1), "third" (priority 3) also converging on the wing.
    let t0 = NOW - 30_000_000;
    let fleet = vec![
        flying("lead", [-1.0, 0.0], [0.5, 0.0], t0, 2),
        flying("wing", [0.0, -1.0], [0.0, 0.5], t0, 1),
        flying("third", [1.0, -0.2], [-0.5, 0.0], t0, 3),
    ];
    let v = views(&fleet);
    let report = checker.check(NOW, &v);
    let events = alarms.update(NOW, &v, &report);
    assert_eq!(events.len(), 3, "{events:?}");
    let actions = resolver.update(NOW, &events, &v);
    // The wing yields to both, once; lead yields to third.
    let holds: Vec<(&str, [f64; 2])> = actions
        .iter()
        .map(|a| match a {
            Resolution::Hold { uav_id, at_m, .. } => (uav_id.as_str(), *at_m),
            Resolution::Release { .. } => panic!("{a:?}"),
        })
        .collect();
    assert_eq!(holds.len(), 2, "{actions:?}");
    let wing = holds.iter().find(|h| h.0 == "wing").unwrap();
    // Held where its horizon puts it now (30 ms after its stamp).
    assert!((wing.1[1] - (-1.0 + 0.5 * 0.03)).abs() < 1e-9, "{wing:?}");
    assert!(holds.iter().any(|h| h.0 == "lead"));
    assert_eq!(resolver.hold_of("wing").unwrap().for_pairs.len(), 2);
    // One of the wing's alarms clears: it keeps holding; the other: released.
    let (wing_lead, _) = PairKey::new("wing", "lead");
    let (wing_third, _) = PairKey::new("wing", "third");
    let later = NOW + secs_to_nanos(5.0);
    let clear = |pair: PairKey| AlarmEvent::Cleared {
        pair,
        raised_server_nanos: NOW,
    };
    assert!(resolver.update(later, &[clear(wing_lead)], &v).is_empty());
    assert_eq!(
        resolver.update(later, &[clear(wing_third)], &v),
        [Resolution::Release {
            uav_id: "wing".to_string(),
            held_nanos: secs_to_nanos(5.0),
        }]
    );
    assert!(resolver.hold_of("wing").is_none());
    assert!(resolver.forget("lead"));
    assert!(!resolver.forget("lead"));
}

#[test]
fn who_yields() {
    let t0 = NOW;
    let low = flying("x", [0.0, 0.0], [0.5, 0.0], t0, 1);
    let high = flying("y", [0.0, 1.0], [0.0, -0.5], t0, 5);
    assert_eq!(yielder(&low.view(), &high.view()), "x");
    assert_eq!(yielder(&high.view(), &low.view()), "x");
    // Equal priorities: the id that sorts last.
    let peer = flying("w", [0.0, 1.0], [0.0, -0.5], t0, 1);
    assert_eq!(yielder(&low.view(), &peer.view()), "x");
    // A hovering UAV cannot yield by holding: the moving one does, whatever the priority.
    let hovering = flying("h", [0.5, 0.0], [0.0, 0.0], t0, 0);
    assert_eq!(yielder(&hovering.view(), &high.view()), "y");
}

/// `n` UAVs hovering within a centimetre of the origin (every pair in conflict), or,
/// `spread`, 10 m apart on a line, stamped at `t0`.
fn pile(n: usize, t0: Nanos, spread: bool) -> Vec<Horizon> {
    (0..n)
        .map(|i| {
            let p = if spread {
                [10.0 * i as f64, 0.0]
            } else {
                [0.01 * (i % 7) as f64, 0.01 * (i % 5) as f64]
            };
            Horizon {
                id: format!("uav-{i:04}"),
                t0,
                dt_secs: 0.1,
                positions: vec![p; 21],
                margin_m: 0.0,
                priority: 0,
            }
        })
        .collect()
}

#[test]
fn a_dense_fleet_is_checked_within_the_bound_and_every_pair_alarmed_within_the_stated_checks() {
    let (n, bound): (usize, usize) = (120, 500);
    let settings = SeparationSettings {
        max_pairs_per_check: bound,
        // Shorter than the round-robin's round: an alarm must not clear only because
        // its pair was not examined for a while.
        clear_after_secs: 0.5,
        ..SeparationSettings::default()
    };
    let pairs = n * (n - 1) / 2;
    let round = pairs.div_ceil(bound);
    let mut checker = LiveChecker::new(settings).unwrap();
    let mut alarms = AlarmBook::new(&settings).unwrap();
    let at = |k: usize| NOW + secs_to_nanos(0.1 * k as f64);
    let mut raised = std::collections::BTreeSet::new();
    for k in 0..3 * round {
        let fleet = pile(n, at(k), false);
        let v = views(&fleet);
        let report = checker.check(at(k), &v);
        assert_eq!(report.near_pairs, pairs);
        // Every neighbouring pair here is compared: the bound is what stops a check.
        assert_eq!(
            (report.examined, report.compared),
            (bound, bound),
            "check {k}"
        );
        assert!(report.pairs.len() <= bound);
        assert_eq!(report.deferred(), pairs - bound);
        for event in alarms.update(at(k), &v, &report) {
            match event {
                AlarmEvent::Raised { pair, .. } => assert!(raised.insert(pair), "raised twice"),
                AlarmEvent::Cleared { pair, .. } => panic!("check {k}: {pair:?} cleared"),
            }
        }
        if k == 0 {
            // The round-robin starts with the first UAV's pairs: every UAV is in an
            // alarmed pair after one check.
            assert!(fleet.iter().all(|h| alarms.is_alarmed(&h.id)));
        }
        if k + 1 == round {
            assert_eq!(
                raised.len(),
                pairs,
                "every pair alarmed within {round} checks"
            );
        }
    }
    assert_eq!(alarms.active().count(), pairs);
    eprintln!(
        "dense fleet: {n} UAVs, {pairs} pairs, {bound} per check: all alarmed in {round} checks"
    );

    // Spread out: a check sees every pair again, and the alarms clear.
    let mut cleared = 0;
    for k in 3 * round..3 * round + 10 {
        let fleet = pile(n, at(k), true);
        let v = views(&fleet);
        let report = checker.check(at(k), &v);
        assert_eq!(report.window, None);
        cleared += alarms
            .update(at(k), &v, &report)
            .iter()
            .filter(|e| matches!(e, AlarmEvent::Cleared { .. }))
            .count();
    }
    assert_eq!(cleared, pairs);

    // Under the default bound (4,096), 80 UAVs on one point are examined in one check.
    let mut unbounded = LiveChecker::new(SeparationSettings::default()).unwrap();
    let fleet = pile(80, NOW, false);
    let report = unbounded.check(NOW, &views(&fleet));
    assert_eq!((report.examined, report.window), (80 * 79 / 2, None));
    assert_eq!(report.losses().count(), 80 * 79 / 2);
}
