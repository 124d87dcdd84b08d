//! `cloudpilot serve`, `cloudpilot uav` and `cloudpilot demo`: the live service, a
//! simulated UAV over a real WebSocket, and both together (the main job).
//!
//! Everything here is wiring: the service is [`crate::service`], the simulated UAV
//! [`crate::uav::sim`], the control logic the pure core.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use crate::model::Dynamics;
use crate::model::effects::ModelVersion;
use crate::model::nominal::{NominalModel, NominalParams};
use crate::mpc::MpcSettings;
use crate::ncs::learning::OnlineSettings;
use crate::ncs::planner::{MpcPlanner, Planner};
use crate::ncs::session::SessionSettings;
use crate::service::auth::generate_token;
use crate::service::learning::{LearningConfig, RefitPool};
use crate::service::ncs_session::NcsFactory;
use crate::uav::sim::{SimUavSettings, run_sim_uav};
use crate::service::{self, AppState, ServiceConfig};
use crate::sim::network::LinkSettings;
use crate::sim::plant::{Effects, PlantSettings};
use crate::store::{LogWriter, Store, WriterSettings};
use crate::trajectory::Trajectory;
use crate::viz::{self, RerunTarget, VizSink};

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
    pub effects: Effects,
    /// Stop after this many seconds (default: run until Ctrl-C).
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
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting tokio")
}

/// Reads a model version (`cloudpilot discrepancy --save-model` output).
pub(crate) fn read_model_version(path: &std::path::Path) -> anyhow::Result<ModelVersion> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let version: ModelVersion = serde_json::from_str(&text)
        .with_context(|| format!("parsing the model version {}", path.display()))?;
    anyhow::ensure!(
        version.kind == ModelVersion::KIND,
        "{} is not a model version (kind `{}`, expected `{}`)",
        path.display(),
        version.kind,
        ModelVersion::KIND
    );
    Ok(version)
}

/// The session factory every live session is made by: the thesis's MPC on the nominal
/// model (or on `model`, a nominal + effects version), exact delay compensation,
/// hovering at the origin until told otherwise, with live GP learning available (one
/// background refit worker) and on if `gp_learning`.
pub(crate) fn session_factory(
    model: Option<&ModelVersion>,
    gp_learning: bool,
) -> anyhow::Result<Arc<NcsFactory>> {
    let settings = MpcSettings::default();
    // Fail here, once, rather than in every session.
    MpcPlanner::new(settings.clone()).context("MPC settings")?;
    let (nominal, model): (NominalParams, Arc<dyn Dynamics>) = match model {
        Some(version) => {
            let built = version
                .build(settings.dt_secs)
                .context("the model version")?;
            // The downlink compensator rolls the state forward with first-order
            // steps: give it the model's own time constants.
            let nominal = version.effective_time_constants();
            (nominal, Arc::new(built))
        }
        None => {
            let nominal = NominalParams::default();
            let model = NominalModel::new(nominal, settings.dt_secs).context("nominal model")?;
            (nominal, Arc::new(model))
        }
    };
    Ok(Arc::new(NcsFactory {
        settings: SessionSettings::default(),
        nominal,
        model,
        planner: Arc::new(move || match MpcPlanner::new(settings.clone()) {
            Ok(p) => Box::new(p) as Box<dyn Planner>,
            Err(e) => unreachable!("settings were validated above: {e}"),
        }),
        initial_trajectory: Trajectory::Hover { x_m: 0.0, y_m: 0.0 },
        learning: Some(LearningConfig {
            settings: OnlineSettings::default(),
            pool: RefitPool::new(1, 64).context("starting the GP refit worker")?,
            start_enabled: gp_learning,
        }),
    }))
}

struct Running {
    state: AppState,
    addr: SocketAddr,
    token: String,
    shutdown: CancellationToken,
    server: tokio::task::JoinHandle<std::io::Result<()>>,
    viz: Arc<dyn VizSink>,
}

async fn start_server(args: &ServerArgs, gp_learning_default: bool) -> anyhow::Result<Running> {
    let model = args.model.as_deref().map(read_model_version).transpose()?;
    let store = Store::open(&args.db)
        .await
        .with_context(|| format!("opening the flight log {}", args.db.display()))?;
    let (log, _writer) = LogWriter::spawn(store.clone(), WriterSettings::default());
    let token = args.token.clone().unwrap_or_else(generate_token);
    anyhow::ensure!(
        !token.trim().is_empty(),
        "the operator token must not be empty"
    );
    let config = ServiceConfig {
        web_dir: Some(args.web.clone()),
        ..ServiceConfig::default()
    };
    // Before the store is opened for nothing: a bad target fails the start.
    let viz = viz::open(args.rerun.as_ref()).context("--rerun")?;
    let state = AppState::with_viz(
        config,
        store,
        log,
        &token,
        session_factory(
            model.as_ref(),
            args.gp_learning.unwrap_or(gp_learning_default),
        )?,
        viz.clone(),
    );
    let listener = TcpListener::bind(args.addr)
        .await
        .with_context(|| format!("binding {}", args.addr))?;
    let addr = listener.local_addr().context("reading the bound address")?;
    let shutdown = CancellationToken::new();
    let server = tokio::spawn(service::serve(listener, state.clone(), shutdown.clone()));
    Ok(Running {
        state,
        addr,
        token,
        shutdown,
        server,
        viz,
    })
}

