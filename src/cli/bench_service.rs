//! `cloudpilot bench --service`: runs [`crate::bench::service`] and prints its report
//! (a line per fleet size as it is measured, or one JSON document).

use anyhow::Context;

use crate::bench::service::{ServiceBenchSettings, run as run_bench};

/// Measures the fleet sizes `uavs`, `secs` each, and prints the report.
pub fn run(uavs: &[usize], secs: f64, gp_learning: bool, json: bool) -> anyhow::Result<()> {
    let settings = ServiceBenchSettings {
        uavs: uavs.to_vec(),
        secs,
        gp_learning,
        ..ServiceBenchSettings::default()
    };
    let report = super::runtime()?
        .block_on(run_bench(&settings, |row| {
            if !json {
                let per_uav = |v: Option<f64>| v.map_or("n/a".to_owned(), |v| format!("{v:.0}"));
                eprintln!(
                    "{:>5} UAVs: {:.2} horizons/s per session (worst {:.2}), tick→horizon p50 {:.0} µs p99 {:.0} µs max {:.0} µs, {} late, {:.0} DB rows/s, {} dropped, server {} CPU µs per UAV-s, {} KiB RSS per UAV, separation monitor p50 {:.0} µs max {:.0} µs per check{}{}",
                    row.uavs,
                    row.horizons_per_session_hz,
                    row.worst_session_hz,
                    row.p50_us,
                    row.p99_us,
                    row.max_us,
                    row.late_ticks,
                    row.db_rows_per_sec,
                    row.db_rows_dropped,
                    per_uav(row.server_cpu_us_per_uav_sec),
                    per_uav(row.server_rss_kib_per_uav),
                    row.separation_check_p50_us,
                    row.separation_check_max_us,
                    match row.refit_interval_secs {
                        Some(every) if gp_learning => format!(
                            ", {} refits ({} adopted): one per session every {every:.1} s, {} sessions on a GP",
                            row.refits, row.refits_adopted, row.sessions_on_gp
                        ),
                        _ if gp_learning => format!(", no refit finished, {} sessions on a GP", row.sessions_on_gp),
                        _ => String::new(),
                    },
                    if row.load.failed.is_empty() {
                        String::new()
                    } else {
                        format!(", {} simulated UAVs failed: {}", row.load.failed.len(), row.load.failed[0])
                    }
                );
            }
        }))
        .context("bench --service")?;
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "served at 10 Hz (every session ≥ 9.9 horizons/s, no log row dropped): {} sessions, with the simulated UAVs (another process) on the same {} cores",
            report.sessions_at_10hz,
            std::thread::available_parallelism().map_or(1, |n| n.get())
        );
        println!(
            "flight-log writer alone: {:.0} rows/s (two samples per horizon, as flown)",
            report.writer_rows_per_sec
        );
    }
    Ok(())
}
