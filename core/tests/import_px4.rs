//! Flight extraction from PX4 logs that pyulog's writer makes from a closed-form flight
//! with a known schedule: landed at both ends, NaN-setpoint periods, a gap in the
//! position estimates, invalid estimates, a too-short stretch and a dropout. The
//! extraction must find exactly the stretches the schedule implies and give the values
//! the closed form and the hold rule imply, in the project's frame (x east, y north).

#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

mod ulog_support;

use cloudpilot_core::import::px4::{
    ImportError, LogSpan, Px4ImportSettings, SETPOINT_TOPIC, TRAJECTORY_TOPIC, extract_flights,
};
use cloudpilot_core::ulog::Ulog;
use serde_json::{Value, json};
use ulog_support::{assert_same_as_pyulog, pyulog_dump, pyulog_write, scratch};

/// Log time of the flight's t = 0, µs.
const T0_US: u64 = 5_000_000;
const EST_PERIOD_US: u64 = 20_000;
/// Setpoints are published 7 ms after each estimate, as separate topics are in PX4.
const SP_PHASE_US: u64 = 7_000;

/// NED position and velocity of the closed-form flight at `t` s.
fn ned(t: f64) -> [f64; 4] {
    [
        2.0 * (0.5 * t).sin() + 0.1 * t,
        1.5 * (0.3 * t).cos() - 0.05 * t,
        (0.5 * t).cos() + 0.1,
        -0.45 * (0.3 * t).sin() - 0.05,
    ]
}

/// NED velocity setpoint at `t` s (reaches ~1.3 m/s: beyond the MPC's 0.6 m/s).
fn ned_setpoint(t: f64) -> [f64; 2] {
    let v = ned(t);
    [v[2] + 0.2 * (2.0 * t).sin(), v[3] - 0.1 * (1.5 * t).cos()]
}

fn secs(rel_us: u64) -> f64 {
    rel_us as f64 * 1e-6
}

fn f32_bits(x: f64) -> u32 {
    (x as f32).to_bits()
}

/// The logged (f32) values, keyed by log time.
struct Logged {
    /// (log µs, [x, y, vx, vy] NED as logged, xy_valid)
    est: Vec<(u64, [f64; 4], bool)>,
    /// (log µs, [vx, vy] NED as logged)
    sp: Vec<(u64, [f64; 2])>,
}

fn round32(x: f64) -> f64 {
    f64::from(x as f32)
}

const LPOS_FORMAT: &str = "vehicle_local_position:uint64_t timestamp;uint64_t timestamp_sample;float x;float y;float z;float vx;float vy;float vz;bool xy_valid;bool z_valid;bool v_xy_valid;bool v_z_valid;uint8_t[4] _padding0;";
const SP_FORMAT: &str = "vehicle_local_position_setpoint:uint64_t timestamp;float x;float y;float z;float vx;float vy;float vz;float[3] acceleration;float[3] thrust;float yaw;float yawspeed;";
const TRAJ_FORMAT: &str = "trajectory_setpoint:uint64_t timestamp;float[3] position;float[3] velocity;float[3] acceleration;float[3] jerk;float yaw;float yawspeed;";
const LAND_FORMAT: &str = "vehicle_land_detected:uint64_t timestamp;bool freefall;bool ground_contact;bool maybe_landed;bool landed;uint8_t[4] _padding0;";

