//! Networked flights in virtual time: the server's [`Session`] and the UAV's
//! [`UavClient`] flying the truth [`Plant`] through two emulated [`Link`]s, each party on
//! its own clock, driven by the discrete-event [`Harness`]. The wire is the real one:
//! every message crosses the links as its JSON text.
//!
//! [`fly`] runs one flight and scores it; the thesis's Experiments 1 and 2 are built
//! from it: [`exp1_case`] is the one way to fly an Experiment 1 case, [`exp2`] the two
//! UAVs of Experiment 2. The planner and the model are arguments: [`thesis`] runs the
//! experiments end to end with the MPC and a GP trained on a previous flight.
//!
//! RMSE window: the error of the **true** position against the trajectory, sampled at
//! every UAV inner-loop tick (100 Hz) from `rmse_from_secs` (default 10 s: the first lap
//! includes the start-up — clock sync, first horizons — and the transient) to the end.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::flight::Flight;
use crate::model::nominal::NominalParams;
use crate::model::{Dynamics, Input, State};
use crate::ncs::CompensationMode;
use crate::ncs::messages::to_json;
use crate::ncs::planner::Planner;
use crate::ncs::session::{Session, SessionError, SessionSettings, SessionStats};
use crate::ncs::uav_client::{UavClient, UavClientError, UavClientSettings};
use crate::sim::harness::{ClockError, Ctx, Endpoint, Harness, HarnessError, Party, PartyClock};
use crate::sim::network::{Link, LinkSettings, LinkSettingsError};
use crate::sim::plant::{Plant, PlantError, PlantSettings};
use crate::trajectory::Trajectory;
use crate::{Nanos, nanos_to_secs, secs_to_nanos};
pub use sample::FlightSample;
use separation::{separation_errors, separation_rmse};

/// One networked flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightSpec {
    /// What to fly; its `t = 0` is true time 0 (the server's clock is ideal).
    pub trajectory: Trajectory,
    /// Flight length, s.
    pub duration_secs: f64,
    /// Start of the RMSE window, s.
    pub rmse_from_secs: f64,
    /// Server → UAV link.
    pub uplink: LinkSettings,
    /// UAV → server link.
    pub downlink: LinkSettings,
    /// UAV clock offset from true time, s.
    pub uav_clock_offset_secs: f64,
    /// UAV clock drift, ppm.
    pub uav_clock_drift_ppm: f64,
    /// The truth plant (hidden effects, measurement).
    pub plant: PlantSettings,
    /// Where the UAV starts, relative to the trajectory's start point, m.
    pub start_offset_m: [f64; 2],
    /// Server session settings (compensation mode etc.).
    pub session: SessionSettings,
    /// UAV client settings.
    pub client: UavClientSettings,
    /// Seeds the links and the measurement noise.
    pub seed: u64,
}

impl FlightSpec {
    /// The thesis's Experiment 1 setting: the 0.5 m / 10 s circle, 60 s, both links
    /// N(0.5, 0.1) s, UAV clock 3.2 s off and drifting 30 ppm, the plant's default
    /// measurement, with `effects` hidden in the plant and `mode` compensation.
    pub fn thesis(mode: CompensationMode, plant: PlantSettings, seed: u64) -> Self {
        Self {
            trajectory: Trajectory::thesis_circle(),
            duration_secs: 60.0,
            rmse_from_secs: 10.0,
            uplink: LinkSettings::thesis(),
            downlink: LinkSettings::thesis(),
            uav_clock_offset_secs: 3.2,
            uav_clock_drift_ppm: 30.0,
            plant,
            start_offset_m: [0.0, 0.0],
            session: SessionSettings {
                compensation: mode,
                ..SessionSettings::default()
            },
            client: UavClientSettings::default(),
            seed,
        }
    }
}

/// Position RMSE of a flight, m (the thesis's Table 5.1 columns).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rmse {
    /// X-RMSE, m.
    pub x_rmse: f64,
    /// Y-RMSE, m.
    pub y_rmse: f64,
    /// `sqrt(x_rmse² + y_rmse²)`, m.
    pub xy_rmse: f64,
}

