//! The operator-stream benchmark (`cloudpilot bench --operator-stream`): what one
//! dashboard receives, bytes/s and messages/s, from a fleet of 100 to 2,000 UAVs.
//!
//! For each fleet size the real service runs in this process with that many UAVs
//! registered; a publisher stands in for their sessions and puts a sample (20 Hz) and a
//! 20-step horizon (10 Hz) of every UAV on the operator stream, as flying sessions do
//! (the sample's `t_secs` is its publication time, so a listener can tell its latency).
//! Listeners connect over loopback WebSockets, one kind at a time for `secs`: the
//! summary only (nothing selected), ten UAVs selected, the unsubscribed firehose (what
//! every listener got before subscriptions; its rate is bounded by what this machine
//! can serialise and send, so the offered load is reported beside it), and ten
//! selected next to a stalled listener (connected, unsubscribed, never reading), whose
//! sample latency is compared with the ten-selected run's.

use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use serde::Serialize;
use tokio::task::JoinHandle;
use tokio_tungstenite::tungstenite::Message;
use tokio_util::sync::CancellationToken;

use crate::service::AppState;
use crate::service::launch::{LaunchError, RunningServer, ServerSettings};
use crate::service::operator::OperatorMsg;
use crate::store::{Horizon, Sample};

/// Largest fleet measured.
pub const MAX_FLEET: usize = 5000;
/// Sample rate per UAV the publisher offers, Hz.
pub const SAMPLE_HZ: u32 = 20;
/// Horizon rate per UAV the publisher offers, Hz.
pub const HORIZON_HZ: u32 = 10;
/// Steps of each horizon (the thesis's MPC horizon).
pub const HORIZON_STEPS: usize = 20;
/// UAVs a selecting listener selects.
pub const SELECTED: usize = 10;

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum OperatorBenchError {
    /// A setting is out of range.
    #[error("{0}")]
    Settings(String),
    /// The server did not start or stop.
    #[error(transparent)]
    Launch(#[from] LaunchError),
    /// A UAV could not be registered.
    #[error("registering the fleet: {0}")]
    Register(#[from] crate::service::ApiError),
    /// A listener could not connect.
    #[error("a listener could not connect: {0}")]
    Connect(String),
}

/// One listener kind at one fleet size.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ListenerRow {
    /// `summary`, `selected_10`, `firehose`, `selected_10_beside_stalled` (ten selected
    /// while an unsubscribed listener that never reads is connected).
    pub listener: &'static str,
    /// Bytes received per second (JSON text).
    pub bytes_per_sec: f64,
    /// Messages received per second.
    pub messages_per_sec: f64,
    /// Samples received per second.
    pub samples_per_sec: f64,
    /// Sample latency (published → received), median, ms; `None` without samples.
    pub latency_p50_ms: Option<f64>,
    /// Sample latency, 99th percentile, ms.
    pub latency_p99_ms: Option<f64>,
    /// Messages the listener missed (`lagged`/`degraded` counts).
    pub skipped: u64,
}

/// One fleet size.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FleetRow {
    /// UAVs registered.
    pub uavs: usize,
    /// What the publisher offers in total, bytes/s (what an unsubscribed listener would
    /// have to take).
    pub offered_bytes_per_sec: f64,
    /// What the publisher offers, messages/s.
    pub offered_messages_per_sec: f64,
    /// One row per listener kind.
    pub listeners: Vec<ListenerRow>,
}

/// Runs the benchmark for each fleet size, `secs` per listener kind; `on_row` sees each
/// fleet as it is measured.
pub async fn run(
    fleets: &[usize],
    secs: f64,
    mut on_row: impl FnMut(&FleetRow),
) -> Result<Vec<FleetRow>, OperatorBenchError> {
    if fleets.is_empty() || fleets.iter().any(|&n| !(1..=MAX_FLEET).contains(&n)) {
        return Err(OperatorBenchError::Settings(format!(
            "fleet sizes must be 1 to {MAX_FLEET}"
        )));
    }
    if !(secs.is_finite() && (1.0..=600.0).contains(&secs)) {
        return Err(OperatorBenchError::Settings(
            "--secs must be in [1, 600]".into(),
        ));
    }
    let mut rows = Vec::new();
    for &uavs in fleets {
        let row = fleet_row(uavs, secs).await?;
        on_row(&row);
        rows.push(row);
    }
    Ok(rows)
}