/// Builds the log spec and the values it logs. `duration_us`: flight length;
/// `est_kept`, `xy_valid`, `sp_nan`, `landed`: the schedule, on times relative to T0.
fn flight_log(
    duration_us: u64,
    est_kept: impl Fn(u64) -> bool,
    xy_valid: impl Fn(u64) -> bool,
    sp_nan: impl Fn(u64) -> bool,
    landed: Option<&dyn Fn(u64) -> bool>,
    trajectory: bool,
    dropouts: &[(u64, u64)],
) -> (Value, Logged) {
    let mut logged = Logged {
        est: Vec::new(),
        sp: Vec::new(),
    };
    let mut est_rows = Vec::new();
    for k in 0..=duration_us / EST_PERIOD_US {
        let rel = k * EST_PERIOD_US;
        if !est_kept(rel) {
            continue;
        }
        let v = ned(secs(rel));
        let valid = xy_valid(rel);
        logged.est.push((T0_US + rel, v.map(round32), valid));
        est_rows.push(json!([
            T0_US + rel,
            T0_US + rel - 3_000,
            f32_bits(v[0]),
            f32_bits(v[1]),
            f32_bits(-3.0),
            f32_bits(v[2]),
            f32_bits(v[3]),
            f32_bits(0.01),
            u8::from(valid),
            1,
            1,
            1
        ]));
    }
    let mut sp_rows = Vec::new();
    for k in 0..duration_us / EST_PERIOD_US {
        let rel = k * EST_PERIOD_US + SP_PHASE_US;
        let sp = if sp_nan(rel) {
            [f64::NAN; 2]
        } else {
            ned_setpoint(secs(rel))
        };
        logged.sp.push((T0_US + rel, sp.map(round32)));
        let nan = f32::NAN.to_bits();
        // The same fields in both formats: 3 position, 3 velocity, 3 acceleration, then
        // thrust[3] (setpoint) or jerk[3] (trajectory), yaw, yawspeed.
        let mut row = vec![json!(T0_US + rel), json!(nan), json!(nan), json!(nan)];
        row.extend([sp[0], sp[1], 0.0].map(|v| json!(f32_bits(v))));
        row.extend((0..3).map(|_| json!(0)));
        let tail = if trajectory { nan } else { 0 };
        row.extend((0..3).map(|_| json!(tail)));
        row.extend((0..2).map(|_| json!(nan)));
        sp_rows.push(Value::Array(row));
    }
    let mut topics = vec![json!({
        "name": "vehicle_local_position", "multi_id": 0, "msg_id": 0,
        "fields": ["timestamp", "timestamp_sample", "x", "y", "z", "vx", "vy", "vz", "xy_valid", "z_valid", "v_xy_valid", "v_z_valid"],
        "rows": est_rows,
    })];
    topics.push(if trajectory {
        json!({"name": "trajectory_setpoint", "multi_id": 0, "msg_id": 1,
               "fields": ["timestamp", "position[0]", "position[1]", "position[2]", "velocity[0]", "velocity[1]", "velocity[2]",
                          "acceleration[0]", "acceleration[1]", "acceleration[2]", "jerk[0]", "jerk[1]", "jerk[2]", "yaw", "yawspeed"],
               "rows": sp_rows})
    } else {
        json!({"name": "vehicle_local_position_setpoint", "multi_id": 0, "msg_id": 1,
               "fields": ["timestamp", "x", "y", "z", "vx", "vy", "vz", "acceleration[0]", "acceleration[1]", "acceleration[2]",
                          "thrust[0]", "thrust[1]", "thrust[2]", "yaw", "yawspeed"],
               "rows": sp_rows})
    });
    if let Some(landed) = landed {
        let rows: Vec<Value> = (0..=duration_us / 1_000_000)
            .map(|m| {
                let rel = m * 1_000_000;
                let l = u8::from(landed(rel));
                json!([T0_US + rel, 0, l, l, l])
            })
            .collect();
        topics.push(json!({"name": "vehicle_land_detected", "multi_id": 0, "msg_id": 2,
                           "fields": ["timestamp", "freefall", "ground_contact", "maybe_landed", "landed"], "rows": rows}));
    }
    let spec = json!({
        "start_timestamp": 1_000_000,
        "formats": [LPOS_FORMAT, SP_FORMAT, TRAJ_FORMAT, LAND_FORMAT],
        "info": [["char[3]", "sys_name", "PX4"]],
        "topics": topics,
        "dropouts": dropouts.iter().map(|&(rel, ms)| json!([T0_US + rel, ms])).collect::<Vec<_>>(),
    });
    (spec, logged)
}

