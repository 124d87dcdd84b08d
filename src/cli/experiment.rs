//! `cloudpilot experiment exp1|exp2`: the thesis's Experiments 1 and 2 in virtual time
//! (`sim::experiment::thesis`), with a table next to the thesis's numbers, JSON, a
//! progress bar and SVG figures.

pub mod plot;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde_json::json;

use crate::physics::EffectSet;
use crate::sim::experiment::thesis::{
    EXP1_STEPS, EXP2_STEPS, Exp1Outcome, Exp2Outcome, THESIS_TABLE_5_1, ThesisSettings, exp1, exp2,
};
use crate::sim::experiment::{Exp1Case, FlightResult, FlightSpec, Rmse};
use crate::viz::{self, DesiredPath, RerunTarget, UavFrame, VizSink};

use plot::{Chart, Series};

/// Arguments of `cloudpilot experiment`.
#[derive(Debug, clap::Args)]
pub struct ExperimentArgs {
    /// Which experiment.
    #[command(subcommand)]
    pub which: Which,
}

/// The experiments.
#[derive(Debug, clap::Subcommand)]
pub enum Which {
    /// Experiment 1: one UAV on the circle, cases (a) no compensation, (b) nominal, (c) GP.
    Exp1(RunArgs),
    /// Experiment 2: two UAVs 0.5 m apart, without vs with compensation + GP.
    Exp2(RunArgs),
}

/// Options shared by both experiments.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Seed (links, measurement noise; the GP's training flight uses seed + 1000).
    #[arg(long, default_value_t = 1, conflicts_with = "seeds")]
    pub seed: u64,
    /// Several seeds, averaged: `1-5` or `1,3,7`.
    #[arg(long)]
    pub seeds: Option<String>,
    /// Write SVG figures (paths, errors over time) into this directory.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Hidden effects of the truth plant (default `time_constant,linear_drag`).
    #[arg(long)]
    pub effects: Option<EffectSet>,
    /// Compensate in exact mode (the UAV reports which horizon input it applied)
    /// instead of the thesis's rule.
    #[arg(long)]
    pub exact: bool,
    /// Log every flight to rerun on the virtual-time timeline, one entity per flight
    /// (`uav/s{seed}-{case}/…`): `save:PATH.rrd` or `connect[:URL]` (needs a build with
    /// `--features rerun`).
    #[arg(long, value_name = "TARGET")]
    pub rerun: Option<RerunTarget>,
}

/// Logs a finished flight to the visualisation sink: its desired path, then a frame
/// every 0.1 s of virtual time (true position, desired position, delays unknown to
/// the UAV side, tracking error). The simulator keeps no horizons, so frames carry none.
fn log_flight(sink: &dyn VizSink, uav_id: &str, flight: &FlightResult) {
    const EVERY: usize = 10; // 100 Hz ticks → 10 Hz frames
    let points: Vec<[f64; 2]> = flight
        .samples
        .iter()
        .step_by(EVERY)
        .map(|s| [s.desired[0], s.desired[1]])
        .collect();
    sink.desired_path(DesiredPath {
        uav_id: uav_id.to_owned(),
        t_secs: flight.samples.first().map_or(0.0, |s| s.t_secs),
        points,
    });
    for s in flight.samples.iter().step_by(EVERY) {
        let (p, d) = ([s.state[0], s.state[1]], [s.desired[0], s.desired[1]]);
        sink.frame(UavFrame {
            uav_id: uav_id.to_owned(),
            t_secs: s.t_secs,
            desired_xy: d,
            position_xy: p,
            horizon_xy: Vec::new(),
            tau_u_secs: None,
            tau_d_secs: None,
            tracking_error_m: (p[0] - d[0]).hypot(p[1] - d[1]),
            failsafe: s.failsafe != crate::ncs::messages::FailsafeStatus::Off,
        });
    }
}

/// Opens `--rerun`, logs `flights` (id, flight) and closes the stream.
fn log_to_rerun<'a>(
    target: Option<&RerunTarget>,
    flights: impl IntoIterator<Item = (String, &'a FlightResult)>,
) -> anyhow::Result<()> {
    let Some(target) = target else {
        return Ok(());
    };
    let sink = viz::open(Some(target)).context("--rerun")?;
    for (id, flight) in flights {
        log_flight(sink.as_ref(), &id, flight);
    }
    sink.shutdown().context("closing the rerun stream")?;
    Ok(())
}

