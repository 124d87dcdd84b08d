//! Figures as plain data: what the library's reports draw, without drawing it.
//!
//! A [`Figure`] is a title, two axis labels and a list of [`Series`] of `(x, y)`
//! points, each with a name for the legend and a [`Mark`] that says what kind of curve
//! it is. The discrepancy workflow ([`crate::discrepancy::figures`]) and the thesis's
//! experiments ([`crate::sim::experiment::report`]) produce them; the shell renders them
//! (`cloudpilot::charts`, SVG). Colours and sizes are the renderer's business.

/// What kind of curve a series is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mark {
    /// A line through the points in order. A point with a non-finite coordinate breaks
    /// the line (e.g. between separate open-loop windows).
    Line,
    /// One dot per point (a scatter).
    Dots,
    /// What the other series are compared against (a desired path, the measurement):
    /// a line, drawn dashed in a neutral colour. Breaks like [`Mark::Line`].
    Reference,
}

/// One curve of a figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// How it is drawn.
    pub mark: Mark,
    /// `(x, y)` in the axes' units.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series named `name`.
    pub fn new(name: impl Into<String>, mark: Mark, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            mark,
            points,
        }
    }

    /// The finite points (the ones drawn).
    pub fn finite_points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
    }
}

/// A chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// A short file-name stem, unique among the figures of one report
    /// (e.g. `prediction_error`).
    pub name: String,
    /// Title above the plot.
    pub title: String,
    /// x axis label, with its unit.
    pub x_label: String,
    /// y axis label, with its unit.
    pub y_label: String,
    /// Both axes on the same scale (paths in metres).
    pub equal_aspect: bool,
    /// The curves, drawn in order.
    pub series: Vec<Series>,
}

/// The break between two pieces of one [`Mark::Line`] series.
pub const BREAK: (f64, f64) = (f64::NAN, f64::NAN);
