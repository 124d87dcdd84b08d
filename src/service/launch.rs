//! A whole server from its settings, and its orderly stop: the flight log (SQLite file
//! and writer task), the session factory (the thesis's MPC, [`NcsFactory::mpc`], with
//! one background GP refit worker), the visualisation sink, the listener and the
//! [`super::serve`] task. `cloudpilot serve`, `cloudpilot demo` and the service
//! benchmark all start servers through here.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use tokio::net::TcpListener;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::model::effects::ModelVersion;
use crate::ncs::learning::OnlineSettings;
use crate::store::{LogWriter, Store, StoreError, WriterSettings};
use crate::trajectory::TrajectoryLimits;
use crate::viz::{self, RerunTarget, VizError, VizSink};

use super::auth::{TokenError, check_token_form, generate_token};
use super::error::ApiError;
use super::learning::{LearningConfig, RefitPool};
use super::limits::EdgeLimits;
use super::ncs_session::{FactoryError, NcsFactory};
use super::separation::SeparationConfig;
use super::state::{AppState, ServiceConfig};
use crate::separation::SeparationError;

/// How to start a server.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerSettings {
    /// Address to listen on; port 0 picks a free one ([`RunningServer::addr`] says which).
    pub addr: SocketAddr,
    /// The SQLite flight log (created if missing; WAL mode).
    pub db: PathBuf,
    /// The operator token; `None`: a fresh one is generated.
    pub token: Option<String>,
    /// Directory to serve the dashboard from; `None`: the copy built into the binary.
    pub web_dir: Option<PathBuf>,
    /// Where every UAV's frames and paths are streamed (rerun), if anywhere.
    pub rerun: Option<RerunTarget>,
    /// The model version every session flies; `None`: the nominal model.
    pub model: Option<ModelVersion>,
    /// Whether sessions start with live GP learning on.
    pub gp_learning: bool,
    /// UAVs registered at start, `(id, token)`, after those the flight log's registry
    /// already holds (a known id gets the new token).
    pub register: Vec<(String, String)>,
    /// Limits at the edge (connections, timeouts, body size, wrong-token throttle).
    pub edge: EdgeLimits,
    /// Limits every assigned trajectory must respect: the geofence and the speed limit.
    pub trajectory_limits: TrajectoryLimits,
    /// Separation between the UAVs: d_min, margins, resolution on or off.
    pub separation: SeparationConfig,
}

impl ServerSettings {
    /// A server on a free loopback port with flight log `db` and operator token
    /// `token`, the rest at its defaults: the built-in dashboard, no rerun, the nominal
    /// model, learning off, nobody pre-registered, the default limits and separation.
    pub fn loopback(db: PathBuf, token: &str) -> Self {
        Self {
            addr: ([127, 0, 0, 1], 0).into(),
            db,
            token: Some(token.to_owned()),
            web_dir: None,
            rerun: None,
            model: None,
            gp_learning: false,
            register: Vec::new(),
            edge: EdgeLimits::default(),
            trajectory_limits: TrajectoryLimits::default(),
            separation: SeparationConfig::default(),
        }
    }
}

