//! The black-box run: a real server with the thesis's MPC, one legitimate simulated UAV
//! flying a circle, and fuzz clients holding valid UAV tokens that send mutated and
//! structured-random protocol messages as fast as the server takes them: extreme
//! stamps (`i64::MIN`, `i64::MAX`, an hour ahead), huge clock offsets, a sent horizon
//! reported as applied with absurd times, numbers out of range, giant arrays, deep
//! nesting, invalid JSON, binary frames, oversized and over-limit frames.
//!
//! Checked: no panic anywhere in the process (a panic hook counts them, caught or
//! not), memory bounded (RSS sampled every second), and the legitimate UAV keeps its
//! 10 Hz horizons in every second of the run and tracks its circle.
//!
//! The fuzz clients stand for attackers on other machines. They run on a runtime of
//! their own whose threads have the lowest CPU priority (nice 19), so that on a
//! 2-core machine the test measures how the server copes with what they send, not how
//! the kernel shares the cores between the server and the test's traffic generator.
//! Everything they generate still reaches the server; the run prints the rate.
//!
//! CI runs 20,000 messages. On demand, e.g. 10⁶:
//! `FUZZ_MESSAGES=1000000 cargo test --release --test fuzz_service -- --nocapture`
//! (`FUZZ_CLIENTS`, default 4; `FUZZ_SEED`, default 1). The numbers are printed.

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use cloudpilot::ncs::messages::{
    AppliedInput, FailsafeStatus, PROTOCOL_VERSION, Telemetry, UavToServer, to_json,
};
use cloudpilot::service::ServiceConfig;
use cloudpilot::service::limits::EdgeLimits;
use cloudpilot::trajectory::Trajectory;
use cloudpilot::uav::sim::{SimUavSettings, run_sim_uav};
use futures_util::{SinkExt, StreamExt};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_json::{Value, json};
use service_support::*;
use tokio_tungstenite::tungstenite::Message;
use tokio_util::sync::CancellationToken;

static PANICS: AtomicU64 = AtomicU64::new(0);

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Resident set size of this process (server, UAVs and fuzzers), bytes.
fn rss_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

/// A runtime for the fuzz clients whose threads run at the lowest CPU priority.
fn low_priority_runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .on_thread_start(|| {
            // SAFETY: plain syscalls on the calling thread (Linux: a thread id is a
            // process id for `setpriority`); a failure only leaves the priority as is.
            unsafe {
                let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
                libc::setpriority(libc::PRIO_PROCESS, tid, 19);
            }
        })
        .build()
        .unwrap()
}

/// A plausible telemetry message at UAV time `stamp`, applying horizon `seq`.
fn telemetry(seq: u64, stamp: i64, horizon_seq: u64) -> Value {
    let t = UavToServer::Telemetry(Telemetry {
        seq,
        stamp_uav_nanos: stamp,
        state: [0.1, -0.2, 0.0, 0.0],
        command: [0.0, 0.0],
        applied: Some(AppliedInput {
            horizon_seq,
            index: 0,
            fraction: 0.1,
            active_since_uav_nanos: stamp,
        }),
        failsafe: FailsafeStatus::Off,
        failsafe_reason: None,
        clock_offset_nanos: Some(0),
        clock_rtt_nanos: Some(1_000_000),
    });
    serde_json::from_str(&to_json(&t)).unwrap()
}

const EXTREME_I64: [i64; 8] = [
    i64::MIN,
    i64::MAX,
    i64::MIN + 1,
    -1,
    0,
    3_600_000_000_000,     // an hour
    1_000_000_000_000_000, // 10⁶ s
    -3_600_000_000_000,
];
const EXTREME_F64: [f64; 7] = [1e308, -1e308, 1e-308, 5e-324, 1e20, -0.0, 4.0e9];

/// One fuzzed frame: a text or a binary message.
enum Frame {
    Text(String),
    Binary(Vec<u8>),
}

