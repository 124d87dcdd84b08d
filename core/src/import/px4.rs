//! Flight stretches from a PX4 log: [`extract_flights`] turns the position estimate and
//! the velocity setpoint of a parsed [`Ulog`] into uniformly sampled [`Flight`]s.
//!
//! # Topics
//!
//! - State: `vehicle_local_position` (instance 0): `timestamp` (µs), `x`, `y` (m), `vx`,
//!   `vy` (m/s), `xy_valid`, `v_xy_valid`.
//! - Input: the velocity setpoint, from `vehicle_local_position_setpoint.vx/vy` (what PX4's
//!   velocity controller tracks, position-P correction included) if the log has it, else
//!   `trajectory_setpoint.velocity[0..2]` (or its older `vx/vy`). A NaN component means the
//!   vehicle was not velocity-controlled (e.g. a position hold with no velocity feed-forward,
//!   manual modes).
//! - Airborne: `vehicle_land_detected.landed`, if the log has it (a warning if not).
//!
//! # Frame
//!
//! PX4's local frame is NED (x north, y east, z down). The project's plane is
//! right-handed with +y up on the dashboard's map, so it is taken as ENU's plane:
//! `x = y_ned` (east), `y = x_ned` (north), and the same for `vx, vy` and the setpoint
//! `ux, uy`. Speeds are kept as logged: a real flight may be far faster than the MPC's
//! limit, and that is data, not an error.
//!
//! # Stretch rules
//!
//! The three topics are merged on the union of their time stamps, each held from its
//! sample to the next (the estimate interpolated linearly between its samples). An
//! interval between two consecutive time stamps belongs to a stretch when
//! - it lies between two estimates no more than [`Px4ImportSettings::max_gap_secs`] apart,
//!   both valid (`xy_valid`, `v_xy_valid`, finite);
//! - the held setpoint is finite in both axes and no older than `max_gap_secs` at its end;
//! - the held `landed` is false (before the first land-detector message the vehicle counts
//!   as landed).
//!
//! A stretch is a maximal run of such intervals; one shorter than
//! [`Px4ImportSettings::min_duration_secs`] is dropped (and listed). Each stretch is
//! resampled with [`resample_zoh`] (states linear, inputs the time-weighted mean of the
//! held setpoint) onto a grid starting at its start, with the step the log's own median
//! spacing of estimates in the stretch unless one is given; its time starts at 0.

use crate::flight::{Flight, FlightSample, ResampleError, resample_zoh};
use crate::model::{Input, State};
use crate::ulog::{Dataset, Ulog};

/// The position-estimate topic.
pub const POSITION_TOPIC: &str = "vehicle_local_position";
/// The preferred velocity-setpoint topic.
pub const SETPOINT_TOPIC: &str = "vehicle_local_position_setpoint";
/// The fallback velocity-setpoint topic.
pub const TRAJECTORY_TOPIC: &str = "trajectory_setpoint";
/// The land-detector topic.
pub const LAND_TOPIC: &str = "vehicle_land_detected";

/// How stretches are cut and sampled.
#[derive(Debug, Clone, PartialEq)]
pub struct Px4ImportSettings {
    /// Longest spacing of estimates inside a stretch, and the oldest a held setpoint may
    /// be, s. A longer gap splits the stretch.
    pub max_gap_secs: f64,
    /// Shortest stretch kept, s.
    pub min_duration_secs: f64,
    /// Step of the uniform grid, s; `None` takes each stretch's median estimate spacing.
    pub dt_secs: Option<f64>,
}

impl Default for Px4ImportSettings {
    fn default() -> Self {
        Px4ImportSettings {
            max_gap_secs: 0.5,
            min_duration_secs: 10.0,
            dt_secs: None,
        }
    }
}

impl Px4ImportSettings {
    /// Checks that every setting is a positive finite number.
    pub fn validate(&self) -> Result<(), ImportError> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.max_gap_secs) {
            return Err(ImportError::BadSettings(
                "max_gap_secs must be finite and > 0",
            ));
        }
        if !(self.min_duration_secs.is_finite() && self.min_duration_secs >= 0.0) {
            return Err(ImportError::BadSettings(
                "min_duration_secs must be finite and >= 0",
            ));
        }
        if self.dt_secs.is_some_and(|dt| !positive(dt)) {
            return Err(ImportError::BadSettings("dt_secs must be finite and > 0"));
        }
        Ok(())
    }
}

/// A span of the log, in the log's time stamps (µs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogSpan {
    /// First time stamp, µs.
    pub start_us: u64,
    /// Last time stamp, µs.
    pub end_us: u64,
}

