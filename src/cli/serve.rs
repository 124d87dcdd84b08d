//! `cloudpilot serve`, `cloudpilot uav` and `cloudpilot demo`: their arguments, and what
//! they print. The server is [`crate::service::launch`], the simulated UAV
//! [`crate::uav::sim`], the demo fleet [`crate::demo`].

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;

use super::{read_model_version, runtime};
use crate::demo::{CELL_PITCH_M, Demo, DemoGrid};
use crate::physics::EffectSet;
use crate::separation::SeparationSettings;
use crate::service::launch::{RunningServer, ServerSettings, StopReport};
use crate::service::limits::EdgeLimits;
use crate::service::separation::SeparationConfig;
use crate::shutdown::stop_signal_or_after;
use crate::sim::network::LinkSettings;
use crate::sim::plant::PlantSettings;
use crate::trajectory::TrajectoryLimits;
use crate::uav::sim::{SimUavSettings, fly_until};
use crate::viz::RerunTarget;

/// Environment variable that sets the operator token when `--token` is not given.
pub const TOKEN_ENV: &str = "CLOUDPILOT_TOKEN";

/// Arguments shared by `serve` and `demo`.
#[derive(Debug, Clone, clap::Args)]
pub struct ServerArgs {
    /// Address to listen on; port 0 picks a free one (the URL printed says which).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// SQLite flight log (created if missing; WAL mode).
    #[arg(long, default_value = "cloudpilot.db")]
    pub db: PathBuf,
    /// Operator token for REST, the dashboard and operator WebSockets. Default: the
    /// CLOUDPILOT_TOKEN environment variable, else a fresh one is generated and printed.
    #[arg(long, env = TOKEN_ENV, hide_env_values = true)]
    pub token: Option<String>,
    /// Serve the dashboard from this directory (e.g. the checkout's `web`, to see edits
    /// on reload) instead of the copy built into the binary.
    #[arg(long, value_name = "DIR")]
    pub web: Option<PathBuf>,
    /// Stream every UAV's desired path, flown path, predicted horizon, delays and
    /// tracking error to rerun: `save:PATH.rrd` or `connect[:URL]` (not in a
    /// `--no-default-features` build).
    #[arg(long, value_name = "TARGET")]
    pub rerun: Option<RerunTarget>,
    /// Fly every session on a saved model version (nominal + named effects, as
    /// `cloudpilot discrepancy --save-model` writes) instead of the nominal model; live
    /// GP learning then learns only what it leaves.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// Whether sessions start with live GP learning on (operators can toggle it per
    /// UAV). Default: off for `serve`, on for `demo`.
    #[arg(long, value_name = "true|false", action = clap::ArgAction::Set)]
    pub gp_learning: Option<bool>,
    /// Half-width of the square geofence around the origin, m: every assigned
    /// trajectory stays within |x|, |y| ≤ this. Default: 5 for `serve`; for `demo`,
    /// sized to hold the fleet's grid.
    #[arg(long, value_name = "HALF_WIDTH_M", value_parser = parse_geofence)]
    pub geofence: Option<f64>,
    #[command(flatten)]
    pub edge: EdgeArgs,
    /// Minimum separation between two UAVs before their tracking-error margins, m:
    /// assignments that come closer are refused (409) and predicted losses raise alarms.
    #[arg(long, value_name = "M", default_value_t = SeparationSettings::default().d_min_m)]
    pub separation_m: f64,
    /// Resolve predicted losses of separation: the lower-priority UAV of the pair holds
    /// its position until the conflict clears, then resumes its trajectory.
    #[arg(long)]
    pub separation_resolve: bool,
}

