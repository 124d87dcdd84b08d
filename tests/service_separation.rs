//! Keeping the fleet apart, through the real service: the assignment check's 409
//! against an independent brute-force computation, the override, the live alarm ahead
//! of a real near-collision of two simulated UAVs flying with the MPC and the thesis's
//! delays, and resolution (a hold) keeping them apart. The flights run in real time
//! (~14 s each).

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use std::f64::consts::PI;

use cloudpilot::service::ServiceConfig;
use cloudpilot::service::separation::SeparationConfig;
use cloudpilot::sim::network::LinkSettings;
use cloudpilot::store::{Event, Sample, Store};
use cloudpilot::trajectory::Trajectory;
use cloudpilot::uav::sim::{SimUavSettings, run_sim_uav};
use serde_json::{Value, json};
use service_support::stub::StubFactory;
use service_support::*;
use tokio_util::sync::CancellationToken;

const D_MIN_M: f64 = 0.5;
/// The margin of a UAV without tracking errors yet (the tracker's default), m.
const UNKNOWN_MARGIN_M: f64 = 0.2;
const RADIUS_M: f64 = 0.8;
const PERIOD_SECS: f64 = 10.0;
/// When the two circles' UAVs meet at their crossing `(0, 0.693)`, s after assignment.
const MEET_SECS: f64 = 7.0;

/// Two circles of radius 0.8 m, centres 0.8 m apart, both counter-clockwise at 0.5 m/s:
/// `a` reaches the upper crossing at angle π/3, `b` at 2π/3, both `MEET_SECS` after
/// their start. They are 1.3–1.6 m apart for the first 4.5 s.
fn crossing() -> (Trajectory, Trajectory) {
    let phase_a = PI / 3.0 - 2.0 * PI * MEET_SECS / PERIOD_SECS;
    let circle = |center_x_m: f64, phase_rad: f64| Trajectory::Circle {
        center_x_m,
        center_y_m: 0.0,
        radius_m: RADIUS_M,
        period_secs: PERIOD_SECS,
        phase_rad,
    };
    (circle(-0.4, phase_a), circle(0.4, phase_a + PI / 3.0))
}

fn at(t: &Trajectory, secs: f64) -> [f64; 2] {
    let s = t.sample(secs);
    [s[0], s[1]]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The independent reference: the first stretch below `required_m` of two
/// trajectories started at `a_start_secs` and `b_start_secs` (on one axis), found by
/// sampling every millisecond from `from_secs` over one common period; its minimum
/// `(time, distance)`.
fn brute_force_closest(
    a: &Trajectory,
    a_start_secs: f64,
    b: &Trajectory,
    b_start_secs: f64,
    from_secs: f64,
    required_m: f64,
) -> Option<(f64, f64)> {
    let mut best: Option<(f64, f64)> = None;
    for i in 0..=(PERIOD_SECS * 1000.0) as usize {
        let t = from_secs + i as f64 * 1e-3;
        let d = dist(at(a, t - a_start_secs), at(b, t - b_start_secs));
        if d < required_m {
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((t, d));
            }
        } else if best.is_some() {
            break;
        }
    }
    best
}

