//! `cloudpilot demo`, the main job: a server and a fleet of simulated UAVs over real
//! WebSockets, each with its own network delays, hidden effects and trajectory (the
//! thesis's UAV first), flying until stopped.

use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::service::ApiError;
use crate::service::auth::generate_token;
use crate::service::launch::{LaunchError, RunningServer, ServerSettings, StopReport};
use crate::sim::network::LinkSettings;
use crate::sim::plant::PlantSettings;
use crate::trajectory::Trajectory;
use crate::uav::sim::{SimUavError, SimUavReport, SimUavSettings, run_sim_uav};

/// Most UAVs a demo flies.
pub const MAX_UAVS: usize = 50;

/// What one demo UAV flies.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoUav {
    /// Its id (`uav-1`, `uav-2`, ...).
    pub id: String,
    /// The emulated link, the same each way.
    pub link: LinkSettings,
    /// Its hidden effects, as a spec (the `record --effects` syntax).
    pub effects: &'static str,
    /// The trajectory it is assigned.
    pub trajectory: Trajectory,
}

/// What the demo's `n`-th UAV (from 0) flies: three kinds in turn, the thesis's UAV
/// (its N(0.5, 0.1) s delays, its circle), a lemniscate on N(0.3, 0.05) s and a fast
/// circle on N(0.1, 0.02) s; each further three one row (2 m) up, then down
/// (`y = 0, 2, −2, 4, −4`: fifteen inside the default geofence). Paths of a row are 1 m
/// apart at their closest, rows 1 m too: more than the 0.9 m the separation check asks
/// of two UAVs not yet flown, whenever each is assigned.
pub fn demo_uav(n: usize) -> DemoUav {
    let row = n / 3;
    let side = if row % 2 == 1 { 1.0 } else { -1.0 };
    let y_m = side * row.div_ceil(2) as f64 * 2.0;
    let (link, effects, trajectory) = match n % 3 {
        0 => (
            LinkSettings::thesis(),
            "quadratic_drag",
            Trajectory::Circle {
                center_x_m: -2.1,
                center_y_m: y_m,
                radius_m: 0.5,
                period_secs: 10.0,
                phase_rad: 0.0,
            },
        ),
        1 => (
            LinkSettings::normal(0.3, 0.05),
            "linear_drag,constant_wind",
            Trajectory::Lemniscate {
                center_x_m: 0.0,
                center_y_m: y_m,
                half_width_m: 0.6,
                period_secs: 16.0,
            },
        ),
        _ => (
            LinkSettings::normal(0.1, 0.02),
            "time_constant",
            Trajectory::Circle {
                center_x_m: 2.0,
                center_y_m: y_m,
                radius_m: 0.4,
                period_secs: 8.0,
                phase_rad: std::f64::consts::FRAC_PI_2,
            },
        ),
    };
    DemoUav {
        id: format!("uav-{}", n + 1),
        link,
        effects,
        trajectory,
    }
}

