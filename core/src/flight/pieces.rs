//! A logged flight as the fits read it, forgiving of real logs: the flight is split
//! wherever two samples are more than a gap limit apart, its longest piece is kept, and
//! that piece is used as it is when its sampling is uniform (every step within 1 % of
//! the mean, [`UniformSeries::from_uniform_samples`]), or resampled by
//! [`resample_zoh`] onto its typical step (the mean of the steps up to 1.5 × the
//! median) when it is not. Every such step is reported as a
//! warning, never hidden: [`UniformPiece::info`] says which piece, how many there were
//! and what was done to it.
//!
//! Speeds are not checked: a logged flight may be far faster than the MPC's limit,
//! and that is data. Limits on speed belong to trajectories, not to logs.

use std::ops::Range;

use serde::Serialize;

use super::csv::{Flight, FlightSample};
use super::resample::{ResampleError, resample_zoh};
use super::series::UniformSeries;
use crate::model::{Input, State};

/// Default gap limit, s: a longer hole between two samples splits the flight (the same
/// limit the service applies to stored flights).
pub const DEFAULT_MAX_GAP_SECS: f64 = 0.5;

/// Why a flight has no usable piece.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PieceError {
    /// The gap limit is not a positive finite number.
    #[error("the gap limit must be finite and > 0 s")]
    BadGapLimit,
    /// The flight has fewer than two samples.
    #[error("the flight has {0} samples, need at least 2")]
    TooFew(usize),
    /// Every piece between gaps is a single sample.
    #[error("no two consecutive samples are within {max_gap_secs} s of each other")]
    OnlyGaps {
        /// The gap limit, s.
        max_gap_secs: f64,
    },
    /// The samples cannot be resampled (non-finite or non-increasing).
    #[error("resampling: {0}")]
    Resample(#[from] ResampleError),
}

/// Which piece was kept and what was done to it (the JSON reports' `input`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PieceInfo {
    /// Time of the piece's first sample, s (on the flight's own axis).
    pub from_secs: f64,
    /// Time of its last sample, s.
    pub to_secs: f64,
    /// Samples of the flight in the piece.
    pub samples: usize,
    /// Pieces the flight was split into by gaps longer than the limit.
    pub pieces: usize,
    /// The uniform step of the series, s.
    pub dt_secs: f64,
    /// True when the piece was resampled (its sampling was not uniform).
    pub resampled: bool,
    /// What a user should know: the split, the resampling.
    pub warnings: Vec<String>,
}

/// The longest piece of a flight, as logged and as a uniform series.
#[derive(Debug, Clone, PartialEq)]
pub struct UniformPiece {
    /// The piece's samples as logged (times on the flight's axis).
    pub flight: Flight,
    /// The piece on a uniform step.
    pub series: UniformSeries,
    /// Which piece, and what was done.
    pub info: PieceInfo,
}