/// The limits at the server's edge an operator sets (defaults: `EdgeLimits`).
#[derive(Debug, Clone, clap::Args)]
pub struct EdgeArgs {
    /// Open TCP connections at most (HTTP and WebSocket); past it: 503.
    #[arg(long, default_value_t = EdgeLimits::default().max_connections)]
    pub max_connections: usize,
    /// Open TCP connections from one client address at most; past it: 503.
    #[arg(long, default_value_t = EdgeLimits::default().max_connections_per_ip)]
    pub max_connections_per_ip: usize,
    /// Open sockets of one UAV at most; past it: 429.
    #[arg(long, default_value_t = EdgeLimits::default().max_sockets_per_uav)]
    pub max_sockets_per_uav: usize,
    /// Seconds a connection has to send a request's headers (also the keep-alive idle time).
    #[arg(long, value_name = "SECS", value_parser = parse_secs, default_value = "10")]
    pub header_timeout: Duration,
    /// Seconds a UAV socket has to send `hello`.
    #[arg(long, value_name = "SECS", value_parser = parse_secs, default_value = "10")]
    pub hello_timeout: Duration,
    /// Seconds without a frame after which a UAV socket is closed (the session stays).
    #[arg(long, value_name = "SECS", value_parser = parse_secs, default_value = "10")]
    pub uav_idle_timeout: Duration,
    /// Wrong tokens from one address, within `--auth-failure-window`, that lock it out.
    #[arg(long, default_value_t = EdgeLimits::default().auth_failures)]
    pub auth_failures: u32,
    /// Seconds the wrong tokens are counted over.
    #[arg(long, value_name = "SECS", value_parser = parse_secs, default_value = "60")]
    pub auth_failure_window: Duration,
    /// Seconds a locked-out address is answered 429.
    #[arg(long, value_name = "SECS", value_parser = parse_secs, default_value = "60")]
    pub auth_lockout: Duration,
    /// Largest REST request body, bytes; past it: 413.
    #[arg(long, default_value_t = EdgeLimits::default().max_body_bytes)]
    pub max_body_bytes: usize,
    /// Frames per second a UAV may send, sustained; past it frames are dropped.
    #[arg(long, value_name = "HZ", default_value_t = EdgeLimits::default().uav_inbound_rate_hz)]
    pub uav_inbound_rate: f64,
    /// Frames a UAV may send at once after a quiet spell.
    #[arg(long, default_value_t = EdgeLimits::default().uav_inbound_burst)]
    pub uav_inbound_burst: u32,
    /// Dropped frames within `--uav-inbound-abuse-window` that close the socket (1008).
    #[arg(long, default_value_t = EdgeLimits::default().uav_inbound_abuse_drops)]
    pub uav_inbound_abuse_drops: u32,
    /// Seconds the dropped frames are counted over.
    #[arg(long, value_name = "SECS", value_parser = parse_secs, default_value = "10")]
    pub uav_inbound_abuse_window: Duration,
}

impl EdgeArgs {
    fn limits(&self) -> anyhow::Result<EdgeLimits> {
        for (flag, n) in [
            ("--max-connections", self.max_connections),
            ("--max-connections-per-ip", self.max_connections_per_ip),
            ("--max-sockets-per-uav", self.max_sockets_per_uav),
            ("--auth-failures", self.auth_failures as usize),
            ("--max-body-bytes", self.max_body_bytes),
            ("--uav-inbound-burst", self.uav_inbound_burst as usize),
            (
                "--uav-inbound-abuse-drops",
                self.uav_inbound_abuse_drops as usize,
            ),
        ] {
            anyhow::ensure!(n > 0, "{flag} must be at least 1");
        }
        anyhow::ensure!(
            self.uav_inbound_rate.is_finite() && self.uav_inbound_rate > 0.0,
            "--uav-inbound-rate must be a positive number of frames per second"
        );
        Ok(EdgeLimits {
            max_body_bytes: self.max_body_bytes,
            max_connections: self.max_connections,
            max_connections_per_ip: self.max_connections_per_ip,
            max_sockets_per_uav: self.max_sockets_per_uav,
            header_timeout: self.header_timeout,
            hello_timeout: self.hello_timeout,
            uav_idle_timeout: self.uav_idle_timeout,
            auth_failures: self.auth_failures,
            auth_failure_window: self.auth_failure_window,
            auth_lockout: self.auth_lockout,
            uav_inbound_rate_hz: self.uav_inbound_rate,
            uav_inbound_burst: self.uav_inbound_burst,
            uav_inbound_abuse_drops: self.uav_inbound_abuse_drops,
            uav_inbound_abuse_window: self.uav_inbound_abuse_window,
        })
    }
}

/// A positive, finite number of seconds.
fn parse_secs(text: &str) -> Result<Duration, String> {
    let secs: f64 = text
        .parse()
        .map_err(|e| format!("not a number of seconds: {e}"))?;
    if !(secs > 0.0 && secs <= 86_400.0) {
        return Err("must be in (0, 86400] seconds".into());
    }
    Duration::try_from_secs_f64(secs).map_err(|e| e.to_string())
}

/// Longest `--duration` accepted, s (a year).
const MAX_RUN_SECS: f64 = 365.0 * 86_400.0;

