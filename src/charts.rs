//! Renders the library's [`Figure`]s as standalone SVG documents: `discrepancy --plot`
//! and `experiment --plot` both write what [`svg`] returns.
//!
//! Hand-written rather than a plotting crate: the figures need lines (with breaks),
//! dashed reference lines, scatter dots, linear axes with round ticks, a legend and an
//! equal-aspect mode for paths in metres, which is about two hundred lines. A plotting
//! crate would need a font backend to lay out its text (the SVG here leaves fonts to the
//! viewer) and brings more to build than it saves.
//!
//! Each series is one `<g class="series">` holding one `<path>` (lines; a break starts a
//! new `M` sub-path) or one `<circle>` per point (dots). Colours come from a fixed
//! palette in series order; [`Mark::Reference`] series are dashed, black then grey.

use std::fmt::Write as _;

use crate::figure::{Figure, Mark, Series};

/// Width of the document, px.
pub const WIDTH_PX: f64 = 820.0;
/// Height of the document, px.
pub const HEIGHT_PX: f64 = 480.0;

const LEFT: f64 = 70.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 50.0;

/// Shades of the reference series, in order.
const REFERENCE_SHADES: [&str; 2] = ["#000000", "#8c8c8c"];

/// Colours of the non-reference series, in order.
const PALETTE: [&str; 8] = [
    "#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
];