impl LogSpan {
    /// Duration, s.
    pub fn duration_secs(&self) -> f64 {
        (self.end_us - self.start_us) as f64 * 1e-6
    }
}

/// One airborne, velocity-controlled stretch.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightStretch {
    /// The samples in the project's frame (see the module docs), time from 0.
    pub flight: Flight,
    /// Where the stretch lies in the log.
    pub span: LogSpan,
    /// The topic the inputs came from.
    pub setpoint_topic: &'static str,
    /// Grid step, s.
    pub dt_secs: f64,
    /// Position estimates the log holds inside the stretch.
    pub estimate_samples: usize,
    /// Largest estimated horizontal speed, m/s.
    pub max_speed_mps: f64,
    /// What a user should know about this stretch (non-uniform sampling, dropouts).
    pub warnings: Vec<String>,
}

/// What [`extract_flights`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Px4Import {
    /// The stretches, in log order.
    pub stretches: Vec<FlightStretch>,
    /// Stretches dropped as shorter than the minimum.
    pub short_spans: Vec<LogSpan>,
    /// What a user should know about the whole log (missing land detector, damage).
    pub warnings: Vec<String>,
}

/// Why no flight could be taken from a log.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImportError {
    /// A setting is out of range.
    #[error("bad import setting: {0}")]
    BadSettings(&'static str),
    /// The log has no records of a topic that is needed.
    #[error("the log has no `{0}` records")]
    MissingTopic(&'static str),
    /// A topic lacks a field that is needed.
    #[error("`{topic}` has no field `{field}`")]
    MissingField {
        /// Topic.
        topic: &'static str,
        /// Field.
        field: &'static str,
    },
    /// Neither setpoint topic has velocity fields.
    #[error(
        "the log has no velocity setpoint (`{SETPOINT_TOPIC}.vx/vy` or `{TRAJECTORY_TOPIC}.velocity`)"
    )]
    NoSetpoint,
    /// Nothing long enough.
    #[error(
        "no airborne, velocity-controlled stretch of at least {min_secs} s (the longest is {longest_secs:.1} s)"
    )]
    NoStretch {
        /// The minimum asked for, s.
        min_secs: f64,
        /// The longest stretch found, s (0 if none).
        longest_secs: f64,
    },
    /// Resampling refused a stretch (should not happen: the samples are checked first).
    #[error("resampling a stretch: {0}")]
    Resample(#[from] ResampleError),
}

/// A topic's records with strictly increasing time stamps (later repeats dropped).
struct Series {
    t_us: Vec<u64>,
    values: Vec<Vec<f64>>,
    dropped: usize,
}

impl Series {
    fn read(
        d: &Dataset,
        topic: &'static str,
        fields: &[&'static str],
    ) -> Result<Series, ImportError> {
        let t = d.timestamps_us().ok_or(ImportError::MissingField {
            topic,
            field: "timestamp",
        })?;
        let columns = fields
            .iter()
            .map(|&field| {
                d.f64_column(field)
                    .ok_or(ImportError::MissingField { topic, field })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut s = Series {
            t_us: Vec::with_capacity(t.len()),
            values: vec![Vec::with_capacity(t.len()); fields.len()],
            dropped: 0,
        };
        for (i, &ts) in t.iter().enumerate() {
            if s.t_us.last().is_some_and(|&last| ts <= last) {
                s.dropped += 1;
                continue;
            }
            s.t_us.push(ts);
            for (out, col) in s.values.iter_mut().zip(&columns) {
                out.push(col[i]);
            }
        }
        Ok(s)
    }

    /// Index of the last record at or before `t_us` (advancing `cursor`).
    fn held(&self, cursor: &mut usize, t_us: u64) -> Option<usize> {
        while *cursor < self.t_us.len() && self.t_us[*cursor] <= t_us {
            *cursor += 1;
        }
        cursor.checked_sub(1)
    }
}

fn records<'a>(ulog: &'a Ulog, topic: &str) -> Option<&'a Dataset> {
    ulog.dataset(topic, 0).filter(|d| !d.is_empty())
}

/// Finds the setpoint topic and reads `(vx, vy)` from it (NED).
fn setpoint(ulog: &Ulog) -> Result<(Series, &'static str), ImportError> {
    let candidates: [(&'static str, [&'static str; 2]); 4] = [
        (SETPOINT_TOPIC, ["vx", "vy"]),
        (TRAJECTORY_TOPIC, ["velocity[0]", "velocity[1]"]),
        (TRAJECTORY_TOPIC, ["vx", "vy"]),
        (SETPOINT_TOPIC, ["velocity[0]", "velocity[1]"]),
    ];
    for (topic, fields) in candidates {
        if let Some(d) = records(ulog, topic)
            && fields.iter().all(|f| d.field(f).is_some())
        {
            return Ok((Series::read(d, topic, &fields)?, topic));
        }
    }
    Err(ImportError::NoSetpoint)
}