/// A run time in seconds: positive, finite, at most a year.
fn parse_run_secs(text: &str) -> Result<f64, String> {
    let secs: f64 = text
        .parse()
        .map_err(|e| format!("not a number of seconds: {e}"))?;
    if !(secs > 0.0 && secs <= MAX_RUN_SECS) {
        return Err(format!("must be in (0, {MAX_RUN_SECS}] seconds"));
    }
    Ok(secs)
}

/// A geofence half-width: a positive, finite number of metres.
fn parse_geofence(text: &str) -> Result<f64, String> {
    let m: f64 = text
        .parse()
        .map_err(|e| format!("not a number of metres: {e}"))?;
    if !(m > 0.0 && m <= 100_000.0) {
        return Err("must be in (0, 100000] m".into());
    }
    Ok(m)
}

/// Arguments of `cloudpilot serve`.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    #[command(flatten)]
    pub server: ServerArgs,
    /// Register a UAV at start-up, `ID:TOKEN` (repeatable). UAVs can also be registered
    /// over REST (`POST /api/uavs`).
    #[arg(long = "register", value_name = "ID:TOKEN")]
    pub register: Vec<String>,
}

/// Arguments of `cloudpilot uav`.
#[derive(Debug, clap::Args)]
pub struct UavArgs {
    /// Server base URL, `ws://HOST:PORT`.
    #[arg(long)]
    pub server: String,
    /// This UAV's id.
    #[arg(long)]
    pub id: String,
    /// This UAV's token.
    #[arg(long, env = "CLOUDPILOT_UAV_TOKEN", hide_env_values = true)]
    pub token: String,
    /// Mean of the emulated one-way delay, each direction, s.
    #[arg(long, default_value_t = 0.0)]
    pub delay_mean: f64,
    /// Standard deviation of the emulated one-way delay, s.
    #[arg(long, default_value_t = 0.0)]
    pub delay_std: f64,
    /// Hidden effects of the simulated UAV (same spec as `record`).
    #[arg(long, default_value = "none")]
    pub effects: EffectSet,
    /// Stop after this many seconds (default: run until Ctrl-C or SIGTERM).
    #[arg(long, value_name = "SECS", value_parser = parse_run_secs)]
    pub duration: Option<f64>,
    /// Seed of the emulated links and the measurement noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Arguments of `cloudpilot demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    #[command(flatten)]
    pub server: ServerArgs,
    /// Number of simulated UAVs.
    #[arg(long, default_value_t = 3)]
    pub uavs: usize,
    /// Stop after this many seconds (default: run until Ctrl-C or SIGTERM).
    #[arg(long, value_name = "SECS", value_parser = parse_run_secs)]
    pub duration: Option<f64>,
}

impl ServerArgs {
    /// The server these arguments ask for (reads `--model`); `gp_learning_default` when
    /// `--gp-learning` is not given, `geofence_default_m` when `--geofence` is not.
    fn settings(
        &self,
        gp_learning_default: bool,
        geofence_default_m: f64,
        register: Vec<(String, String)>,
    ) -> anyhow::Result<ServerSettings> {
        Ok(ServerSettings {
            addr: self.addr,
            db: self.db.clone(),
            token: self.token.clone(),
            web_dir: self.web.clone(),
            rerun: self.rerun.clone(),
            model: self.model.as_deref().map(read_model_version).transpose()?,
            gp_learning: self.gp_learning.unwrap_or(gp_learning_default),
            register,
            edge: self.edge.limits()?,
            trajectory_limits: TrajectoryLimits {
                geofence_half_width_m: self.geofence.unwrap_or(geofence_default_m),
                ..TrajectoryLimits::default()
            },
            separation: self.separation()?,
        })
    }

    fn separation(&self) -> anyhow::Result<SeparationConfig> {
        let config = SeparationConfig {
            settings: SeparationSettings {
                d_min_m: self.separation_m,
                ..SeparationSettings::default()
            },
            resolve: self.separation_resolve,
            ..SeparationConfig::default()
        };
        config
            .validate()
            .with_context(|| format!("--separation-m {}", self.separation_m))?;
        Ok(config)
    }
}

fn print_stop(report: StopReport) {
    if report.viz_dropped > 0 {
        eprintln!(
            "rerun: {} frames dropped (the logger could not keep up)",
            report.viz_dropped
        );
    }
}

