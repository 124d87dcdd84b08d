//! The downlink delay compensator (server side), (2.4)–(2.5):
//! `x̂(k) = f^{τd}(x(k−τd))`.
//!
//! Telemetry reports the state at its sample time `t_s` (mapped to the server clock
//! with the offset the UAV reports); it reaches the server `τd` later. The server rolls
//! the sample forward to now with its model and the inputs the UAV applied over
//! `[t_s, now)`, which it reconstructs from the horizons it sent:
//!
//! - [`CompensationMode::Thesis`] — the thesis's assumption (Section 4.2): at every
//!   time `t` the UAV applied `u(k|k)`, the step for `t` of the newest horizon the server
//!   had *sent* by `t` (as if `τu = 0`).
//! - [`CompensationMode::Exact`] — the telemetry says which horizon step `(seq, index)`
//!   the UAV was applying at `t_s`; the server continues along that horizon and switches
//!   to each later horizon `j` at its predicted arrival `stamp_j + τ̂u`, where `τ̂u` is
//!   the mean measured uplink delay (from `active_since − stamp` in the telemetry).
//!   Up to `t_s` nothing needs replaying (the state is measured); after `t_s` the only
//!   unknown is when in-flight horizons arrive, so with a constant uplink delay this
//!   replays exactly what the UAV flies.
//! - [`CompensationMode::None`] — the thesis's case (a): the delayed sample is used as
//!   if it were current.
//!
//! **Fractional delays.** The interval `[t_s, now)` is cut where the applied input
//! changes; each constant-input piece is propagated with whole model steps
//! ([`Dynamics::step`], the model in use: nominal or learned) and the remainder `r < dt`
//! with the exact nominal flow ([`NominalModel::step_secs`]) plus the fraction `r/dt` of
//! the model's residual over the nominal step, `(r/dt)·(f(x,u) − f_n(x,u))`. That is
//! exact for the nominal model and first-order accurate for a learned one.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::model::nominal::{NominalModel, NominalParams};
use crate::model::{Dynamics, Input, State};
use crate::{NANOS_PER_SEC, Nanos, nanos_to_secs, secs_to_nanos};

use super::messages::AppliedInput;

/// How the server turns delayed telemetry into the MPC's initial state (and how the UAV
/// picks inputs: `None` also switches the UAV to "first input of the newest horizon").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CompensationMode {
    /// No compensation (thesis case (a)).
    None,
    /// The thesis's compensation: the server assumes `u(k−i|k−i)` was applied.
    Thesis,
    /// Replays the inputs the UAV reports it applied, with measured `τu`.
    #[default]
    Exact,
}

/// Downlink compensator settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DownlinkSettings {
    /// How long sent horizons are kept for replay, s. Default 10.
    pub history_secs: f64,
    /// A sample older than this is not rolled forward (no estimate: the session stops
    /// sending horizons and the UAV's failsafe takes over), s. Default 2.
    pub max_extrapolation_secs: f64,
    /// Number of recent `τu` and `τd` measurements averaged. Default 32.
    pub delay_window: usize,
    /// `τ̂u` assumed by exact mode before the first measurement, s. Default 0.
    pub initial_tau_u_secs: f64,
}

impl Default for DownlinkSettings {
    fn default() -> Self {
        Self {
            history_secs: 10.0,
            max_extrapolation_secs: 2.0,
            delay_window: 32,
            initial_tau_u_secs: 0.0,
        }
    }
}

/// A horizon the server sent, kept for replay.
#[derive(Debug, Clone, PartialEq)]
pub struct SentHorizon {
    /// Its sequence number.
    pub seq: u64,
    /// When `u(k|k)` starts, server clock.
    pub stamp_server_nanos: Nanos,
    /// Step, s.
    pub dt_secs: f64,
    /// `u(k+i|k)`.
    pub inputs: Vec<Input>,
}

impl SentHorizon {
    fn dt_nanos(&self) -> Nanos {
        secs_to_nanos(self.dt_secs).max(1)
    }

    /// The input held at server time `t` and when it stops being held (the next step
    /// boundary). Past the end: zero velocity (the UAV's failsafe holds position).
    fn input_at(&self, t: Nanos) -> (Input, Nanos) {
        let dt = self.dt_nanos();
        let elapsed = (t - self.stamp_server_nanos).max(0);
        let index = elapsed / dt;
        let next = self.stamp_server_nanos + (index + 1) * dt;
        let u = self
            .inputs
            .get(index as usize)
            .copied()
            .unwrap_or_else(Input::zeros);
        (u, next.max(t + 1))
    }
}

