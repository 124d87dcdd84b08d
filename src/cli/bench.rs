//! `cloudpilot bench`: the MPC's solve times next to a reference QP solver
//! ([`crate::bench::mpc`]), or with `--service` the live service
//! ([`super::bench_service`]), or with `--operator-stream` what a dashboard receives
//! ([`super::bench_operator`]); prints a table or JSON.

use crate::bench::mpc::{
    BenchDetails, BenchReport, GP_FLIGHT_SECS, GP_INDUCING, LIVE_CHECK_UAVS, measure, scenario,
};

/// Options of `cloudpilot bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Print one JSON object instead of the human-readable table.
    #[arg(long)]
    pub json: bool,
    /// Timed repetitions of the 10 s flight (100 solves each) per model.
    #[arg(long, default_value_t = 20)]
    pub flights: usize,
    /// Benchmark the live service instead of the solver: sessions served at 10 Hz with
    /// simulated UAVs over loopback, tick-to-horizon latency, DB rows/s.
    #[arg(long)]
    pub service: bool,
    /// With `--service`: live GP learning on in every session; reports the refits
    /// finished, the refit interval each session achieved and the sessions flying a GP.
    #[arg(long, requires = "service")]
    pub gp: bool,
    /// Fleet sizes to run with `--service`.
    #[arg(long, value_delimiter = ',', default_values_t = [1, 5, 10, 20, 40])]
    pub uavs: Vec<usize>,
    /// Measured seconds per fleet size with `--service` (after a 5 s warm-up), per
    /// listener kind with `--operator-stream`.
    #[arg(long, default_value_t = 10.0)]
    pub secs: f64,
    /// Benchmark the operator stream instead: bytes/s and messages/s one dashboard
    /// receives (summary only, ten UAVs selected, the unsubscribed firehose) and its
    /// latency beside a stalled listener.
    #[arg(long, conflicts_with = "service")]
    pub operator_stream: bool,
    /// Fleet sizes to run with `--operator-stream`.
    #[arg(long, value_delimiter = ',', default_values_t = [100, 500, 2000])]
    pub stream_uavs: Vec<usize>,
}

/// Runs the benchmark and prints the report.
pub fn run(options: &BenchArgs) -> anyhow::Result<()> {
    if options.service {
        return super::bench_service::run(&options.uavs, options.secs, options.gp, options.json);
    }
    if options.operator_stream {
        return super::bench_operator::run(&options.stream_uavs, options.secs, options.json);
    }
    let (report, details) = measure(options.flights)?;
    if options.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table(&report, &details);
    }
    Ok(())
}

fn print_table(report: &BenchReport, extras: &BenchDetails) {
    println!("scenario: {}", scenario());
    println!(
        "closed loop on the solved model, warm-started; {} timed solves per model",
        extras.solves_per_model
    );
    println!(
        "gp: nominal + sparse VFE residual, M = {GP_INDUCING}, fitted (untimed) on a {GP_FLIGHT_SECS} s simulated flight with quadratic_drag hidden"
    );
    println!();
    println!(
        "nominal   median {:8.2} us   p99 {:8.2} us   (mean {:.2} iterations, {} not converged)",
        report.nominal.median_us,
        report.nominal.p99_us,
        extras.nominal_iterations_mean,
        extras.nominal_not_converged
    );
    match (report.gp.median_us, report.gp.p99_us) {
        (Some(m), Some(p)) => println!(
            "gp (M={GP_INDUCING}) median {m:8.2} us   p99 {p:8.2} us   (mean {:.2} iterations, {} not converged)",
            extras.gp_iterations_mean, extras.gp_not_converged
        ),
        _ => println!(
            "gp (M={GP_INDUCING}) missing: {}",
            report.gp.missing.as_deref().unwrap_or("unknown")
        ),
    }
    println!(
        "reference {}: median {:.2} us ({:.1}x the nominal MPC median), max relative objective difference {:.2e}",
        report.reference.solver,
        report.reference.median_us,
        extras.reference_median_over_nominal,
        report.reference.objective_rel_diff
    );
    println!();
    let mpc_fleet_us = report.nominal.median_us * LIVE_CHECK_UAVS as f64;
    println!(
        "live separation check at {LIVE_CHECK_UAVS} UAVs, per 0.1 s tick (check + alarms, one core), next to {:.0} us of nominal MPC solves for the same fleet ({LIVE_CHECK_UAVS} x median):",
        mpc_fleet_us
    );
    for t in &report.live_check {
        println!(
            "  {:5}  median {:9.1} us   p99 {:9.1} us   (check alone {:.1} us; {:.1}% of the fleet's MPC; {} near pairs, {} examined, {} compared, {} alarms up)",
            t.layout,
            t.median_us,
            t.p99_us,
            t.check_median_us,
            100.0 * t.median_us / mpc_fleet_us,
            t.near_pairs,
            t.examined,
            t.compared,
            t.alarms_active
        );
    }
    match report.sessions_per_core_10hz {
        Some(s) => println!(
            "capacity: {s:.0} UAV sessions per core at 10 Hz (0.1 s / median GP solve; assumes the solve is all the per-session work)"
        ),
        None => println!(
            "capacity: GP missing; on the nominal model {:.0} sessions per core at 10 Hz (0.1 s / median solve; assumes the solve is all the work)",
            extras.nominal_sessions_per_core_10hz
        ),
    }
}