/// A "nice" tick step for a span: 1, 2 or 5 × 10^k, about six ticks.
fn tick_step(span: f64) -> f64 {
    let raw = (span / 6.0).max(1e-12);
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let nice = if norm < 1.5 {
        1.0
    } else if norm < 3.5 {
        2.0
    } else if norm < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

/// The tick positions covering `[lo, hi]`.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let step = tick_step(hi - lo);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

fn fmt_tick(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    format!("{v:.decimals$}")
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The data range of all finite points, padded by 5 % (a unit range if there are none).
fn bounds(series: &[Series]) -> [f64; 4] {
    let mut b = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    for (x, y) in series.iter().flat_map(Series::finite_points) {
        b = [b[0].min(x), b[1].max(x), b[2].min(y), b[3].max(y)];
    }
    if !(b[0].is_finite() && b[2].is_finite()) {
        return [0.0, 1.0, 0.0, 1.0];
    }
    let pad = |lo: f64, hi: f64| {
        let span = hi - lo;
        if span < 1e-12 {
            (lo - 0.5, hi + 0.5)
        } else {
            (lo - 0.05 * span, hi + 0.05 * span)
        }
    };
    let ((x0, x1), (y0, y1)) = (pad(b[0], b[1]), pad(b[2], b[3]));
    [x0, x1, y0, y1]
}

/// `figure` as an SVG document of [`WIDTH_PX`] × [`HEIGHT_PX`].
pub fn svg(figure: &Figure) -> String {
    let (pw, ph) = (WIDTH_PX - LEFT - RIGHT, HEIGHT_PX - TOP - BOTTOM);
    let [mut x0, mut x1, mut y0, mut y1] = bounds(&figure.series);
    if figure.equal_aspect {
        // Widen the narrower span so one unit is the same length on both axes.
        let scale = ((x1 - x0) / pw).max((y1 - y0) / ph);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        (x0, x1) = (cx - scale * pw / 2.0, cx + scale * pw / 2.0);
        (y0, y1) = (cy - scale * ph / 2.0, cy + scale * ph / 2.0);
    }
    let sx = |x: f64| LEFT + (x - x0) / (x1 - x0) * pw;
    let sy = |y: f64| TOP + ph - (y - y0) / (y1 - y0) * ph;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH_PX}" height="{HEIGHT_PX}" viewBox="0 0 {WIDTH_PX} {HEIGHT_PX}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text class="title" x="{}" y="22" text-anchor="middle" font-size="14">{}</text>"#,
        WIDTH_PX / 2.0,
        escape(&figure.title)
    );
    let x_step = tick_step(x1 - x0);
    for t in ticks(x0, x1) {
        let x = sx(t);
        let _ = writeln!(
            s,
            r##"<line x1="{x:.1}" y1="{TOP}" x2="{x:.1}" y2="{:.1}" stroke="#e4e4e4"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
            TOP + ph,
            TOP + ph + 16.0,
            fmt_tick(t, x_step)
        );
    }
    let y_step = tick_step(y1 - y0);
    for t in ticks(y0, y1) {
        let y = sy(t);
        let _ = writeln!(
            s,
            r##"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#e4e4e4"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
            LEFT + pw,
            LEFT - 6.0,
            y + 4.0,
            fmt_tick(t, y_step)
        );
    }
    let _ = writeln!(
        s,
        r##"<rect x="{LEFT}" y="{TOP}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>"##
    );
    let _ = writeln!(
        s,
        r#"<text class="x-label" x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
        LEFT + pw / 2.0,
        HEIGHT_PX - 12.0,
        escape(&figure.x_label)
    );
    let _ = writeln!(
        s,
        r#"<text class="y-label" transform="translate(18 {:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
        TOP + ph / 2.0,
        escape(&figure.y_label)
    );
    let mut palette = PALETTE.iter().cycle();
    let mut references = REFERENCE_SHADES.iter().cycle();
    let mut legend = String::new();
    for (i, series) in figure.series.iter().enumerate() {
        let (color, dash) = match series.mark {
            Mark::Reference => (
                references.next().copied().unwrap_or("#000000"),
                r#" stroke-dasharray="6 4""#,
            ),
            Mark::Line | Mark::Dots => (palette.next().copied().unwrap_or("#000000"), ""),
        };
        let _ = write!(s, r#"<g class="series">"#);
        match series.mark {
            Mark::Line | Mark::Reference => {
                let mut d = String::new();
                let mut pen_up = true;
                for &(x, y) in &series.points {
                    if !(x.is_finite() && y.is_finite()) {
                        pen_up = true;
                        continue;
                    }
                    let _ = write!(
                        d,
                        "{}{:.2},{:.2} ",
                        if pen_up { "M" } else { "L" },
                        sx(x),
                        sy(y)
                    );
                    pen_up = false;
                }
                let _ = write!(
                    s,
                    r#"<path d="{}" fill="none" stroke="{color}" stroke-width="1.4"{dash}/>"#,
                    d.trim_end()
                );
            }
            Mark::Dots => {
                for (x, y) in series.finite_points() {
                    let _ = write!(
                        s,
                        r#"<circle cx="{:.1}" cy="{:.1}" r="1.6" fill="{color}" fill-opacity="0.6"/>"#,
                        sx(x),
                        sy(y)
                    );
                }
            }
        }
        let _ = writeln!(s, "</g>");
        let ly = TOP + 16.0 + 16.0 * i as f64;
        let lx = LEFT + 10.0;
        let _ = writeln!(
            legend,
            r#"<line x1="{lx:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" stroke="{color}" stroke-width="3"{dash}/><text class="legend" x="{:.1}" y="{:.1}">{}</text>"#,
            lx + 18.0,
            lx + 24.0,
            ly + 4.0,
            escape(&series.name)
        );
    }
    // The legend on a translucent box, so it stays legible over the data.
    let longest = figure
        .series
        .iter()
        .map(|x| x.name.chars().count())
        .max()
        .unwrap_or(0);
    let _ = writeln!(
        s,
        r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="white" fill-opacity="0.8"/>"#,
        LEFT + 4.0,
        TOP + 4.0,
        40.0 + 7.5 * longest as f64,
        8.0 + 16.0 * figure.series.len() as f64
    );
    s.push_str(&legend);
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::figure::BREAK;

    #[test]
    fn tick_steps_are_one_two_five_and_cover_the_range() {
        assert_eq!(tick_step(6.0), 1.0);
        assert_eq!(tick_step(12.0), 2.0);
        assert!((tick_step(0.3) - 0.05).abs() < 1e-12);
        let t = ticks(-0.037, 0.052);
        assert!(t.first().is_some_and(|v| *v >= -0.037) && t.last().is_some_and(|v| *v <= 0.052));
        assert!(t.len() >= 4);
        assert_eq!(fmt_tick(0.6000000000000001, 0.2), "0.6");
        assert_eq!(fmt_tick(-1e-17, 0.05), "0.00");
    }

    fn figure(equal_aspect: bool) -> Figure {
        Figure {
            name: "f".into(),
            title: "a < b & \"c\"".into(),
            x_label: "t (s)".into(),
            y_label: "e (m)".into(),
            equal_aspect,
            series: vec![
                Series::new(
                    "line",
                    Mark::Line,
                    vec![(0.0, 0.0), (1.0, 1.0), BREAK, (2.0, 0.5), (3.0, 0.25)],
                ),
                Series::new("dots", Mark::Dots, vec![(0.5, 0.2), (1.5, 0.8), BREAK]),
                Series::new("desired", Mark::Reference, vec![(0.0, 1.0), (3.0, 0.0)]),
            ],
        }
    }

    #[test]
    fn the_svg_is_xml_with_one_group_per_series_and_every_point() {
        let text = svg(&figure(false));
        let doc = roxmltree::Document::parse(&text).unwrap();
        let root = doc.root_element();
        assert_eq!(root.tag_name().name(), "svg");
        let class = |c: &str| {
            root.descendants()
                .filter(|n| n.attribute("class") == Some(c))
                .map(|n| n.text().unwrap_or_default().to_string())
                .collect::<Vec<_>>()
        };
        assert_eq!(class("title"), ["a < b & \"c\""]);
        assert_eq!(class("x-label"), ["t (s)"]);
        assert_eq!(class("y-label"), ["e (m)"]);
        assert_eq!(class("legend"), ["line", "dots", "desired"]);
        let groups: Vec<_> = root
            .descendants()
            .filter(|n| n.attribute("class") == Some("series"))
            .collect();
        assert_eq!(groups.len(), 3);
        // The line: one path, two sub-paths (the break), four points.
        let path = |g: &roxmltree::Node<'_, '_>| {
            let paths: Vec<_> = g.children().filter(|n| n.has_tag_name("path")).collect();
            assert_eq!(paths.len(), 1);
            paths[0].attribute("d").unwrap().to_string()
        };
        let d = path(&groups[0]);
        assert_eq!(d.matches('M').count(), 2, "{d}");
        assert_eq!(d.matches(['M', 'L']).count(), 4, "{d}");
        // The dots: one circle per finite point.
        assert_eq!(
            groups[1]
                .children()
                .filter(|n| n.has_tag_name("circle"))
                .count(),
            2
        );
        // The reference is a dashed path.
        let reference = groups[2]
            .children()
            .find(|n| n.has_tag_name("path"))
            .unwrap();
        assert!(reference.attribute("stroke-dasharray").is_some());
        assert_eq!(path(&groups[2]).matches(['M', 'L']).count(), 2);
    }

    /// The drawn positions of a line series' points.
    fn drawn(text: &str, series: usize) -> Vec<(f64, f64)> {
        let doc = roxmltree::Document::parse(text).unwrap();
        let g = doc
            .descendants()
            .filter(|n| n.attribute("class") == Some("series"))
            .nth(series)
            .unwrap();
        let d = g.children().find(|n| n.has_tag_name("path")).unwrap();
        d.attribute("d")
            .unwrap()
            .split_whitespace()
            .map(|p| {
                let (x, y) = p[1..].split_once(',').unwrap();
                (x.parse().unwrap(), y.parse().unwrap())
            })
            .collect()
    }

    #[test]
    fn points_map_linearly_and_equal_aspect_keeps_units_square() {
        let plain = svg(&figure(false));
        let p = drawn(&plain, 0);
        // y grows upwards; x spacing is proportional to data spacing.
        assert!(p[1].1 < p[0].1);
        let dx = |i: usize, j: usize| p[j].0 - p[i].0;
        assert!((dx(0, 1) - dx(2, 3)).abs() < 0.02);
        let square = svg(&figure(true));
        let q = drawn(&square, 0);
        // One data unit is the same length in x and y: (0,0) → (1,1) is a 45° line.
        let (ddx, ddy) = (q[1].0 - q[0].0, q[0].1 - q[1].1);
        assert!((ddx - ddy).abs() < 0.02, "{ddx} vs {ddy}");
    }

    #[test]
    fn an_empty_figure_still_renders() {
        let f = Figure {
            series: vec![Series::new("none", Mark::Line, vec![BREAK])],
            ..figure(false)
        };
        let text = svg(&f);
        assert!(roxmltree::Document::parse(&text).is_ok());
    }
}
