//! Two UAVs on crossing straight lines in virtual time, each a full networked flight
//! (`sim::experiment::fly`: Session + UavClient + truth plant with the thesis's hidden
//! effects, N(0.5, 0.1) s each way, JSON on the wire, the MPC), with the separation
//! checks run each tick as the service will run them: the predicted horizons
//! (`x̂(k)` and the MPC's `X(k)`), each UAV's e95 margin from its tracking errors,
//! the live check, the alarms and, opt-in, the hold.
//!
//! The two flights share no link, so they run one after the other: the lead (higher
//! priority) first, its horizons recorded; then the wing, whose planner seam does each
//! tick's separation work against the lead's horizon of the same tick. The lead never
//! yields, so nothing the wing does could change its flight: the pair is causal.
//! Holding is done through the reference the MPC sees (a hover at the hold point, then
//! the line resumed where it paused), which is what the service's `set_trajectory`
//! would give the session. The tick time is recovered from the session's reference:
//! it samples the line at the tick time.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::sync::{Arc, Mutex};

use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::model::{Dynamics, State};
use cloudpilot_core::mpc::MpcSettings;
use cloudpilot_core::ncs::CompensationMode;
use cloudpilot_core::ncs::planner::{MpcPlanner, Plan, PlanRequest, Planner};
use cloudpilot_core::separation::SeparationSettings;
use cloudpilot_core::separation::alarm::{AlarmBook, AlarmEvent};
use cloudpilot_core::separation::live::{HorizonView, LiveChecker};
use cloudpilot_core::separation::resolution::{Resolution, Resolver};
use cloudpilot_core::separation::tracking::{TrackingErrorSettings, TrackingErrorTracker};
use cloudpilot_core::sim::experiment::thesis::thesis_effects;
use cloudpilot_core::sim::experiment::{FlightSample, FlightSpec, fly};
use cloudpilot_core::sim::plant::PlantSettings;
use cloudpilot_core::trajectory::Trajectory;
use cloudpilot_core::{Nanos, nanos_to_secs, secs_to_nanos};

const MPC_DT_SECS: f64 = 0.1;
const FLIGHT_SECS: f64 = 20.0;
/// Both UAVs hold their start point this long before setting off (a settled tracking
/// error at the start, as a UAV hovering before its assignment has).
const START_DELAY_SECS: f64 = 3.0;
const SPEED_MPS: f64 = 0.5;

/// A straight line flown at `SPEED_MPS` from `START_DELAY_SECS` on; both cross the
/// origin 8 s after setting off.
#[derive(Debug, Clone, Copy)]
struct Line {
    from: [f64; 2],
    to: [f64; 2],
}

const LEAD: Line = Line {
    from: [-4.0, 0.0],
    to: [8.0, 0.0],
};
const WING: Line = Line {
    from: [0.0, -4.0],
    to: [0.0, 8.0],
};

impl Line {
    fn trajectory(&self) -> Trajectory {
        Trajectory::Waypoints {
            points: vec![self.from, self.to],
            speed_mps: SPEED_MPS,
        }
    }

    /// The tick time of a plan: the session samples the line at the tick time, so the
    /// distance of `reference[0]` along the line says when (the server ticks on the
    /// MPC grid).
    fn tick_time(&self, reference0: &State) -> Nanos {
        let (dx, dy) = (self.to[0] - self.from[0], self.to[1] - self.from[1]);
        let len = dx.hypot(dy);
        let along =
            ((reference0[0] - self.from[0]) * dx + (reference0[1] - self.from[1]) * dy) / len;
        let ticks = (along / SPEED_MPS / MPC_DT_SECS).round() as Nanos;
        ticks * secs_to_nanos(MPC_DT_SECS)
    }

    /// The reference the MPC flies at tick `t`: the line started `START_DELAY_SECS` plus
    /// `paused` late, or a hover at `hold`.
    fn reference(&self, t: Nanos, paused: Nanos, hold: Option<[f64; 2]>, len: usize) -> Vec<State> {
        if let Some(p) = hold {
            return vec![State::new(p[0], p[1], 0.0, 0.0); len];
        }
        let traj = self.trajectory();
        let t0 = nanos_to_secs(t - paused) - START_DELAY_SECS;
        (0..len)
            .map(|i| {
                let at = t0 + i as f64 * MPC_DT_SECS;
                let s = traj.sample(at);
                // Before setting off: at rest on the start point.
                if at < 0.0 {
                    State::new(s[0], s[1], 0.0, 0.0)
                } else {
                    s
                }
            })
            .collect()
    }
}

/// One tick of a UAV: its predicted horizon and its tracking error then.
#[derive(Debug, Clone)]
struct Tick {
    t: Nanos,
    positions: Vec<[f64; 2]>,
    error_m: f64,
}

fn tick_of(t: Nanos, x0: &State, reference0: &State, plan: &Plan) -> Tick {
    Tick {
        t,
        positions: std::iter::once(x0)
            .chain(&plan.predicted)
            .map(|s| [s[0], s[1]])
            .collect(),
        error_m: (x0[0] - reference0[0]).hypot(x0[1] - reference0[1]),
    }
}