/// `cloudpilot serve`.
pub fn serve(args: &ServeArgs) -> anyhow::Result<()> {
    let register = args
        .register
        .iter()
        .map(|entry| {
            entry
                .split_once(':')
                .map(|(id, token)| (id.to_owned(), token.to_owned()))
                .with_context(|| format!("--register {entry}: expected ID:TOKEN"))
        })
        .collect::<anyhow::Result<_>>()?;
    let settings = args.server.settings(
        false,
        TrajectoryLimits::default().geofence_half_width_m,
        register,
    )?;
    runtime()?.block_on(async {
        let server = RunningServer::start(&settings)
            .await
            .context("starting the server")?;
        println!("serving on http://{}", server.addr());
        println!("dashboard: {}", server.dashboard_url());
        stop_signal_or_after(None).await;
        print_stop(server.stop().await.context("stopping the server")?);
        Ok(())
    })
}

/// `cloudpilot uav`.
pub fn uav(args: &UavArgs) -> anyhow::Result<()> {
    let link = LinkSettings::normal(args.delay_mean, args.delay_std);
    let settings = SimUavSettings {
        server_url: args.server.clone(),
        uav_id: args.id.clone(),
        token: args.token.clone(),
        uplink: link.clone(),
        downlink: link,
        plant: PlantSettings::with_effects(args.effects),
        seed: args.seed,
        ..SimUavSettings::default()
    };
    let report = runtime()?
        .block_on(fly_until(settings, stop_signal_or_after(args.duration)))
        .context("flying")?;
    println!(
        "flew {} inner-loop steps over {} connection(s), {} horizons received",
        report.inner_steps, report.connections, report.horizons_received
    );
    Ok(())
}

/// `cloudpilot demo`.
pub fn demo(args: &DemoArgs) -> anyhow::Result<()> {
    let grid = DemoGrid::for_fleet(args.uavs);
    let settings = args
        .server
        .settings(true, grid.geofence_half_width_m(), Vec::new())?;
    println!(
        "{} UAVs on a {}×{} grid, {} m apart; geofence |x|, |y| ≤ {} m",
        args.uavs,
        grid.columns,
        grid.rows,
        CELL_PITCH_M,
        settings.trajectory_limits.geofence_half_width_m
    );
    runtime()?.block_on(async {
        let demo = Demo::start(&settings, args.uavs)
            .await
            .context("starting the demo")?;
        // A fleet's first UAVs show the three kinds; the rest repeat them.
        const LISTED: usize = 9;
        for uav in demo.uavs().iter().take(LISTED) {
            println!(
                "{}: delay N({}, {}) s each way, hidden effects {}",
                uav.id, uav.link.delay_mean_secs, uav.link.delay_std_secs, uav.effects
            );
        }
        if demo.uavs().len() > LISTED {
            println!("... and {} more like them", demo.uavs().len() - LISTED);
        }
        println!("dashboard: {}", demo.server().dashboard_url());
        stop_signal_or_after(args.duration).await;
        print_stop(demo.stop().await.context("stopping the demo")?);
        println!("stopped; flights are in {}", args.server.db.display());
        Ok(())
    })
}

#[cfg(test)]
mod edge_flag_tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        edge: EdgeArgs,
    }

    /// The flags' defaults are `EdgeLimits::default()` (the durations are written as
    /// strings in the attributes, so this keeps the two in step).
    #[test]
    fn edge_flag_defaults_are_the_edge_limits_defaults() {
        let cli = Cli::try_parse_from(["serve"]).unwrap();
        assert_eq!(cli.edge.limits().unwrap(), EdgeLimits::default());
        let cli = Cli::try_parse_from(["serve", "--hello-timeout", "2.5"]).unwrap();
        assert_eq!(cli.edge.hello_timeout, Duration::from_millis(2500));
        for bad in ["0", "-1", "nan", "1e9"] {
            assert!(Cli::try_parse_from(["serve", "--uav-idle-timeout", bad]).is_err());
        }
        let zero = Cli::try_parse_from(["serve", "--max-connections", "0"]).unwrap();
        assert!(zero.edge.limits().is_err());
        for bad in ["0", "-5", "NaN", "inf"] {
            let flag = format!("--uav-inbound-rate={bad}");
            let cli = Cli::try_parse_from(["serve", flag.as_str()]).unwrap();
            assert!(cli.edge.limits().is_err(), "--uav-inbound-rate {bad}");
        }
    }

    /// `--duration` of `uav` and `demo`: a number that could not be waited for (it
    /// would panic the timer) is refused by the parser.
    #[test]
    fn run_durations_are_positive_finite_and_bounded() {
        assert_eq!(parse_run_secs("2.5"), Ok(2.5));
        for bad in ["0", "-1", "nan", "inf", "1e300", "soon"] {
            assert!(parse_run_secs(bad).is_err(), "{bad}");
        }
    }
}
