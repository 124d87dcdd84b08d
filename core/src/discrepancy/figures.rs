//! The discrepancy report's figures, as data ([`Figure`]):
//!
//! - `residual_<effect>` per named effect (`residual_time` when nothing is named): the
//!   residual series of the starting and of the new model against the effect's
//!   [`Regressor`], the same one the diagnostics correlate. A constant wind's regressor
//!   is a constant, which has nothing to spread the dots along: its figure shows the
//!   residual over time in flight with the starting model's mean per axis as lines (the
//!   mean is what the diagnostics' t-statistic tests). The same figure stands for "nothing
//!   named": a flat cloud around zero is what no discrepancy looks like.
//! - `prediction_error`: the held-out open-loop position error of both models.
//! - `predicted_vs_measured_x`, `_y`: the held-out measurement and both models'
//!   open-loop predictions.
//!
//! - `unexplained_time`, `_position`, `_speed`, `_command`, when the report has
//!   `unexplained`: the adopted model's residual over the whole flight against each
//!   variable the dependence search looks at (the x residual against x position and
//!   `u_x`, the y residual against y, both against the speed `|v|`).
//!
//! The held-out figures show consecutive, non-overlapping windows of the gap horizon
//! (the gap metric itself starts one every `gap_stride_secs`, which would overlap),
//! simulated by [`evaluate::open_loop_windows`].

use crate::figure::{BREAK, Figure, Mark, Series};
use crate::flight::UniformSeries;
use crate::model::effects::{EffectsModel, ModelVersion};
use crate::model::evaluate::{self, OpenLoopWindow};
use crate::physics::Effect;

use super::find::{Regressor, RegressorContext, ResidualSample, residual_series};
use super::{DiscrepancyError, DiscrepancyReport, DiscrepancySettings};

/// The figures of `report`, which `analyse` made from `flight`, `start` and `settings`.
pub fn figures(
    report: &DiscrepancyReport,
    flight: &UniformSeries,
    start: &ModelVersion,
    settings: &DiscrepancySettings,
) -> Result<Vec<Figure>, DiscrepancyError> {
    let window_steps = settings.find.residual_window_steps(flight.dt_secs());
    let mut out: Vec<Figure> = if report.effects.is_empty() {
        vec![residual_figure(
            None,
            report,
            flight,
            settings,
            window_steps,
        )]
    } else {
        report
            .effects
            .iter()
            .map(|e| residual_figure(Some(e), report, flight, settings, window_steps))
            .collect()
    };
    out.extend(held_out_figures(report, flight, start)?);
    if report.unexplained.is_some() {
        out.extend(unexplained_figures(report, flight, settings)?);
    }
    Ok(out)
}

/// A variable of a residual sample, per residual axis.
type ResidualKey<'a> = &'a dyn Fn(&ResidualSample, usize) -> f64;

/// The adopted model's residual against time, position, speed and command.
fn unexplained_figures(
    report: &DiscrepancyReport,
    flight: &UniformSeries,
    settings: &DiscrepancySettings,
) -> Result<Vec<Figure>, DiscrepancyError> {
    let adopted = report.model.build(flight.dt_secs())?;
    let series = residual_series(
        &adopted,
        flight,
        0..flight.len(),
        settings.find.residual_window_steps(flight.dt_secs()),
    );
    let speed = |s: &ResidualSample| s.velocity[0].hypot(s.velocity[1]);
    let kinds: [(&str, &str, ResidualKey<'_>); 4] = [
        ("time", "time in flight (s)", &|s, _| s.t_secs),
        (
            "position",
            "position along the residual's axis (m)",
            &|s, a| s.position[a],
        ),
        ("speed", "speed |v| (m/s)", &|s, _| speed(s)),
        (
            "command",
            "command along the residual's axis (m/s)",
            &|s, a| s.command[a],
        ),
    ];
    Ok(kinds
        .iter()
        .map(|(name, label, key)| Figure {
            name: format!("unexplained_{name}"),
            title: format!(
                "{:.1} s velocity residual of the adopted model vs {name} (whole flight)",
                settings.find.residual_horizon_secs
            ),
            x_label: label.to_string(),
            y_label: "residual, measured - predicted (m/s)".to_string(),
            equal_aspect: false,
            series: [(0, "x"), (1, "y")]
                .iter()
                .map(|&(axis, axis_name)| {
                    Series::new(
                        axis_name,
                        Mark::Dots,
                        series
                            .iter()
                            .map(|s| (key(s, axis), s.residual[axis]))
                            .collect(),
                    )
                })
                .collect(),
        })
        .collect())
}

fn residual_figure(
    effect: Option<&Effect>,
    report: &DiscrepancyReport,
    flight: &UniformSeries,
    settings: &DiscrepancySettings,
    window_steps: usize,
) -> Figure {
    let regressor = effect.map_or(Regressor::Constant, |e| {
        Regressor::for_effect(e, flight.dt_secs())
    });
    let over_time = regressor == Regressor::Constant;
    let (before, after) = (
        &report.findings_before.series,
        &report.findings_after.series,
    );
    let points = |series: &[ResidualSample], axis: usize| -> Vec<(f64, f64)> {
        let ctx = RegressorContext::new(flight, series, window_steps);
        series
            .iter()
            .map(|s| {
                let x = if over_time {
                    s.t_secs
                } else {
                    regressor.value(s, axis, &ctx)
                };
                (x, s.residual[axis])
            })
            .collect()
    };
    let mut series = vec![
        Series::new("x, starting model", Mark::Dots, points(before, 0)),
        Series::new("y, starting model", Mark::Dots, points(before, 1)),
        Series::new(
            "x and y, new model",
            Mark::Dots,
            [points(after, 0), points(after, 1)].concat(),
        ),
    ];
    let what = match effect {
        None => "over time, with its mean (nothing named)".to_string(),
        Some(e) if over_time => format!("over time, with its mean ({})", e.name()),
        Some(e) => format!("vs the regressor of {}", e.name()),
    };
    if over_time {
        let (t0, t1) = before
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
                (lo.min(s.t_secs), hi.max(s.t_secs))
            });
        for (axis, name) in [(0, "x"), (1, "y")] {
            let mean =
                before.iter().map(|s| s.residual[axis]).sum::<f64>() / before.len().max(1) as f64;
            series.push(Series::new(
                format!("mean {name}, starting model"),
                Mark::Line,
                vec![(t0, mean), (t1, mean)],
            ));
        }
    }
    Figure {
        name: effect.map_or("residual_time".to_string(), |e| {
            format!("residual_{}", e.name())
        }),
        title: format!(
            "{:.1} s velocity residual {what}",
            settings.find.residual_horizon_secs
        ),
        x_label: if over_time {
            "time in flight (s)".to_string()
        } else {
            regressor.label().to_string()
        },
        y_label: "residual, measured - predicted (m/s)".to_string(),
        equal_aspect: false,
        series,
    }
}

