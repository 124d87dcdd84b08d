//! The flight CSV format, used by `learn`, `discrepancy` and flight export:
//!
//! ```text
//! t,x,y,vx,vy,ux,uy
//! 0,0,0,0,0,0.3,-0.1
//! 0.01,0.0000049,...
//! ```
//!
//! One header line, then one sample per line; SI units (s, m, m/s); strictly increasing
//! time; `u` is the velocity command applied from that sample to the next.
//! [`Flight::read_csv`] also requires uniform sampling (what `record` writes);
//! [`Flight::read_csv_with`] with [`Spacing::Increasing`] accepts any spacing (other
//! tools' logs, with gaps and jitter), for [`super::pieces`] to split and resample. Numbers are written with Rust's shortest round-trip formatting, so
//! write → read gives back bit-identical values. Blank lines are ignored, and a trailing
//! `\r` is accepted.

use std::io::{BufRead, BufReader, Read, Write};

use serde::{Deserialize, Serialize};

use crate::model::{Input, State};

/// The exact header line.
pub const HEADER: &str = "t,x,y,vx,vy,ux,uy";

/// Column count of [`HEADER`].
const COLUMNS: usize = 7;

/// Relative tolerance on the sample period when checking uniform sampling (absorbs the
/// decimal rounding of time stamps written by other tools).
const PERIOD_REL_TOL: f64 = 1e-6;

/// What [`Flight::read_csv_with`] requires of the time column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spacing {
    /// Every step equal to the first (within a relative 1e-6).
    Uniform,
    /// Only strictly increasing; gaps and jitter are left to [`super::pieces`].
    Increasing,
}

/// One recorded sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlightSample {
    /// Time, s.
    pub t_secs: f64,
    /// `[x, y, vx, vy]`, m and m/s (measured, in recorded flights).
    pub state: State,
    /// `[ux, uy]`, m/s: the command applied from this sample to the next.
    pub input: Input,
}

/// A uniformly sampled flight.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Flight {
    /// The samples, in time order.
    pub samples: Vec<FlightSample>,
}

/// Why a flight CSV could not be read or written. Line numbers count from 1 (the header).
#[derive(Debug, thiserror::Error)]
pub enum FlightCsvError {
    /// The reader or writer failed.
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// The input has no header line.
    #[error("empty flight CSV: expected the header `{HEADER}`")]
    Empty,
    /// The first line is not [`HEADER`].
    #[error("line 1: bad header `{found}`, expected `{HEADER}`")]
    BadHeader {
        /// What the first line held.
        found: String,
    },
    /// A line does not have seven columns.
    #[error("line {line}: expected {COLUMNS} columns, found {found}")]
    ColumnCount {
        /// Line number.
        line: usize,
        /// Columns found.
        found: usize,
    },
    /// A field is not a number.
    #[error("line {line}, column `{column}`: `{text}` is not a number")]
    BadNumber {
        /// Line number.
        line: usize,
        /// The column's header name.
        column: &'static str,
        /// The field.
        text: String,
    },
    /// A field is NaN or infinite.
    #[error("line {line}, column `{column}`: {value} is not finite")]
    NonFinite {
        /// Line number.
        line: usize,
        /// The column's header name.
        column: &'static str,
        /// The value.
        value: f64,
    },
    /// Time does not increase.
    #[error("line {line}: time {t_secs} s does not increase (previous {previous_secs} s)")]
    NonIncreasingTime {
        /// Line number.
        line: usize,
        /// This line's time.
        t_secs: f64,
        /// The previous line's time.
        previous_secs: f64,
    },
    /// The time step differs from the first one.
    #[error(
        "line {line}: time step {found_secs} s differs from the sample period {period_secs} s (sampling must be uniform)"
    )]
    NonUniformTime {
        /// Line number.
        line: usize,
        /// This step.
        found_secs: f64,
        /// The first step.
        period_secs: f64,
    },
}

const COLUMN_NAMES: [&str; COLUMNS] = ["t", "x", "y", "vx", "vy", "ux", "uy"];

