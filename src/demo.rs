//! `cloudpilot demo`, the main job: a server and a fleet of simulated UAVs over real
//! WebSockets, each with its own network delays, hidden effects and trajectory (the
//! thesis's UAV first), flying until stopped.

use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::service::auth::generate_token;
use crate::service::launch::{LaunchError, RunningServer, ServerSettings, StopReport};
use crate::service::status::UavStatus;
use crate::service::{ApiError, AppState};
use crate::sim::network::LinkSettings;
use crate::sim::plant::PlantSettings;
use crate::trajectory::Trajectory;
use crate::uav::sim::{SimUavError, SimUavReport, SimUavSettings, run_sim_uav};

/// Most UAVs a demo flies (the fleet size one node is built for).
pub const MAX_UAVS: usize = 2000;

/// Distance between neighbouring cells of the demo's grid, m. Every demo trajectory
/// stays within 0.6 m of its cell's centre, so neighbours' paths are at least 1.3 m
/// apart: the separation minimum (0.5 m) plus a tracking-error margin of 0.4 m each.
pub const CELL_PITCH_M: f64 = 2.5;

/// Farthest any demo trajectory goes from its cell's centre, m (the lemniscate's
/// half-width).
const TRAJECTORY_REACH_M: f64 = 0.6;

/// The smallest geofence the demo uses, half-width in m (the server's default).
const MIN_GEOFENCE_HALF_WIDTH_M: f64 = 5.0;

/// Room left between the outermost paths and the geofence, m.
const GEOFENCE_CLEARANCE_M: f64 = 1.0;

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

/// The demo's grid for `fleet` UAVs: columns, rows (as square as it gets) and where a
/// cell's centre is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoGrid {
    /// Cells per row.
    pub columns: usize,
    /// Rows.
    pub rows: usize,
}

impl DemoGrid {
    /// The grid for `fleet` UAVs (at least one cell).
    pub fn for_fleet(fleet: usize) -> Self {
        let fleet = fleet.max(1);
        let columns = (1..=fleet).find(|c| c * c >= fleet).unwrap_or(fleet);
        Self {
            columns,
            rows: fleet.div_ceil(columns),
        }
    }

    /// The centre of cell `n` (row-major from the top left), m; the grid is centred on
    /// the origin.
    pub fn center_m(&self, n: usize) -> [f64; 2] {
        let (column, row) = ((n % self.columns) as f64, (n / self.columns) as f64);
        let x0 = (self.columns as f64 - 1.0) / 2.0;
        let y0 = (self.rows as f64 - 1.0) / 2.0;
        [(column - x0) * CELL_PITCH_M, (y0 - row) * CELL_PITCH_M]
    }

    /// The half-width of a square geofence around the origin holding every path with
    /// [`GEOFENCE_CLEARANCE_M`] to spare, rounded up to a whole metre, at least the
    /// server's default 5 m.
    pub fn geofence_half_width_m(&self) -> f64 {
        let extent = (self.columns.max(self.rows) as f64 - 1.0) / 2.0 * CELL_PITCH_M;
        (extent + TRAJECTORY_REACH_M + GEOFENCE_CLEARANCE_M)
            .ceil()
            .max(MIN_GEOFENCE_HALF_WIDTH_M)
    }
}