/// Waits for Ctrl-C, or `duration_secs` when given.
async fn wait_for_stop(duration_secs: Option<f64>) {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    match duration_secs {
        Some(secs) => {
            tokio::select! {
                _ = tokio::time::sleep(std::time::Duration::from_secs_f64(secs.max(0.0))) => {}
                _ = ctrl_c => {}
            }
        }
        None => ctrl_c.await,
    }
}

async fn stop_server(running: Running) -> anyhow::Result<()> {
    running.shutdown.cancel();
    running
        .server
        .await
        .context("server task")?
        .context("serving")?;
    running.state.store().close().await;
    // Flushing a file or a viewer connection may block: off the runtime's workers.
    let viz = running.viz;
    let dropped = viz.dropped_messages();
    tokio::task::spawn_blocking(move || viz.shutdown())
        .await
        .context("rerun shutdown")?
        .context("closing the rerun stream")?;
    if dropped > 0 {
        eprintln!("rerun: {dropped} frames dropped (the logger could not keep up)");
    }
    Ok(())
}

/// `cloudpilot serve`.
pub fn serve(args: &ServeArgs) -> anyhow::Result<()> {
    runtime()?.block_on(async {
        let running = start_server(&args.server, false).await?;
        for entry in &args.register {
            let (id, token) = entry
                .split_once(':')
                .with_context(|| format!("--register {entry}: expected ID:TOKEN"))?;
            running
                .state
                .register_uav(id, token)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        println!("serving on http://{}", running.addr);
        println!(
            "dashboard: http://{}/?token={}",
            running.addr, running.token
        );
        wait_for_stop(None).await;
        stop_server(running).await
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
    runtime()?.block_on(async {
        let cancel = CancellationToken::new();
        let flying = tokio::spawn(run_sim_uav(settings, cancel.clone()));
        wait_for_stop(args.duration).await;
        cancel.cancel();
        let report = flying.await.context("UAV task")?.context("flying")?;
        println!(
            "flew {} inner-loop steps over {} connection(s), {} horizons received",
            report.inner_steps, report.connections, report.horizons_received
        );
        Ok(())
    })
}

/// What the demo's n-th UAV flies: its delays, hidden effects and trajectory.
fn demo_uav(n: usize) -> (LinkSettings, &'static str, Trajectory) {
    let column = (n / 3) as f64 * 1.6;
    match n % 3 {
        // The thesis's UAV: its delays, its circle.
        0 => (
            LinkSettings::thesis(),
            "quadratic_drag",
            Trajectory::Circle {
                center_x_m: -1.4 + column,
                center_y_m: 0.0,
                radius_m: 0.5,
                period_secs: 10.0,
                phase_rad: 0.0,
            },
        ),
        1 => (
            LinkSettings::normal(0.3, 0.05),
            "linear_drag,constant_wind",
            Trajectory::Lemniscate {
                center_x_m: 0.2 + column,
                center_y_m: 0.0,
                half_width_m: 0.6,
                period_secs: 16.0,
            },
        ),
        _ => (
            LinkSettings::normal(0.1, 0.02),
            "time_constant",
            Trajectory::Circle {
                center_x_m: 1.8 + column,
                center_y_m: 0.0,
                radius_m: 0.4,
                period_secs: 8.0,
                phase_rad: std::f64::consts::FRAC_PI_2,
            },
        ),
    }
}

/// `cloudpilot demo`: the server, `--uavs` simulated UAVs with different delays and
/// hidden effects, each assigned a trajectory; runs until Ctrl-C or `--duration`.
pub fn demo(args: &DemoArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=50).contains(&args.uavs),
        "--uavs must be between 1 and 50"
    );
    runtime()?.block_on(async {
        let running = start_server(&args.server, true).await?;
        let cancel = CancellationToken::new();
        let mut fleet = Vec::new();
        for n in 0..args.uavs {
            let id = format!("uav-{}", n + 1);
            let token = generate_token();
            let (link, effects, trajectory) = demo_uav(n);
            running
                .state
                .register_uav(&id, &token)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            running
                .state
                .assign_trajectory(&id, trajectory.clone())
                .await
                .map_err(|e| anyhow::anyhow!("assigning {id} its trajectory: {e}"))?;
            let start = trajectory.sample(0.0);
            let settings = SimUavSettings {
                server_url: format!("ws://{}", running.addr),
                uav_id: id.clone(),
                token,
                uplink: link.clone(),
                downlink: link.clone(),
                plant: PlantSettings::with_effects(effects.parse().context("demo effects")?),
                initial_state: [start[0], start[1], 0.0, 0.0],
                seed: n as u64 + 1,
                ..SimUavSettings::default()
            };
            println!(
                "{id}: delay N({}, {}) s each way, hidden effects {effects}",
                link.delay_mean_secs, link.delay_std_secs
            );
            fleet.push(tokio::spawn(run_sim_uav(settings, cancel.clone())));
        }
        println!(
            "dashboard: http://{}/?token={}",
            running.addr, running.token
        );
        wait_for_stop(args.duration).await;
        cancel.cancel();
        for uav in fleet {
            uav.await.context("UAV task")?.context("simulated UAV")?;
        }
        stop_server(running).await?;
        println!("stopped; flights are in {}", args.server.db.display());
        Ok(())
    })
}