/// Why a server could not start or stop cleanly.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The operator token breaks the token rules (`auth::check_token_form`).
    #[error("the operator token (--token or CLOUDPILOT_TOKEN): {0}")]
    OperatorToken(TokenError),
    /// The separation settings are out of range.
    #[error("separation settings: {0}")]
    Separation(#[from] SeparationError),
    /// The visualisation target could not be opened.
    #[error("opening the visualisation stream: {0}")]
    Viz(#[source] VizError),
    /// The flight log could not be opened.
    #[error("opening the flight log {path}: {source}")]
    Store {
        /// The database file.
        path: PathBuf,
        /// Why.
        source: StoreError,
    },
    /// The session factory could not be built (MPC settings, model version).
    #[error("the session factory: {0}")]
    Factory(#[from] FactoryError),
    /// The GP refit worker thread could not be started.
    #[error("starting the GP refit worker: {0}")]
    RefitPool(#[source] std::io::Error),
    /// The address could not be bound.
    #[error("binding {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// The UAV registry stored in the flight log could not be restored.
    #[error("restoring the UAV registry: {0}")]
    Restore(#[source] ApiError),
    /// A UAV given in the settings could not be registered.
    #[error("registering UAV `{id}`: {source}")]
    Register {
        /// The UAV.
        id: String,
        /// Why.
        source: ApiError,
    },
    /// Serving failed.
    #[error("serving: {0}")]
    Serve(#[source] std::io::Error),
    /// The server task ended abnormally (panicked or was cancelled).
    #[error("the server task failed: {0}")]
    Task(#[from] tokio::task::JoinError),
    /// The visualisation stream did not close cleanly.
    #[error("closing the visualisation stream: {0}")]
    VizShutdown(#[source] VizError),
}

/// A server running on its own task.
pub struct RunningServer {
    state: AppState,
    addr: SocketAddr,
    token: String,
    shutdown: CancellationToken,
    server: JoinHandle<std::io::Result<()>>,
    viz: Arc<dyn VizSink>,
}

/// What stopping a server reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StopReport {
    /// Visualisation frames and paths dropped because the sink could not keep up.
    pub viz_dropped: u64,
}

impl RunningServer {
    /// Opens the flight log, builds the MPC session factory, opens the viz sink, binds
    /// the address, registers the UAVs given and starts serving. Must run inside a
    /// multi-threaded tokio runtime.
    pub async fn start(settings: &ServerSettings) -> Result<Self, LaunchError> {
        let token = settings.token.clone().unwrap_or_else(generate_token);
        check_token_form(&token).map_err(LaunchError::OperatorToken)?;
        settings.separation.validate()?;
        // Before the store is opened for nothing: a bad target fails the start.
        let viz = viz::open(settings.rerun.as_ref()).map_err(LaunchError::Viz)?;
        let learning = LearningConfig {
            settings: OnlineSettings::default(),
            pool: RefitPool::new(1, 64).map_err(LaunchError::RefitPool)?,
            start_enabled: settings.gp_learning,
        };
        let factory = NcsFactory::mpc(settings.model.as_ref(), Some(learning))?;
        let store = Store::open(&settings.db)
            .await
            .map_err(|source| LaunchError::Store {
                path: settings.db.clone(),
                source,
            })?;
        let (log, _writer) = LogWriter::spawn(store.clone(), WriterSettings::default());
        let config = ServiceConfig {
            web_dir: settings.web_dir.clone(),
            edge: settings.edge.clone(),
            limits: settings.trajectory_limits,
            separation: settings.separation,
            ..ServiceConfig::default()
        };
        let state = AppState::with_viz(config, store, log, &token, Arc::new(factory), viz.clone());
        state
            .restore_registry()
            .await
            .map_err(LaunchError::Restore)?;
        let listener =
            TcpListener::bind(settings.addr)
                .await
                .map_err(|source| LaunchError::Bind {
                    addr: settings.addr,
                    source,
                })?;
        let addr = listener.local_addr().map_err(|source| LaunchError::Bind {
            addr: settings.addr,
            source,
        })?;
        let shutdown = CancellationToken::new();
        let server = tokio::spawn(super::serve(listener, state.clone(), shutdown.clone()));
        let running = Self {
            state,
            addr,
            token,
            shutdown,
            server,
            viz,
        };
        for (id, token) in &settings.register {
            if let Err(source) = running.state.register_uav(id, token).await {
                let _ = running.stop().await;
                return Err(LaunchError::Register {
                    id: id.clone(),
                    source,
                });
            }
        }
        Ok(running)
    }

    /// The service state (registry, store, metrics).
    pub fn state(&self) -> &AppState {
        &self.state
    }

    /// The address the server listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The operator token.
    pub fn token(&self) -> &str {
        &self.token
    }

    /// The dashboard's URL, with the operator token.
    pub fn dashboard_url(&self) -> String {
        format!("http://{}/?token={}", self.addr, self.token)
    }

    /// Stops in order: every session and connection (their flights are ended), the
    /// log is flushed, the store closed, the visualisation stream flushed and closed.
    pub async fn stop(self) -> Result<StopReport, LaunchError> {
        self.shutdown.cancel();
        self.server.await?.map_err(LaunchError::Serve)?;
        self.state.store().close().await;
        // Flushing a file or a viewer connection may block: off the runtime's workers.
        let viz = self.viz;
        let viz_dropped = viz.dropped_messages();
        tokio::task::spawn_blocking(move || viz.shutdown())
            .await?
            .map_err(LaunchError::VizShutdown)?;
        Ok(StopReport { viz_dropped })
    }
}
