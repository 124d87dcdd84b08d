//! `cloudpilot bench --service`: how many UAV sessions this machine serves at 10 Hz.
//!
//! For each fleet size the real service (MPC sessions on the nominal model, a SQLite
//! file in the temp directory) runs in this process with that many simulated UAVs
//! connected over loopback WebSockets (10 ms emulated delay each way), each flying a
//! circle. After a warm-up the service's own metrics (`GET /api/metrics`) are read
//! twice, `--secs` apart: horizons per session per second, the tick-to-horizon latency
//! (tick fired → horizon queued for the socket; solve plus scheduling) p50/p99, and the
//! flight-log rows written per second. The simulated UAVs (100 Hz truth plant each)
//! run on the same cores, so the capacity reported is a lower bound for the server
//! alone. Separately, the log writer's own capacity is measured by writing samples
//! as fast as it takes them.

use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use crate::uav::sim::{SimUavSettings, run_sim_uav};
use crate::service::{self, AppState, ServiceConfig};
use crate::sim::network::LinkSettings;
use crate::store::{LogRecord, LogWriter, NewFlight, Sample, Store, WriterSettings};
use crate::trajectory::Trajectory;

/// One fleet size's measurement.
#[derive(Debug, Clone, Serialize)]
pub struct FleetRow {
    /// Simulated UAVs (= sessions).
    pub uavs: usize,
    /// Horizons sent per session per second (10 when every tick makes one).
    pub horizons_per_session_hz: f64,
    /// Tick-to-horizon latency median, µs.
    pub p50_us: f64,
    /// Tick-to-horizon latency 99th percentile, µs.
    pub p99_us: f64,
    /// Ticks whose latency exceeded the 100 ms period.
    pub late_ticks: u64,
    /// Flight-log rows written per second.
    pub db_rows_per_sec: f64,
    /// Flight-log rows dropped (queue full).
    pub db_rows_dropped: u64,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct ServiceBench {
    /// One row per fleet size.
    pub fleet: Vec<FleetRow>,
    /// The largest fleet served at ≥ 9.5 horizons per session per second with p99
    /// latency under the period.
    pub sessions_at_10hz: usize,
    /// Samples per second the log writer sustains on its own (batched transactions).
    pub writer_rows_per_sec: f64,
}

fn temp_db(tag: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("cloudpilot-bench-{}-{tag}.db", std::process::id()))
}

fn remove_db(path: &std::path::Path) {
    for suffix in ["", "-wal", "-shm"] {
        let mut p = path.as_os_str().to_owned();
        p.push(suffix);
        let _ = std::fs::remove_file(std::path::PathBuf::from(p));
    }
}

async fn fleet_row(uavs: usize, warmup_secs: f64, secs: f64) -> anyhow::Result<FleetRow> {
    let db = temp_db(&format!("fleet-{uavs}"));
    remove_db(&db);
    let store = Store::open(&db)
        .await
        .context("opening the bench database")?;
    let (log, _writer) = LogWriter::spawn(store.clone(), WriterSettings::default());
    let config = ServiceConfig {
        web_dir: None,
        ..ServiceConfig::default()
    };
    let state = AppState::new(
        config,
        store.clone(),
        log,
        "bench-operator",
        super::serve::session_factory(None, false)?,
    );
    let listener = TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    let shutdown = CancellationToken::new();
    let server = tokio::spawn(service::serve(listener, state.clone(), shutdown.clone()));
    let cancel = CancellationToken::new();
    let mut fleet = Vec::new();
    for n in 0..uavs {
        let id = format!("bench-{n}");
        let token = format!("bench-token-{n}");
        state
            .register_uav(&id, &token)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let phase = n as f64 * 0.37;
        let circle = Trajectory::Circle {
            center_x_m: 0.0,
            center_y_m: 0.0,
            radius_m: 0.5,
            period_secs: 10.0,
            phase_rad: phase,
        };
        state
            .assign_trajectory(&id, circle)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let link = LinkSettings::constant(0.01);
        let settings = SimUavSettings {
            server_url: format!("ws://{addr}"),
            uav_id: id,
            token,
            uplink: link.clone(),
            downlink: link,
            initial_state: [0.5 * phase.cos(), 0.5 * phase.sin(), 0.0, 0.0],
            seed: n as u64 + 1,
            ..SimUavSettings::default()
        };
        fleet.push(tokio::spawn(run_sim_uav(settings, cancel.clone())));
    }
    tokio::time::sleep(Duration::from_secs_f64(warmup_secs)).await;
    let before = state.metrics();
    state.clear_latencies();
    tokio::time::sleep(Duration::from_secs_f64(secs)).await;
    let after = state.metrics();
    cancel.cancel();
    for uav in fleet {
        let _ = uav.await;
    }
    shutdown.cancel();
    server.await.context("server task")??;
    store.close().await;
    remove_db(&db);
    Ok(FleetRow {
        uavs,
        horizons_per_session_hz: (after.horizons - before.horizons) as f64 / (uavs as f64 * secs),
        p50_us: after.tick_to_horizon.p50_us,
        p99_us: after.tick_to_horizon.p99_us,
        late_ticks: after.late_ticks - before.late_ticks,
        db_rows_per_sec: (after.log_written - before.log_written) as f64 / secs,
        db_rows_dropped: after.log_dropped - before.log_dropped,
    })
}

