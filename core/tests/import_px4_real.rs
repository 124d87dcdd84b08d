//! Measurement on real PX4 flights (not shipped with the project: their licence is
//! unknown). Run with the folder that holds them:
//!
//! ```text
//! CLOUDPILOT_REAL_PX4=/path/to/real-px4 cargo test --release -p cloudpilot-core \
//!     --test import_px4_real -- --ignored --nocapture
//! ```
//!
//! For each `log_*.ulg` there: the reader must agree with pyulog on every field, and the
//! extracted stretches are compared with the flight CSV someone else made from the same
//! log (`px4_flugdrohne_<log name>_0.csv`, NED, 50 Hz, linear interpolation, held
//! setpoints): RMS difference per column over the overlap, after finding the time offset.

#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

mod ulog_support;

use std::path::PathBuf;

use cloudpilot_core::flight::Flight;
use cloudpilot_core::import::px4::{Px4ImportSettings, extract_flights};
use cloudpilot_core::ulog::Ulog;
use ulog_support::{assert_same_as_pyulog, pyulog_dump, scratch};

fn folder() -> PathBuf {
    PathBuf::from(std::env::var("CLOUDPILOT_REAL_PX4").expect(
        "set CLOUDPILOT_REAL_PX4 to the folder with the real PX4 logs (see the file's docs)",
    ))
}

/// Values of a 50 Hz flight at `t` s by linear interpolation, NED order
/// `[x_n, y_e, vx_n, vy_e, ux_n, uy_e]` (the project's frame mapped back).
fn ned_at(flight: &Flight, t: f64) -> Option<[f64; 6]> {
    let dt = flight.sample_period_secs()?;
    if t < 0.0 || t > flight.duration_secs() {
        return None;
    }
    let k = ((t / dt).floor() as usize).min(flight.samples.len() - 2);
    let (a, b) = (&flight.samples[k], &flight.samples[k + 1]);
    let w = (t - a.t_secs) / dt;
    let lerp = |x: f64, y: f64| x + (y - x) * w;
    let s = |i: usize| lerp(a.state[i], b.state[i]);
    // Inputs are held per step (time-weighted means of the held setpoint).
    Some([s(1), s(0), s(3), s(2), a.input[1], a.input[0]])
}

/// Mean squared position difference of the CSV against `flight` shifted by `offset_secs`
/// (CSV time + offset = flight time), and the number of overlapping samples.
fn position_mse(csv: &Flight, flight: &Flight, offset_secs: f64) -> (f64, usize) {
    let (mut sum, mut n) = (0.0, 0);
    for s in &csv.samples {
        if let Some(v) = ned_at(flight, s.t_secs + offset_secs) {
            sum += (v[0] - s.state[0]).powi(2) + (v[1] - s.state[1]).powi(2);
            n += 1;
        }
    }
    (if n > 0 { sum / n as f64 } else { f64::INFINITY }, n)
}

#[test]
#[ignore = "needs the real PX4 logs: set CLOUDPILOT_REAL_PX4 (see the file's docs)"]
fn real_px4_logs_read_like_pyulog_and_match_the_reference_csvs() {
    let dir = folder();
    let mut logs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "ulg"))
        .collect();
    logs.sort();
    assert!(!logs.is_empty(), "no .ulg in {}", dir.display());
    let tmp = scratch("real-px4");
    for log in logs {
        let stem = log.file_stem().unwrap().to_string_lossy().to_string();
        let bytes = std::fs::read(&log).unwrap();
        let ulog = Ulog::parse(&bytes).unwrap();
        // pyulog writes its dump next to the log; keep the read-only folder untouched.
        let copy = tmp.join(format!("{stem}.ulg"));
        std::fs::write(&copy, &bytes).unwrap();
        let compared = assert_same_as_pyulog(&ulog, &pyulog_dump(&copy));
        println!(
            "{stem}: same as pyulog: {} topic instances, {} fields, {} values; {} issues",
            compared.datasets,
            compared.fields,
            compared.values,
            ulog.issue_count()
        );

        let settings = Px4ImportSettings {
            dt_secs: Some(0.02),
            ..Default::default()
        };
        let import = extract_flights(&ulog, &settings).unwrap();
        for w in &import.warnings {
            println!("  warning: {w}");
        }
        for (i, s) in import.stretches.iter().enumerate() {
            println!(
                "  stretch {i}: log {:.2}–{:.2} s ({:.1} s), {} estimates, max speed {:.2} m/s, from {}; {:?}",
                (s.span.start_us - ulog.start_timestamp_us) as f64 * 1e-6,
                (s.span.end_us - ulog.start_timestamp_us) as f64 * 1e-6,
                s.span.duration_secs(),
                s.estimate_samples,
                s.max_speed_mps,
                s.setpoint_topic,
                s.warnings
            );
        }
        println!(
            "  dropped as short: {:?}",
            import
                .short_spans
                .iter()
                .map(|s| s.duration_secs())
                .collect::<Vec<_>>()
        );

        let csv_path = dir.join(format!("px4_flugdrohne_{stem}_0.csv"));
        let Ok(text) = std::fs::read(&csv_path) else {
            println!("  (no reference CSV)");
            continue;
        };
        let csv = Flight::read_csv(text.as_slice()).unwrap();
        // The CSV's t = 0 is somewhere in the log: find the stretch and offset that fit.
        let mut best: Option<(f64, usize, f64)> = None;
        for (i, s) in import.stretches.iter().enumerate() {
            let coarse = (-(csv.duration_secs() as i64)..=(s.flight.duration_secs() as i64))
                .flat_map(|whole| (0..50).map(move |f| whole as f64 + f as f64 * 0.02));
            for offset in coarse {
                let (mse, n) = position_mse(&csv, &s.flight, offset);
                if n * 2 > csv.samples.len() && best.is_none_or(|b| mse < b.0) {
                    best = Some((mse, i, offset));
                }
            }
        }
        let (_, i, coarse) = best.expect("no stretch overlaps the CSV");
        let stretch = &import.stretches[i].flight;
        let offset = (-20..=20)
            .map(|ms| coarse + ms as f64 * 1e-3)
            .min_by(|a, b| {
                position_mse(&csv, stretch, *a)
                    .0
                    .total_cmp(&position_mse(&csv, stretch, *b).0)
            })
            .unwrap();
        let mut sq = [0.0; 6];
        let mut n = 0;
        for s in &csv.samples {
            if let Some(v) = ned_at(stretch, s.t_secs + offset) {
                let want = [
                    s.state[0], s.state[1], s.state[2], s.state[3], s.input[0], s.input[1],
                ];
                for c in 0..6 {
                    sq[c] += (v[c] - want[c]).powi(2);
                }
                n += 1;
            }
        }
        let rms = sq.map(|s| (s / n as f64).sqrt());
        println!(
            "  vs {}: stretch {i} at offset {offset:.3} s, overlap {:.1} s of {:.1} s; RMS x {:.4} m, y {:.4} m, vx {:.4}, vy {:.4}, ux {:.4}, uy {:.4} m/s",
            csv_path.file_name().unwrap().to_string_lossy(),
            n as f64 * 0.02,
            csv.duration_secs(),
            rms[0],
            rms[1],
            rms[2],
            rms[3],
            rms[4],
            rms[5]
        );
        assert!(
            n * 10 >= csv.samples.len() * 9,
            "overlap {n} of {}",
            csv.samples.len()
        );
    }
}
