//! The service benchmark (`cloudpilot bench --service`): how many UAV sessions this
//! machine serves at 10 Hz.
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

use serde::Serialize;
use tokio_util::sync::CancellationToken;

use crate::service::ApiError;
use crate::service::launch::{LaunchError, RunningServer, ServerSettings};
use crate::sim::network::LinkSettings;
use crate::store::writer::WriterStopped;
use crate::store::{LogRecord, LogWriter, NewFlight, Sample, Store, StoreError, WriterSettings};
use crate::trajectory::Trajectory;
use crate::uav::sim::{SimUavSettings, run_sim_uav};

/// What to measure.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceBenchSettings {
    /// The fleet sizes, each 1 to [`MAX_FLEET`]. Default 1, 5, 10, 20, 40.
    pub uavs: Vec<usize>,
    /// How long each fleet is measured, s. Default 10.
    pub secs: f64,
    /// How long each fleet flies before the measurement (connect, clock sync, the
    /// first horizons), s. Default 5.
    pub warmup_secs: f64,
    /// Samples written to measure the log writer alone. Default 200 000.
    pub writer_rows: usize,
}

impl Default for ServiceBenchSettings {
    fn default() -> Self {
        Self {
            uavs: vec![1, 5, 10, 20, 40],
            secs: 10.0,
            warmup_secs: 5.0,
            writer_rows: 200_000,
        }
    }
}

/// Largest fleet measured.
pub const MAX_FLEET: usize = 500;

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum ServiceBenchError {
    /// A setting is out of range.
    #[error("{0}")]
    Settings(&'static str),
    /// A server could not start or stop.
    #[error(transparent)]
    Launch(#[from] LaunchError),
    /// A simulated UAV could not be registered or given its circle.
    #[error("setting up a simulated UAV: {0}")]
    Setup(#[from] ApiError),
    /// The writer benchmark's database failed.
    #[error("the writer benchmark's database: {0}")]
    Store(#[from] StoreError),
    /// The log writer stopped during its benchmark.
    #[error("the log writer stopped: {0}")]
    Writer(#[from] WriterStopped),
    /// The log writer lost rows during its benchmark.
    #[error("the log writer wrote {written} of {rows} rows ({dropped} dropped, {failed} failed)")]
    Lost {
        /// Rows given.
        rows: usize,
        /// Rows written.
        written: u64,
        /// Rows dropped (queue full).
        dropped: u64,
        /// Rows whose write failed.
        failed: u64,
    },
}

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

async fn fleet_row(
    uavs: usize,
    warmup_secs: f64,
    secs: f64,
) -> Result<FleetRow, ServiceBenchError> {
    let db = temp_db(&format!("fleet-{uavs}"));
    remove_db(&db);
    let server = RunningServer::start(&ServerSettings {
        addr: ([127, 0, 0, 1], 0).into(),
        db: db.clone(),
        token: Some("bench-operator".into()),
        web_dir: None,
        rerun: None,
        model: None,
        gp_learning: false,
        register: Vec::new(),
        edge: Default::default(),
        separation: Default::default(),
    })
    .await?;
    let state = server.state().clone();
    let addr = server.addr();
    let cancel = CancellationToken::new();
    let mut fleet = Vec::new();
    for n in 0..uavs {
        let id = format!("bench-{n}");
        let token = format!("bench-token-{n:08}");
        state.register_uav(&id, &token).await?;
        let phase = n as f64 * 0.37;
        let circle = Trajectory::Circle {
            center_x_m: 0.0,
            center_y_m: 0.0,
            radius_m: 0.5,
            period_secs: 10.0,
            phase_rad: phase,
        };
        // The fleet shares one circle on purpose (a load, not a traffic plan): its
        // separation conflicts are accepted, and the live check sees every pair.
        state.assign_trajectory_with(&id, circle, true).await?;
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
    server.stop().await?;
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
async fn writer_capacity(rows: usize) -> Result<f64, ServiceBenchError> {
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
        log.flush().await?;
        k += chunk;
    }
    let secs = started.elapsed().as_secs_f64();
    if log.written() as usize != rows {
        return Err(ServiceBenchError::Lost {
            rows,
            written: log.written(),
            dropped: log.dropped(),
            failed: log.failed(),
        });
    }
    drop(log);
    let _ = writer.await;
    store.close().await;
    remove_db(&db);
    Ok(rows as f64 / secs)
}

/// Measures each fleet size in turn (`on_row` sees each row as it is measured), then
/// the log writer alone. Must run inside a multi-threaded tokio runtime.
pub async fn run(
    settings: &ServiceBenchSettings,
    mut on_row: impl FnMut(&FleetRow),
) -> Result<ServiceBench, ServiceBenchError> {
    let secs_ok = settings.secs.is_finite() && settings.secs > 0.0;
    let warmup_ok = settings.warmup_secs.is_finite() && settings.warmup_secs >= 0.0;
    if !(secs_ok && warmup_ok) {
        return Err(ServiceBenchError::Settings(
            "the measurement time must be a positive number of seconds, the warm-up one not negative",
        ));
    }
    if !settings.uavs.iter().all(|n| (1..=MAX_FLEET).contains(n)) {
        return Err(ServiceBenchError::Settings(
            "fleet sizes must be from 1 to 500",
        ));
    }
    let mut fleet = Vec::new();
    for &n in &settings.uavs {
        let row = fleet_row(n, settings.warmup_secs, settings.secs).await?;
        on_row(&row);
        fleet.push(row);
    }
    let sessions_at_10hz = fleet
        .iter()
        .filter(|r| r.horizons_per_session_hz >= 9.5 && r.p99_us < 100_000.0)
        .map(|r| r.uavs)
        .max()
        .unwrap_or(0);
    let writer_rows_per_sec = writer_capacity(settings.writer_rows).await?;
    Ok(ServiceBench {
        fleet,
        sessions_at_10hz,
        writer_rows_per_sec,
    })
}
