//! `cloudpilot discrepancy`: run the model-discrepancy workflow on a flight CSV, print
//! the report (text or JSON), optionally save the new model version and write SVG plots.
//!
//! `--flight ID --db PATH` analyses a stored flight instead, exactly as
//! `POST /api/flights/{id}/discrepancy` does ([`crate::service::discrepancy`]).

mod svg;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;

use cloudpilot_core::discrepancy::find::ResidualSample;
use cloudpilot_core::discrepancy::{DiscrepancyReport, DiscrepancySettings, analyse};
use cloudpilot_core::flight::{Flight, UniformSeries};
use cloudpilot_core::model::Dynamics;
use cloudpilot_core::model::effects::{EffectsModel, ModelVersion};
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::physics::Effect;

use crate::service::discrepancy::{StoredFlightReport, analyse_stored_flight};
use crate::store::Store;

use svg::{Chart, Mark, Series};

/// Arguments of `cloudpilot discrepancy`.
#[derive(Debug, Clone, Args)]
pub struct DiscrepancyArgs {
    /// Flight CSV (`t,x,y,vx,vy,ux,uy`, uniform sampling).
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present = "flight",
        conflicts_with = "flight"
    )]
    pub csv: Option<PathBuf>,
    /// A stored flight's id (with `--db`): its longest stretch without a 0.5 s gap,
    /// resampled onto its mean step.
    #[arg(long, value_name = "ID", requires = "db")]
    pub flight: Option<i64>,
    /// The flight log the `--flight` is in.
    #[arg(long, value_name = "PATH", requires = "flight")]
    pub db: Option<PathBuf>,
    /// Nominal x time constant of the starting model, s.
    #[arg(long, value_name = "S", default_value_t = 0.3)]
    pub tau_x: f64,
    /// Nominal y time constant of the starting model, s.
    #[arg(long, value_name = "S", default_value_t = 0.3)]
    pub tau_y: f64,
    /// Start from a saved model version (JSON) instead of the nominal time constants.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["tau_x", "tau_y"])]
    pub model: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write SVG plots into this directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    /// Save the new model version (nominal + named effects) as JSON.
    #[arg(long, value_name = "FILE")]
    pub save_model: Option<PathBuf>,
}

/// Runs the workflow on an in-memory flight with the default settings.
pub fn report_for(
    flight: &Flight,
    start: &ModelVersion,
) -> Result<(UniformSeries, DiscrepancyReport)> {
    let measured = UniformSeries::from_flight(flight)?;
    let report = analyse(&measured, start, &DiscrepancySettings::default())?;
    Ok((measured, report))
}

