//! `cloudpilot <subcommand>`: the command-line entry point. It lists the subcommands (clap)
//! and dispatches to `cloudpilot::cli`, where each one's arguments and printing are.

use clap::{Parser, Subcommand};

/// Cloud GP-MPC for fleets of UAVs, with packet-based network delay compensation.
#[derive(Debug, Parser)]
#[command(name = "cloudpilot", version, about)]
struct Cli {
    /// Log lines on stderr as `text` or `json` (filtered by `RUST_LOG`, default `info`).
    #[arg(long, global = true, value_enum, default_value_t = cloudpilot::logging::LogFormat::Text)]
    log_format: cloudpilot::logging::LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The main job: the server, simulated UAVs with network delays and hidden effects,
    /// and the dashboard, on an embedded SQLite flight log.
    Demo(cloudpilot::cli::serve::DemoArgs),
    /// Run the fleet service: UAV WebSockets, REST API, operator streams, dashboard.
    Serve(cloudpilot::cli::serve::ServeArgs),
    /// A simulated UAV (truth plant + UAV client + emulated delays) over a real WebSocket.
    Uav(cloudpilot::cli::serve::UavArgs),
    /// Many simulated UAVs flown in shards against a server: the load generator
    /// `bench --service` runs as a separate process.
    Swarm(cloudpilot::cli::swarm::SwarmArgs),
    /// Fly the simulated truth UAV (with hidden effects) and record a flight CSV.
    Record(cloudpilot::cli::record::RecordArgs),
    /// Time the MPC solver on the standard circle scenario, next to a reference QP solver.
    Bench(cloudpilot::cli::bench::BenchArgs),
    /// Fit the sparse GP residual on a flight (CSV or PX4 log) and report held-out prediction errors.
    Learn(cloudpilot::cli::learn::LearnArgs),
    /// Find where the model and a measured flight disagree, name the missing effects,
    /// and show the gap shrink.
    Discrepancy(cloudpilot::cli::discrepancy::DiscrepancyArgs),
    /// Store a real flight log (a PX4 ULog's stretches, or a flight CSV) as flights.
    Import(cloudpilot::cli::import::ImportArgs),
    /// Write a stored flight as a rerun recording (.rrd), as the live stream logs it.
    Export(cloudpilot::cli::export::ExportArgs),
    /// Reproduce the thesis's Experiments 1 and 2 in virtual time (MPC, delays, GP).
    Experiment(cloudpilot::cli::experiment::ExperimentArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    cloudpilot::logging::init(cli.log_format)?;
    match cli.command {
        Command::Demo(args) => cloudpilot::cli::serve::demo(&args),
        Command::Serve(args) => cloudpilot::cli::serve::serve(&args),
        Command::Uav(args) => cloudpilot::cli::serve::uav(&args),
        Command::Swarm(args) => cloudpilot::cli::swarm::run(&args),
        Command::Record(args) => cloudpilot::cli::record::run(&args),
        Command::Bench(args) => cloudpilot::cli::bench::run(&args),
        Command::Learn(args) => cloudpilot::cli::learn::run(&args),
        Command::Discrepancy(args) => cloudpilot::cli::discrepancy::run(&args),
        Command::Import(args) => cloudpilot::cli::import::run(&args),
        Command::Export(args) => cloudpilot::cli::export::run(&args),
        Command::Experiment(args) => cloudpilot::cli::experiment::run(&args),
    }
}