fn sample(flight_id: i64, t_secs: f64, n: usize) -> Sample {
    let phase = n as f64 * 0.1 + t_secs;
    Sample {
        flight_id,
        t_secs,
        x: 10.0 * phase.cos(),
        y: 10.0 * phase.sin(),
        vx: -0.5 * phase.sin(),
        vy: 0.5 * phase.cos(),
        ux: -0.45 * phase.sin(),
        uy: 0.45 * phase.cos(),
        tau_u_secs: Some(0.5 + 0.01 * phase.sin()),
        tau_d_secs: Some(0.5 + 0.01 * phase.cos()),
        desired_x: 10.0 * (phase + 0.01).cos(),
        desired_y: 10.0 * (phase + 0.01).sin(),
    }
}

fn horizon(flight_id: i64, t_secs: f64, n: usize, seq: i64) -> Horizon {
    let s = sample(flight_id, t_secs, n);
    Horizon {
        flight_id,
        t_secs,
        seq,
        inputs: (0..HORIZON_STEPS)
            .map(|k| [s.ux + 1e-3 * k as f64, s.uy - 1e-3 * k as f64])
            .collect(),
        predicted: (0..HORIZON_STEPS)
            .map(|k| {
                let dt = 0.1 * k as f64;
                [s.x + s.vx * dt, s.y + s.vy * dt, s.vx, s.vy]
            })
            .collect(),
    }
}

/// Puts every UAV's samples and horizons on the operator stream until cancelled.
fn publish(
    state: AppState,
    ids: Vec<String>,
    epoch: Instant,
    stop: CancellationToken,
) -> JoinHandle<()> {
    tokio::spawn(async move {
        let mut every = tokio::time::interval(Duration::from_secs(1) / SAMPLE_HZ);
        every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let per_horizon = SAMPLE_HZ / HORIZON_HZ;
        let mut tick = 0u32;
        loop {
            tokio::select! {
                _ = stop.cancelled() => return,
                _ = every.tick() => {}
            }
            let t_secs = epoch.elapsed().as_secs_f64();
            for (n, id) in ids.iter().enumerate() {
                let flight_id = n as i64 + 1;
                state
                    .operators()
                    .send(&OperatorMsg::sample(id, &sample(flight_id, t_secs, n)));
                if tick.is_multiple_of(per_horizon) {
                    let h = horizon(flight_id, t_secs, n, i64::from(tick / per_horizon));
                    state.operators().send(&OperatorMsg::horizon(id, &h));
                }
            }
            tick = tick.wrapping_add(1);
            // The publisher shares the runtime with the listeners it measures.
            tokio::task::yield_now().await;
        }
    })
}

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn connect(url: &str, subscribe: Option<&[String]>) -> Result<Socket, OperatorBenchError> {
    let (mut ws, _) = tokio_tungstenite::connect_async(url)
        .await
        .map_err(|e| OperatorBenchError::Connect(e.to_string()))?;
    if let Some(uavs) = subscribe {
        let msg = serde_json::json!({ "type": "subscribe", "uavs": uavs }).to_string();
        ws.send(Message::Text(msg.into()))
            .await
            .map_err(|e| OperatorBenchError::Connect(e.to_string()))?;
    }
    Ok(ws)
}

#[derive(Default)]
struct Tally {
    bytes: u64,
    messages: u64,
    samples: u64,
    skipped: u64,
    latencies_ms: Vec<f64>,
}