/// Splits `flight` at gaps longer than `max_gap_secs` and puts its longest piece (the
/// one covering the most time; the first of equals) onto a uniform step (see the
/// module docs).
pub fn longest_uniform_piece(
    flight: &Flight,
    max_gap_secs: f64,
) -> Result<UniformPiece, PieceError> {
    if !(max_gap_secs.is_finite() && max_gap_secs > 0.0) {
        return Err(PieceError::BadGapLimit);
    }
    let samples = &flight.samples;
    if samples.len() < 2 {
        return Err(PieceError::TooFew(samples.len()));
    }
    let points: Vec<(f64, State, Input)> = flight.points().collect();
    // Refuse non-finite and then non-increasing samples before measuring any step.
    if let Some(index) = points
        .iter()
        .position(|(t, x, u)| !t.is_finite() || x.iter().chain(u.iter()).any(|v| !v.is_finite()))
    {
        return Err(ResampleError::NonFinite { index }.into());
    }
    if let Some(index) = points.windows(2).position(|w| w[1].0 <= w[0].0) {
        return Err(ResampleError::NotIncreasing { index: index + 1 }.into());
    }

    let times: Vec<f64> = points.iter().map(|p| p.0).collect();
    let pieces = gap_free_runs(&times, max_gap_secs);
    let largest_gap = pieces
        .windows(2)
        .map(|w| (times[w[1].start] - times[w[0].end - 1], times[w[0].end - 1]))
        .fold(None::<(f64, f64)>, |best, g| match best {
            Some(b) if b.0 >= g.0 => Some(b),
            _ => Some(g),
        });
    let best = longest_run(&times, &pieces).ok_or(PieceError::OnlyGaps { max_gap_secs })?;
    let piece = &points[best.clone()];
    let (from_secs, to_secs) = (piece[0].0, piece[piece.len() - 1].0);

    let mut warnings = Vec::new();
    if let Some((gap, at)) = largest_gap {
        warnings.push(format!(
            "the flight has {} pieces split by gaps longer than {max_gap_secs} s (the largest {gap:.2} s at t = {at:.2} s); the longest, {from_secs:.2}–{to_secs:.2} s ({} samples), is used",
            pieces.len(),
            piece.len()
        ));
    }
    let (series, resampled) = match UniformSeries::from_uniform_samples(piece) {
        Ok(series) => (series, false),
        // Finite and increasing was checked above: the sampling is not uniform.
        Err(_) => {
            let mut steps: Vec<f64> = piece.windows(2).map(|w| w[1].0 - w[0].0).collect();
            steps.sort_by(f64::total_cmp);
            let median = steps[steps.len() / 2];
            let (lo, hi) = (steps[0], steps[steps.len() - 1]);
            let dt_secs = typical_step_secs(&steps);
            warnings.push(format!(
                "non-uniform sampling: steps from {:.2} to {:.2} ms (median {:.2} ms); resampled onto a {:.2} ms grid",
                lo * 1e3,
                hi * 1e3,
                median * 1e3,
                dt_secs * 1e3
            ));
            (resample_zoh(piece, dt_secs)?, true)
        }
    };
    let info = PieceInfo {
        from_secs,
        to_secs,
        samples: piece.len(),
        pieces: pieces.len(),
        dt_secs: series.dt_secs(),
        resampled,
        warnings,
    };
    let flight = Flight {
        samples: piece
            .iter()
            .map(|&(t_secs, state, input)| FlightSample {
                t_secs,
                state,
                input,
            })
            .collect(),
    };
    Ok(UniformPiece {
        flight,
        series,
        info,
    })
}

/// The runs of increasing `times` without a step longer than `max_gap_secs`, in order;
/// together they cover every index.
pub fn gap_free_runs(times: &[f64], max_gap_secs: f64) -> Vec<Range<usize>> {
    let mut runs = Vec::new();
    let mut start = 0;
    for i in 1..=times.len() {
        if times
            .get(i)
            .is_none_or(|&t| t - times[i - 1] > max_gap_secs)
        {
            runs.push(start..i);
            start = i;
        }
    }
    runs
}

/// Of `runs` with at least two samples, the one covering the most time (the first of
/// equals).
pub fn longest_run(times: &[f64], runs: &[Range<usize>]) -> Option<Range<usize>> {
    let span = |r: &Range<usize>| times[r.end - 1] - times[r.start];
    runs.iter()
        .filter(|r| r.len() >= 2)
        .fold(None::<&Range<usize>>, |best, r| match best {
            Some(b) if span(b) >= span(r) => Some(b),
            _ => Some(r),
        })
        .cloned()
}