/// Why the demo could not start, or did not stop cleanly.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// The fleet size is out of range.
    #[error("the demo flies 1 to {MAX_UAVS} UAVs, not {0}")]
    FleetSize(usize),
    /// The server failed.
    #[error(transparent)]
    Launch(#[from] LaunchError),
    /// A UAV could not be registered or assigned its trajectory.
    #[error("setting up {id}: {source}")]
    Setup {
        /// The UAV.
        id: String,
        /// Why.
        source: ApiError,
    },
    /// A demo UAV's effect spec does not parse.
    #[error("the demo effects `{spec}`: {reason}")]
    Effects {
        /// The spec.
        spec: &'static str,
        /// Why.
        reason: String,
    },
    /// A simulated UAV failed.
    #[error("simulated UAV {id}: {source}")]
    Uav {
        /// The UAV.
        id: String,
        /// Why.
        source: SimUavError,
    },
    /// A simulated UAV's task ended abnormally.
    #[error("a simulated UAV's task failed: {0}")]
    Task(#[from] tokio::task::JoinError),
}

type Flying = JoinHandle<Result<SimUavReport, SimUavError>>;

/// A running demo.
pub struct Demo {
    server: RunningServer,
    uavs: Vec<DemoUav>,
    cancel: CancellationToken,
    fleet: Vec<Flying>,
}

impl Demo {
    /// Starts the server, then registers `uavs` UAVs ([`demo_uav`]), assigns each its
    /// trajectory and starts it flying, starting on its trajectory.
    pub async fn start(settings: &ServerSettings, uavs: usize) -> Result<Self, DemoError> {
        if !(1..=MAX_UAVS).contains(&uavs) {
            return Err(DemoError::FleetSize(uavs));
        }
        let server = RunningServer::start(settings).await?;
        let mut demo = Self {
            server,
            uavs: Vec::new(),
            cancel: CancellationToken::new(),
            fleet: Vec::new(),
        };
        for n in 0..uavs {
            if let Err(e) = demo.launch(demo_uav(n), n as u64 + 1).await {
                // Stopping is best effort here: the setup error is the one to report.
                let _ = demo.stop().await;
                return Err(e);
            }
        }
        Ok(demo)
    }

    async fn launch(&mut self, uav: DemoUav, seed: u64) -> Result<(), DemoError> {
        let setup = |source| DemoError::Setup {
            id: uav.id.clone(),
            source,
        };
        let token = generate_token();
        let state = self.server.state();
        state.register_uav(&uav.id, &token).await.map_err(setup)?;
        state
            .assign_trajectory(&uav.id, uav.trajectory.clone())
            .await
            .map_err(setup)?;
        let effects = uav.effects.parse().map_err(|e| DemoError::Effects {
            spec: uav.effects,
            reason: format!("{e}"),
        })?;
        let start = uav.trajectory.sample(0.0);
        let settings = SimUavSettings {
            server_url: format!("ws://{}", self.server.addr()),
            uav_id: uav.id.clone(),
            token,
            uplink: uav.link.clone(),
            downlink: uav.link.clone(),
            plant: PlantSettings::with_effects(effects),
            initial_state: [start[0], start[1], 0.0, 0.0],
            seed,
            ..SimUavSettings::default()
        };
        self.fleet
            .push(tokio::spawn(run_sim_uav(settings, self.cancel.clone())));
        self.uavs.push(uav);
        Ok(())
    }

    /// The UAVs flying.
    pub fn uavs(&self) -> &[DemoUav] {
        &self.uavs
    }

    /// The server.
    pub fn server(&self) -> &RunningServer {
        &self.server
    }

    /// Lands the fleet (stops the simulated UAVs), then stops the server.
    pub async fn stop(self) -> Result<StopReport, DemoError> {
        self.cancel.cancel();
        // The first failure is reported, after everything has stopped.
        let mut failed = None;
        for (uav, flying) in self.uavs.iter().zip(self.fleet) {
            let error = match flying.await {
                Ok(Ok(_)) => continue,
                Ok(Err(source)) => DemoError::Uav {
                    id: uav.id.clone(),
                    source,
                },
                Err(e) => DemoError::Task(e),
            };
            failed.get_or_insert(error);
        }
        let report = self.server.stop().await?;
        failed.map_or(Ok(report), Err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::separation::SeparationSettings;
    use crate::separation::assignment::{Assigned, check_assignment};
    use crate::separation::tracking::TrackingErrorSettings;

    /// The demo assigns its UAVs one after another through the service's separation
    /// check, milliseconds apart: its default fleet, and every fleet that fits in the
    /// geofence, must pass it whatever those milliseconds are (each UAV with the margin
    /// of a UAV not yet flown).
    #[test]
    fn the_default_layout_passes_the_separation_check() {
        let settings = SeparationSettings::default();
        let margin_m = TrackingErrorSettings::default().unknown_error_m;
        let limits = crate::trajectory::TrajectoryLimits::default();
        let fleet: Vec<DemoUav> = (0..15).map(demo_uav).collect();
        for uav in &fleet {
            assert_eq!(uav.trajectory.validate(&limits), Ok(()), "{}", uav.id);
        }
        for offset_ms in [0, 7, 50, 400, 2_500] {
            let assigned: Vec<Assigned<'_>> = fleet
                .iter()
                .enumerate()
                .map(|(i, uav)| Assigned {
                    uav_id: &uav.id,
                    trajectory: &uav.trajectory,
                    start_server_nanos: i as i64 * offset_ms * 1_000_000,
                    margin_m,
                })
                .collect();
            for (i, new) in assigned.iter().enumerate() {
                let now = new.start_server_nanos;
                let result = check_assignment(new, &assigned[..i], now, &settings);
                assert_eq!(result, Ok(()), "{} with offset {offset_ms} ms", new.uav_id);
            }
        }
    }
}
