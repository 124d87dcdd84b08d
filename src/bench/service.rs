//! The service benchmark (`cloudpilot bench --service`): how many UAV sessions this
//! machine serves at 10 Hz.
//!
//! For each fleet size the real service (MPC sessions on the nominal model, a SQLite
//! file in the temp directory) runs in this process; the simulated UAVs fly in a child
//! process (`cloudpilot swarm`, [`crate::uav::swarm`]) over loopback WebSockets (10 ms
//! emulated delay each way), each a circle. So this process's CPU time is the
//! server's alone. After a warm-up the service is read twice, `--secs` apart: horizons
//! per session per second (the mean and the worst session), the tick-to-horizon
//! latency (tick fired → horizon queued for the socket; solve plus scheduling)
//! p50/p99/max, late ticks, the flight-log rows written and dropped, and the server's
//! CPU time per UAV-second and resident memory per UAV, and the live separation
//! monitor's median and largest cost per check (its window of recent checks, the
//! warm-up's included; what `/api/metrics` shows). The load generator shares the
//! machine's cores, so the capacity reported is a lower bound for the server alone.
//! Separately, the log writer's own capacity is measured by writing the live mix (two
//! samples per horizon) as fast as it takes them.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::demo::DemoGrid;
use crate::ncs::learning::OnlineSettings;
use crate::service::ApiError;
use crate::service::launch::{LaunchError, RunningServer, ServerSettings};
use crate::service::limits::EdgeLimits;
use crate::store::writer::WriterStopped;
use crate::store::{
    Horizon, LogRecord, LogWriter, NewFlight, Sample, Store, StoreError, WriterSettings,
};
use crate::trajectory::TrajectoryLimits;
use crate::uav::swarm::{SwarmReport, SwarmUav, fleet_circle, token_file};

/// What to measure.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceBenchSettings {
    /// The fleet sizes, each at least 1. Default 1, 5, 10, 20, 40.
    pub uavs: Vec<usize>,
    /// How long each fleet is measured, s. Default 10.
    pub secs: f64,
    /// How long each fleet flies before the measurement (connect, clock sync, the
    /// first horizons), s. Default 5; a fleet of more than 500 gets 1 s more per 250.
    pub warmup_secs: f64,
    /// Samples written to measure the log writer alone. Default 200 000.
    pub writer_rows: usize,
    /// The `cloudpilot` executable that runs the load (`swarm`). Default: this
    /// process's own executable.
    pub swarm_exe: Option<PathBuf>,
    /// Live GP learning on in every session (the refits on the service's bounded
    /// pool). The warm-up then lasts at least until a session's window holds enough
    /// data for its first refit.
    pub gp_learning: bool,
}

impl Default for ServiceBenchSettings {
    fn default() -> Self {
        Self {
            uavs: vec![1, 5, 10, 20, 40],
            secs: 10.0,
            warmup_secs: 5.0,
            writer_rows: 200_000,
            swarm_exe: None,
            gp_learning: false,
        }
    }
}

/// A session counts as served at 10 Hz from this many horizons per second.
pub const SERVED_HZ: f64 = 9.9;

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
    /// The load generator could not be started or did not report.
    #[error("the load generator (`swarm`): {0}")]
    Load(String),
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
    /// Horizons sent per session per second, mean over the sessions (10 when every
    /// tick makes one).
    pub horizons_per_session_hz: f64,
    /// The worst session's horizons per second.
    pub worst_session_hz: f64,
    /// Tick-to-horizon latency median, µs.
    pub p50_us: f64,
    /// Tick-to-horizon latency 99th percentile, µs.
    pub p99_us: f64,
    /// Tick-to-horizon latency maximum, µs.
    pub max_us: f64,
    /// Ticks whose latency exceeded the 100 ms period.
    pub late_ticks: u64,
    /// Flight-log rows written per second.
    pub db_rows_per_sec: f64,
    /// Flight-log rows written during the measurement.
    pub db_rows_written: u64,
    /// Flight-log rows dropped (queue full) during the measurement.
    pub db_rows_dropped: u64,
    /// The server's CPU time (user + system) per UAV-second, µs; `null` where the
    /// process's CPU time cannot be read.
    pub server_cpu_us_per_uav_sec: Option<f64>,
    /// The server's resident memory above the idle server's, per UAV, KiB; `null`
    /// where it cannot be read.
    pub server_rss_kib_per_uav: Option<f64>,
    /// Live GP refits that finished during the measurement (adopted or rejected).
    pub refits: u64,
    /// Of those, the ones the adoption gate swapped in.
    pub refits_adopted: u64,
    /// The refit interval each session achieved, s: the UAV-seconds measured per
    /// finished refit (`null` without learning, or with no refit finished). The pool
    /// runs one fit at a time, so with many sessions learning the interval stretches
    /// past the schedule's and no tick waits.
    pub refit_interval_secs: Option<f64>,
    /// Sessions flying a learned GP at the end of the measurement.
    pub sessions_on_gp: usize,
    /// The live separation monitor's median cost per check (check + alarms +
    /// resolution), µs, over its recent checks (`GET /api/metrics` → `separation`).
    pub separation_check_p50_us: f64,
    /// Its largest recent cost, µs.
    pub separation_check_max_us: f64,
    /// What the load generator reported (connections, horizons received, failures).
    pub load: SwarmReport,
}