fn held_out_figures(
    report: &DiscrepancyReport,
    flight: &UniformSeries,
    start: &ModelVersion,
) -> Result<Vec<Figure>, DiscrepancyError> {
    let dt = flight.dt_secs();
    let states = flight.states();
    let horizon = ((report.gap_horizon_secs / dt).round() as usize).max(1);
    let starts =
        evaluate::window_starts(report.holdout_start_sample..flight.len(), horizon, horizon);
    let windows = |m: &EffectsModel| evaluate::open_loop_windows(m, flight, &starts, horizon);
    let (before, after) = (
        windows(&start.build(dt)?),
        windows(&report.model.build(dt)?),
    );
    let t = |k: usize| k as f64 * dt;
    // Each window as a piece of line: its measured start, then its predictions.
    let predicted = |ws: &[OpenLoopWindow], axis: usize| -> Vec<(f64, f64)> {
        let mut pts = Vec::new();
        for w in ws {
            pts.push((t(w.start), states[w.start][axis]));
            for (j, s) in w.predicted.iter().enumerate() {
                pts.push((t(w.start + 1 + j), s[axis]));
            }
            pts.push(BREAK);
        }
        pts
    };
    let errors = |ws: &[OpenLoopWindow], axis: usize| -> Vec<(f64, f64)> {
        let mut pts = Vec::new();
        for w in ws {
            for (j, s) in w.predicted.iter().enumerate() {
                let k = w.start + 1 + j;
                pts.push((t(k), s[axis] - states[k][axis]));
            }
            pts.push(BREAK);
        }
        pts
    };
    let gaps = format!("gap {:.4} -> {:.4} m", report.gap_before, report.gap_after);
    let mut out = vec![Figure {
        name: "prediction_error".to_string(),
        title: format!(
            "held-out open-loop position error, {:.1} s windows ({gaps})",
            report.gap_horizon_secs
        ),
        x_label: "t (s)".to_string(),
        y_label: "predicted - measured (m)".to_string(),
        equal_aspect: false,
        series: vec![
            Series::new("x, starting model", Mark::Line, errors(&before, 0)),
            Series::new("y, starting model", Mark::Line, errors(&before, 1)),
            Series::new("x, new model", Mark::Line, errors(&after, 0)),
            Series::new("y, new model", Mark::Line, errors(&after, 1)),
        ],
    }];
    for (axis, name) in [(0, "x"), (1, "y")] {
        let measured = (report.holdout_start_sample..states.len())
            .map(|k| (t(k), states[k][axis]))
            .collect();
        out.push(Figure {
            name: format!("predicted_vs_measured_{name}"),
            title: format!(
                "held-out {name}: measured vs {:.1} s open-loop predictions ({gaps})",
                report.gap_horizon_secs
            ),
            x_label: "t (s)".to_string(),
            y_label: format!("{name} (m)"),
            equal_aspect: false,
            series: vec![
                Series::new("measured", Mark::Reference, measured),
                Series::new("starting model", Mark::Line, predicted(&before, axis)),
                Series::new("new model", Mark::Line, predicted(&after, axis)),
            ],
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discrepancy::analyse;
    use crate::model::State;
    use crate::model::nominal::NominalParams;
    use crate::physics::{EffectName, EffectSet};
    use crate::sim::plant::{PlantSettings, excitation_commands, record_flight};

    fn analysed(effects: EffectSet, seed: u64) -> (UniformSeries, ModelVersion, DiscrepancyReport) {
        let excitation = excitation_commands(seed, 40.0, 0.6);
        let flight = record_flight(
            &PlantSettings::with_effects(effects),
            &State::zeros(),
            &mut |t, x| excitation.command(t, x),
            40.0,
            100.0,
            seed,
        )
        .unwrap();
        let measured = UniformSeries::from_flight(&flight).unwrap();
        let start = ModelVersion::nominal_only(NominalParams::default());
        let report = analyse(&measured, &start, &DiscrepancySettings::default()).unwrap();
        (measured, start, report)
    }

    fn finite_count(s: &Series) -> usize {
        s.finite_points().count()
    }

    #[test]
    fn one_figure_per_named_effect_and_the_held_out_windows() {
        let (flight, start, report) = analysed(EffectSet::realistic(EffectName::AxisCoupling), 4);
        assert_eq!(report.effects.len(), 1, "{}", report.summary);
        let figs = figures(&report, &flight, &start, &DiscrepancySettings::default()).unwrap();
        let names: Vec<&str> = figs.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "residual_axis_coupling",
                "prediction_error",
                "predicted_vs_measured_x",
                "predicted_vs_measured_y"
            ]
        );
        // Residual scatter: one dot per residual sample and axis.
        let n = report.findings_before.series.len();
        let m = report.findings_after.series.len();
        let residual = &figs[0];
        assert_eq!(residual.series.len(), 3);
        assert_eq!(finite_count(&residual.series[0]), n);
        assert_eq!(finite_count(&residual.series[1]), n);
        assert_eq!(finite_count(&residual.series[2]), 2 * m);
        assert!(residual.x_label.contains("other axis command"));
        // The x dots of the starting model sit at −u_y: the regressor of axis coupling.
        let s0 = report.findings_before.series[0];
        assert_eq!(
            residual.series[0].points[0],
            (-s0.command[1], s0.residual[0])
        );

        // Held out: non-overlapping windows of the gap horizon from the split.
        let h = (report.gap_horizon_secs / flight.dt_secs()).round() as usize;
        let windows = (flight.len() - report.holdout_start_sample - 1) / h;
        let error = &figs[1];
        assert_eq!(error.series.len(), 4);
        for s in &error.series {
            assert_eq!(finite_count(s), windows * h, "{}", s.name);
            assert_eq!(s.points.len(), windows * (h + 1), "{}", s.name);
        }
        let x = &figs[2];
        assert_eq!(x.series[0].mark, Mark::Reference);
        assert_eq!(
            finite_count(&x.series[0]),
            flight.len() - report.holdout_start_sample
        );
        // Each window starts at the measured state and its error at its first step is
        // the same as in the error figure.
        assert_eq!(finite_count(&x.series[1]), windows * (h + 1));
        let k0 = report.holdout_start_sample;
        assert_eq!(x.series[1].points[0].1, flight.states()[k0][0]);
        let first_error = error.series[0].points[0].1;
        assert!((x.series[1].points[1].1 - flight.states()[k0 + 1][0] - first_error).abs() < 1e-12);
        // The new model's errors are smaller than the starting model's.
        let rms = |s: &Series| {
            (s.finite_points().map(|p| p.1 * p.1).sum::<f64>() / finite_count(s) as f64).sqrt()
        };
        assert!(rms(&error.series[2]) < rms(&error.series[0]));
    }

    #[test]
    fn a_constant_wind_is_shown_over_time_with_its_mean() {
        let (flight, start, report) = analysed(EffectSet::realistic(EffectName::ConstantWind), 2);
        assert_eq!(
            report.effects[0].name(),
            EffectName::ConstantWind,
            "{}",
            report.summary
        );
        let figs = figures(&report, &flight, &start, &DiscrepancySettings::default()).unwrap();
        let wind = &figs[0];
        assert_eq!(wind.name, "residual_constant_wind");
        assert_eq!(wind.x_label, "time in flight (s)");
        let series = &report.findings_before.series;
        assert_eq!(wind.series[0].points[5].0, series[5].t_secs);
        // The two mean lines are the starting model's mean residual per axis, the
        // quantity the diagnostics' t-statistic tests.
        assert_eq!(wind.series.len(), 5);
        for axis in 0..2 {
            let line = &wind.series[3 + axis];
            assert_eq!(line.mark, Mark::Line);
            let mean = series.iter().map(|s| s.residual[axis]).sum::<f64>() / series.len() as f64;
            assert!(
                (line.points[0].1 - mean).abs() < 1e-12 && line.points[1].1 == line.points[0].1
            );
            assert_eq!(line.points[0].0, series[0].t_secs);
        }
        let t_stat = report
            .findings_before
            .correlations
            .iter()
            .find(|c| c.regressor == "constant")
            .unwrap();
        assert!(
            t_stat.value[0].abs() > 3.0 || t_stat.value[1].abs() > 3.0,
            "{t_stat:?}"
        );
    }
}