/// Reads `ws` for `secs`, counting what arrives.
async fn listen(mut ws: Socket, secs: f64, epoch: Instant) -> Tally {
    let mut tally = Tally::default();
    let until = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
    while let Ok(Some(Ok(frame))) = tokio::time::timeout_at(until, ws.next()).await {
        let Message::Text(text) = frame else {
            continue;
        };
        tally.bytes += text.len() as u64;
        tally.messages += 1;
        let text = text.as_str();
        if text.starts_with(r#"{"type":"sample""#) {
            tally.samples += 1;
            if let Some(t) = serde_json::from_str::<serde_json::Value>(text)
                .ok()
                .and_then(|v| v["sample"]["t_secs"].as_f64())
            {
                tally
                    .latencies_ms
                    .push((epoch.elapsed().as_secs_f64() - t) * 1e3);
            }
        } else if text.starts_with(r#"{"type":"lagged""#)
            || text.starts_with(r#"{"type":"degraded""#)
        {
            tally.skipped += serde_json::from_str::<serde_json::Value>(text)
                .ok()
                .and_then(|v| v["skipped"].as_u64())
                .unwrap_or(0);
        }
    }
    let _ = ws.close(None).await;
    tally
}

fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    Some(sorted[((last as f64) * q).round() as usize])
}

fn row(listener: &'static str, mut tally: Tally, secs: f64) -> ListenerRow {
    tally.latencies_ms.sort_by(f64::total_cmp);
    ListenerRow {
        listener,
        bytes_per_sec: tally.bytes as f64 / secs,
        messages_per_sec: tally.messages as f64 / secs,
        samples_per_sec: tally.samples as f64 / secs,
        latency_p50_ms: percentile(&tally.latencies_ms, 0.5),
        latency_p99_ms: percentile(&tally.latencies_ms, 0.99),
        skipped: tally.skipped,
    }
}

async fn fleet_row(uavs: usize, secs: f64) -> Result<FleetRow, OperatorBenchError> {
    let dir = std::env::temp_dir().join(format!(
        "cloudpilot-bench-operator-{}-{uavs}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).map_err(|e| OperatorBenchError::Settings(e.to_string()))?;
    let server = RunningServer::start(&ServerSettings::loopback(
        dir.join("bench.db"),
        "bench-operator-token",
    ))
    .await?;
    let state = server.state().clone();
    let ids: Vec<String> = (0..uavs).map(|n| format!("uav-{}", n + 1)).collect();
    for (n, id) in ids.iter().enumerate() {
        state
            .register_uav(id, &format!("bench-uav-token-{n:08}"))
            .await?;
    }
    let epoch = Instant::now();
    let stop = CancellationToken::new();
    let publisher = publish(state.clone(), ids.clone(), epoch, stop.clone());
    let url = format!(
        "ws://{}/ws/operator?token={}",
        server.addr(),
        server.token()
    );
    let summary_url = format!("{url}&stream=summary");
    let selected: Vec<String> = ids.iter().take(SELECTED).cloned().collect();

    let mut listeners = Vec::new();
    let ws = connect(&summary_url, None).await?;
    listeners.push(row("summary", listen(ws, secs, epoch).await, secs));
    let ws = connect(&url, Some(&selected)).await?;
    listeners.push(row("selected_10", listen(ws, secs, epoch).await, secs));
    let ws = connect(&url, None).await?;
    listeners.push(row("firehose", listen(ws, secs, epoch).await, secs));
    // An unsubscribed listener that never reads: its socket's buffers fill within
    // seconds and its task waits on them, while the other listener is measured.
    let stalled = connect(&url, None).await?;
    let ws = connect(&url, Some(&selected)).await?;
    listeners.push(row(
        "selected_10_beside_stalled",
        listen(ws, secs, epoch).await,
        secs,
    ));
    drop(stalled);

    stop.cancel();
    let _ = publisher.await;
    let sample_bytes = OperatorMsg::sample(&ids[0], &sample(1, 100.0, 0))
        .to_json()
        .len();
    let horizon_bytes = OperatorMsg::horizon(&ids[0], &horizon(1, 100.0, 0, 1000))
        .to_json()
        .len();
    let n = uavs as f64;
    server.stop().await?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(FleetRow {
        uavs,
        offered_bytes_per_sec: n
            * (f64::from(SAMPLE_HZ) * sample_bytes as f64
                + f64::from(HORIZON_HZ) * horizon_bytes as f64),
        offered_messages_per_sec: n * f64::from(SAMPLE_HZ + HORIZON_HZ),
        listeners,
    })
}