fn put_body(trajectory: &Trajectory, override_conflicts: Option<bool>) -> String {
    match override_conflicts {
        None => serde_json::to_string(trajectory).unwrap(),
        Some(o) => json!({ "trajectory": trajectory, "override": o }).to_string(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crossing_circle_is_refused_with_the_closest_approach_and_accepted_by_override() {
    let s = Server::start(ServiceConfig::default(), std::sync::Arc::new(StubFactory)).await;
    for id in ["a", "b"] {
        s.state
            .register_uav(id, &format!("token-{id}-0123456789"))
            .await
            .unwrap();
    }
    let (circle_a, circle_b) = crossing();
    let before = s.state.clock().now_nanos();
    let put = http(
        s.addr,
        "PUT",
        "/api/uavs/a/trajectory",
        Some(OPERATOR),
        Some(&put_body(&circle_a, None)),
    )
    .await;
    let after = s.state.clock().now_nanos();
    assert_eq!(put.status, 204, "{put:?}");

    let refused = http(
        s.addr,
        "PUT",
        "/api/uavs/b/trajectory",
        Some(OPERATOR),
        Some(&put_body(&circle_b, None)),
    )
    .await;
    assert_eq!(refused.status, 409, "{refused:?}");
    let body = refused.json();
    assert_eq!(body["error"], "separation_conflict", "{body}");
    assert!(body["message"].as_str().unwrap().contains("override"));
    let conflicts = body["conflicts"].as_array().unwrap();
    assert_eq!(conflicts.len(), 1, "{body}");
    let c = &conflicts[0];
    assert_eq!(c["other_uav_id"], "a");
    let required_m = c["required_m"].as_f64().unwrap();
    assert!(
        (required_m - (D_MIN_M + 2.0 * UNKNOWN_MARGIN_M)).abs() < 1e-9,
        "{required_m}"
    );

    // The check ran at `closest_server_nanos − closest_in_secs`; `a` started between
    // `before` and `after` (a few ms apart, far inside the tolerance).
    let secs = |n: i64| n as f64 * 1e-9;
    let closest_in_secs = c["closest_in_secs"].as_f64().unwrap();
    let check_secs = secs(c["closest_server_nanos"].as_i64().unwrap()) - closest_in_secs;
    let a_start_secs = secs(before + (after - before) / 2);
    assert!(secs(after - before) < 0.05, "{}", secs(after - before));
    let (t_ref, d_ref) = brute_force_closest(
        &circle_a,
        a_start_secs,
        &circle_b,
        check_secs,
        check_secs,
        required_m,
    )
    .unwrap();
    // Within one MPC step of the reference, and the two meet head-on at the crossing.
    assert!(
        (check_secs + closest_in_secs - t_ref).abs() < 0.1,
        "closest approach in {closest_in_secs:.3} s; reference {:.3} s",
        t_ref - check_secs
    );
    assert!(
        (closest_in_secs - MEET_SECS).abs() < 0.1,
        "{closest_in_secs}"
    );
    eprintln!(
        "409: closest approach in {closest_in_secs:.4} s, reference {:.4} s",
        t_ref - check_secs
    );
    let distance_m = c["distance_m"].as_f64().unwrap();
    assert!(
        distance_m <= d_ref + 0.01 && distance_m < 0.05,
        "{distance_m} vs {d_ref}"
    );
    let crossing_m = [0.0, (RADIUS_M * RADIUS_M - 0.16_f64).sqrt()];
    for key in ["new_at_m", "other_at_m"] {
        let p = [c[key][0].as_f64().unwrap(), c[key][1].as_f64().unwrap()];
        assert!(dist(p, crossing_m) < 0.06, "{key}: {p:?}");
    }
    let first_loss = secs(c["first_loss_server_nanos"].as_i64().unwrap()) - check_secs;
    assert!(
        first_loss > 4.5 && first_loss < closest_in_secs,
        "{first_loss}"
    );

    // The document describes the 409 it answers.
    let doc = http(s.addr, "GET", "/api/openapi.json", None, None)
        .await
        .json();
    let answers = &doc["paths"]["/api/uavs/{id}/trajectory"]["put"]["responses"];
    assert!(answers["409"].is_object(), "{answers}");

    // Nothing was assigned to `b`; a wrapped body without `override` is refused the
    // same way, a typo in it is a 422, and `"override": true` accepts it.
    let status = http(s.addr, "GET", "/api/uavs/b", Some(OPERATOR), None).await;
    assert_eq!(
        status.json()["session"]["trajectory"],
        Value::Null,
        "{status:?}"
    );
    let wrapped = http(
        s.addr,
        "PUT",
        "/api/uavs/b/trajectory",
        Some(OPERATOR),
        Some(&put_body(&circle_b, Some(false))),
    )
    .await;
    assert_eq!(wrapped.status, 409, "{wrapped:?}");
    let typo = json!({ "trajectory": circle_b, "overide": true }).to_string();
    let typo = http(
        s.addr,
        "PUT",
        "/api/uavs/b/trajectory",
        Some(OPERATOR),
        Some(&typo),
    )
    .await;
    assert_eq!(typo.status, 422, "{typo:?}");
    assert!(typo.body.contains("overide"), "{typo:?}");
    let accepted = http(
        s.addr,
        "PUT",
        "/api/uavs/b/trajectory",
        Some(OPERATOR),
        Some(&put_body(&circle_b, Some(true))),
    )
    .await;
    assert_eq!(accepted.status, 204, "{accepted:?}");
    let metrics = http(s.addr, "GET", "/api/metrics", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(metrics["separation"]["assignments_refused"], 2, "{metrics}");
    assert_eq!(
        metrics["separation"]["assignments_overridden"], 1,
        "{metrics}"
    );

    // A circle well clear of `a` passes.
    let clear = Trajectory::Circle {
        center_x_m: 3.0,
        center_y_m: 0.0,
        radius_m: 0.5,
        period_secs: PERIOD_SECS,
        phase_rad: 0.0,
    };
    let put = http(
        s.addr,
        "PUT",
        "/api/uavs/b/trajectory",
        Some(OPERATOR),
        Some(&put_body(&clear, None)),
    )
    .await;
    assert_eq!(put.status, 204, "{put:?}");
    s.stop().await;
}

/// What a crossing flight left in the flight log.
struct Flown {
    samples: [Vec<Sample>; 2],
    events: [Vec<Event>; 2],
    /// Each flight's start, Unix s.
    start_secs: [f64; 2],
    /// The separation messages of the operator stream.
    stream: Vec<Value>,
    metrics: Value,
}

/// Two straight lines crossing at right angles at the origin, flown at 0.5 m/s: `a`
/// east along `y = 0`, `b` north along `x = 0`, both at the crossing 9 s after their
/// start.
fn crossing_lines() -> (Trajectory, Trajectory) {
    let line = |points: Vec<[f64; 2]>| Trajectory::Waypoints {
        points,
        speed_mps: 0.5,
    };
    (
        line(vec![[-4.5, 0.0], [3.0, 0.0]]),
        line(vec![[0.0, -4.5], [0.0, 3.0]]),
    )
}

fn put(s: &Server, id: &str, body: String) -> impl std::future::Future<Output = Answer> {
    let addr = s.addr;
    let path = format!("/api/uavs/{id}/trajectory");
    async move { http(addr, "PUT", &path, Some(OPERATOR), Some(&body)).await }
}

/// Registers `a` and `b` (`priorities`: `a`'s at registration, `b`'s by
/// `PUT …/priority`), has them hover at their paths' start points until their links
/// are up (clock sync takes a few seconds with the thesis's delays), then assigns
/// `paths` (`b`'s with `"override": true`) and flies both for `secs` more with the MPC
/// and the thesis's delays.
async fn fly_crossing(
    resolve: bool,
    paths: (Trajectory, Trajectory),
    secs: f64,
    priorities: [i32; 2],
) -> Flown {
    let s = Server::start(
        ServiceConfig {
            web_dir: None,
            separation: SeparationConfig {
                resolve,
                ..SeparationConfig::default()
            },
            ..ServiceConfig::default()
        },
        mpc_factory(None),
    )
    .await;
    let (path_a, path_b) = paths;
    let mut operator = ws_connect(&s.ws_url("/ws/operator"), Some(OPERATOR))
        .await
        .unwrap();
    let cancel = CancellationToken::new();
    let listener = {
        let cancel = cancel.clone();
        tokio::spawn(async move {
            let mut seen = Vec::new();
            loop {
                tokio::select! {
                    _ = cancel.cancelled() => break,
                    msg = next_json(&mut operator) => {
                        if msg["type"] == "separation" {
                            seen.push(msg);
                        }
                    }
                }
            }
            seen
        })
    };
    let mut runs = Vec::new();
    for (id, trajectory, seed) in [("a", &path_a, 1), ("b", &path_b, 2)] {
        let token = format!("token-{id}-0123456789");
        if id == "a" {
            s.state
                .register_uav_with(id, &token, Some(priorities[0]))
                .await
                .unwrap();
        } else {
            s.state.register_uav(id, &token).await.unwrap();
            let body = json!({ "priority": priorities[1] }).to_string();
            let set = http(
                s.addr,
                "PUT",
                "/api/uavs/b/priority",
                Some(OPERATOR),
                Some(&body),
            )
            .await;
            assert_eq!(set.status, 204, "{set:?}");
        }
        let start = trajectory.sample(0.0);
        let hover = Trajectory::Hover {
            x_m: start[0],
            y_m: start[1],
        };
        let answer = put(&s, id, put_body(&hover, None)).await;
        assert_eq!(answer.status, 204, "{answer:?}");
        let settings = SimUavSettings {
            server_url: format!("ws://{}", s.addr),
            uav_id: id.to_string(),
            token,
            uplink: LinkSettings::thesis(),
            downlink: LinkSettings::thesis(),
            initial_state: [start[0], start[1], 0.0, 0.0],
            seed,
            ..SimUavSettings::default()
        };
        runs.push(tokio::spawn(run_sim_uav(settings, cancel.clone())));
    }
    // Liveness guard, not a timing assertion: both links synced and flying.
    for _ in 0..200 {
        let fleet = http(s.addr, "GET", "/api/uavs", Some(OPERATOR), None)
            .await
            .json();
        let flying = fleet.as_array().unwrap().iter().all(|u| {
            let session = &u["session"];
            u["connected"] == true
                && !session["state"].is_null()
                && !session["clock_offset_secs"].is_null()
                && session["failsafe"].is_null()
        });
        if flying {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    tokio::time::sleep(std::time::Duration::from_secs(1)).await;
    for (id, trajectory) in [("a", &path_a), ("b", &path_b)] {
        let answer = put(&s, id, put_body(trajectory, Some(true))).await;
        assert_eq!(answer.status, 204, "{answer:?}");
    }
    tokio::time::sleep(std::time::Duration::from_secs_f64(secs)).await;
    let metrics = http(s.addr, "GET", "/api/metrics", Some(OPERATOR), None)
        .await
        .json();
    cancel.cancel();
    for r in runs {
        r.await.unwrap().unwrap();
    }
    let stream = listener.await.unwrap();
    s.state.log().flush().await.unwrap();
    let (store, _dir, _path) = s.stop().await;
    let flights = store.list_flights().await.unwrap();
    let flight_of = |id: &str| flights.iter().find(|f| f.uav_id == id).unwrap();
    let (fa, fb) = (flight_of("a"), flight_of("b"));
    let read = |store: &Store, id: i64| {
        let store = store.clone();
        async move {
            (
                store.samples(id, None, None).await.unwrap(),
                store.events(id).await.unwrap(),
            )
        }
    };
    let (sa, ea) = read(&store, fa.id).await;
    let (sb, eb) = read(&store, fb.id).await;
    Flown {
        samples: [sa, sb],
        events: [ea, eb],
        start_secs: [
            fa.started_at_unix_ms as f64 / 1000.0,
            fb.started_at_unix_ms as f64 / 1000.0,
        ],
        stream,
        metrics,
    }
}

impl Flown {
    /// The measured distance between the two UAVs over time (Unix s): `b`'s samples
    /// interpolated at each of `a`'s.
    fn distances(&self) -> Vec<(f64, f64)> {
        let [sa, sb] = &self.samples;
        let tb: Vec<f64> = sb.iter().map(|s| self.start_secs[1] + s.t_secs).collect();
        sa.iter()
            .filter_map(|s| {
                let t = self.start_secs[0] + s.t_secs;
                let i = tb.partition_point(|x| *x <= t);
                if i == 0 || i >= tb.len() {
                    return None;
                }
                let (p, q) = (&sb[i - 1], &sb[i]);
                let w = (t - tb[i - 1]) / (tb[i] - tb[i - 1]);
                let b = [p.x + w * (q.x - p.x), p.y + w * (q.y - p.y)];
                Some((t, dist([s.x, s.y], b)))
            })
            .collect()
    }

    fn closest(&self) -> (f64, f64) {
        self.distances()
            .into_iter()
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .unwrap()
    }

    /// `(Unix s, detail)` of UAV `k`'s events of `kind`.
    fn events_of(&self, k: usize, kind: &str) -> Vec<(f64, Value)> {
        self.events[k]
            .iter()
            .filter(|e| e.kind == kind)
            .map(|e| (self.start_secs[k] + e.t_secs, e.detail.clone()))
            .collect()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_overridden_conflict_raises_the_live_alarm_ahead_of_the_closest_approach() {
    let flown = fly_crossing(false, crossing(), 9.0, [0, 0]).await;
    // They really come close: the conflict was real.
    let (t_closest, d_closest) = flown.closest();
    assert!(d_closest < D_MIN_M, "closest {d_closest:.3} m");
    // The override was recorded.
    let overrides = flown.events_of(1, "separation_override");
    assert_eq!(overrides.len(), 1, "{:?}", flown.events[1]);
    assert_eq!(overrides[0].1["conflicts"][0]["other_uav_id"], "a");

    // The alarm, in both flights' logs, raised at least 1 s before the closest approach.
    for k in 0..2 {
        let raised: Vec<f64> = flown
            .events_of(k, "separation_alarm")
            .into_iter()
            .filter(|(_, d)| d["state"] == "raised")
            .map(|(t, _)| t)
            .filter(|t| *t < t_closest)
            .collect();
        let first = raised.first().copied().unwrap_or(f64::INFINITY);
        eprintln!(
            "override: UAV {k} alarmed {:.2} s before the measured closest approach \
             ({d_closest:.3} m)",
            t_closest - first
        );
        assert!(
            t_closest - first >= 1.0,
            "UAV {k}: alarm {:.2} s before the closest approach ({d_closest:.3} m)",
            t_closest - first
        );
    }
    let msg = flown
        .stream
        .iter()
        .find(|m| m["alarm"]["state"] == "raised")
        .unwrap_or_else(|| panic!("no separation message: {:?}", flown.stream));
    assert_eq!(msg["alarm"]["uav_a"], "a");
    assert_eq!(msg["alarm"]["uav_b"], "b");
    // About its pair only: nothing in it grows with the fleet.
    let fields: Vec<&str> = msg["alarm"]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(
        fields,
        [
            "a_at_m",
            "b_at_m",
            "closest_in_secs",
            "first_loss_in_secs",
            "min_distance_m",
            "required_m",
            "state",
            "uav_a",
            "uav_b"
        ]
    );
    assert!(msg["alarm"]["closest_in_secs"].as_f64().unwrap() > 0.0);
    let m = &flown.metrics["separation"];
    assert!(m["alarms_raised"].as_u64().unwrap() >= 1, "{m}");
    assert!(m["checks"].as_u64().unwrap() > 20, "{m}");
    assert_eq!(m["holds"], 0, "{m}");
    // Without resolution nobody holds.
    assert!(flown.events_of(1, "separation_hold").is_empty());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_resolution_the_yielding_uav_holds_and_the_pair_stays_apart() {
    let flown = fly_crossing(true, crossing_lines(), 15.0, [0, 0]).await;
    let (t_closest, d_closest) = flown.closest();
    let t0 = flown.start_secs[0];
    let seen: Vec<_> = flown.events[1]
        .iter()
        .map(|e| (flown.start_secs[1] + e.t_secs - t0, &e.kind, &e.detail))
        .collect();
    assert!(
        d_closest >= D_MIN_M,
        "measured minimum distance {d_closest:.3} m at {:.2} s; b's events {seen:?}",
        t_closest - t0
    );
    eprintln!("resolution: measured minimum distance {d_closest:.3} m");
    // `b` (equal priorities: the id that sorts last) held and was released.
    let holds = flown.events_of(1, "separation_hold");
    assert!(!holds.is_empty(), "{:?}", flown.events[1]);
    assert!(flown.events_of(0, "separation_hold").is_empty());
    let releases = flown.events_of(1, "separation_release");
    assert!(!releases.is_empty(), "{:?}", flown.events[1]);
    assert!(releases[0].1["held_secs"].as_f64().unwrap() > 0.5);
    eprintln!(
        "resolution: {} hold(s), the first {:.2} s",
        holds.len(),
        releases[0].1["held_secs"].as_f64().unwrap()
    );
    assert!(flown.metrics["separation"]["holds"].as_u64().unwrap() >= 1);
}

/// Who held (by index) in a resolved crossing, after checking the pair stayed apart.
fn holders(flown: &Flown) -> Vec<usize> {
    let (_, d_closest) = flown.closest();
    assert!(
        d_closest >= D_MIN_M,
        "measured minimum distance {d_closest:.3} m"
    );
    (0..2)
        .filter(|&k| !flown.events_of(k, "separation_hold").is_empty())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_resolution_the_lower_priority_uav_holds_whatever_the_ids() {
    // `b` higher: `a` (whose id would win a tie) holds, `b` never does.
    let flown = fly_crossing(true, crossing_lines(), 15.0, [0, 1]).await;
    assert_eq!(holders(&flown), [0], "a's events {:?}", flown.events[0]);
    assert!(!flown.events_of(0, "separation_release").is_empty());
    // Swapped: `b` holds, `a` never does.
    let flown = fly_crossing(true, crossing_lines(), 15.0, [5, -1]).await;
    assert_eq!(holders(&flown), [1], "b's events {:?}", flown.events[1]);
}

/// The hover test's circles: radius 1 m at 0.52 m/s, under the 0.6 m/s limit.
const HOVER_TEST_PERIOD_SECS: f64 = 12.0;

/// Connects the stub UAV `id` and reports it at `at` (the stub session takes it as its
/// state); returns the socket, to keep it open.
async fn stub_uav_at(s: &Server, id: &str, at: [f64; 2]) -> Ws {
    let mut ws = ws_connect(
        &s.ws_url(&format!("/ws/uav/{id}")),
        Some(&format!("token-{id}-0123456789")),
    )
    .await
    .unwrap();
    send_text(
        &mut ws,
        &json!({ "type": "state", "state": [at[0], at[1], 0.0, 0.0] }).to_string(),
    )
    .await;
    next_of_type(&mut ws, "ack").await;
    ws
}

async fn command(s: &Server, id: &str, body: Value) -> Answer {
    let path = format!("/api/uavs/{id}/command");
    http(
        s.addr,
        "POST",
        &path,
        Some(OPERATOR),
        Some(&body.to_string()),
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hover_is_checked_as_an_assignment_both_ways() {
    let s = Server::start(ServiceConfig::default(), std::sync::Arc::new(StubFactory)).await;
    for id in ["a", "b", "c"] {
        s.state
            .register_uav(id, &format!("token-{id}-0123456789"))
            .await
            .unwrap();
    }
    // `a` flies a circle through (1, 0).
    let circle = Trajectory::Circle {
        center_x_m: 0.0,
        center_y_m: 0.0,
        radius_m: 1.0,
        period_secs: HOVER_TEST_PERIOD_SECS,
        phase_rad: PI / 2.0,
    };
    let before = s.state.clock().now_nanos();
    let answer = put(&s, "a", put_body(&circle, None)).await;
    let after = s.state.clock().now_nanos();
    assert_eq!(answer.status, 204, "{answer:?}");

    // A hover of `b` on that circle is refused, naming `a` and where they meet.
    let _b = stub_uav_at(&s, "b", [1.0, 0.0]).await;
    let refused = command(&s, "b", json!({ "command": "hover" })).await;
    assert_eq!(refused.status, 409, "{refused:?}");
    let body = refused.json();
    assert_eq!(body["error"], "separation_conflict", "{body}");
    assert!(
        body["message"].as_str().unwrap().contains("override"),
        "{body}"
    );
    let c = &body["conflicts"][0];
    assert_eq!(c["other_uav_id"], "a", "{body}");
    let p = |key: &str| [c[key][0].as_f64().unwrap(), c[key][1].as_f64().unwrap()];
    assert!(dist(p("new_at_m"), [1.0, 0.0]) < 1e-9, "{c}");
    assert!(dist(p("other_at_m"), [1.0, 0.0]) < 0.02, "{c}");
    // `a` starts at (0, 1) (phase π/2) and, counter-clockwise, reaches (1, 0) three
    // quarters of a lap after its start (between `before` and `after`).
    let closest = c["closest_server_nanos"].as_i64().unwrap();
    let expected = |t: i64| t as f64 * 1e-9 + 0.75 * HOVER_TEST_PERIOD_SECS;
    let closest_secs = closest as f64 * 1e-9;
    assert!(
        closest_secs > expected(before) - 1e-3 && closest_secs < expected(after) + 1e-3,
        "{c}; a assigned within {:.3} s",
        (after - before) as f64 * 1e-9
    );
    let status = http(s.addr, "GET", "/api/uavs/b", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(status["session"]["trajectory"], Value::Null, "{status}");

    // Overridden, it is taken and recorded.
    let taken = command(&s, "b", json!({ "command": "hover", "override": true })).await;
    assert_eq!(taken.status, 204, "{taken:?}");
    let status = http(s.addr, "GET", "/api/uavs/b", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(status["session"]["trajectory"]["kind"], "hover", "{status}");
    let metrics = http(s.addr, "GET", "/api/metrics", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(metrics["separation"]["assignments_refused"], 1, "{metrics}");
    assert_eq!(
        metrics["separation"]["assignments_overridden"], 1,
        "{metrics}"
    );

    // `c` hovers clear of everyone; then a new circle for `a` through both hovers is
    // refused, naming both (`c` was never assigned a trajectory: only its hover counts).
    let _c = stub_uav_at(&s, "c", [3.0, 0.0]).await;
    let clear = command(&s, "c", json!({ "command": "hover" })).await;
    assert_eq!(clear.status, 204, "{clear:?}");
    let through = Trajectory::Circle {
        center_x_m: 2.0,
        center_y_m: 0.0,
        radius_m: 1.0,
        period_secs: HOVER_TEST_PERIOD_SECS,
        phase_rad: PI / 2.0,
    };
    let refused = put(&s, "a", put_body(&through, None)).await;
    assert_eq!(refused.status, 409, "{refused:?}");
    let mut named: Vec<String> = refused.json()["conflicts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["other_uav_id"].as_str().unwrap().to_owned())
        .collect();
    named.sort();
    assert_eq!(named, ["b", "c"]);
    s.state.log().flush().await.unwrap();
    let (store, _dir, _path) = s.stop().await;
    let flights = store.list_flights().await.unwrap();
    let b_flight = flights.iter().find(|f| f.uav_id == "b").unwrap();
    let events = store.events(b_flight.id).await.unwrap();
    let overrides: Vec<&Event> = events
        .iter()
        .filter(|e| e.kind == "separation_override")
        .collect();
    assert_eq!(overrides.len(), 1, "{events:?}");
    assert_eq!(overrides[0].detail["conflicts"][0]["other_uav_id"], "a");
}