impl Flight {
    /// The samples as `(t_secs, state, input)`, the form resampling and the
    /// discrepancy workflow take.
    pub fn points(&self) -> impl Iterator<Item = (f64, State, Input)> + '_ {
        self.samples.iter().map(|s| (s.t_secs, s.state, s.input))
    }

    /// The sample period, s (from the first two samples), or `None` with fewer than two.
    pub fn sample_period_secs(&self) -> Option<f64> {
        match self.samples.as_slice() {
            [a, b, ..] => Some(b.t_secs - a.t_secs),
            _ => None,
        }
    }

    /// Duration from the first to the last sample, s (0 when empty).
    pub fn duration_secs(&self) -> f64 {
        match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) => b.t_secs - a.t_secs,
            _ => 0.0,
        }
    }

    /// Writes the CSV (header + one line per sample). Fails with
    /// [`FlightCsvError::NonFinite`] on a NaN or infinite value (nothing after that line
    /// is written). Does not check the time stamps; `read_csv` does.
    pub fn write_csv(&self, writer: impl Write) -> Result<(), FlightCsvError> {
        let mut w = std::io::BufWriter::new(writer);
        writeln!(w, "{HEADER}")?;
        for (i, s) in self.samples.iter().enumerate() {
            // Refuse to write what `read_csv` would reject, naming the line it would be.
            let values = [
                s.t_secs, s.state[0], s.state[1], s.state[2], s.state[3], s.input[0], s.input[1],
            ];
            if let Some((c, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(FlightCsvError::NonFinite {
                    line: i + 2,
                    column: COLUMN_NAMES[c],
                    value: *v,
                });
            }
            writeln!(
                w,
                "{},{},{},{},{},{},{}",
                s.t_secs, s.state[0], s.state[1], s.state[2], s.state[3], s.input[0], s.input[1]
            )?;
        }
        w.flush()?;
        Ok(())
    }

    /// The CSV as a string (fails only on a non-finite value).
    pub fn to_csv_string(&self) -> Result<String, FlightCsvError> {
        let mut buf = Vec::new();
        self.write_csv(&mut buf)?;
        Ok(String::from_utf8(buf).expect("the writer emits only ASCII"))
    }

    /// Reads and validates a uniformly sampled CSV (see the module docs).
    pub fn read_csv(reader: impl Read) -> Result<Flight, FlightCsvError> {
        Self::read_csv_with(reader, Spacing::Uniform)
    }

    /// Reads and validates a CSV whose time column obeys `spacing`.
    pub fn read_csv_with(reader: impl Read, spacing: Spacing) -> Result<Flight, FlightCsvError> {
        let mut lines = BufReader::new(reader).lines().enumerate();
        let header = match lines.next() {
            None => return Err(FlightCsvError::Empty),
            Some((_, line)) => line?,
        };
        let header = header.trim_end_matches('\r');
        if header.trim() != HEADER {
            return Err(FlightCsvError::BadHeader {
                found: header.to_string(),
            });
        }
        let mut samples: Vec<FlightSample> = Vec::new();
        let mut period: Option<f64> = None;
        for (index, line) in lines {
            let line_no = index + 1;
            let line = line?;
            let line = line.trim_end_matches('\r');
            if line.trim().is_empty() {
                continue;
            }
            let fields: Vec<&str> = line.split(',').collect();
            if fields.len() != COLUMNS {
                return Err(FlightCsvError::ColumnCount {
                    line: line_no,
                    found: fields.len(),
                });
            }
            let mut v = [0.0; COLUMNS];
            for (i, field) in fields.iter().enumerate() {
                let text = field.trim();
                let value: f64 = text.parse().map_err(|_| FlightCsvError::BadNumber {
                    line: line_no,
                    column: COLUMN_NAMES[i],
                    text: text.to_string(),
                })?;
                if !value.is_finite() {
                    return Err(FlightCsvError::NonFinite {
                        line: line_no,
                        column: COLUMN_NAMES[i],
                        value,
                    });
                }
                v[i] = value;
            }
            let t_secs = v[0];
            if let Some(prev) = samples.last() {
                let step = t_secs - prev.t_secs;
                if step <= 0.0 {
                    return Err(FlightCsvError::NonIncreasingTime {
                        line: line_no,
                        t_secs,
                        previous_secs: prev.t_secs,
                    });
                }
                match period {
                    _ if spacing == Spacing::Increasing => {}
                    None => period = Some(step),
                    Some(p) => {
                        if (step - p).abs() > PERIOD_REL_TOL * p {
                            return Err(FlightCsvError::NonUniformTime {
                                line: line_no,
                                found_secs: step,
                                period_secs: p,
                            });
                        }
                    }
                }
            }
            samples.push(FlightSample {
                t_secs,
                state: State::new(v[1], v[2], v[3], v[4]),
                input: Input::new(v[5], v[6]),
            });
        }
        Ok(Flight { samples })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flight() -> Flight {
        Flight {
            samples: (0..50)
                .map(|k| {
                    let t = k as f64 * 0.01;
                    FlightSample {
                        t_secs: t,
                        state: State::new(t.sin(), -1.0 / 3.0 * t, 1e-17 * t, -0.6),
                        input: Input::new(0.1 * k as f64, std::f64::consts::PI),
                    }
                })
                .collect(),
        }
    }

    fn read(text: &str) -> Result<Flight, FlightCsvError> {
        Flight::read_csv(text.as_bytes())
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let f = flight();
        let text = f.to_csv_string().unwrap();
        assert!(text.starts_with("t,x,y,vx,vy,ux,uy\n0,0,"));
        let back = read(&text).unwrap();
        assert_eq!(back, f);
        assert!((back.sample_period_secs().unwrap() - 0.01).abs() < 1e-15);
        assert!((back.duration_secs() - 0.49).abs() < 1e-12);
    }

    #[test]
    fn accepts_crlf_blank_lines_and_header_only() {
        let f = read("t,x,y,vx,vy,ux,uy\r\n0,1,2,3,4,5,6\r\n\r\n0.5,1,2,3,4,5,6\r\n").unwrap();
        assert_eq!(f.samples.len(), 2);
        assert_eq!(f.samples[1].input, Input::new(5.0, 6.0));
        let empty = read("t,x,y,vx,vy,ux,uy\n").unwrap();
        assert!(empty.samples.is_empty());
        assert_eq!(empty.sample_period_secs(), None);
    }

    #[test]
    fn each_error_names_its_line() {
        assert!(matches!(read(""), Err(FlightCsvError::Empty)));
        assert!(matches!(
            read("t,x,y,vx,vy,ux\n0,0,0,0,0,0\n"),
            Err(FlightCsvError::BadHeader { found }) if found == "t,x,y,vx,vy,ux"
        ));
        assert!(matches!(
            read("t,x,y,vx,vy,ux,uy\n0,0,0,0,0,0,0\n0.1,0,0,0,0,0\n"),
            Err(FlightCsvError::ColumnCount { line: 3, found: 6 })
        ));
        assert!(matches!(
            read("t,x,y,vx,vy,ux,uy\n0,0,0,zero,0,0,0\n"),
            Err(FlightCsvError::BadNumber { line: 2, column: "vx", text }) if text == "zero"
        ));
        assert!(matches!(
            read("t,x,y,vx,vy,ux,uy\n0,0,0,0,0,0,NaN\n"),
            Err(FlightCsvError::NonFinite {
                line: 2,
                column: "uy",
                ..
            })
        ));
        assert!(matches!(
            read("t,x,y,vx,vy,ux,uy\n0,0,0,0,0,0,0\n0,1,0,0,0,0,inf\n"),
            Err(FlightCsvError::NonFinite {
                line: 3,
                column: "uy",
                ..
            })
        ));
        assert!(matches!(
            read("t,x,y,vx,vy,ux,uy\n0.2,0,0,0,0,0,0\n0.1,0,0,0,0,0,0\n"),
            Err(FlightCsvError::NonIncreasingTime { line: 3, .. })
        ));
        assert!(matches!(
            read("t,x,y,vx,vy,ux,uy\n0,0,0,0,0,0,0\n0.1,0,0,0,0,0,0\n\n0.25,0,0,0,0,0,0\n"),
            Err(FlightCsvError::NonUniformTime { line: 5, .. })
        ));
        let mut bad = flight();
        bad.samples[3].state[2] = f64::NAN;
        assert!(matches!(
            bad.to_csv_string(),
            Err(FlightCsvError::NonFinite {
                line: 5,
                column: "vx",
                ..
            })
        ));
        let jumpy = "t,x,y,vx,vy,ux,uy\n0,0,0,0,0,0,0\n0.1,0,0,0,0,0,0\n\n0.25,0,0,0,0,0,0\n";
        let f = Flight::read_csv_with(jumpy.as_bytes(), Spacing::Increasing).unwrap();
        assert_eq!(f.samples.len(), 3);
        assert!(matches!(
            Flight::read_csv_with(
                "t,x,y,vx,vy,ux,uy\n0.2,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n".as_bytes(),
                Spacing::Increasing
            ),
            Err(FlightCsvError::NonIncreasingTime { line: 3, .. })
        ));
        let msg = read("t,x,y,vx,vy,ux,uy\n0,0,0,0,0,0\n")
            .unwrap_err()
            .to_string();
        assert!(msg.starts_with("line 2:"), "{msg}");
    }
}