/// A telemetry sample on the server clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DownlinkSample {
    /// Sample time, server clock.
    pub stamp_server_nanos: Nanos,
    /// Measured state.
    pub state: State,
    /// The command applied from the sample time on.
    pub command: Input,
    /// Which horizon step (`None`: failsafe).
    pub applied: Option<AppliedInput>,
    /// `applied.active_since_uav_nanos` on the server clock.
    pub active_since_server_nanos: Option<Nanos>,
}

/// What happened to a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SampleOutcome {
    /// The newest sample so far: the estimate now starts from it.
    Newest,
    /// Older than the newest (reordered); used only for delay statistics.
    Older,
}

/// A piece of the reconstructed input signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputSegment {
    /// Start, server clock.
    pub start_server_nanos: Nanos,
    /// End (exclusive), server clock.
    pub end_server_nanos: Nanos,
    /// Input held over the piece.
    pub input: Input,
}

/// The compensated state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DownlinkEstimate {
    /// `x̂(now)`.
    pub state: State,
    /// The sample it was rolled forward from, server clock.
    pub sample_stamp_server_nanos: Nanos,
    /// `now − sample stamp`, s: the horizon of the roll-forward.
    pub age_secs: f64,
}

/// Rolls delayed telemetry forward to now.
#[derive(Debug, Clone)]
pub struct DownlinkCompensator {
    settings: DownlinkSettings,
    nominal_params: NominalParams,
    sent: VecDeque<SentHorizon>,
    latest: Option<DownlinkSample>,
    tau_u_secs: VecDeque<(u64, f64)>,
    tau_d_secs: VecDeque<f64>,
}

impl DownlinkCompensator {
    /// A compensator whose fractional steps use the nominal model with `nominal_params`.
    pub fn new(settings: DownlinkSettings, nominal_params: NominalParams) -> Self {
        Self {
            settings,
            nominal_params,
            sent: VecDeque::new(),
            latest: None,
            tau_u_secs: VecDeque::new(),
            tau_d_secs: VecDeque::new(),
        }
    }

    /// The settings.
    pub fn settings(&self) -> &DownlinkSettings {
        &self.settings
    }

    /// Records a horizon as sent at its stamp.
    pub fn record_sent(&mut self, horizon: SentHorizon) {
        let keep_from = horizon.stamp_server_nanos - secs_to_nanos(self.settings.history_secs);
        self.sent.push_back(horizon);
        while self
            .sent
            .front()
            .is_some_and(|h| h.stamp_server_nanos < keep_from)
        {
            self.sent.pop_front();
        }
    }

    /// The horizons kept.
    pub fn sent(&self) -> impl Iterator<Item = &SentHorizon> {
        self.sent.iter()
    }

    fn find_sent(&self, seq: u64) -> Option<&SentHorizon> {
        self.sent.iter().find(|h| h.seq == seq)
    }

    /// Takes a telemetry sample received at `received_server_nanos`.
    pub fn on_sample(
        &mut self,
        sample: DownlinkSample,
        received_server_nanos: Nanos,
    ) -> SampleOutcome {
        push_window(
            &mut self.tau_d_secs,
            nanos_to_secs(received_server_nanos - sample.stamp_server_nanos),
            self.settings.delay_window,
        );
        if let (Some(a), Some(since)) = (sample.applied, sample.active_since_server_nanos) {
            let known = self.tau_u_secs.iter().any(|(s, _)| *s == a.horizon_seq);
            if !known {
                if let Some(h) = self.find_sent(a.horizon_seq) {
                    let tau = nanos_to_secs(since - h.stamp_server_nanos);
                    let window = self.settings.delay_window;
                    if self.tau_u_secs.len() >= window {
                        self.tau_u_secs.pop_front();
                    }
                    self.tau_u_secs.push_back((a.horizon_seq, tau));
                }
            }
        }
        if self
            .latest
            .is_some_and(|l| l.stamp_server_nanos >= sample.stamp_server_nanos)
        {
            return SampleOutcome::Older;
        }
        self.latest = Some(sample);
        SampleOutcome::Newest
    }

    /// The newest sample.
    pub fn latest(&self) -> Option<&DownlinkSample> {
        self.latest.as_ref()
    }

    /// Mean measured uplink delay `τu`, s (`None` before a measurement).
    pub fn tau_u_secs(&self) -> Option<f64> {
        mean(self.tau_u_secs.iter().map(|(_, t)| *t))
    }

    /// Mean measured downlink delay `τd`, s.
    pub fn tau_d_secs(&self) -> Option<f64> {
        mean(self.tau_d_secs.iter().copied())
    }