/// Extracts the airborne, velocity-controlled stretches (see the module docs).
pub fn extract_flights(
    ulog: &Ulog,
    settings: &Px4ImportSettings,
) -> Result<Px4Import, ImportError> {
    settings.validate()?;
    let lpos = records(ulog, POSITION_TOPIC).ok_or(ImportError::MissingTopic(POSITION_TOPIC))?;
    // x, y, vx, vy, xy_valid, v_xy_valid (NED).
    let est = Series::read(
        lpos,
        POSITION_TOPIC,
        &["x", "y", "vx", "vy", "xy_valid", "v_xy_valid"],
    )?;
    let (sp, setpoint_topic) = setpoint(ulog)?;
    let land = match records(ulog, LAND_TOPIC) {
        Some(d) => Some(Series::read(d, LAND_TOPIC, &["landed"])?),
        None => None,
    };

    let mut warnings = Vec::new();
    if land.is_none() {
        warnings.push(format!(
            "no `{LAND_TOPIC}` in the log: stretches are not checked for being airborne"
        ));
    }
    for (topic, s) in [
        (POSITION_TOPIC, Some(&est)),
        (setpoint_topic, Some(&sp)),
        (LAND_TOPIC, land.as_ref()),
    ] {
        if let Some(s) = s.filter(|s| s.dropped > 0) {
            warnings.push(format!(
                "`{topic}`: {} records with a time stamp not after the previous one were skipped",
                s.dropped
            ));
        }
    }
    if ulog.issue_count() > 0 {
        let first = ulog
            .issues()
            .first()
            .map(|e| e.to_string())
            .unwrap_or_default();
        warnings.push(format!(
            "the log is damaged in {} places (first: {first}); the readable rest is used",
            ulog.issue_count()
        ));
    }

    let timeline = merged_times(&[
        &est.t_us,
        &sp.t_us,
        land.as_ref().map_or(&[][..], |l| &l.t_us),
    ]);
    let max_gap_us = (settings.max_gap_secs * 1e6).round() as u64;
    let est_ok = |j: usize| {
        (0..4).all(|c| est.values[c][j].is_finite())
            && est.values[4][j] != 0.0
            && est.values[5][j] != 0.0
    };

    // Walk the elementary intervals [τ_i, τ_{i+1}) and collect maximal good runs.
    let mut spans: Vec<LogSpan> = Vec::new();
    let (mut ce, mut cs, mut cl) = (0, 0, 0);
    let mut open: Option<u64> = None;
    for w in timeline.windows(2) {
        let (a, b) = (w[0], w[1]);
        let e = est.held(&mut ce, a);
        let good_est = e.is_some_and(|j| {
            j + 1 < est.t_us.len()
                && est.t_us[j + 1] - est.t_us[j] <= max_gap_us
                && est_ok(j)
                && est_ok(j + 1)
        });
        let good_sp = sp.held(&mut cs, a).is_some_and(|k| {
            sp.values[0][k].is_finite()
                && sp.values[1][k].is_finite()
                && b - sp.t_us[k] <= max_gap_us
        });
        let airborne = match &land {
            None => true,
            Some(l) => l.held(&mut cl, a).is_some_and(|m| l.values[0][m] == 0.0),
        };
        match (good_est && good_sp && airborne, open) {
            (true, None) => open = Some(a),
            (false, Some(start)) => {
                spans.push(LogSpan {
                    start_us: start,
                    end_us: a,
                });
                open = None;
            }
            _ => {}
        }
    }
    if let (Some(start), Some(&end)) = (open, timeline.last()) {
        spans.push(LogSpan {
            start_us: start,
            end_us: end,
        });
    }

    let mut stretches = Vec::new();
    let mut short_spans = Vec::new();
    for span in spans {
        if span.duration_secs() < settings.min_duration_secs {
            short_spans.push(span);
            continue;
        }
        stretches.push(stretch(
            ulog,
            &est,
            &sp,
            setpoint_topic,
            &timeline,
            span,
            settings,
        )?);
    }
    if stretches.is_empty() {
        let longest_secs = short_spans
            .iter()
            .map(LogSpan::duration_secs)
            .fold(0.0, f64::max);
        return Err(ImportError::NoStretch {
            min_secs: settings.min_duration_secs,
            longest_secs,
        });
    }
    Ok(Px4Import {
        stretches,
        short_spans,
        warnings,
    })
}