/// The lead's planner: the MPC on its line, each tick recorded.
struct Recording {
    mpc: MpcPlanner,
    ticks: Arc<Mutex<Vec<Tick>>>,
}

impl Planner for Recording {
    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan {
        let t = LEAD.tick_time(&request.reference[0]);
        let reference = LEAD.reference(t, 0, None, request.reference.len());
        let plan = self.mpc.plan(&PlanRequest {
            reference: &reference,
            ..*request
        });
        self.ticks
            .lock()
            .unwrap()
            .push(tick_of(t, &request.x0, &reference[0], &plan));
        plan
    }

    fn name(&self) -> String {
        "recording mpc".to_string()
    }
}

/// What the wing's separation duties saw and did.
#[derive(Debug, Default)]
struct Outcome {
    raised: Vec<Nanos>,
    holds: Vec<(Nanos, [f64; 2])>,
    releases: Vec<(Nanos, Nanos)>,
    lead_told_to_hold: bool,
    margins: Vec<(f64, f64)>,
}

/// The wing's planner: the MPC on its line, plus, each tick, the service's separation
/// work against the lead's horizon of the same tick.
struct Separated {
    mpc: MpcPlanner,
    lead: Vec<Tick>,
    lead_fed: usize,
    resolve: bool,
    checker: LiveChecker,
    alarms: AlarmBook,
    resolver: Resolver,
    lead_error: TrackingErrorTracker,
    wing_error: TrackingErrorTracker,
    hold: Option<[f64; 2]>,
    paused: Nanos,
    outcome: Arc<Mutex<Outcome>>,
}

impl Planner for Separated {
    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan {
        let t = WING.tick_time(&request.reference[0]);
        let reference = WING.reference(t, self.paused, self.hold, request.reference.len());
        let plan = self.mpc.plan(&PlanRequest {
            reference: &reference,
            ..*request
        });
        let own = tick_of(t, &request.x0, &reference[0], &plan);
        self.wing_error.push(t, own.error_m).unwrap();
        while let Some(l) = self.lead.get(self.lead_fed).filter(|l| l.t <= t) {
            self.lead_error.push(l.t, l.error_m).unwrap();
            self.lead_fed += 1;
        }
        let Some(lead) = self.lead_fed.checked_sub(1).and_then(|i| self.lead.get(i)) else {
            return plan;
        };
        let (lead_margin, wing_margin) = (self.lead_error.margin_m(), self.wing_error.margin_m());
        let views = [
            HorizonView {
                uav_id: "lead",
                t0_server_nanos: lead.t,
                dt_secs: MPC_DT_SECS,
                positions_m: &lead.positions,
                margin_m: lead_margin,
                priority: 2,
            },
            HorizonView {
                uav_id: "wing",
                t0_server_nanos: t,
                dt_secs: MPC_DT_SECS,
                positions_m: &own.positions,
                margin_m: wing_margin,
                priority: 1,
            },
        ];
        let report = self.checker.check(t, &views);
        let events = self.alarms.update(t, &views, &report);
        let mut outcome = self.outcome.lock().unwrap();
        outcome.margins.push((lead_margin, wing_margin));
        for e in &events {
            if matches!(e, AlarmEvent::Raised { .. }) {
                outcome.raised.push(t);
            }
        }
        if self.resolve {
            // The service acts after the tick: the hold shapes the next plan.
            for action in self.resolver.update(t, &events, &views) {
                match action {
                    Resolution::Hold { uav_id, at_m, .. } if uav_id == "wing" => {
                        self.hold = Some(at_m);
                        self.mpc.reset();
                        outcome.holds.push((t, at_m));
                    }
                    Resolution::Release { uav_id, held_nanos } if uav_id == "wing" => {
                        self.hold = None;
                        self.paused += held_nanos;
                        self.mpc.reset();
                        outcome.releases.push((t, held_nanos));
                    }
                    _ => outcome.lead_told_to_hold = true,
                }
            }
        }
        plan
    }

    fn name(&self) -> String {
        "separated mpc".to_string()
    }
}

fn spec(line: Line, id: &str, seed: u64) -> FlightSpec {
    let mut spec = FlightSpec::thesis(
        CompensationMode::Exact,
        PlantSettings::with_effects(thesis_effects()),
        seed,
    );
    spec.trajectory = line.trajectory();
    spec.duration_secs = FLIGHT_SECS;
    spec.client.uav_id = id.to_string();
    spec
}

fn model() -> (NominalParams, Arc<dyn Dynamics>) {
    let p = NominalParams::default();
    (p, Arc::new(NominalModel::new(p, MPC_DT_SECS).unwrap()))
}