/// Writes `rows` samples through a fresh writer, in queue-sized chunks, and returns
/// rows per second.
async fn writer_capacity(rows: usize) -> anyhow::Result<f64> {
    let db = temp_db("writer");
    remove_db(&db);
    let store = Store::open(&db).await?;
    let flight_id = store
        .create_flight(&NewFlight {
            uav_id: "bench".into(),
            started_at_unix_ms: 0,
            model: "nominal".into(),
            settings: serde_json::json!({}),
        })
        .await?;
    let settings = WriterSettings::default();
    let (log, writer) = LogWriter::spawn(store.clone(), settings);
    let started = Instant::now();
    let mut k = 0;
    while k < rows {
        let chunk = (rows - k).min(settings.queue_capacity);
        for i in k..k + chunk {
            let t = i as f64 * 0.01;
            log.log(LogRecord::Sample(Sample {
                flight_id,
                t_secs: t,
                x: t.cos(),
                y: t.sin(),
                vx: -t.sin(),
                vy: t.cos(),
                ux: 0.1,
                uy: -0.1,
                tau_u_secs: Some(0.5),
                tau_d_secs: Some(0.5),
                desired_x: t.cos(),
                desired_y: t.sin(),
            }));
        }
        log.flush()
            .await
            .map_err(|_| anyhow::anyhow!("the writer stopped"))?;
        k += chunk;
    }
    let secs = started.elapsed().as_secs_f64();
    anyhow::ensure!(
        log.written() as usize == rows,
        "wrote {} of {rows} rows ({} dropped, {} failed)",
        log.written(),
        log.dropped(),
        log.failed()
    );
    drop(log);
    let _ = writer.await;
    store.close().await;
    remove_db(&db);
    Ok(rows as f64 / secs)
}

/// Runs the service benchmark for each fleet size and prints the report.
pub fn run(uavs: &[usize], secs: f64, json: bool) -> anyhow::Result<()> {
    anyhow::ensure!(
        secs.is_finite() && secs > 0.0,
        "--secs must be a positive number"
    );
    anyhow::ensure!(
        uavs.iter().all(|&n| (1..=500).contains(&n)),
        "--uavs takes fleet sizes from 1 to 500"
    );
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting tokio")?;
    let report = runtime.block_on(async {
        let mut fleet = Vec::new();
        for &n in uavs {
            let row = fleet_row(n, 5.0, secs).await?;
            if !json {
                eprintln!(
                    "{n:>4} UAVs: {:.2} horizons/s per session, tick→horizon p50 {:.0} µs p99 {:.0} µs, {} late, {:.0} DB rows/s, {} dropped",
                    row.horizons_per_session_hz,
                    row.p50_us,
                    row.p99_us,
                    row.late_ticks,
                    row.db_rows_per_sec,
                    row.db_rows_dropped
                );
            }
            fleet.push(row);
        }
        let sessions_at_10hz = fleet
            .iter()
            .filter(|r| r.horizons_per_session_hz >= 9.5 && r.p99_us < 100_000.0)
            .map(|r| r.uavs)
            .max()
            .unwrap_or(0);
        let writer_rows_per_sec = writer_capacity(200_000).await?;
        anyhow::Ok(ServiceBench {
            fleet,
            sessions_at_10hz,
            writer_rows_per_sec,
        })
    })?;
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "served at 10 Hz (≥ 9.5 horizons/s per session, p99 < 100 ms): {} sessions, with the simulated UAVs on the same {} cores",
            report.sessions_at_10hz,
            std::thread::available_parallelism().map_or(1, |n| n.get())
        );
        println!(
            "flight-log writer alone: {:.0} rows/s",
            report.writer_rows_per_sec
        );
    }
    Ok(())
}