/// Parses `1-5` or `1,3,7`.
fn parse_seeds(s: &str) -> anyhow::Result<Vec<u64>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        if let Some((a, b)) = part.split_once('-') {
            let (a, b): (u64, u64) = (a.trim().parse()?, b.trim().parse()?);
            if b < a {
                bail!("empty seed range `{part}`");
            }
            out.extend(a..=b);
        } else {
            out.push(part.parse()?);
        }
    }
    if out.is_empty() {
        bail!("no seeds in `{s}`");
    }
    Ok(out)
}

/// A bar that appears only once the run has taken more than a second, on a terminal,
/// and never with `--json`.
struct Progress {
    bar: ProgressBar,
    started: Instant,
    enabled: bool,
    shown: bool,
}

impl Progress {
    fn new(total: u64, json: bool) -> Self {
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden());
        if let Ok(style) = ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} [{elapsed}]") {
            bar.set_style(style);
        }
        Self {
            bar,
            started: Instant::now(),
            enabled: !json && std::io::stderr().is_terminal(),
            shown: false,
        }
    }

    fn step(&mut self, msg: &str) {
        if self.enabled && !self.shown && self.started.elapsed() > Duration::from_secs(1) {
            self.bar.set_draw_target(ProgressDrawTarget::stderr());
            self.shown = true;
        }
        self.bar.set_message(msg.to_string());
        self.bar.inc(1);
    }

    fn finish(self) {
        self.bar.finish_and_clear();
    }
}

fn settings(args: &RunArgs) -> ThesisSettings {
    let mut s = ThesisSettings::default();
    if let Some(e) = args.effects {
        s.effects = e;
    }
    if args.exact {
        s.compensation = crate::ncs::CompensationMode::Exact;
    }
    s
}

fn effects_label(e: &EffectSet) -> String {
    let names: Vec<&str> = e.enabled().iter().map(|n| n.as_str()).collect();
    if names.is_empty() {
        "none".to_string()
    } else {
        names.join(",")
    }
}

fn rmse_json(r: &Rmse) -> serde_json::Value {
    json!({"x_rmse": r.x_rmse, "y_rmse": r.y_rmse, "xy_rmse": r.xy_rmse})
}

fn mean_rmse(rs: &[Rmse]) -> Rmse {
    let n = rs.len().max(1) as f64;
    let x = rs.iter().map(|r| r.x_rmse).sum::<f64>() / n;
    let y = rs.iter().map(|r| r.y_rmse).sum::<f64>() / n;
    let xy = rs.iter().map(|r| r.xy_rmse).sum::<f64>() / n;
    Rmse {
        x_rmse: x,
        y_rmse: y,
        xy_rmse: xy,
    }
}

/// Runs `cloudpilot experiment`.
pub fn run(args: &ExperimentArgs) -> anyhow::Result<()> {
    match &args.which {
        Which::Exp1(a) => run_exp1(a),
        Which::Exp2(a) => run_exp2(a),
    }
}

fn seeds_of(args: &RunArgs) -> anyhow::Result<Vec<u64>> {
    match &args.seeds {
        Some(s) => parse_seeds(s),
        None => Ok(vec![args.seed]),
    }
}

fn window_note() -> String {
    let spec = FlightSpec::thesis(crate::ncs::CompensationMode::None, Default::default(), 0);
    format!(
        "RMSE window: true position vs the circle at every 100 Hz UAV tick from t = {:.0} s to {:.0} s \
         (the first lap — clock sync, first horizons, transient — is left out).",
        spec.rmse_from_secs, spec.duration_secs
    )
}