fn fly_lead() -> (Vec<FlightSample>, Vec<Tick>) {
    let ticks = Arc::new(Mutex::new(Vec::new()));
    let planner = Recording {
        mpc: MpcPlanner::new(MpcSettings::default()).unwrap(),
        ticks: Arc::clone(&ticks),
    };
    let (p, m) = model();
    let flight = fly(&spec(LEAD, "lead", 17), p, m, Box::new(planner)).unwrap();
    let ticks = ticks.lock().unwrap().clone();
    (flight.samples, ticks)
}

fn fly_wing(
    lead: &[Tick],
    resolve: bool,
    settings: SeparationSettings,
) -> (Vec<FlightSample>, Outcome) {
    let outcome = Arc::new(Mutex::new(Outcome::default()));
    let tracking = TrackingErrorSettings::default();
    let planner = Separated {
        mpc: MpcPlanner::new(MpcSettings::default()).unwrap(),
        lead: lead.to_vec(),
        lead_fed: 0,
        resolve,
        checker: LiveChecker::new(settings).unwrap(),
        alarms: AlarmBook::new(&settings).unwrap(),
        resolver: Resolver::new(),
        lead_error: TrackingErrorTracker::new(tracking).unwrap(),
        wing_error: TrackingErrorTracker::new(tracking).unwrap(),
        hold: None,
        paused: 0,
        outcome: Arc::clone(&outcome),
    };
    let (p, m) = model();
    let flight = fly(&spec(WING, "wing", 29), p, m, Box::new(planner)).unwrap();
    let outcome = std::mem::take(&mut *outcome.lock().unwrap());
    (flight.samples, outcome)
}

/// True distance between the UAVs at every lead sample (the wing's true position
/// interpolated at the same true time): `(t_secs, distance_m)`.
fn true_distances(lead: &[FlightSample], wing: &[FlightSample]) -> Vec<(f64, f64)> {
    let mut j = 0;
    lead.iter()
        .filter_map(|s| {
            while j + 2 < wing.len() && wing[j + 1].t_secs <= s.t_secs {
                j += 1;
            }
            let (w0, w1) = (wing.get(j)?, wing.get(j + 1)?);
            if s.t_secs < w0.t_secs || s.t_secs > w1.t_secs {
                return None;
            }
            let f = (s.t_secs - w0.t_secs) / (w1.t_secs - w0.t_secs);
            let w = [
                w0.state[0] + f * (w1.state[0] - w0.state[0]),
                w0.state[1] + f * (w1.state[1] - w0.state[1]),
            ];
            Some((s.t_secs, (s.state[0] - w[0]).hypot(s.state[1] - w[1])))
        })
        .collect()
}

#[test]
fn the_alarm_fires_well_before_the_closest_approach_and_a_hold_keeps_them_apart() {
    let settings = SeparationSettings::default();
    let (lead_samples, lead_ticks) = fly_lead();
    assert!(lead_ticks.len() > 150, "the lead flew horizons");

    // Without resolution (an operator override): they fly through each other.
    let (wing_samples, seen) = fly_wing(&lead_ticks, false, settings);
    let d = true_distances(&lead_samples, &wing_samples);
    let (t_ca, d_ca) = d
        .iter()
        .copied()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    let t_loss = d.iter().find(|x| x.1 < settings.d_min_m).unwrap().0;
    let t_alarm = nanos_to_secs(*seen.raised.first().expect("an alarm was raised"));
    let (lead_m, wing_m) = seen.margins[seen.margins.len() / 2];
    eprintln!(
        "unresolved: closest {d_ca:.3} m at {t_ca:.2} s, below d_min from {t_loss:.2} s, \
         alarm at {t_alarm:.2} s; margins {lead_m:.3} / {wing_m:.3} m; {} alarm(s)",
        seen.raised.len()
    );
    assert!(d_ca < settings.d_min_m, "the scenario must lose separation");
    assert!(
        t_ca - t_alarm >= 1.0,
        "alarm at {t_alarm:.2} s, closest approach at {t_ca:.2} s"
    );
    assert!(
        t_loss - t_alarm >= 1.0,
        "alarm at {t_alarm:.2} s, loss at {t_loss:.2} s"
    );
    assert_eq!(seen.raised.len(), 1, "one alarm for one encounter");

    // With resolution: the wing holds, the lead passes, the wing goes on.
    let (wing_samples, done) = fly_wing(&lead_ticks, true, settings);
    let d = true_distances(&lead_samples, &wing_samples);
    let (t_min, d_min) = d
        .iter()
        .copied()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    let end = wing_samples.last().unwrap().state;
    eprintln!(
        "resolved: min distance {d_min:.3} m at {t_min:.2} s; holds {:?}; releases {:?}; \
         wing ends at ({:.2}, {:.2})",
        done.holds, done.releases, end[0], end[1]
    );
    assert!(!done.lead_told_to_hold);
    assert!(!done.holds.is_empty() && !done.releases.is_empty());
    assert!(
        d_min >= settings.d_min_m,
        "separation lost: {d_min:.3} m at {t_min:.2} s"
    );
    // It did go on past the crossing once the lead had gone.
    assert!(end[1] > 0.5, "the wing stayed behind: {end:?}");
}
