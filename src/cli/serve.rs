//! `cloudpilot serve`, `cloudpilot uav` and `cloudpilot demo`: their arguments, and what
//! they print. The server is [`crate::service::launch`], the simulated UAV
//! [`crate::uav::sim`], the demo fleet [`crate::demo`].

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;

use super::{read_model_version, runtime};
use crate::demo::Demo;
use crate::physics::EffectSet;
use crate::service::launch::{RunningServer, ServerSettings, StopReport};
use crate::shutdown::stop_signal_or_after;
use crate::sim::network::LinkSettings;
use crate::sim::plant::PlantSettings;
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
    /// Directory of the dashboard served at `/`.
    #[arg(long, default_value = "web")]
    pub web: PathBuf,
    /// Stream every UAV's desired path, flown path, predicted horizon, delays and
    /// tracking error to rerun: `save:PATH.rrd` or `connect[:URL]` (needs a build with
    /// `--features rerun`).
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
    #[arg(long)]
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
    #[arg(long)]
    pub duration: Option<f64>,
}

impl ServerArgs {
    /// The server these arguments ask for (reads `--model`); `gp_learning_default` when
    /// `--gp-learning` is not given.
    fn settings(
        &self,
        gp_learning_default: bool,
        register: Vec<(String, String)>,
    ) -> anyhow::Result<ServerSettings> {
        Ok(ServerSettings {
            addr: self.addr,
            db: self.db.clone(),
            token: self.token.clone(),
            web_dir: Some(self.web.clone()),
            rerun: self.rerun.clone(),
            model: self.model.as_deref().map(read_model_version).transpose()?,
            gp_learning: self.gp_learning.unwrap_or(gp_learning_default),
            register,
        })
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
    let settings = args.server.settings(false, register)?;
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
    let settings = args.server.settings(true, Vec::new())?;
    runtime()?.block_on(async {
        let demo = Demo::start(&settings, args.uavs)
            .await
            .context("starting the demo")?;
        for uav in demo.uavs() {
            println!(
                "{}: delay N({}, {}) s each way, hidden effects {}",
                uav.id, uav.link.delay_mean_secs, uav.link.delay_std_secs, uav.effects
            );
        }
        println!("dashboard: {}", demo.server().dashboard_url());
        stop_signal_or_after(args.duration).await;
        print_stop(demo.stop().await.context("stopping the demo")?);
        println!("stopped; flights are in {}", args.server.db.display());
        Ok(())
    })
}