fn run_exp1(args: &RunArgs) -> anyhow::Result<()> {
    let settings = settings(args);
    let seeds = seeds_of(args)?;
    let mut progress = Progress::new(EXP1_STEPS * seeds.len() as u64, args.json);
    let started = Instant::now();
    let mut outcomes: Vec<(u64, Exp1Outcome)> = Vec::new();
    for &seed in &seeds {
        let out = exp1(&settings, seed, &mut |m| {
            progress.step(&format!("seed {seed}: {m}"))
        })
        .with_context(|| format!("experiment 1, seed {seed}"))?;
        outcomes.push((seed, out));
    }
    progress.finish();
    let elapsed = started.elapsed().as_secs_f64();
    let per_case = |f: fn(&Exp1Outcome) -> &FlightResult| {
        mean_rmse(&outcomes.iter().map(|(_, o)| f(o).rmse).collect::<Vec<_>>())
    };
    let means = [
        (Exp1Case::A, per_case(|o| &o.a)),
        (Exp1Case::B, per_case(|o| &o.b)),
        (Exp1Case::C, per_case(|o| &o.c)),
    ];
    if let Some(dir) = &args.plot {
        let (seed, first) = &outcomes[0];
        plot_exp1(dir, *seed, first)?;
    }
    log_to_rerun(
        args.rerun.as_ref(),
        outcomes.iter().flat_map(|(seed, o)| {
            [("a", &o.a), ("b", &o.b), ("c", &o.c)].map(|(case, f)| (format!("s{seed}-{case}"), f))
        }),
    )?;
    if args.json {
        let mut v = json!({
            "a": rmse_json(&means[0].1),
            "b": rmse_json(&means[1].1),
            "c": rmse_json(&means[2].1),
            "hidden_effects": effects_label(&settings.effects),
            "seeds": seeds,
        });
        if outcomes.len() > 1 {
            v["per_seed"] = outcomes
                .iter()
                .map(|(seed, o)| {
                    json!({"seed": seed, "a": rmse_json(&o.a.rmse), "b": rmse_json(&o.b.rmse), "c": rmse_json(&o.c.rmse)})
                })
                .collect();
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "Experiment 1 — circle r = 0.5 m, T = 10 s, 60 s; τu, τd ~ N(0.5, 0.1) s; MPC H = 20, dt = 0.1 s"
    );
    println!(
        "hidden effects: {}; compensation {:?}; GP trained on a previous flight (case (b) setting, seed + {})",
        effects_label(&settings.effects),
        settings.compensation,
        settings.training_seed_offset
    );
    println!("seeds: {seeds:?} (mean)");
    println!();
    println!(
        "{:<28} {:>9} {:>9} {:>9}   {:>9} {:>9} {:>9}",
        "case", "X-RMSE", "Y-RMSE", "XY-RMSE", "thesis X", "thesis Y", "thesis XY"
    );
    let names = [
        "(a) no compensation",
        "(b) compensation, nominal",
        "(c) compensation, GP",
    ];
    for ((_, m), ((_, t), name)) in means.iter().zip(THESIS_TABLE_5_1.iter().zip(names)) {
        println!(
            "{:<28} {:>9.4} {:>9.4} {:>9.4}   {:>9.4} {:>9.4} {:>9.4}",
            name, m.x_rmse, m.y_rmse, m.xy_rmse, t.x_rmse, t.y_rmse, t.xy_rmse
        );
    }
    println!("(m) {}", window_note());
    println!(
        "(c)/(a) XY = {:.3} (thesis {:.3}); {} flights in {elapsed:.1} s",
        means[2].1.xy_rmse / means[0].1.xy_rmse,
        THESIS_TABLE_5_1[2].1.xy_rmse / THESIS_TABLE_5_1[0].1.xy_rmse,
        4 * seeds.len()
    );
    Ok(())
}

fn run_exp2(args: &RunArgs) -> anyhow::Result<()> {
    let settings = settings(args);
    let seeds = seeds_of(args)?;
    let mut progress = Progress::new(EXP2_STEPS * seeds.len() as u64, args.json);
    let mut outcomes: Vec<(u64, Exp2Outcome)> = Vec::new();
    for &seed in &seeds {
        let out = exp2(&settings, seed, &mut |m| {
            progress.step(&format!("seed {seed}: {m}"))
        })
        .with_context(|| format!("experiment 2, seed {seed}"))?;
        outcomes.push((seed, out));
    }
    progress.finish();
    if let Some(dir) = &args.plot {
        let (seed, first) = &outcomes[0];
        plot_exp2(dir, *seed, first)?;
    }
    log_to_rerun(
        args.rerun.as_ref(),
        outcomes.iter().flat_map(|(seed, o)| {
            [("without", &o.without), ("with", &o.with)]
                .into_iter()
                .flat_map(move |(mode, r)| {
                    r.flights
                        .iter()
                        .enumerate()
                        .map(move |(i, f)| (format!("s{seed}-{mode}-{}", i + 1), f))
                })
        }),
    )?;
    let n = outcomes.len() as f64;
    let summary = |f: fn(&Exp2Outcome) -> &crate::sim::experiment::Exp2Result| {
        let sep = outcomes
            .iter()
            .map(|(_, o)| f(o).separation_rmse)
            .sum::<f64>()
            / n;
        let uavs: Vec<Rmse> = (0..2)
            .map(|i| {
                mean_rmse(
                    &outcomes
                        .iter()
                        .map(|(_, o)| f(o).uavs[i])
                        .collect::<Vec<_>>(),
                )
            })
            .collect();
        (sep, uavs)
    };
    let (sep_wo, uavs_wo) = summary(|o| &o.without);
    let (sep_w, uavs_w) = summary(|o| &o.with);
    if args.json {
        let mut v = json!({
            "without": {"separation_rmse": sep_wo, "uavs": uavs_wo.iter().map(rmse_json).collect::<Vec<_>>()},
            "with": {"separation_rmse": sep_w, "uavs": uavs_w.iter().map(rmse_json).collect::<Vec<_>>()},
            "hidden_effects": effects_label(&settings.effects),
            "seeds": seeds,
        });
        if outcomes.len() > 1 {
            v["per_seed"] = outcomes
                .iter()
                .map(|(seed, o)| json!({"seed": seed, "without": o.without, "with": o.with}))
                .collect();
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "Experiment 2 — two UAVs on the r = 0.5 m circle, centres 0.5 m apart in x; links N(0.5, 0.1) s and N(0.3, 0.05) s"
    );
    println!(
        "hidden effects: {}; seeds {seeds:?} (mean)",
        effects_label(&settings.effects)
    );
    println!();
    println!(
        "{:<34} {:>12} {:>12} {:>16}",
        "", "UAV 1 XY", "UAV 2 XY", "separation RMSE"
    );
    println!(
        "{:<34} {:>12.4} {:>12.4} {:>16.4}",
        "without compensation (nominal)", uavs_wo[0].xy_rmse, uavs_wo[1].xy_rmse, sep_wo
    );
    println!(
        "{:<34} {:>12.4} {:>12.4} {:>16.4}",
        format!("with compensation ({:?}) + GP", settings.compensation),
        uavs_w[0].xy_rmse,
        uavs_w[1].xy_rmse,
        sep_w
    );
    println!(
        "(m) separation error = | |p1 − p2| − 0.5 m |, same window; with/without = {:.3}",
        sep_w / sep_wo
    );
    println!("{}", window_note());
    Ok(())
}

const COLORS: [&str; 3] = ["#d62728", "#1f77b4", "#2ca02c"];

fn write_svg(dir: &Path, name: &str, chart: &Chart<'_>) -> anyhow::Result<()> {
    let path = dir.join(name);
    std::fs::write(&path, chart.to_svg()).with_context(|| format!("writing {}", path.display()))
}

fn path_chart<'a>(title: &'a str, flights: &[(&'a str, &FlightResult)], from: f64) -> Chart<'a> {
    let mut series = Vec::new();
    if let Some((_, f)) = flights.first() {
        series.push(Series {
            label: "desired",
            color: "black",
            dashed: true,
            points: f
                .samples
                .iter()
                .filter(|s| s.t_secs >= from)
                .map(|s| (s.desired[0], s.desired[1]))
                .collect(),
        });
    }
    for (i, (label, f)) in flights.iter().enumerate() {
        series.push(Series {
            label,
            color: COLORS[i % COLORS.len()],
            dashed: false,
            points: f
                .samples
                .iter()
                .filter(|s| s.t_secs >= from)
                .map(|s| (s.state[0], s.state[1]))
                .collect(),
        });
    }
    Chart {
        title,
        x_label: "x [m]",
        y_label: "y [m]",
        equal_aspect: true,
        series,
    }
}

fn plot_exp1(dir: &Path, seed: u64, o: &Exp1Outcome) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let from = FlightSpec::thesis(crate::ncs::CompensationMode::None, Default::default(), 0)
        .rmse_from_secs;
    let cases = [
        ("a", "(a) no compensation", &o.a),
        ("b", "(b) compensation, nominal", &o.b),
        ("c", "(c) compensation, GP", &o.c),
    ];
    for (key, label, f) in cases {
        let title =
            format!("Experiment 1 {label}, seed {seed}: desired vs flown (t ≥ {from:.0} s)");
        write_svg(
            dir,
            &format!("exp1_path_{key}.svg"),
            &path_chart(&title, &[(label, f)], from),
        )?;
    }
    let error = |f: &FlightResult| -> Vec<(f64, f64)> {
        f.samples
            .iter()
            .step_by(5)
            .map(|s| {
                (
                    s.t_secs,
                    ((s.state[0] - s.desired[0]).powi(2) + (s.state[1] - s.desired[1]).powi(2))
                        .sqrt(),
                )
            })
            .collect()
    };
    let title = format!("Experiment 1, seed {seed}: XY tracking error");
    let chart = Chart {
        title: &title,
        x_label: "t [s]",
        y_label: "|p − p_d| [m]",
        equal_aspect: false,
        series: cases
            .iter()
            .enumerate()
            .map(|(i, (_, label, f))| Series {
                label,
                color: COLORS[i],
                dashed: false,
                points: error(f),
            })
            .collect(),
    };
    write_svg(dir, "exp1_error.svg", &chart)
}

/// `| |p1 − p2| − 0.5 |` over time, pairing each UAV-1 sample with UAV 2's nearest.
fn separation_series(a: &FlightResult, b: &FlightResult) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut j = 0;
    for s in a.samples.iter().step_by(5) {
        while j + 1 < b.samples.len()
            && (b.samples[j + 1].t_secs - s.t_secs).abs() <= (b.samples[j].t_secs - s.t_secs).abs()
        {
            j += 1;
        }
        let Some(o) = b.samples.get(j) else { break };
        let d = ((s.state[0] - o.state[0]).powi(2) + (s.state[1] - o.state[1]).powi(2)).sqrt();
        out.push((s.t_secs, (d - 0.5).abs()));
    }
    out
}

fn plot_exp2(dir: &Path, seed: u64, o: &Exp2Outcome) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let from = FlightSpec::thesis(crate::ncs::CompensationMode::None, Default::default(), 0)
        .rmse_from_secs;
    let mut seps = Vec::new();
    for (key, label, r) in [
        ("without", "without compensation", &o.without),
        ("with", "with compensation + GP", &o.with),
    ] {
        let [f1, f2] = r.flights.as_slice() else {
            bail!(
                "experiment 2 returned {} flights, expected 2",
                r.flights.len()
            );
        };
        let title = format!("Experiment 2 {label}, seed {seed} (t ≥ {from:.0} s)");
        let mut chart = path_chart(&title, &[("UAV 1", f1), ("UAV 2", f2)], from);
        // UAV 2's desired circle too.
        chart.series.push(Series {
            label: "desired UAV 2",
            color: "gray",
            dashed: true,
            points: f2
                .samples
                .iter()
                .filter(|s| s.t_secs >= from)
                .map(|s| (s.desired[0], s.desired[1]))
                .collect(),
        });
        write_svg(dir, &format!("exp2_path_{key}.svg"), &chart)?;
        seps.push((label, separation_series(f1, f2)));
    }
    let title = format!("Experiment 2, seed {seed}: separation error");
    let chart = Chart {
        title: &title,
        x_label: "t [s]",
        y_label: "| |p1 − p2| − 0.5 | [m]",
        equal_aspect: false,
        series: seps
            .into_iter()
            .enumerate()
            .map(|(i, (label, points))| Series {
                label,
                color: COLORS[i],
                dashed: false,
                points,
            })
            .collect(),
    };
    write_svg(dir, "exp2_separation.svg", &chart)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_parse_ranges_and_lists() {
        assert_eq!(parse_seeds("1-5").unwrap_or_default(), vec![1, 2, 3, 4, 5]);
        assert_eq!(parse_seeds("1,3, 7").unwrap_or_default(), vec![1, 3, 7]);
        assert_eq!(parse_seeds("2-3,9").unwrap_or_default(), vec![2, 3, 9]);
        assert!(parse_seeds("5-1").is_err());
        assert!(parse_seeds("x").is_err());
        assert!(parse_seeds("").is_err());
    }
}
