//! `cloudpilot experiment exp1|exp2`: the thesis's Experiments 1 and 2 in virtual time
//! (`sim::experiment::thesis`), over one or more seeds, with a progress bar; prints the
//! report of `sim::experiment::report` (a table beside the thesis's numbers, or JSON)
//! and writes its figures.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::physics::EffectSet;
use crate::sim::experiment::FlightResult;
use crate::sim::experiment::report::{Exp1Report, Exp2Report};
use crate::sim::experiment::thesis::{EXP1_STEPS, EXP2_STEPS, ThesisSettings, exp1, exp2};
use crate::viz::experiment_flight::log_flight;
use crate::viz::{self, RerunTarget};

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
    /// (`uav/s{seed}-{case}/…`): `save:PATH.rrd` or `connect[:URL]` (not in a
    /// `--no-default-features` build).
    #[arg(long, value_name = "TARGET")]
    pub rerun: Option<RerunTarget>,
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

/// Runs `experiment` for every seed with the progress bar; returns (seed, outcome).
fn run_seeds<T, E: std::error::Error + Send + Sync + 'static>(
    args: &RunArgs,
    name: &str,
    steps: u64,
    experiment: impl Fn(u64, &mut dyn FnMut(&str)) -> Result<T, E>,
) -> anyhow::Result<Vec<(u64, T)>> {
    let seeds = seeds_of(args)?;
    let mut progress = Progress::new(steps * seeds.len() as u64, args.json);
    let mut outcomes = Vec::with_capacity(seeds.len());
    for seed in seeds {
        let out = experiment(seed, &mut |m| progress.step(&format!("seed {seed}: {m}")))
            .with_context(|| format!("{name}, seed {seed}"))?;
        outcomes.push((seed, out));
    }
    progress.finish();
    Ok(outcomes)
}

/// Prints the report (JSON or text) and writes the figures.
fn print(
    args: &RunArgs,
    json: serde_json::Value,
    text: String,
    figures: impl FnOnce() -> Vec<crate::figure::Figure>,
) -> anyhow::Result<()> {
    if let Some(dir) = &args.plot {
        super::write_figures(dir, &figures())?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        print!("{text}");
    }
    Ok(())
}

fn run_exp1(args: &RunArgs) -> anyhow::Result<()> {
    let settings = settings(args);
    let started = Instant::now();
    let outcomes = run_seeds(args, "experiment 1", EXP1_STEPS, |seed, progress| {
        exp1(&settings, seed, progress)
    })?;
    let elapsed_secs = started.elapsed().as_secs_f64();
    log_to_rerun(
        args.rerun.as_ref(),
        outcomes.iter().flat_map(|(seed, o)| {
            [("a", &o.a), ("b", &o.b), ("c", &o.c)].map(|(case, f)| (format!("s{seed}-{case}"), f))
        }),
    )?;
    let report = Exp1Report::new(&settings, &outcomes)?;
    let text = format!("{}run in {elapsed_secs:.1} s\n", report.text());
    print(args, report.json(), text, || report.figures())
}

fn run_exp2(args: &RunArgs) -> anyhow::Result<()> {
    let settings = settings(args);
    let outcomes = run_seeds(args, "experiment 2", EXP2_STEPS, |seed, progress| {
        exp2(&settings, seed, progress)
    })?;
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
    let report = Exp2Report::new(&settings, &outcomes)?;
    print(args, report.json(), report.text(), || report.figures())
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