/// Mutates one value somewhere in `v` into something extreme.
fn mutate(v: &mut Value, rng: &mut StdRng) {
    match v {
        Value::Object(map) if !map.is_empty() => {
            let n = rng.random_range(0..map.len());
            let key = map.keys().nth(n).cloned().unwrap();
            match rng.random_range(0..6) {
                0 => {
                    map.remove(&key);
                }
                1 => {
                    map.insert(key, Value::Null);
                }
                _ => mutate(map.get_mut(&key).unwrap(), rng),
            }
        }
        Value::Array(items) if !items.is_empty() && rng.random_range(0..4) > 0 => {
            let n = rng.random_range(0..items.len());
            mutate(&mut items[n], rng);
        }
        _ => {
            *v = match rng.random_range(0..9) {
                0..=2 => json!(EXTREME_I64[rng.random_range(0..EXTREME_I64.len())]),
                3 | 4 => json!(EXTREME_F64[rng.random_range(0..EXTREME_F64.len())]),
                5 => json!(u64::MAX),
                6 => json!("x".repeat(rng.random_range(0..200))),
                7 => Value::Array(vec![json!(1.0); rng.random_range(0..5000)]),
                _ => json!({ "nested": [true, null, -1] }),
            }
        }
    }
}

/// The next fuzzed frame for a client whose newest received horizon is `horizon_seq`.
fn fuzz_frame(rng: &mut StdRng, seq: u64, horizon_seq: u64) -> Frame {
    let now_ish = seq as i64 * 10_000_000;
    let text = match rng.random_range(0..20) {
        // The first attack: an extreme stamp, then a sent horizon as applied.
        0 | 1 => {
            let stamp = EXTREME_I64[rng.random_range(0..EXTREME_I64.len())];
            telemetry(seq, stamp, horizon_seq).to_string()
        }
        // A future stamp (clock glitch), with an applied horizon.
        2 => telemetry(seq, now_ish + 3_600_000_000_000, horizon_seq).to_string(),
        // Huge clock offsets and round trips.
        3 => {
            let mut t = telemetry(seq, now_ish, horizon_seq);
            t["clock_offset_nanos"] = json!(EXTREME_I64[rng.random_range(0..EXTREME_I64.len())]);
            t["clock_rtt_nanos"] = json!(EXTREME_I64[rng.random_range(0..EXTREME_I64.len())]);
            t.to_string()
        }
        // A plausible message with one field mutated (several times).
        4..=9 => {
            let mut t = match rng.random_range(0..4) {
                0 => json!({ "type": "clock_sync_request", "seq": seq, "t0_uav_nanos": now_ish }),
                1 => json!({
                    "type": "hello", "uav_id": "fuzz", "protocol_version": PROTOCOL_VERSION,
                    "inner_loop_hz": 100.0, "telemetry_hz": 20.0,
                }),
                _ => telemetry(seq, now_ish, horizon_seq),
            };
            for _ in 0..rng.random_range(1..4) {
                mutate(&mut t, rng);
            }
            t.to_string()
        }
        // Non-finite numbers (not JSON) and broken JSON.
        10 => telemetry(seq, now_ish, horizon_seq).to_string().replace(
            "0.1",
            ["NaN", "Infinity", "-Infinity", "1e999"][rng.random_range(0..4)],
        ),
        11 => {
            let s = telemetry(seq, now_ish, horizon_seq).to_string();
            s[..rng.random_range(0..s.len())].to_owned()
        }
        // Giant arrays where a horizon or state is expected.
        12 => {
            let mut t = telemetry(seq, now_ish, horizon_seq);
            t["state"] = Value::Array(vec![json!(0.0); rng.random_range(4..8000)]);
            t.to_string()
        }
        // Deep nesting.
        13 => {
            let depth = rng.random_range(10..3000);
            format!(
                "{{\"type\":\"telemetry\",\"state\":{}{}}}",
                "[".repeat(depth),
                "]".repeat(depth)
            )
        }
        // Random characters.
        14 => (0..rng.random_range(0..300))
            .map(|_| char::from_u32(rng.random_range(0..0x800)).unwrap_or('?'))
            .collect(),
        // Binary frames.
        15 => {
            return Frame::Binary(
                (0..rng.random_range(0..2000))
                    .map(|_| rng.random::<u8>())
                    .collect(),
            );
        }
        // Over the message limit (an error, the connection stays), rarely over the
        // frame limit (the connection is closed; the client reconnects).
        16 => {
            let n = if rng.random_range(0..50) == 0 {
                1_100_000
            } else {
                70_000
            };
            format!("{{\"type\":\"telemetry\",\"pad\":\"{}\"}}", "a".repeat(n))
        }
        // Unknown types and extra fields.
        17 => json!({ "type": "launch_missiles", "seq": seq }).to_string(),
        18 => {
            let mut t = telemetry(seq, now_ish, horizon_seq);
            t["clockwise"] = json!(true);
            t.to_string()
        }
        // Valid telemetry with a sane, advancing stamp.
        _ => telemetry(seq, now_ish, horizon_seq).to_string(),
    };
    Frame::Text(text)
}