/// What the project-frame flight must hold on a grid from `span.start_us` with a 20 ms
/// step: the estimates interpolated linearly, the setpoint held and averaged over each
/// step, the last setpoint before the end continuing after it; NED mapped to (east, north).
fn check_stretch(
    stretch: &cloudpilot_core::import::px4::FlightStretch,
    logged: &Logged,
    span: LogSpan,
) {
    assert_eq!(stretch.span, span);
    assert!(
        (stretch.dt_secs - 0.02).abs() < 1e-12,
        "{}",
        stretch.dt_secs
    );
    let samples = &stretch.flight.samples;
    let duration = span.duration_secs();
    let n = samples.len();
    assert!(
        (n - 1) as f64 * 0.02 <= duration + 1e-9 && n as f64 * 0.02 > duration - 1e-9,
        "{n} samples for {duration} s"
    );
    // The setpoint as a held function of log µs, the last value before the end continuing.
    let held = |t_us: u64| -> [f64; 2] {
        let t = t_us.min(span.end_us - 1);
        logged.sp.iter().rev().find(|s| s.0 <= t).unwrap().1
    };
    for (k, s) in samples.iter().enumerate() {
        assert!((s.t_secs - k as f64 * 0.02).abs() < 1e-9);
        let g = span.start_us + k as u64 * EST_PERIOD_US;
        let j = logged.est.iter().rposition(|e| e.0 <= g).unwrap();
        let (ta, a, _) = logged.est[j];
        let x = match logged.est.get(j + 1) {
            Some(&(tb, b, _)) if g > ta => {
                let w = (g - ta) as f64 / (tb - ta) as f64;
                [0, 1, 2, 3].map(|c| a[c] + (b[c] - a[c]) * w)
            }
            _ => a,
        };
        // Integrate the held setpoint over [g, g + 20 ms) through its change points.
        let mut acc = [0.0; 2];
        let mut from = g;
        let end = g + EST_PERIOD_US;
        while from < end {
            let next_change = logged
                .sp
                .iter()
                .map(|s| s.0)
                .find(|&t| t > from && t < span.end_us)
                .unwrap_or(u64::MAX)
                .min(end);
            let v = held(from);
            for c in 0..2 {
                acc[c] += v[c] * (next_change - from) as f64;
            }
            from = next_change;
        }
        let u = acc.map(|a| a / EST_PERIOD_US as f64);
        let want_state = [x[1], x[0], x[3], x[2]];
        let want_input = [u[1], u[0]];
        for c in 0..4 {
            assert!(
                (s.state[c] - want_state[c]).abs() < 1e-9,
                "sample {k} state[{c}]: {} vs {}",
                s.state[c],
                want_state[c]
            );
        }
        for c in 0..2 {
            assert!(
                (s.input[c] - want_input[c]).abs() < 1e-9,
                "sample {k} input[{c}]: {} vs {}",
                s.input[c],
                want_input[c]
            );
        }
    }
}

fn span(start_s: f64, end_s: f64) -> LogSpan {
    LogSpan {
        start_us: T0_US + (start_s * 1e6).round() as u64,
        end_us: T0_US + (end_s * 1e6).round() as u64,
    }
}

fn within(rel: u64, from_s: f64, to_s: f64) -> bool {
    (from_s * 1e6).round() as u64 <= rel && rel < (to_s * 1e6).round() as u64
}

#[test]
fn stretches_follow_the_schedule_and_values_the_closed_form() {
    let landed = |rel: u64| !within(rel, 8.0, 92.0);
    let (spec, logged) = flight_log(
        100_000_000,
        |rel| !(rel > 50_000_000 && rel < 51_000_000),
        |rel| !within(rel, 70.0, 70.5),
        |rel| within(rel, 30.0, 33.0) || within(rel, 76.0, 80.0),
        Some(&landed),
        false,
        &[(60_000_001, 5)],
    );
    let dir = scratch("import-schedule");
    let ulog = written(&dir, "flight", &spec);
    assert_same_as_pyulog(&ulog, &pyulog_dump(&dir.join("flight.ulg")));

    let import = extract_flights(&ulog, &Px4ImportSettings::default()).unwrap();
    let spans: Vec<LogSpan> = import.stretches.iter().map(|s| s.span).collect();
    let want = [
        span(8.0, 30.007),
        span(33.007, 50.0),
        span(51.0, 69.98),
        span(80.007, 92.0),
    ];
    assert_eq!(spans, want);
    assert_eq!(import.short_spans, [span(70.5, 76.007)]);
    assert!(import.warnings.is_empty(), "{:?}", import.warnings);
    for (stretch, span) in import.stretches.iter().zip(want) {
        assert_eq!(stretch.setpoint_topic, SETPOINT_TOPIC);
        check_stretch(stretch, &logged, span);
    }
    // The dropout inside the third stretch (dated at the last record before it, 60.0 s).
    assert_eq!(
        import.stretches[2].warnings,
        ["logging dropout of 5 ms at 9.00 s"]
    );
    // Real speeds are kept, not clipped to the MPC's limit.
    let fastest = import
        .stretches
        .iter()
        .map(|s| s.max_speed_mps)
        .fold(0.0, f64::max);
    assert!(fastest > 1.0, "{fastest}");
    // A longer minimum keeps only the stretches that are long enough.
    let long = Px4ImportSettings {
        min_duration_secs: 18.0,
        ..Default::default()
    };
    let import = extract_flights(&ulog, &long).unwrap();
    assert_eq!(
        import.stretches.iter().map(|s| s.span).collect::<Vec<_>>(),
        [want[0], want[2]]
    );
    // A given grid step replaces the median spacing.
    let coarse = Px4ImportSettings {
        dt_secs: Some(0.1),
        ..Default::default()
    };
    let import = extract_flights(&ulog, &coarse).unwrap();
    assert_eq!(import.stretches[0].dt_secs, 0.1);
    assert_eq!(import.stretches[0].flight.samples.len(), 221);
}