    /// The input signal the mode assumes over `[from, to)` starting from `sample`.
    pub fn input_schedule(
        &self,
        mode: CompensationMode,
        sample: &DownlinkSample,
        to_server_nanos: Nanos,
    ) -> Vec<InputSegment> {
        let from = sample.stamp_server_nanos;
        let mut out = Vec::new();
        if to_server_nanos <= from || mode == CompensationMode::None {
            return out;
        }
        // Exact mode: the base is the horizon in use at the sample (or the failsafe
        // command), and later horizons switch in at their predicted arrival.
        let tau_u = secs_to_nanos(
            self.tau_u_secs()
                .unwrap_or(self.settings.initial_tau_u_secs),
        );
        let base = sample.applied.and_then(|a| self.find_sent(a.horizon_seq));
        let switches: Vec<(Nanos, &SentHorizon)> = match mode {
            CompensationMode::Thesis => self
                .sent
                .iter()
                .map(|h| (h.stamp_server_nanos, h))
                .collect(),
            _ => self
                .sent
                .iter()
                .filter(|h| match base {
                    Some(b) => h.stamp_server_nanos > b.stamp_server_nanos,
                    None => h.stamp_server_nanos + tau_u > from,
                })
                .map(|h| ((h.stamp_server_nanos + tau_u).max(from + 1), h))
                .collect(),
        };
        let mut t = from;
        while t < to_server_nanos {
            // The source at t: the last switch at or before t.
            let idx = switches.partition_point(|(at, _)| *at <= t);
            let current = if idx > 0 {
                Some(switches[idx - 1].1)
            } else if mode == CompensationMode::Exact {
                base
            } else {
                None
            };
            let next_switch = switches.get(idx).map(|(at, _)| *at).unwrap_or(Nanos::MAX);
            let (input, step_end) = match current {
                Some(h) => h.input_at(t),
                None => (sample.command, Nanos::MAX),
            };
            let end = step_end.min(next_switch).min(to_server_nanos);
            match out.last_mut() {
                Some(InputSegment {
                    end_server_nanos,
                    input: last,
                    ..
                }) if *last == input => *end_server_nanos = end,
                _ => out.push(InputSegment {
                    start_server_nanos: t,
                    end_server_nanos: end,
                    input,
                }),
            }
            t = end;
        }
        out
    }

    /// `x̂(now)` by the mode's rule with `model`; `None` without a sample or when the
    /// newest sample is older than `max_extrapolation_secs`.
    pub fn estimate(
        &self,
        mode: CompensationMode,
        model: &dyn Dynamics,
        now_server_nanos: Nanos,
    ) -> Option<DownlinkEstimate> {
        let sample = self.latest.as_ref()?;
        let age_secs = nanos_to_secs(now_server_nanos - sample.stamp_server_nanos);
        if age_secs > self.settings.max_extrapolation_secs {
            return None;
        }
        let segments = self.input_schedule(mode, sample, now_server_nanos);
        let state = propagate(model, &self.nominal_params, &sample.state, &segments);
        Some(DownlinkEstimate {
            state,
            sample_stamp_server_nanos: sample.stamp_server_nanos,
            age_secs,
        })
    }
}

/// Rolls `x0` through piecewise-constant `segments`: whole steps with `model`, the
/// remainder with the nominal flow plus the scaled residual (see the module docs).
pub fn propagate(
    model: &dyn Dynamics,
    nominal_params: &NominalParams,
    x0: &State,
    segments: &[InputSegment],
) -> State {
    let dt = model.dt_secs();
    let dt_nanos = secs_to_nanos(dt).max(1);
    let nominal = NominalModel::new(*nominal_params, dt).ok();
    let mut x = *x0;
    for seg in segments {
        let duration = (seg.end_server_nanos - seg.start_server_nanos).max(0);
        let u = seg.input;
        for _ in 0..duration / dt_nanos {
            x = model.step(&x, &u);
        }
        let rem_secs = (duration % dt_nanos) as f64 / NANOS_PER_SEC;
        if rem_secs > 0.0 {
            x = match &nominal {
                Some(n) => {
                    let residual = model.step(&x, &u) - n.step(&x, &u);
                    n.step_secs(&x, &u, rem_secs) + residual * (rem_secs / dt)
                }
                // Invalid nominal parameters (cannot happen once a session validated
                // them): interpolate the model's own step linearly.
                None => x + (model.step(&x, &u) - x) * (rem_secs / dt),
            };
        }
    }
    x
}

fn push_window(window: &mut VecDeque<f64>, value: f64, len: usize) {
    if window.len() >= len.max(1) {
        window.pop_front();
    }
    window.push_back(value);
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (n, sum) = values.fold((0usize, 0.0), |(n, s), v| (n + 1, s + v));
    (n > 0).then(|| sum / n as f64)
}
