//! `cloudpilot <subcommand>`: the command-line entry point. Argument parsing only; the
//! work is in `cloudpilot::cli`.

use clap::{Parser, Subcommand};

/// Cloud GP-MPC for fleets of UAVs, with packet-based network delay compensation.
#[derive(Debug, Parser)]
#[command(name = "cloudpilot", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Fly the simulated truth UAV (with hidden effects) and record a flight CSV.
    Record(cloudpilot::cli::record::RecordArgs),
    /// Time the MPC solver on the standard circle scenario, next to a reference QP solver.
    Bench(cloudpilot::cli::bench::BenchArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Record(args) => cloudpilot::cli::record::run(&args),
        Command::Bench(args) => cloudpilot::cli::bench::run(&args),
    }
}
