//! `cloudpilot bench --operator-stream`: runs [`crate::bench::operator_stream`] and
//! prints its report (a block per fleet size as it is measured, or one JSON document).

use anyhow::Context;

use crate::bench::operator_stream::{FleetRow, run as run_bench};

fn print_fleet(row: &FleetRow) {
    eprintln!(
        "{} UAVs: offered {:.0} msg/s, {:.1} kB/s (every sample and horizon)",
        row.uavs,
        row.offered_messages_per_sec,
        row.offered_bytes_per_sec / 1e3
    );
    for l in &row.listeners {
        let ms = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
        eprintln!(
            "  {:<27} {:>9.1} kB/s {:>8.1} msg/s {:>8.1} samples/s  latency p50 {} ms p99 {} ms  skipped {}",
            l.listener,
            l.bytes_per_sec / 1e3,
            l.messages_per_sec,
            l.samples_per_sec,
            ms(l.latency_p50_ms),
            ms(l.latency_p99_ms),
            l.skipped
        );
    }
}

/// Measures the fleet sizes `uavs`, `secs` per listener kind, and prints the report.
pub fn run(uavs: &[usize], secs: f64, json: bool) -> anyhow::Result<()> {
    let rows = super::runtime()?
        .block_on(run_bench(uavs, secs, |row| {
            if !json {
                print_fleet(row);
            }
        }))
        .context("bench --operator-stream")?;
    if json {
        println!("{}", serde_json::to_string(&rows)?);
    }
    Ok(())
}