/// The subcommand.
pub fn run(args: &DiscrepancyArgs) -> Result<()> {
    let start = match &args.model {
        Some(path) => super::serve::read_model_version(path)?,
        None => ModelVersion::nominal_only(NominalParams {
            tau_x_secs: args.tau_x,
            tau_y_secs: args.tau_y,
        }),
    };
    let (label, measured, report, json) = match (&args.csv, args.flight, &args.db) {
        (Some(csv), _, _) => {
            let file =
                std::fs::File::open(csv).with_context(|| format!("opening {}", csv.display()))?;
            let flight =
                Flight::read_csv(file).with_context(|| format!("reading {}", csv.display()))?;
            let (measured, mut report) = report_for(&flight, &start)?;
            report.model.source = format!("cloudpilot discrepancy --csv {}", csv.display());
            let json = serde_json::to_string_pretty(&report)?;
            (csv.display().to_string(), measured, report, json)
        }
        (None, Some(id), Some(db)) => {
            let (measured, stored) = stored_flight_report(db, id, start.clone())?;
            let json = serde_json::to_string_pretty(&stored)?;
            let label = format!(
                "{} flight {id} ({:.1}–{:.1} s)",
                db.display(),
                stored.analysed.from_secs,
                stored.analysed.to_secs
            );
            (label, measured, stored.report, json)
        }
        _ => anyhow::bail!("give --csv FILE or --flight ID --db PATH"),
    };
    if let Some(path) = &args.save_model {
        let json = serde_json::to_string_pretty(&report.model)?;
        std::fs::write(path, json + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(dir) = &args.plot {
        write_plots(dir, &measured, &start, &report)?;
    }
    let out = if args.json {
        json + "\n"
    } else {
        text_report(&label, &measured, &report)
    };
    // `write_all` rather than `print!`, so a closed pipe (`| head`) is an error, not a panic.
    use std::io::Write as _;
    std::io::stdout()
        .lock()
        .write_all(out.as_bytes())
        .context("writing the report to stdout")?;
    Ok(())
}

/// Opens the flight log and runs the workflow on a stored flight.
fn stored_flight_report(
    db: &Path,
    flight_id: i64,
    start: ModelVersion,
) -> Result<(UniformSeries, StoredFlightReport)> {
    anyhow::ensure!(db.exists(), "no flight log at {}", db.display());
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting tokio")?;
    runtime.block_on(async {
        let store = Store::open(db)
            .await
            .with_context(|| format!("opening {}", db.display()))?;
        let result = analyse_stored_flight(&store, flight_id, start)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"));
        store.close().await;
        result
    })
}

/// The human-readable report.
pub fn text_report(source: &str, flight: &UniformSeries, r: &DiscrepancyReport) -> String {
    let mut s = String::new();
    let fit_secs = flight.duration_secs() - r.holdout_secs;
    let _ = writeln!(
        s,
        "flight {}: {:.1} s at {:.0} Hz ({fit_secs:.1} s to find and fit, {:.1} s held out)",
        source,
        flight.duration_secs(),
        1.0 / flight.dt_secs(),
        r.holdout_secs
    );
    let _ = writeln!(s, "verdict: {}", r.summary);
    let (b, a) = (&r.gap_before_detail, &r.gap_after_detail);
    let _ = writeln!(
        s,
        "gap (held out, {:.1} s open loop, position RMSE): before {:.4} m (x {:.4}, y {:.4}) -> after {:.4} m (x {:.4}, y {:.4}): {:+.0} %",
        r.gap_horizon_secs,
        b.total_m,
        b.x_m,
        b.y_m,
        a.total_m,
        a.x_m,
        a.y_m,
        -100.0 * r.gap_reduction
    );
    let _ = writeln!(
        s,
        "noise floor ~ {:.4} m (sigma_v {:.1} mm/s, sigma_p {:.2} mm): {:.0} % of the remaining squared gap",
        r.noise_floor,
        1e3 * r.noise.sigma_velocity_mps,
        1e3 * r.noise.sigma_position_m,
        100.0 * r.noise_share
    );
    for (label, f) in [("before", &r.findings_before), ("after", &r.findings_after)] {
        let _ = writeln!(s, "-- {label} (fit part)");
        let o = &f.one_step_rmse;
        let _ = writeln!(
            s,
            "   one-step RMSE x {:.2e} m, y {:.2e} m, vx {:.2e} m/s, vy {:.2e} m/s; 0.1 s residual RMS vx {:.4}, vy {:.4} m/s",
            o[0], o[1], o[2], o[3], f.residual_rms[0], f.residual_rms[1]
        );
        let _ = writeln!(
            s,
            "   whiteness (Ljung-Box, {} lags): Q {:.0} / {:.0}, p {:.2e} / {:.2e}",
            f.ljung_box[0].lags,
            f.ljung_box[0].q,
            f.ljung_box[1].q,
            f.ljung_box[0].p_value,
            f.ljung_box[1].p_value
        );
        let corr: Vec<String> = f
            .correlations
            .iter()
            .map(|c| {
                format!(
                    "{} [{}] {:+.2}/{:+.2}",
                    c.regressor, c.effect, c.value[0], c.value[1]
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "   regressors (r_x/r_y; constant: t-stat): {}",
            corr.join(", ")
        );
        let _ = writeln!(
            s,
            "   lag scan peak: {:.2} s (r {:+.2})",
            f.lag.lag_secs, f.lag.correlation
        );
        let overall = f.residual_rms[0].hypot(f.residual_rms[1]).max(1e-12);
        let mut bins: Vec<_> = f.regimes.iter().filter(|b| b.count >= 5).collect();
        bins.sort_by(|x, y| (y.rms[0].hypot(y.rms[1])).total_cmp(&x.rms[0].hypot(x.rms[1])));
        let worst: Vec<String> = bins
            .iter()
            .take(4)
            .map(|b| {
                format!(
                    "{} {} (n {}, x{:.1})",
                    b.regime,
                    b.bin,
                    b.count,
                    b.rms[0].hypot(b.rms[1]) / overall
                )
            })
            .collect();
        let _ = writeln!(s, "   worst regimes (RMS / overall): {}", worst.join("; "));
    }
    let _ = writeln!(s, "-- selection (BIC + min RSS reduction)");
    for (i, round) in r.selection.rounds.iter().enumerate() {
        let top: Vec<String> = round
            .candidates
            .iter()
            .take(3)
            .map(|c| {
                format!(
                    "{} (rss {:.4}, -{:.0} %)",
                    c.name,
                    c.rss,
                    100.0 * (1.0 - c.rss / round.rss_before)
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "   round {}: rss {:.4}; best {}; {}",
            i + 1,
            round.rss_before,
            top.join(", "),
            match round.accepted {
                Some(n) => format!("accepted {n}"),
                None => "stop".to_string(),
            }
        );
    }
    if !r.selection.pruned.is_empty() {
        let pruned: Vec<String> = r.selection.pruned.iter().map(|n| n.to_string()).collect();
        let _ = writeln!(s, "   pruned: {}", pruned.join(", "));
    }
    s
}

/// The regressor that names `effect`, for a residual sample on `axis`, with its label.
fn regressor(effect: &Effect, flight: &UniformSeries, s: &ResidualSample, axis: usize) -> f64 {
    match *effect {
        Effect::TimeConstant { .. } => s.command[axis] - s.velocity[axis],
        Effect::LinearDrag { .. } => s.velocity[axis],
        Effect::QuadraticDrag { .. } => s.velocity[axis] * s.velocity[axis].abs(),
        Effect::ConstantWind { .. } => s.t_secs,
        Effect::InputDelay { delay_secs } => {
            // u(t − d) − u(t) over the residual's window, the command change the delay hides.
            let dt = flight.dt_secs();
            let lag = (delay_secs / dt).round() as usize;
            let k0 = (s.t_secs / dt).round() as usize;
            let inputs = flight.inputs();
            let h = 10.min(inputs.len().saturating_sub(k0)).max(1);
            (k0..k0 + h)
                .map(|k| {
                    inputs[k.saturating_sub(lag)][axis] - inputs[k.min(inputs.len() - 1)][axis]
                })
                .sum::<f64>()
                / h as f64
        }
        Effect::InputSaturation { .. } => s.command[axis],
        Effect::AxisCoupling { .. } => {
            if axis == 0 {
                -s.command[1]
            } else {
                s.command[0]
            }
        }
    }
}

fn regressor_label(effect: &Effect) -> &'static str {
    match effect {
        Effect::TimeConstant { .. } => "u - v (m/s)",
        Effect::LinearDrag { .. } => "v (m/s)",
        Effect::QuadraticDrag { .. } => "v|v| (m2/s2)",
        Effect::ConstantWind { .. } => "time in flight (s)",
        Effect::InputDelay { .. } => "u(t - d) - u(t) (m/s)",
        Effect::InputSaturation { .. } => "command u (m/s)",
        Effect::AxisCoupling { .. } => "other axis command (-u_y for x, u_x for y) (m/s)",
    }
}

/// Writes `residual_<effect>.svg` per named effect (or `residual_time.svg` when nothing
/// is named), `prediction_error.svg` and `predicted_vs_measured_{x,y}.svg`.
pub fn write_plots(
    dir: &Path,
    flight: &UniformSeries,
    start: &ModelVersion,
    r: &DiscrepancyReport,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let write = |name: &str, chart: &Chart| -> Result<()> {
        let path = dir.join(name);
        std::fs::write(&path, chart.render(820.0, 480.0))
            .with_context(|| format!("writing {}", path.display()))
    };
    let time_effect = Effect::ConstantWind {
        ax_mps2: 0.0,
        ay_mps2: 0.0,
    };
    let plotted: Vec<(Effect, String)> = if r.effects.is_empty() {
        vec![(time_effect, "residual_time.svg".to_string())]
    } else {
        r.effects
            .iter()
            .map(|e| (*e, format!("residual_{}.svg", e.name())))
            .collect()
    };
    for (effect, file) in plotted {
        let pts = |series: &[ResidualSample], axis: usize| -> Vec<(f64, f64)> {
            series
                .iter()
                .map(|s| (regressor(&effect, flight, s, axis), s.residual[axis]))
                .collect()
        };
        let chart = Chart {
            title: format!(
                "0.1 s velocity residual vs the regressor of {}",
                if r.effects.is_empty() {
                    "none (time)".to_string()
                } else {
                    effect.name().to_string()
                }
            ),
            x_label: regressor_label(&effect).to_string(),
            y_label: "residual, measured - predicted (m/s)".to_string(),
            series: vec![
                Series {
                    name: "x, starting model".into(),
                    color: "#1f77b4",
                    mark: Mark::Dots,
                    points: pts(&r.findings_before.series, 0),
                },
                Series {
                    name: "y, starting model".into(),
                    color: "#ff7f0e",
                    mark: Mark::Dots,
                    points: pts(&r.findings_before.series, 1),
                },
                Series {
                    name: "x and y, new model".into(),
                    color: "#999999",
                    mark: Mark::Dots,
                    points: [
                        pts(&r.findings_after.series, 0),
                        pts(&r.findings_after.series, 1),
                    ]
                    .concat(),
                },
            ],
        };
        write(&file, &chart)?;
    }
    // Predicted vs measured on the held-out part: consecutive open-loop windows of the
    // gap horizon, each started from the measured state.
    let dt = flight.dt_secs();
    let before = start.build(dt)?;
    let after = r.model.build(dt)?;
    let h = ((r.gap_horizon_secs / dt).round() as usize).max(1);
    let states = flight.states();
    let windows = |m: &EffectsModel, axis: usize| -> Vec<(f64, f64)> {
        let mut pts = Vec::new();
        let mut k0 = r.holdout_start_sample;
        while k0 + h < states.len() {
            pts.push((k0 as f64 * dt, states[k0][axis]));
            for (j, s) in m
                .simulate_logged(&states[k0], flight.inputs(), k0, h)
                .iter()
                .enumerate()
            {
                pts.push(((k0 + 1 + j) as f64 * dt, s[axis]));
            }
            pts.push((f64::NAN, f64::NAN));
            k0 += h;
        }
        pts
    };
    // The same windows as open-loop position errors, where the before/after difference
    // is visible at any flight size.
    let errors = |m: &EffectsModel, axis: usize| -> Vec<(f64, f64)> {
        let mut pts = Vec::new();
        let mut k0 = r.holdout_start_sample;
        while k0 + h < states.len() {
            for (j, s) in m
                .simulate_logged(&states[k0], flight.inputs(), k0, h)
                .iter()
                .enumerate()
            {
                pts.push(((k0 + 1 + j) as f64 * dt, s[axis] - states[k0 + 1 + j][axis]));
            }
            pts.push((f64::NAN, f64::NAN));
            k0 += h;
        }
        pts
    };
    let chart = Chart {
        title: format!(
            "held-out open-loop position error, {:.1} s windows (gap {:.4} -> {:.4} m)",
            r.gap_horizon_secs, r.gap_before, r.gap_after
        ),
        x_label: "t (s)".into(),
        y_label: "predicted - measured (m)".into(),
        series: vec![
            Series {
                name: "x, starting model".into(),
                color: "#d62728",
                mark: Mark::Line,
                points: errors(&before, 0),
            },
            Series {
                name: "y, starting model".into(),
                color: "#ff9896",
                mark: Mark::Line,
                points: errors(&before, 1),
            },
            Series {
                name: "x, new model".into(),
                color: "#2ca02c",
                mark: Mark::Line,
                points: errors(&after, 0),
            },
            Series {
                name: "y, new model".into(),
                color: "#98df8a",
                mark: Mark::Line,
                points: errors(&after, 1),
            },
        ],
    };
    write("prediction_error.svg", &chart)?;
    for (axis, name) in [(0, "x"), (1, "y")] {
        let measured: Vec<(f64, f64)> = (r.holdout_start_sample..states.len())
            .map(|k| (k as f64 * dt, states[k][axis]))
            .collect();
        let chart = Chart {
            title: format!(
                "held-out {name}: measured vs {:.1} s open-loop predictions (gap {:.4} -> {:.4} m)",
                r.gap_horizon_secs, r.gap_before, r.gap_after
            ),
            x_label: "t (s)".into(),
            y_label: format!("{name} (m)"),
            series: vec![
                Series {
                    name: "measured".into(),
                    color: "#000000",
                    mark: Mark::Line,
                    points: measured,
                },
                Series {
                    name: "starting model".into(),
                    color: "#d62728",
                    mark: Mark::Line,
                    points: windows(&before, axis),
                },
                Series {
                    name: "new model".into(),
                    color: "#2ca02c",
                    mark: Mark::Line,
                    points: windows(&after, axis),
                },
            ],
        };
        write(&format!("predicted_vs_measured_{name}.svg"), &chart)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cloudpilot_core::model::State;
    use cloudpilot_core::physics::{EffectName, EffectSet};
    use cloudpilot_core::sim::plant::{PlantSettings, excitation_commands, record_flight};

    fn recorded(effects: EffectSet, seed: u64, secs: f64) -> Flight {
        let excitation = excitation_commands(seed, secs, 0.6);
        record_flight(
            &PlantSettings::with_effects(effects),
            &State::zeros(),
            &mut |t, x| excitation.command(t, x),
            secs,
            100.0,
            seed,
        )
        .unwrap()
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "cloudpilot-discrepancy-{name}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn run_reads_the_csv_writes_the_model_and_plots() {
        let dir = temp_dir("run");
        let csv = dir.join("flight.csv");
        let flight = recorded(EffectSet::realistic(EffectName::AxisCoupling), 4, 40.0);
        flight
            .write_csv(std::fs::File::create(&csv).unwrap())
            .unwrap();
        let args = DiscrepancyArgs {
            csv: Some(csv.clone()),
            flight: None,
            db: None,
            tau_x: 0.3,
            tau_y: 0.3,
            model: None,
            json: true,
            plot: Some(dir.join("plots")),
            save_model: Some(dir.join("model.json")),
        };
        run(&args).unwrap();
        let model: ModelVersion =
            serde_json::from_str(&std::fs::read_to_string(dir.join("model.json")).unwrap())
                .unwrap();
        assert_eq!(model.effects.len(), 1);
        assert_eq!(model.effects[0].name(), EffectName::AxisCoupling);
        for f in [
            "residual_axis_coupling.svg",
            "prediction_error.svg",
            "predicted_vs_measured_x.svg",
            "predicted_vs_measured_y.svg",
        ] {
            let svg = std::fs::read_to_string(dir.join("plots").join(f)).unwrap();
            assert!(
                svg.starts_with("<svg") && svg.contains("<circle") | svg.contains("<path"),
                "{f}"
            );
        }
        // Starting from the saved model finds nothing more.
        let (_, again) = report_for(&flight, &model).unwrap();
        assert!(again.effects.is_empty(), "{}", again.summary);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn json_report_has_the_documented_keys_and_text_names_the_effect() {
        let flight = recorded(EffectSet::realistic(EffectName::InputSaturation), 9, 40.0);
        let start = ModelVersion::new(NominalParams::default(), EffectSet::none(), "nominal");
        let (measured, report) = report_for(&flight, &start).unwrap();
        let json: serde_json::Value = serde_json::to_value(&report).unwrap();
        assert_eq!(json["effects"][0]["name"], "input_saturation");
        assert!(json["effects"][0]["params"]["limit_mps"].as_f64().unwrap() > 0.3);
        assert!(json["gap_before"].as_f64().unwrap() > json["gap_after"].as_f64().unwrap());
        assert_eq!(json["verdict"], "effects_named");
        let text = text_report("f.csv", &measured, &report);
        assert!(
            text.contains("verdict: named: input_saturation (limit_mps="),
            "{text}"
        );
    }
}