/// The sorted union of several sorted, strictly increasing time-stamp lists.
fn merged_times(lists: &[&[u64]]) -> Vec<u64> {
    let mut all: Vec<u64> = lists.iter().flat_map(|l| l.iter().copied()).collect();
    all.sort_unstable();
    all.dedup();
    all
}

/// NED `(north, east)` to the project's `(x, y)` = `(east, north)`.
fn to_project(north: f64, east: f64) -> (f64, f64) {
    (east, north)
}

fn stretch(
    ulog: &Ulog,
    est: &Series,
    sp: &Series,
    setpoint_topic: &'static str,
    timeline: &[u64],
    span: LogSpan,
    settings: &Px4ImportSettings,
) -> Result<FlightStretch, ImportError> {
    let first = timeline.partition_point(|&t| t < span.start_us);
    let last = timeline.partition_point(|&t| t <= span.end_us);
    let secs = |t_us: u64| (t_us - span.start_us) as f64 * 1e-6;
    let (mut ce, mut cs) = (0, 0);
    let mut samples: Vec<(f64, State, Input)> = Vec::with_capacity(last - first);
    for &t in &timeline[first..last] {
        // Inside the span every held estimate has a valid successor (or is at `t`).
        let Some(j) = est.held(&mut ce, t) else {
            continue;
        };
        let at = |c: usize| -> f64 {
            let a = est.values[c][j];
            match est.t_us.get(j + 1) {
                Some(&tb) if t > est.t_us[j] => {
                    let w = (t - est.t_us[j]) as f64 / (tb - est.t_us[j]) as f64;
                    a + (est.values[c][j + 1] - a) * w
                }
                _ => a,
            }
        };
        let (x, y) = to_project(at(0), at(1));
        let (vx, vy) = to_project(at(2), at(3));
        let input = match sp.held(&mut cs, t) {
            // The end point's input would apply after the stretch: the last one continues.
            Some(k) if t < span.end_us => {
                let (ux, uy) = to_project(sp.values[0][k], sp.values[1][k]);
                Input::new(ux, uy)
            }
            _ => samples.last().map_or(Input::zeros(), |s| s.2),
        };
        samples.push((secs(t), State::new(x, y, vx, vy), input));
    }

    let e0 = est.t_us.partition_point(|&t| t < span.start_us);
    let e1 = est.t_us.partition_point(|&t| t <= span.end_us);
    let spacing: Vec<f64> = est.t_us[e0..e1]
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 * 1e-6)
        .collect();
    let median = median(&spacing);
    let dt_secs = match (settings.dt_secs, median) {
        (Some(dt), _) => dt,
        (None, Some(m)) => m,
        // Fewer than two estimates inside (a stretch within one estimate interval):
        // one step of the longest allowed gap.
        (None, None) => settings.max_gap_secs,
    };
    let mut warnings = Vec::new();
    if let Some(m) = median {
        let (lo, hi) = spacing
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &s| {
                (lo.min(s), hi.max(s))
            });
        if hi - lo > 0.1 * m {
            warnings.push(format!(
                "estimates spaced {:.1} to {:.1} ms (median {:.1} ms): resampled onto a {:.1} ms grid",
                lo * 1e3,
                hi * 1e3,
                m * 1e3,
                dt_secs * 1e3
            ));
        }
    }
    for d in &ulog.dropouts {
        if (span.start_us..=span.end_us).contains(&d.timestamp_us) {
            warnings.push(format!(
                "logging dropout of {} ms at {:.2} s",
                d.duration_ms,
                secs(d.timestamp_us)
            ));
        }
    }
    let max_speed_mps = (e0..e1)
        .map(|j| est.values[2][j].hypot(est.values[3][j]))
        .fold(0.0, f64::max);

    let series = resample_zoh(&samples, dt_secs)?;
    let flight = Flight {
        samples: series
            .states()
            .iter()
            .zip(series.inputs())
            .enumerate()
            .map(|(k, (&state, &input))| FlightSample {
                t_secs: k as f64 * dt_secs,
                state,
                input,
            })
            .collect(),
    };
    Ok(FlightStretch {
        flight,
        span,
        setpoint_topic,
        dt_secs,
        estimate_samples: e1 - e0,
        max_speed_mps,
        warnings,
    })
}

fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}