/// The typical step of sorted positive `sorted_steps`: the mean of the ordinary steps
/// (up to 1.5 × the median; longer ones are lost samples), robust to jitter, which puts
/// the median itself on either side of the rate. 0 for no steps.
pub fn typical_step_secs(sorted_steps: &[f64]) -> f64 {
    let Some(&median) = sorted_steps.get(sorted_steps.len() / 2) else {
        return 0.0;
    };
    let ordinary = &sorted_steps[..sorted_steps.partition_point(|&s| s <= 1.5 * median)];
    ordinary.iter().sum::<f64>() / ordinary.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flight(times: &[f64]) -> Flight {
        Flight {
            samples: times
                .iter()
                .enumerate()
                .map(|(k, &t)| FlightSample {
                    t_secs: t,
                    state: State::new(2.0 * t, -t, 2.0, -1.0),
                    input: Input::new(k as f64, 0.0),
                })
                .collect(),
        }
    }

    #[test]
    fn a_uniform_flight_is_used_as_it_is() {
        let times: Vec<f64> = (0..100).map(|k| k as f64 * 0.02).collect();
        let f = flight(&times);
        let p = longest_uniform_piece(&f, DEFAULT_MAX_GAP_SECS).unwrap();
        assert_eq!(p.series, UniformSeries::from_flight(&f).unwrap());
        assert_eq!(p.flight, f);
        assert!(p.info.warnings.is_empty(), "{:?}", p.info.warnings);
        assert_eq!((p.info.pieces, p.info.samples), (1, 100));
        assert!(!p.info.resampled);
    }

    #[test]
    fn a_gap_splits_the_flight_and_the_longest_piece_is_kept() {
        // 0–1.98 s, a 1.02 s hole, 3–6.98 s, a 0.6 s hole, 7.58–8 s.
        let times: Vec<f64> = (0..100)
            .map(|k| k as f64 * 0.02)
            .chain((0..200).map(|k| 3.0 + k as f64 * 0.02))
            .chain((0..22).map(|k| 7.58 + k as f64 * 0.02))
            .collect();
        let p = longest_uniform_piece(&flight(&times), 0.5).unwrap();
        assert_eq!(p.info.pieces, 3);
        assert_eq!(p.info.samples, 200);
        assert_eq!(p.info.from_secs, 3.0);
        assert!((p.info.to_secs - 6.98).abs() < 1e-12);
        assert_eq!(p.series.len(), 200);
        assert!((p.series.dt_secs() - 0.02).abs() < 1e-12);
        assert_eq!(p.info.warnings.len(), 1);
        let w = &p.info.warnings[0];
        assert!(
            w.contains("3 pieces") && w.contains("1.02 s at t = 1.98 s"),
            "{w}"
        );
        // The kept samples are the piece's, unchanged: input k counts from sample 100.
        assert_eq!(p.series.inputs()[0][0], 100.0);
        // A larger limit joins the last two pieces (the 1.02 s hole still splits).
        let p = longest_uniform_piece(&flight(&times), 0.8).unwrap();
        assert_eq!((p.info.pieces, p.info.from_secs), (2, 3.0));
        assert!((p.info.to_secs - 8.0).abs() < 1e-12);
        assert!(
            p.info.resampled,
            "a 0.6 s step inside a piece is not uniform"
        );
    }

    #[test]
    fn jittered_sampling_is_resampled_onto_the_typical_step() {
        // 20 Hz with a 10 ms late sample every third step: median and mean step 50 ms.
        let times: Vec<f64> = (0..300)
            .map(|k| k as f64 * 0.05 + if k % 3 == 1 { 0.01 } else { 0.0 })
            .collect();
        let p = longest_uniform_piece(&flight(&times), 0.5).unwrap();
        assert!(p.info.resampled);
        assert!((p.series.dt_secs() - 0.05).abs() < 1e-12);
        assert_eq!(p.series.len(), 300);
        // The position is linear in time, so interpolation gives it exactly on the grid.
        for (k, x) in p.series.states().iter().enumerate() {
            assert!((x[0] - 2.0 * 0.05 * k as f64).abs() < 1e-9, "k {k}");
        }
        let w = &p.info.warnings[0];
        assert!(
            w.starts_with("non-uniform sampling") && w.contains("median 50.00 ms"),
            "{w}"
        );
        // Alternating 16 and 24 ms steps: the median is 24 ms, the rate 50 Hz (the mean
        // step is off by at most the jitter over the sample count: 4 ms / 299).
        let times: Vec<f64> = (0..300)
            .map(|k| k as f64 * 0.02 + if k % 2 == 1 { 0.004 } else { 0.0 })
            .collect();
        let p = longest_uniform_piece(&flight(&times), 0.5).unwrap();
        assert!(
            (p.series.dt_secs() - 0.02).abs() < 0.004 / 299.0,
            "{}",
            p.series.dt_secs()
        );
    }

    #[test]
    fn fast_flights_are_data_and_bad_ones_are_refused() {
        let times: Vec<f64> = (0..100).map(|k| k as f64 * 0.02).collect();
        let mut fast = flight(&times);
        for s in &mut fast.samples {
            s.state[2] = 12.0;
            s.input[0] = 15.0;
        }
        assert!(longest_uniform_piece(&fast, 0.5).is_ok());
        assert_eq!(
            longest_uniform_piece(&flight(&[0.0]), 0.5),
            Err(PieceError::TooFew(1))
        );
        assert_eq!(
            longest_uniform_piece(&flight(&[0.0, 1.0, 2.0]), 0.5),
            Err(PieceError::OnlyGaps { max_gap_secs: 0.5 })
        );
        assert_eq!(
            longest_uniform_piece(&flight(&[0.0, 0.1]), 0.0),
            Err(PieceError::BadGapLimit)
        );
        assert!(matches!(
            longest_uniform_piece(&flight(&[0.0, 0.1, 0.1]), 0.5),
            Err(PieceError::Resample(ResampleError::NotIncreasing {
                index: 2
            }))
        ));
        let mut nan = flight(&times);
        nan.samples[5].state[1] = f64::NAN;
        assert!(matches!(
            longest_uniform_piece(&nan, 0.5),
            Err(PieceError::Resample(ResampleError::NonFinite { index: 5 }))
        ));
    }
}