/// One fuzz client: connects with its token, sends until `budget` is spent, reading
/// (and remembering the newest horizon's seq) concurrently; reconnects when closed.
async fn fuzz_client(
    url: String,
    token: String,
    seed: u64,
    budget: Arc<AtomicU64>,
    sent: Arc<AtomicU64>,
) {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut seq = 0u64;
    loop {
        let Ok(ws) = ws_connect(&url, Some(&token)).await else {
            tokio::time::sleep(Duration::from_millis(50)).await;
            continue;
        };
        let (mut sink, mut stream) = ws.split();
        let newest = Arc::new(AtomicU64::new(0));
        let reader = {
            let newest = newest.clone();
            tokio::spawn(async move {
                while let Some(Ok(msg)) = stream.next().await {
                    if let Message::Text(t) = msg
                        && let Ok(v) = serde_json::from_str::<Value>(t.as_str())
                        && v["type"] == "horizon"
                        && let Some(s) = v["seq"].as_u64()
                    {
                        newest.store(s, Ordering::Relaxed);
                    }
                }
            })
        };
        // A valid hello first, most of the time, so the session gets past it.
        if rng.random_range(0..4) > 0 {
            let hello = json!({
                "type": "hello", "uav_id": url.rsplit('/').next().unwrap(),
                "protocol_version": PROTOCOL_VERSION, "inner_loop_hz": 100.0, "telemetry_hz": 20.0,
            });
            if sink
                .send(Message::Text(hello.to_string().into()))
                .await
                .is_err()
            {
                continue;
            }
        }
        loop {
            if budget
                .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |b| b.checked_sub(1))
                .is_err()
            {
                let _ = sink.close().await;
                reader.abort();
                return;
            }
            seq += 1;
            let frame = match fuzz_frame(&mut rng, seq, newest.load(Ordering::Relaxed)) {
                Frame::Text(t) => Message::Text(t.into()),
                Frame::Binary(b) => Message::Binary(b.into()),
            };
            sent.fetch_add(1, Ordering::Relaxed);
            if sink.send(frame).await.is_err() {
                break;
            }
        }
        reader.abort();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fuzzed_messages_cause_no_panic_no_memory_growth_and_leave_a_legit_uav_at_10_hz() {
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        PANICS.fetch_add(1, Ordering::Relaxed);
        default_hook(info);
    }));
    let messages = env_u64("FUZZ_MESSAGES", 20_000);
    let clients = env_u64("FUZZ_CLIENTS", 4);
    let seed = env_u64("FUZZ_SEED", 1);

    let s = Server::start(
        ServiceConfig {
            web_dir: None,
            // A flooding client is closed and locked out for the abuse window; 1 s
            // instead of the default 10 s lets the fuzz clients come back, and flood
            // again, ten times as often.
            edge: EdgeLimits {
                uav_inbound_abuse_window: Duration::from_secs(1),
                ..EdgeLimits::default()
            },
            ..ServiceConfig::default()
        },
        mpc_factory(None),
    )
    .await;
    s.state
        .register_uav("legit", "token-legit-0123456789")
        .await
        .unwrap();
    let circle = Trajectory::Circle {
        center_x_m: 0.0,
        center_y_m: 0.0,
        radius_m: 0.5,
        period_secs: 10.0,
        phase_rad: 0.0,
    };
    s.state
        .assign_trajectory("legit", circle.clone())
        .await
        .unwrap();
    for c in 0..clients {
        s.state
            .register_uav(&format!("fuzz-{c}"), &format!("token-fuzz-{c}-0123456789"))
            .await
            .unwrap();
    }

    // Memory: sampled every second on a thread of its own; a run-away allocation (the
    // issue's first defect grows ~300 MB/s) stops the process before it takes the
    // machine down.
    let rss_limit_bytes = env_u64("FUZZ_RSS_LIMIT_MB", 2048) * 1024 * 1024;
    let done = Arc::new(AtomicBool::new(false));
    let rss_series = {
        let done = done.clone();
        std::thread::spawn(move || {
            let mut series = Vec::new();
            let mut last = Instant::now();
            while !done.load(Ordering::Relaxed) {
                let rss = rss_bytes();
                if rss > rss_limit_bytes {
                    eprintln!("RSS {} MB over the limit: stopping", rss >> 20);
                    std::process::exit(3);
                }
                if last.elapsed() >= Duration::from_secs(1) || series.is_empty() {
                    series.push(rss);
                    last = Instant::now();
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            series
        })
    };

    let cancel = CancellationToken::new();
    let legit = tokio::spawn(run_sim_uav(
        SimUavSettings {
            server_url: format!("ws://{}", s.addr),
            uav_id: "legit".into(),
            token: "token-legit-0123456789".into(),
            initial_state: [0.5, 0.0, 0.0, 0.0],
            ..SimUavSettings::default()
        },
        cancel.clone(),
    ));
    // The legitimate UAV settles first.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let started = Instant::now();
    let budget = Arc::new(AtomicU64::new(messages));
    let sent = Arc::new(AtomicU64::new(0));
    let fuzz_runtime = low_priority_runtime();
    let fuzzers: Vec<_> = (0..clients)
        .map(|c| {
            fuzz_runtime.spawn(fuzz_client(
                s.ws_url(&format!("/ws/uav/fuzz-{c}")),
                format!("token-fuzz-{c}-0123456789"),
                seed * 1000 + c,
                budget.clone(),
                sent.clone(),
            ))
        })
        .collect();
    for f in fuzzers {
        f.await.unwrap();
    }
    let fuzz_secs = started.elapsed().as_secs_f64();
    fuzz_runtime.shutdown_background();
    // A little more clean flight after the storm.
    tokio::time::sleep(Duration::from_secs(2)).await;
    cancel.cancel();
    let report = legit.await.unwrap().unwrap();
    done.store(true, Ordering::Relaxed);
    let rss = rss_series.join().unwrap();
    s.state.log().flush().await.unwrap();

    let flight_id = s
        .state
        .fleet_status()
        .into_iter()
        .find(|u| u.id == "legit")
        .and_then(|u| u.flight_id)
        .unwrap();
    let horizons = s.state.store().horizons(flight_id).await.unwrap();
    let samples = s
        .state
        .store()
        .samples(flight_id, None, None)
        .await
        .unwrap();
    // Horizons per whole second of the flight, from the first whole second after the
    // first horizon (clock sync comes first) to the last whole second.
    let first_secs = horizons.first().map_or(0.0, |h| h.t_secs).ceil() as usize;
    let last_secs = horizons.last().map_or(0.0, |h| h.t_secs).floor() as usize;
    let mut per_second = vec![0u32; last_secs.max(first_secs)];
    for h in &horizons {
        let i = h.t_secs.floor() as usize;
        if i < last_secs {
            per_second[i] += 1;
        }
    }
    let per_second = &per_second[first_secs..];
    let min_rate = per_second.iter().copied().min().unwrap_or(0);
    // The mean rate from the horizons' own times, (n − 1) intervals over their span. A
    // mean of whole-second counts is quantised: a tick on a second's boundary lands in
    // one second or the next, which over the CI run's 8 s moves the mean by 0.125.
    let times: Vec<f64> = horizons
        .iter()
        .map(|h| h.t_secs)
        .filter(|&t| t >= first_secs as f64)
        .collect();
    let mean_rate = match (times.first(), times.last()) {
        (Some(first), Some(last)) if last > first => (times.len() - 1) as f64 / (last - first),
        _ => 0.0,
    };
    // Ticks with no horizon: a gap of k control periods misses k − 1.
    let missed_ticks: u64 = times
        .windows(2)
        .map(|w| (((w[1] - w[0]) / 0.1).round() as u64).saturating_sub(1))
        .sum();
    let max_gap_secs = times.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    let tracked: Vec<_> = samples.iter().filter(|x| x.t_secs >= 3.0).collect();
    let rmse_m = (tracked
        .iter()
        .map(|x| (x.x - x.desired_x).powi(2) + (x.y - x.desired_y).powi(2))
        .sum::<f64>()
        / tracked.len().max(1) as f64)
        .sqrt();
    let rss_mb: Vec<u64> = rss.iter().map(|b| b >> 20).collect();
    let m = http(s.addr, "GET", "/api/metrics", Some(OPERATOR), None)
        .await
        .json();
    println!(
        "fuzz: {} messages from {clients} clients in {fuzz_secs:.1} s ({:.0}/s); panics {}; \
         RSS MB first {} max {} last {}; legit UAV: horizons/s mean {mean_rate:.2} min {min_rate} \
         over {} s, {} horizons received, tracking RMSE {rmse_m:.3} m; server faults {}; \
         frames dropped over budget {}",
        sent.load(Ordering::Relaxed),
        sent.load(Ordering::Relaxed) as f64 / fuzz_secs,
        PANICS.load(Ordering::Relaxed),
        rss_mb.first().unwrap_or(&0),
        rss_mb.iter().max().unwrap_or(&0),
        rss_mb.last().unwrap_or(&0),
        per_second.len(),
        report.horizons_received,
        m["faults"],
        m["inbound_dropped"],
    );
    println!("fuzz: RSS MB each second: {rss_mb:?}");
    println!("fuzz: legit UAV horizons in each second: {per_second:?}");
    println!(
        "fuzz: legit UAV ticks with no horizon {missed_ticks} of {}, longest gap {max_gap_secs:.3} s",
        times.len() as u64 + missed_ticks
    );

    assert_eq!(sent.load(Ordering::Relaxed), messages);
    assert_eq!(PANICS.load(Ordering::Relaxed), 0, "panics in the process");
    assert_eq!(m["faults"], 0, "{m}");
    // Bounded memory: no more than 256 MB above the first sample, whatever the count.
    let first = *rss.first().unwrap();
    let max = *rss.iter().max().unwrap();
    assert!(
        max < first + (256 << 20),
        "RSS grew from {} MB to {} MB",
        first >> 20,
        max >> 20
    );
    assert!(mean_rate >= 9.9, "legit UAV: {mean_rate:.2} horizons/s");
    assert!(
        min_rate >= 9,
        "legit UAV: a second with {min_rate} horizons"
    );
    assert!(rmse_m < 0.1, "legit UAV tracking RMSE {rmse_m:.3} m");
    s.stop().await;
}