/// What the demo's `n`-th UAV (from 0) of a fleet laid out on `grid` flies, centred on
/// its cell: three kinds in turn, the thesis's UAV (its N(0.5, 0.1) s delays, its
/// circle), a lemniscate on N(0.3, 0.05) s and a fast circle on N(0.1, 0.02) s.
pub fn demo_uav(n: usize, grid: &DemoGrid) -> DemoUav {
    let [cx, cy] = grid.center_m(n);
    let (link, effects, trajectory) = match n % 3 {
        0 => (
            LinkSettings::thesis(),
            "quadratic_drag",
            Trajectory::Circle {
                center_x_m: cx,
                center_y_m: cy,
                radius_m: 0.5,
                period_secs: 10.0,
                phase_rad: 0.0,
            },
        ),
        1 => (
            LinkSettings::normal(0.3, 0.05),
            "linear_drag,constant_wind",
            Trajectory::Lemniscate {
                center_x_m: cx,
                center_y_m: cy,
                half_width_m: TRAJECTORY_REACH_M,
                period_secs: 16.0,
            },
        ),
        _ => (
            LinkSettings::normal(0.1, 0.02),
            "time_constant",
            Trajectory::Circle {
                center_x_m: cx,
                center_y_m: cy,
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
    take_off: Option<JoinHandle<()>>,
}

/// How often the take-off looks for UAVs ready for their trajectory.
const TAKE_OFF_POLL: std::time::Duration = std::time::Duration::from_millis(200);

/// Where a demo UAV waits for its link: hovering at its trajectory's start point.
fn start_hover(trajectory: &Trajectory) -> Trajectory {
    let start = trajectory.sample(0.0);
    Trajectory::Hover {
        x_m: start[0],
        y_m: start[1],
    }
}

/// Whether a UAV flies the server's horizons: linked, its state and clock offset
/// known, no failsafe (clock sync takes a few seconds with the thesis's delays).
fn flying(status: &UavStatus) -> bool {
    let s = &status.session;
    status.connected && s.state.is_some() && s.clock_offset_secs.is_some() && s.failsafe.is_none()
}

/// Gives the UAVs that fly their trajectories, a batch per poll (a refused batch is
/// tried again), until every UAV has its own (or an operator assigned it something
/// else first) or `cancel`.
async fn take_off(state: AppState, all: Vec<DemoUav>, cancel: CancellationToken) {
    let mut waiting = all.clone();
    while !waiting.is_empty() {
        tokio::select! {
            () = cancel.cancelled() => return,
            () = tokio::time::sleep(TAKE_OFF_POLL) => {}
        }
        let mut ready = Vec::new();
        waiting.retain(|uav| {
            let Some(status) = state.uav_status(&uav.id) else {
                return false;
            };
            if status.session.trajectory.as_ref() != Some(&start_hover(&uav.trajectory)) {
                return false; // an operator took over
            }
            if flying(&status) {
                ready.push((uav.id.as_str().to_owned(), uav.trajectory.clone()));
                return false;
            }
            true
        });
        if ready.is_empty() {
            continue;
        }
        let batch: Vec<(&str, Trajectory)> = ready
            .iter()
            .map(|(id, t)| (id.as_str(), t.clone()))
            .collect();
        if let Err(e) = state.assign_trajectories(&batch).await {
            // Refused (e.g. a neighbour's margin grew under load): they keep hovering
            // and are tried again at the next poll.
            tracing::warn!(uavs = batch.len(), error = %e, "the demo could not give UAVs their trajectories yet");
            let refused: Vec<&str> = batch.iter().map(|(id, _)| *id).collect();
            waiting.extend(
                all.iter()
                    .filter(|u| refused.contains(&u.id.as_str()))
                    .cloned(),
            );
        }
    }
}

impl Demo {
    /// Starts the server, then registers `uavs` UAVs ([`demo_uav`] on
    /// [`DemoGrid::for_fleet`]) in one database transaction, has each hover at its
    /// trajectory's start point, and only then starts them flying; a take-off task
    /// gives each its trajectory once its link is up (in batches, one transaction
    /// each; not a UAV an operator assigned something else first). Nothing flies
    /// while the fleet is set up: a flying UAV's flight log keeps SQLite's write lock
    /// busy, and registrations queued behind it one by one timed out at a few hundred
    /// UAVs. The server's geofence must hold the grid
    /// ([`DemoGrid::geofence_half_width_m`]); a smaller one refuses the first UAV
    /// outside it. The fleet connects from this machine, one socket per UAV, so the
    /// connection caps (in total and per address) are raised to hold it with the
    /// settings' caps to spare for operators.
    pub async fn start(settings: &ServerSettings, uavs: usize) -> Result<Self, DemoError> {
        if !(1..=MAX_UAVS).contains(&uavs) {
            return Err(DemoError::FleetSize(uavs));
        }
        let mut settings = settings.clone();
        let edge = &mut settings.edge;
        edge.max_connections_per_ip = edge.max_connections_per_ip.saturating_add(uavs);
        edge.max_connections = edge.max_connections.saturating_add(uavs);
        let server = RunningServer::start(&settings).await?;
        let mut demo = Self {
            server,
            uavs: Vec::new(),
            cancel: CancellationToken::new(),
            fleet: Vec::new(),
            take_off: None,
        };
        let grid = DemoGrid::for_fleet(uavs);
        let fleet: Vec<(DemoUav, String)> = (0..uavs)
            .map(|n| (demo_uav(n, &grid), generate_token()))
            .collect();
        if let Err(e) = demo.set_up(&fleet).await {
            // Stopping is best effort here: the setup error is the one to report.
            let _ = demo.stop().await;
            return Err(e);
        }
        for (n, (uav, token)) in fleet.into_iter().enumerate() {
            if let Err(e) = demo.launch(uav, token, n as u64 + 1) {
                let _ = demo.stop().await;
                return Err(e);
            }
        }
        demo.take_off = Some(tokio::spawn(take_off(
            demo.server.state().clone(),
            demo.uavs.clone(),
            demo.cancel.clone(),
        )));
        Ok(demo)
    }

    /// Registers the whole fleet, then has every UAV hover at its trajectory's start
    /// point (one transaction each, while nothing flies): a trajectory assigned
    /// before its UAV flies runs on without it, and the UAV would start seconds
    /// behind, a catch-up whose tracking error inflates its neighbours' separation
    /// margins (at 500 UAVs: hundreds of separation alarms in the first 30 s).
    async fn set_up(&self, fleet: &[(DemoUav, String)]) -> Result<(), DemoError> {
        let state = self.server.state();
        let setup = |source| DemoError::Setup {
            id: format!("the fleet ({} UAVs)", fleet.len()),
            source,
        };
        let ids: Vec<(&str, &str)> = fleet
            .iter()
            .map(|(u, token)| (u.id.as_str(), token.as_str()))
            .collect();
        state.register_uavs(&ids).await.map_err(setup)?;
        let hovers: Vec<(&str, Trajectory)> = fleet
            .iter()
            .map(|(u, _)| (u.id.as_str(), start_hover(&u.trajectory)))
            .collect();
        state.assign_trajectories(&hovers).await.map_err(setup)
    }

    /// Starts a registered, assigned UAV flying.
    fn launch(&mut self, uav: DemoUav, token: String, seed: u64) -> Result<(), DemoError> {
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
        if let Some(take_off) = self.take_off {
            take_off.await?;
        }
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
mod layout_tests {
    use super::*;
    use crate::core::separation::SeparationSettings;
    use crate::core::separation::assignment::{Assigned, check_assignment};
    use crate::trajectory::TrajectoryLimits;

    /// The fleet as the assignment check sees it: UAV `i` assigned at `i * step_nanos`,
    /// each with `margin_m`.
    fn assigned(uavs: &[DemoUav], margin_m: f64, step_nanos: i64) -> Vec<Assigned<'_>> {
        uavs.iter()
            .enumerate()
            .map(|(i, u)| Assigned {
                uav_id: &u.id,
                trajectory: &u.trajectory,
                start_server_nanos: i as i64 * step_nanos,
                margin_m,
            })
            .collect()
    }

    fn fleet(n: usize) -> (DemoGrid, Vec<DemoUav>) {
        let grid = DemoGrid::for_fleet(n);
        (grid, (0..n).map(|i| demo_uav(i, &grid)).collect())
    }

    /// Every demo fleet up to the largest fits its geofence and keeps the speed limit,
    /// and the small fleets keep the server's default 5 m geofence.
    #[test]
    fn every_fleet_size_fits_its_geofence() {
        for n in [1, 2, 3, 9, 10, 50, 499, 500, 501, 1999, MAX_UAVS] {
            let (grid, uavs) = fleet(n);
            assert!(grid.columns * grid.rows >= n, "{n}: {grid:?}");
            assert!(
                grid.columns * (grid.rows - 1) < n,
                "{n}: no empty row {grid:?}"
            );
            let limits = TrajectoryLimits {
                geofence_half_width_m: grid.geofence_half_width_m(),
                ..TrajectoryLimits::default()
            };
            for uav in &uavs {
                uav.trajectory
                    .validate(&limits)
                    .unwrap_or_else(|e| panic!("{n} UAVs, {}: {e}", uav.id));
            }
        }
        for n in 1..=9 {
            assert_eq!(DemoGrid::for_fleet(n).geofence_half_width_m(), 5.0, "{n}");
        }
        assert!(DemoGrid::for_fleet(10).geofence_half_width_m() > 5.0);
    }

    /// The layout is conflict-free by the core's assignment check: every UAV's path
    /// against every other's, with a 0.4 m tracking-error margin each on top of the
    /// 0.5 m separation minimum, all started at once.
    #[test]
    fn the_layout_passes_the_separation_assignment_check() {
        let settings = SeparationSettings::default();
        for n in [3, 10, 500] {
            let (_, uavs) = fleet(n);
            let assigned = assigned(&uavs, 0.4, 0);
            for new in &assigned {
                check_assignment(new, &assigned, 0, &settings)
                    .unwrap_or_else(|e| panic!("{n} UAVs, {}: {e}", new.uav_id));
            }
        }
    }

    /// The check above can fail: on a grid of half the pitch the neighbours conflict.
    #[test]
    fn a_grid_too_tight_fails_the_same_check() {
        let grid = DemoGrid::for_fleet(4);
        let mut uavs: Vec<DemoUav> = (0..4).map(|i| demo_uav(i, &grid)).collect();
        for uav in &mut uavs {
            if let Trajectory::Circle {
                center_x_m,
                center_y_m,
                ..
            }
            | Trajectory::Lemniscate {
                center_x_m,
                center_y_m,
                ..
            } = &mut uav.trajectory
            {
                *center_x_m /= 2.0;
                *center_y_m /= 2.0;
            }
        }
        let assigned = assigned(&uavs, 0.4, 0);
        let settings = SeparationSettings::default();
        assert!(check_assignment(&assigned[0], &assigned, 0, &settings).is_err());
    }

    /// The demo assigns its UAVs one after another through the service's separation
    /// check, milliseconds apart: its fleets must pass it whatever those milliseconds
    /// are (each UAV with the margin of a UAV not yet flown).
    #[test]
    fn the_layout_passes_the_check_at_any_assignment_timing() {
        let settings = SeparationSettings::default();
        let margin_m =
            crate::core::separation::tracking::TrackingErrorSettings::default().unknown_error_m;
        for n in [3, 15, 100] {
            let (_, uavs) = fleet(n);
            for offset_ms in [0, 7, 50, 400, 2_500] {
                let assigned = assigned(&uavs, margin_m, offset_ms * 1_000_000);
                for (i, new) in assigned.iter().enumerate() {
                    let now = new.start_server_nanos;
                    let result = check_assignment(new, &assigned[..i], now, &settings);
                    assert_eq!(result, Ok(()), "{n} UAVs, {} at {offset_ms} ms", new.uav_id);
                }
            }
        }
    }

    #[test]
    fn cells_are_centred_and_a_pitch_apart() {
        let grid = DemoGrid::for_fleet(9);
        assert_eq!((grid.columns, grid.rows), (3, 3));
        assert_eq!(grid.center_m(4), [0.0, 0.0]);
        assert_eq!(grid.center_m(0), [-CELL_PITCH_M, CELL_PITCH_M]);
        assert_eq!(grid.center_m(8), [CELL_PITCH_M, -CELL_PITCH_M]);
    }
}