#[test]
fn trajectory_setpoint_is_the_fallback_and_a_missing_land_detector_is_a_warning() {
    let (spec, logged) = flight_log(30_000_000, |_| true, |_| true, |_| false, None, true, &[]);
    let dir = scratch("import-trajectory");
    let ulog = written(&dir, "flight", &spec);
    let import = extract_flights(&ulog, &Px4ImportSettings::default()).unwrap();
    assert_eq!(import.stretches.len(), 1);
    let stretch = &import.stretches[0];
    assert_eq!(stretch.setpoint_topic, TRAJECTORY_TOPIC);
    check_stretch(stretch, &logged, span(0.007, 30.0));
    assert_eq!(import.warnings.len(), 1);
    assert!(
        import.warnings[0].contains("no `vehicle_land_detected`"),
        "{:?}",
        import.warnings
    );
}

/// The log pyulog's writer makes from `spec`, parsed.
fn written(dir: &std::path::Path, name: &str, spec: &Value) -> Ulog {
    let path = dir.join(format!("{name}.ulg"));
    pyulog_write(spec, &path);
    Ulog::parse(&std::fs::read(&path).unwrap()).unwrap()
}

#[test]
fn logs_without_what_is_needed_get_a_clear_error() {
    let dir = scratch("import-errors");
    let landed = |_: u64| false;
    // Always NaN: never velocity-controlled.
    let (spec, _) = flight_log(
        20_000_000,
        |_| true,
        |_| true,
        |_| true,
        Some(&landed),
        false,
        &[],
    );
    let ulog = written(&dir, "nan", &spec);
    let e = extract_flights(&ulog, &Px4ImportSettings::default()).unwrap_err();
    assert_eq!(
        e,
        ImportError::NoStretch {
            min_secs: 10.0,
            longest_secs: 0.0
        }
    );
    // A NaN period leaving only 6 s stretches.
    let (spec, _) = flight_log(
        20_000_000,
        |_| true,
        |_| true,
        |rel| within(rel, 6.0, 14.0),
        Some(&landed),
        false,
        &[],
    );
    let ulog = written(&dir, "short", &spec);
    let e = extract_flights(&ulog, &Px4ImportSettings::default()).unwrap_err();
    assert!(
        matches!(e, ImportError::NoStretch { longest_secs, .. } if (longest_secs - 6.0).abs() < 0.01),
        "{e}"
    );
    assert!(
        e.to_string().starts_with(
            "no airborne, velocity-controlled stretch of at least 10 s (the longest is 6.0 s)"
        ),
        "{e}"
    );
    // No setpoint topic at all.
    let mut spec_no_sp = spec.clone();
    spec_no_sp["topics"].as_array_mut().unwrap().remove(1);
    let ulog = written(&dir, "nosp", &spec_no_sp);
    assert_eq!(
        extract_flights(&ulog, &Px4ImportSettings::default()),
        Err(ImportError::NoSetpoint)
    );
    // No position estimate.
    let mut spec_no_pos = spec.clone();
    spec_no_pos["topics"].as_array_mut().unwrap().remove(0);
    let ulog = written(&dir, "nopos", &spec_no_pos);
    let e = extract_flights(&ulog, &Px4ImportSettings::default()).unwrap_err();
    assert_eq!(
        e.to_string(),
        "the log has no `vehicle_local_position` records"
    );
    // Settings out of range.
    let bad = Px4ImportSettings {
        max_gap_secs: 0.0,
        ..Default::default()
    };
    assert!(matches!(
        extract_flights(&ulog, &bad),
        Err(ImportError::BadSettings(_))
    ));
}