impl FleetRow {
    /// Whether every session got at least [`SERVED_HZ`] horizons per second and no
    /// flight-log row was dropped.
    pub fn served_at_10hz(&self) -> bool {
        self.worst_session_hz >= SERVED_HZ && self.db_rows_dropped == 0
    }
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct ServiceBench {
    /// One row per fleet size.
    pub fleet: Vec<FleetRow>,
    /// The largest fleet in which every session got ≥ 9.9 horizons per second with no
    /// flight-log row dropped.
    pub sessions_at_10hz: usize,
    /// Rows per second the log writer sustains on its own (batched transactions), in
    /// the live mix of two samples per horizon.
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

/// This process's CPU time (user + system), µs, from `/proc/self/stat` (in clock
/// ticks of 10 ms, the fixed `USER_HZ` of Linux's ABI); `None` elsewhere.
fn process_cpu_us() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command (which may hold spaces) start at the state, field 3.
    let after = stat.rsplit_once(')')?.1;
    let mut fields = after.split_whitespace();
    let utime: f64 = fields.nth(11)?.parse().ok()?;
    let stime: f64 = fields.next()?.parse().ok()?;
    Some((utime + stime) * 10_000.0)
}

/// This process's resident memory, KiB, from `/proc/self/status`; `None` elsewhere.
fn process_rss_kib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Horizons sent so far by each of the sessions `ids`.
fn horizons_by_session(state: &crate::service::AppState, ids: &[String]) -> Vec<u64> {
    ids.iter()
        .map(|id| state.uav_status(id).map_or(0, |s| s.session.horizons_sent))
        .collect()
}

/// Sessions of `ids` whose model is a learned GP.
fn sessions_on_gp(state: &crate::service::AppState, ids: &[String]) -> usize {
    ids.iter()
        .filter(|id| {
            state
                .uav_status(id)
                .is_some_and(|s| s.session.model.ends_with("+gp"))
        })
        .count()
}

async fn fleet_row(
    uavs: usize,
    warmup_secs: f64,
    secs: f64,
    swarm_exe: &std::path::Path,
    gp_learning: bool,
) -> Result<FleetRow, ServiceBenchError> {
    let db = temp_db(&format!("fleet-{uavs}"));
    remove_db(&db);
    // The whole fleet connects from loopback: the edge's caps are set above it.
    let edge = EdgeLimits {
        max_connections: 2 * uavs + 64,
        max_connections_per_ip: 2 * uavs + 64,
        ..EdgeLimits::default()
    };
    let server = RunningServer::start(&ServerSettings {
        gp_learning,
        edge,
        trajectory_limits: TrajectoryLimits {
            geofence_half_width_m: DemoGrid::for_fleet(uavs).geofence_half_width_m(),
            ..TrajectoryLimits::default()
        },
        ..ServerSettings::loopback(db.clone(), "bench-operator-token")
    })
    .await?;
    let state = server.state().clone();
    let addr = server.addr();
    let mut fleet = Vec::with_capacity(uavs);
    for n in 0..uavs {
        let uav = SwarmUav {
            id: format!("bench-{n}"),
            token: format!("bench-token-{n:08}"),
        };
        // Each UAV on its own cell: a fleet that keeps its separation, as a real one.
        state.register_uav(&uav.id, &uav.token).await?;
        state
            .assign_trajectory(&uav.id, fleet_circle(n, uavs).0)
            .await?;
        fleet.push(uav);
    }
    let ids: Vec<String> = fleet.iter().map(|u| u.id.clone()).collect();
    let tokens = std::env::temp_dir().join(format!(
        "cloudpilot-bench-{}-fleet-{uavs}.tokens",
        std::process::id()
    ));
    std::fs::write(&tokens, token_file(&fleet))
        .map_err(|e| ServiceBenchError::Load(format!("writing {}: {e}", tokens.display())))?;
    let idle_rss_kib = process_rss_kib();
    let flying_secs = warmup_secs + secs + 1.0;
    let child = tokio::process::Command::new(swarm_exe)
        .arg("swarm")
        .arg("--server")
        .arg(format!("ws://{addr}"))
        .arg("--token-file")
        .arg(&tokens)
        .arg("--duration")
        .arg(flying_secs.to_string())
        .env("RUST_LOG", "warn")
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .map_err(|e| ServiceBenchError::Load(format!("starting {}: {e}", swarm_exe.display())))?;
    tokio::time::sleep(Duration::from_secs_f64(warmup_secs)).await;
    let before = state.metrics();
    let totals_before = state.metric_totals();
    let horizons_before = horizons_by_session(&state, &ids);
    let cpu_before = process_cpu_us();
    state.clear_latencies();
    let started = Instant::now();
    tokio::time::sleep(Duration::from_secs_f64(secs)).await;
    let after = state.metrics();
    let totals_after = state.metric_totals();
    let horizons_after = horizons_by_session(&state, &ids);
    let on_gp = sessions_on_gp(&state, &ids);
    let cpu_after = process_cpu_us();
    let measured_secs = started.elapsed().as_secs_f64();
    let loaded_rss_kib = process_rss_kib();
    let output = child
        .wait_with_output()
        .await
        .map_err(|e| ServiceBenchError::Load(e.to_string()))?;
    let _ = std::fs::remove_file(&tokens);
    server.stop().await?;
    remove_db(&db);
    let load: SwarmReport = serde_json::from_slice(&output.stdout).map_err(|e| {
        ServiceBenchError::Load(format!(
            "it exited with {} and no report ({e})",
            output.status
        ))
    })?;
    let rates: Vec<f64> = horizons_after
        .iter()
        .zip(&horizons_before)
        .map(|(a, b)| a.saturating_sub(*b) as f64 / measured_secs)
        .collect();
    let mean_hz = rates.iter().sum::<f64>() / uavs as f64;
    let worst_hz = rates.iter().copied().fold(f64::INFINITY, f64::min);
    let uav_secs = uavs as f64 * measured_secs;
    let written = after.log_written - before.log_written;
    let refits_adopted = totals_after.refits_adopted - totals_before.refits_adopted;
    let refits = refits_adopted + (totals_after.refits_rejected - totals_before.refits_rejected);
    Ok(FleetRow {
        uavs,
        horizons_per_session_hz: mean_hz,
        worst_session_hz: worst_hz,
        p50_us: after.tick_to_horizon.p50_us,
        p99_us: after.tick_to_horizon.p99_us,
        max_us: after.tick_to_horizon.max_us,
        late_ticks: after.late_ticks - before.late_ticks,
        db_rows_per_sec: written as f64 / measured_secs,
        db_rows_written: written,
        db_rows_dropped: after.log_dropped - before.log_dropped,
        server_cpu_us_per_uav_sec: cpu_before.zip(cpu_after).map(|(b, a)| (a - b) / uav_secs),
        server_rss_kib_per_uav: idle_rss_kib
            .zip(loaded_rss_kib)
            .map(|(idle, loaded)| (loaded - idle).max(0.0) / uavs as f64),
        refits,
        refits_adopted,
        refit_interval_secs: (gp_learning && refits > 0).then(|| uav_secs / refits as f64),
        sessions_on_gp: on_gp,
        separation_check_p50_us: after.separation.check_p50_us,
        separation_check_max_us: after.separation.check_max_us,
        load,
    })
}

/// Writes `rows` records through a fresh writer, in queue-sized chunks, and returns
/// rows per second. The records are the live mix: a session logs two samples (20 Hz)
/// per horizon (10 Hz, H = 20 inputs and predicted states), and a horizon row is
/// several times a sample's size, so samples alone would flatter the writer.
async fn writer_capacity(rows: usize) -> Result<f64, ServiceBenchError> {
    const H: usize = 20;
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
            let record = if i % 3 == 2 {
                LogRecord::Horizon(Horizon {
                    flight_id,
                    t_secs: t,
                    seq: i as i64,
                    inputs: (0..H)
                        .map(|j| {
                            let a = t + j as f64 * 0.1;
                            [0.6 * a.cos(), 0.6 * a.sin()]
                        })
                        .collect(),
                    predicted: (0..H)
                        .map(|j| {
                            let a = t + j as f64 * 0.1;
                            [a.cos(), a.sin(), -a.sin(), a.cos()]
                        })
                        .collect(),
                })
            } else {
                LogRecord::Sample(Sample {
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
                })
            };
            log.log(record);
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
    if settings.uavs.contains(&0) {
        return Err(ServiceBenchError::Settings(
            "a fleet needs at least one UAV",
        ));
    }
    let swarm_exe = match &settings.swarm_exe {
        Some(exe) => exe.clone(),
        None => std::env::current_exe()
            .map_err(|e| ServiceBenchError::Load(format!("finding this executable: {e}")))?,
    };
    let mut fleet = Vec::new();
    for &n in &settings.uavs {
        // Connecting a large fleet takes longer than the warm-up of a small one.
        let mut warmup_secs = settings.warmup_secs + n.saturating_sub(500) as f64 / 250.0;
        if settings.gp_learning {
            // The first refit waits for `min_secs` of telemetry in the window.
            warmup_secs = warmup_secs.max(OnlineSettings::default().min_secs + 5.0);
        }
        let row = fleet_row(
            n,
            warmup_secs,
            settings.secs,
            &swarm_exe,
            settings.gp_learning,
        )
        .await?;
        on_row(&row);
        fleet.push(row);
    }
    let sessions_at_10hz = fleet
        .iter()
        .filter(|r| r.served_at_10hz())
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
