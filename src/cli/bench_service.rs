//! `cloudpilot bench --service`: runs [`crate::bench::service`] and prints its report
//! (a line per fleet size as it is measured, or one JSON document).

use anyhow::Context;

use crate::bench::service::{ServiceBenchSettings, run as run_bench};

/// Measures the fleet sizes `uavs`, `secs` each, and prints the report.
pub fn run(uavs: &[usize], secs: f64, json: bool) -> anyhow::Result<()> {
    let settings = ServiceBenchSettings {
        uavs: uavs.to_vec(),
        secs,
        ..ServiceBenchSettings::default()
    };
    let report = super::runtime()?
        .block_on(run_bench(&settings, |row| {
            if !json {
                eprintln!(
                    "{:>4} UAVs: {:.2} horizons/s per session, tick→horizon p50 {:.0} µs p99 {:.0} µs, {} late, {:.0} DB rows/s, {} dropped",
                    row.uavs,
                    row.horizons_per_session_hz,
                    row.p50_us,
                    row.p99_us,
                    row.late_ticks,
                    row.db_rows_per_sec,
                    row.db_rows_dropped
                );
            }
        }))
        .context("bench --service")?;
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