/// The outcome of [`fly`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightResult {
    /// RMSE over the window.
    pub rmse: Rmse,
    /// Every inner-loop tick.
    pub samples: Vec<FlightSample>,
    /// The session's view at the end.
    pub session: SessionStats,
    /// Messages the UAV could not parse.
    pub uav_parse_errors: u64,
    /// What was flown.
    pub spec: FlightSpec,
}

impl FlightResult {
    /// The flight as the UAV would log it, in the flight CSV format: UAV-clock time,
    /// measured state, applied command (training data for the GP, as in the thesis's
    /// "trained on a previous flight").
    pub fn to_flight(&self) -> Flight {
        Flight {
            samples: self
                .samples
                .iter()
                .map(|s| crate::flight::FlightSample {
                    t_secs: s.t_uav_secs,
                    state: State::from(s.measured),
                    input: Input::from(s.command),
                })
                .collect(),
        }
    }
}

/// Why a flight could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExperimentError {
    /// Bad link settings.
    #[error("link: {0}")]
    Link(#[from] LinkSettingsError),
    /// Bad clock.
    #[error("clock: {0}")]
    Clock(#[from] ClockError),
    /// Harness failure.
    #[error("harness: {0}")]
    Harness(#[from] HarnessError),
    /// Bad plant settings.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// Bad session settings.
    #[error("session: {0}")]
    Session(#[from] SessionError),
    /// Bad client settings.
    #[error("client: {0}")]
    Client(#[from] UavClientError),
    /// Bad spec.
    #[error("invalid flight spec: {0}")]
    Spec(&'static str),
    /// Bad MPC settings.
    #[error("mpc: {0}")]
    Mpc(#[from] crate::mpc::MpcError),
    /// Bad nominal model parameters.
    #[error("model: {0}")]
    Model(String),
    /// The GP could not be trained on the training flight.
    #[error("learning: {0}")]
    Learning(String),
}

/// The server as a harness party: the session, ticked at the MPC rate.
pub struct ServerParty {
    session: Session,
    tick_nanos: Nanos,
    next_tick_local: Nanos,
}

impl Party for ServerParty {
    type In = String;
    type Out = String;

    fn next_wakeup_local(&self) -> Option<Nanos> {
        Some(self.next_tick_local)
    }

    fn on_wakeup(&mut self, ctx: &mut Ctx<'_, String>) {
        for h in self.session.on_tick(ctx.local_nanos()).to_uav {
            ctx.send(to_json(&h));
        }
        self.next_tick_local += self.tick_nanos;
    }

    fn on_message(&mut self, msg: String, ctx: &mut Ctx<'_, String>) {
        for reply in self.session.on_text(&msg, ctx.local_nanos()).to_uav {
            ctx.send(to_json(&reply));
        }
    }
}

/// The UAV as a harness party: the client's inner loop flying the truth plant. It reads
/// true time (through `Ctx::true_nanos`) only to advance the plant, which is physics.
pub struct UavParty {
    client: UavClient,
    plant: Plant,
    trajectory: Trajectory,
    tick_nanos: Nanos,
    next_tick_local: Nanos,
    first_tick_local: Nanos,
    connected: bool,
    last_true_nanos: Nanos,
    command: Input,
    samples: Vec<FlightSample>,
    parse_errors: u64,
    plant_error: Option<PlantError>,
}

impl Party for UavParty {
    type In = String;
    type Out = String;

    fn next_wakeup_local(&self) -> Option<Nanos> {
        // A plant failure ends the UAV's loop (reported by `fly`).
        self.plant_error.is_none().then_some(self.next_tick_local)
    }

    fn on_wakeup(&mut self, ctx: &mut Ctx<'_, String>) {
        let now_local = ctx.local_nanos();
        let now_true = ctx.true_nanos();
        if !self.connected {
            self.connected = true;
            for m in self.client.connect(now_local) {
                ctx.send(to_json(&m));
            }
        }
        let dt = nanos_to_secs(now_true - self.last_true_nanos).max(0.0);
        if let Err(e) = self.plant.advance(dt, &self.command) {
            self.plant_error = Some(e);
            return;
        }
        self.last_true_nanos = now_true;
        let measured = self.plant.measure();
        let tick = self.client.on_tick(now_local, &measured);
        self.command = tick.uplink.command;
        for m in tick.outgoing {
            ctx.send(to_json(&m));
        }
        let t_secs = nanos_to_secs(now_true);
        let x = self.plant.true_state();
        let d = self.trajectory.sample(t_secs);
        self.samples.push(FlightSample {
            t_secs,
            t_uav_secs: nanos_to_secs(now_local - self.first_tick_local),
            state: [x[0], x[1], x[2], x[3]],
            measured: [measured[0], measured[1], measured[2], measured[3]],
            desired: [d[0], d[1], d[2], d[3]],
            command: [self.command[0], self.command[1]],
            failsafe: tick.uplink.failsafe,
        });
        self.next_tick_local += self.tick_nanos;
    }

    fn on_message(&mut self, msg: String, ctx: &mut Ctx<'_, String>) {
        if self.client.on_text(&msg, ctx.local_nanos()).is_err() {
            self.parse_errors += 1;
        }
    }
}

/// RMSE of `samples` with `t_secs ≥ from_secs`.
pub fn rmse(samples: &[FlightSample], from_secs: f64) -> Rmse {
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for s in samples.iter().filter(|s| s.t_secs >= from_secs) {
        sx += (s.state[0] - s.desired[0]).powi(2);
        sy += (s.state[1] - s.desired[1]).powi(2);
        n += 1;
    }
    let n = n.max(1) as f64;
    let (x, y) = ((sx / n).sqrt(), (sy / n).sqrt());
    Rmse {
        x_rmse: x,
        y_rmse: y,
        xy_rmse: (x * x + y * y).sqrt(),
    }
}

/// Flies `spec` with the server planning with `planner` on `model` (`nominal_params`
/// are the session's nominal time constants, used for fractional downlink steps).
pub fn fly(
    spec: &FlightSpec,
    nominal_params: NominalParams,
    model: Arc<dyn Dynamics>,
    planner: Box<dyn Planner>,
) -> Result<FlightResult, ExperimentError> {
    if !(spec.duration_secs.is_finite() && spec.duration_secs > 0.0) {
        return Err(ExperimentError::Spec(
            "duration_secs must be finite and > 0",
        ));
    }
    let tick_nanos = secs_to_nanos(model.dt_secs());
    let session = Session::new(
        spec.client.uav_id.clone(),
        spec.session,
        nominal_params,
        model,
        planner,
        spec.trajectory.clone(),
        0,
    )?;
    let client = UavClient::new(spec.client.clone())?;
    let start = spec.trajectory.sample(0.0);
    let x0 = State::new(
        start[0] + spec.start_offset_m[0],
        start[1] + spec.start_offset_m[1],
        0.0,
        0.0,
    );
    let plant = Plant::new(spec.plant, x0, spec.seed.wrapping_mul(3).wrapping_add(1))?;
    let uav_clock = PartyClock::new(
        secs_to_nanos(spec.uav_clock_offset_secs),
        spec.uav_clock_drift_ppm,
    )?;
    let first_uav_tick = uav_clock.local_from_true(0);
    let server = Endpoint {
        party: ServerParty {
            session,
            tick_nanos,
            next_tick_local: 0,
        },
        clock: PartyClock::ideal(),
        outgoing: Link::new(
            spec.uplink.clone(),
            spec.seed.wrapping_mul(7).wrapping_add(2),
        )?,
    };
    let uav = Endpoint {
        party: UavParty {
            client,
            plant,
            trajectory: spec.trajectory.clone(),
            tick_nanos: secs_to_nanos(1.0 / spec.client.inner_loop_hz),
            next_tick_local: first_uav_tick,
            first_tick_local: first_uav_tick,
            connected: false,
            last_true_nanos: 0,
            command: Input::zeros(),
            samples: Vec::new(),
            parse_errors: 0,
            plant_error: None,
        },
        clock: uav_clock,
        outgoing: Link::new(
            spec.downlink.clone(),
            spec.seed.wrapping_mul(11).wrapping_add(3),
        )?,
    };
    let mut harness = Harness::new(server, uav)?;
    harness.run_until(secs_to_nanos(spec.duration_secs))?;
    let (server, uav) = harness.into_parties();
    if let Some(e) = uav.plant_error {
        return Err(ExperimentError::Plant(e));
    }
    Ok(FlightResult {
        rmse: rmse(&uav.samples, spec.rmse_from_secs),
        samples: uav.samples,
        session: server.session.stats(),
        uav_parse_errors: uav.parse_errors,
        spec: spec.clone(),
    })
}

/// The thesis's Experiment 1 cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Exp1Case {
    /// No delay compensation; nominal model.
    A,
    /// Compensation with the nominal model.
    B,
    /// Compensation with the learned (GP) model.
    C,
}

/// Runs one Experiment 1 case: the thesis's circle with N(0.5, 0.1) s links, `plant`'s
/// hidden effects, case (a) uncompensated, (b)/(c) with `compensation` (the thesis's
/// rule or exact mode), planning with `model` (nominal for a/b, learned for c).
/// [`thesis::exp1`] flies all three with the MPC through this.
pub fn exp1_case(
    case: Exp1Case,
    compensation: CompensationMode,
    plant: PlantSettings,
    seed: u64,
    nominal_params: NominalParams,
    model: Arc<dyn Dynamics>,
    planner: Box<dyn Planner>,
) -> Result<FlightResult, ExperimentError> {
    let mode = match case {
        Exp1Case::A => CompensationMode::None,
        Exp1Case::B | Exp1Case::C => compensation,
    };
    fly(
        &FlightSpec::thesis(mode, plant, seed),
        nominal_params,
        model,
        planner,
    )
}

/// Distance between the centres of Experiment 2's two circles (along x), m: the
/// nominal spacing of its two UAVs.
pub const EXP2_SPACING_M: f64 = 0.5;

/// Experiment 2: two UAVs on the same circle [`EXP2_SPACING_M`] apart in x, delays
/// N(0.5, 0.1) and N(0.3, 0.05) s. Each pair runs in its own harness (nothing couples
/// them in flight).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Exp2Result {
    /// Per UAV.
    pub uavs: Vec<Rmse>,
    /// RMSE of `| |p1 − p2| − spacing |` over the window, m ([`separation`]).
    pub separation_rmse: f64,
    /// The two flights (for plots; not serialised).
    #[serde(skip)]
    pub flights: Vec<FlightResult>,
}

/// Experiment 2's two flights: the thesis's setting (`FlightSpec::thesis`) with UAV
/// `i`'s circle centred at `(i · EXP2_SPACING_M, 0)` and its links N(0.5, 0.1) s and
/// N(0.3, 0.05) s.
pub fn exp2_specs(mode: CompensationMode, plant: PlantSettings, seed: u64) -> Vec<FlightSpec> {
    let delays = [(0.5, 0.1), (0.3, 0.05)];
    delays
        .into_iter()
        .enumerate()
        .map(|(i, (mean, std))| {
            let mut spec =
                FlightSpec::thesis(mode, plant, seed.wrapping_mul(31).wrapping_add(i as u64));
            spec.uplink = LinkSettings::normal(mean, std);
            spec.downlink = LinkSettings::normal(mean, std);
            spec.trajectory = Trajectory::Circle {
                center_x_m: EXP2_SPACING_M * i as f64,
                center_y_m: 0.0,
                radius_m: 0.5,
                period_secs: 10.0,
                phase_rad: 0.0,
            };
            spec.client.uav_id = format!("uav-{}", i + 1);
            spec
        })
        .collect()
}

/// Runs Experiment 2 ([`exp2_specs`]) with `mode` (None for "without"), planner and
/// model from the factories (called once per UAV).
pub fn exp2(
    mode: CompensationMode,
    plant: PlantSettings,
    seed: u64,
    nominal_params: NominalParams,
    model: &dyn Fn() -> Arc<dyn Dynamics>,
    planner: &dyn Fn() -> Box<dyn Planner>,
) -> Result<Exp2Result, ExperimentError> {
    let mut flights = Vec::new();
    for spec in exp2_specs(mode, plant, seed) {
        flights.push(fly(&spec, nominal_params, model(), planner())?);
    }
    let from = FlightSpec::thesis(mode, plant, seed).rmse_from_secs;
    let errors = separation_errors(&flights[0].samples, &flights[1].samples, EXP2_SPACING_M);
    Ok(Exp2Result {
        uavs: flights.iter().map(|f| f.rmse).collect(),
        separation_rmse: separation_rmse(&errors, from),
        flights,
    })
}

pub mod report;
pub mod sample;
pub mod separation;
pub mod thesis;
