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
//!   the UAV was applying at `t_s`. Up to `t_s` nothing needs replaying (the state is
//!   measured); after `t_s` the UAV continues along that horizon until a newer one
//!   arrives, and the only unknown is when the in-flight horizons arrive. The server
//!   measures `τu` for every horizon the telemetry reports (`active_since − stamp`) and
//!   replays the *expected* input: each later horizon weighted by the probability,
//!   under the empirical distribution of `τu` and conditioned on it not having arrived
//!   by `t_s`, that it is the newest arrived at `t`. With a constant `τu` this is
//!   exactly the signal the UAV flew; with a varying one it is the minimum-mean-square
//!   choice for a linear model. (Before the first `τu` measurement each horizon is
//!   assumed to switch in at `stamp + initial_tau_u_secs`.)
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
use crate::model::{Dynamics, Input, State, switch_command};
use crate::{NANOS_PER_SEC, Nanos, nanos_to_secs, secs_to_nanos};

use super::messages::{AppliedInput, Horizon};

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

impl CompensationMode {
    /// Every mode (for lists and schemas of the allowed values).
    pub const ALL: [CompensationMode; 3] = [
        CompensationMode::None,
        CompensationMode::Thesis,
        CompensationMode::Exact,
    ];
}

/// Downlink compensator settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DownlinkSettings {
    /// How long sent horizons are kept for replay, s. Default 10.
    pub history_secs: f64,
    /// A sample older than this is not rolled forward (no estimate: the session stops
    /// sending horizons and the UAV's failsafe takes over), s. Default 2.
    pub max_extrapolation_secs: f64,
    /// Number of recent `τu` and `τd` measurements kept (exact mode uses the `τu`
    /// ones as an empirical distribution). Default 64.
    pub delay_window: usize,
    /// `τ̂u` assumed by exact mode before the first measurement, s. Default 0.
    pub initial_tau_u_secs: f64,
    /// Time resolution of exact mode's expected-input signal, s. Default 0.01 (the
    /// UAV's inner-loop step: arrivals are only acted on at inner-loop ticks).
    pub exact_resolution_secs: f64,
}

impl Default for DownlinkSettings {
    fn default() -> Self {
        Self {
            history_secs: 10.0,
            max_extrapolation_secs: 2.0,
            delay_window: 64,
            initial_tau_u_secs: 0.0,
            exact_resolution_secs: 0.01,
        }
    }
}

/// Longest time a [`DownlinkSettings`] field may hold, s: a minute of delay or
/// extrapolation is already no control at all.
pub const MAX_DOWNLINK_SECS: f64 = 60.0;

/// Longest sent-horizon history accepted, s.
pub const MAX_HISTORY_SECS: f64 = 3600.0;

/// Most delay measurements kept per direction.
pub const MAX_DELAY_WINDOW: usize = 4096;

/// A [`DownlinkSettings`] field out of range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("invalid downlink setting `{field}`: {reason}")]
pub struct InvalidDownlinkSetting {
    /// The field.
    pub field: &'static str,
    /// The rule it breaks.
    pub reason: &'static str,
}

impl DownlinkSettings {
    /// Checks every field: times finite and in range (the history and the
    /// extrapolation limit and the exact grid's step above 0), the delay window in
    /// `1..=MAX_DELAY_WINDOW`.
    pub fn validate(&self) -> Result<(), InvalidDownlinkSetting> {
        let invalid = |field, reason| Err(InvalidDownlinkSetting { field, reason });
        if !(self.history_secs > 0.0 && self.history_secs <= MAX_HISTORY_SECS) {
            return invalid("history_secs", "must be in (0, 3600] s");
        }
        for (field, value) in [
            ("max_extrapolation_secs", self.max_extrapolation_secs),
            ("exact_resolution_secs", self.exact_resolution_secs),
        ] {
            if !(value > 0.0 && value <= MAX_DOWNLINK_SECS) {
                return invalid(field, "must be in (0, 60] s");
            }
        }
        if !(0.0..=MAX_DOWNLINK_SECS).contains(&self.initial_tau_u_secs) {
            return invalid("initial_tau_u_secs", "must be in [0, 60] s");
        }
        if !(1..=MAX_DELAY_WINDOW).contains(&self.delay_window) {
            return invalid("delay_window", "must be in 1..=4096");
        }
        Ok(())
    }
}

/// Most cuts of exact mode's fixed grid: the grid's step grows when the span would
/// need more, so the schedule's size never depends on the stamps it is given.
pub const MAX_GRID_CUTS: usize = 4096;

/// Most sent horizons kept, whatever the tick times (`history_secs` at 10 Hz is 100).
pub const MAX_SENT: usize = 1024;

/// Step length of a sent horizon, ns (at least 1).
fn dt_nanos(h: &Horizon) -> Nanos {
    secs_to_nanos(h.dt_secs).max(1)
}

/// The input a sent horizon holds at server time `t` and when it stops being held (the
/// next step boundary). Past the end: zero velocity (the UAV's failsafe holds position)
/// for good, so a long span past the end is one piece, not one per step.
fn input_at(h: &Horizon, t: Nanos) -> (Input, Nanos) {
    let dt = dt_nanos(h);
    let elapsed = t.saturating_sub(h.stamp_server_nanos).max(0);
    let index = elapsed / dt;
    match h.input(usize::try_from(index).unwrap_or(usize::MAX)) {
        Some(u) => {
            let next = h
                .stamp_server_nanos
                .saturating_add(index.saturating_add(1).saturating_mul(dt));
            (u, next.max(t.saturating_add(1)))
        }
        None => (Input::zeros(), Nanos::MAX),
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
    /// `x̂(now)`, or `x̂(now + d)` for a model with an input delay `d`.
    pub state: State,
    /// The sample it was rolled forward from, server clock.
    pub sample_stamp_server_nanos: Nanos,
    /// `now − sample stamp`, s: the horizon of the roll-forward.
    pub age_secs: f64,
    /// The command in force at the end of the roll-forward (the one the next planned
    /// input replaces; a model's feedforward jumps by the difference).
    pub command: Input,
}

/// Rolls delayed telemetry forward to now.
#[derive(Debug, Clone)]
pub struct DownlinkCompensator {
    settings: DownlinkSettings,
    nominal_params: NominalParams,
    /// The horizons sent, as sent (the wire type: what the UAV flies is what is replayed).
    sent: VecDeque<Horizon>,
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
    pub fn record_sent(&mut self, horizon: Horizon) {
        let keep_from = horizon
            .stamp_server_nanos
            .saturating_sub(secs_to_nanos(self.settings.history_secs));
        self.sent.push_back(horizon);
        while self
            .sent
            .front()
            .is_some_and(|h| h.stamp_server_nanos < keep_from)
            || self.sent.len() > MAX_SENT
        {
            self.sent.pop_front();
        }
    }

    /// The horizons kept.
    pub fn sent(&self) -> impl Iterator<Item = &Horizon> {
        self.sent.iter()
    }

    fn find_sent(&self, seq: u64) -> Option<&Horizon> {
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
            nanos_to_secs(received_server_nanos.saturating_sub(sample.stamp_server_nanos)),
            self.settings.delay_window,
        );
        if let (Some(a), Some(since)) = (sample.applied, sample.active_since_server_nanos) {
            let known = self.tau_u_secs.iter().any(|(s, _)| *s == a.horizon_seq);
            if !known && let Some(h) = self.find_sent(a.horizon_seq) {
                let tau = nanos_to_secs(since.saturating_sub(h.stamp_server_nanos));
                let window = self.settings.delay_window;
                if self.tau_u_secs.len() >= window {
                    self.tau_u_secs.pop_front();
                }
                self.tau_u_secs.push_back((a.horizon_seq, tau));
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

    /// Drops the newest sample (the link it came over ended), so the next sample is the
    /// newest whatever its stamp; the delay statistics and sent horizons stay.
    pub fn forget_latest(&mut self) {
        self.latest = None;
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
        if mode == CompensationMode::Exact && !self.tau_u_secs.is_empty() {
            return self.expected_schedule(sample, to_server_nanos);
        }
        // Exact mode before any `τu` measurement: the base is the horizon in use at the
        // sample (or the failsafe command), and later horizons switch in at
        // `stamp + initial_tau_u_secs`.
        let tau_u = secs_to_nanos(
            self.tau_u_secs()
                .unwrap_or(self.settings.initial_tau_u_secs),
        );
        let base = sample.applied.and_then(|a| self.find_sent(a.horizon_seq));
        let switches: Vec<(Nanos, &Horizon)> = match mode {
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
                    None => h.stamp_server_nanos.saturating_add(tau_u) > from,
                })
                .map(|h| {
                    let at = h.stamp_server_nanos.saturating_add(tau_u);
                    (at.max(from.saturating_add(1)), h)
                })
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
                Some(h) => input_at(h, t),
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

    /// Exact mode's input signal: the horizon in use at the sample, mixed with each
    /// later horizon `j` by the probability that it is the one in use at `t`,
    /// `P(j arrived by t | not by t_s) · Π_{j' newer} P(j' not arrived by t | not by t_s)`,
    /// from the empirical distribution of the measured `τu` (a horizon later than every
    /// measurement is assumed not to arrive within the window). The result is the expected applied input; for a linear model it gives
    /// the minimum-mean-square state estimate, and with a constant `τu` it is exactly
    /// the signal the UAV flew.
    fn expected_schedule(&self, sample: &DownlinkSample, to: Nanos) -> Vec<InputSegment> {
        let from = sample.stamp_server_nanos;
        let mut taus: Vec<Nanos> = self
            .tau_u_secs
            .iter()
            .map(|(_, t)| secs_to_nanos(*t))
            .collect();
        taus.sort_unstable();
        let n = taus.len() as f64;
        // F(d) = #{τ ≤ d} / n.
        let cdf = |d: Nanos| taus.partition_point(|t| *t <= d) as f64 / n;
        let base = sample.applied.and_then(|a| self.find_sent(a.horizon_seq));
        let max_tau = taus.last().copied().unwrap_or(0);
        let candidates: Vec<&Horizon> = self
            .sent
            .iter()
            .filter(|h| match base {
                Some(b) => h.stamp_server_nanos > b.stamp_server_nanos,
                // In failsafe: any horizon that may still be in flight.
                None => h.stamp_server_nanos.saturating_add(max_tau) >= from,
            })
            .filter(|h| h.stamp_server_nanos < to)
            .collect();
        // Breakpoints: a fixed grid (arrival probabilities change continuously) and
        // every step boundary of every horizon involved.
        let span = to.saturating_sub(from);
        let res = secs_to_nanos(self.settings.exact_resolution_secs)
            .max(1)
            .max(span / MAX_GRID_CUTS as Nanos + 1);
        let mut cuts: Vec<Nanos> = (0..MAX_GRID_CUTS as Nanos)
            .map(|m| from.saturating_add(m.saturating_mul(res)))
            .take_while(|t| *t < to)
            .collect();
        for h in candidates.iter().copied().chain(base) {
            // At most one cut per step of the horizon (its length is bounded by the
            // message limits).
            let dt = dt_nanos(h);
            let first = from.saturating_sub(h.stamp_server_nanos).max(0) / dt + 1;
            let end = h
                .stamp_server_nanos
                .saturating_add(dt.saturating_mul(h.inputs.len() as Nanos));
            let mut b = h
                .stamp_server_nanos
                .saturating_add(first.saturating_mul(dt));
            while b < to && b <= end {
                cuts.push(b);
                b = b.saturating_add(dt);
            }
        }
        cuts.push(to);
        cuts.sort_unstable();
        cuts.dedup();
        let mut out: Vec<InputSegment> = Vec::with_capacity(cuts.len());
        for w in cuts.windows(2) {
            let (a, b) = (w[0], w[1]);
            let mid = a + (b - a) / 2; // a < b: no overflow
            let mut input = Input::zeros();
            // Newest first: each candidate takes the probability mass left over by the
            // newer ones.
            let mut remaining = 1.0;
            for h in candidates.iter().rev() {
                let lo = cdf(from.saturating_sub(h.stamp_server_nanos));
                let hi = cdf(mid.saturating_sub(h.stamp_server_nanos));
                let p = if lo < 1.0 {
                    ((hi - lo) / (1.0 - lo)).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                if p > 0.0 {
                    input += input_at(h, mid).0 * (remaining * p);
                    remaining *= 1.0 - p;
                }
            }
            let base_input = match base {
                Some(h) => input_at(h, mid).0,
                None => sample.command,
            };
            input += base_input * remaining;
            out.push(InputSegment {
                start_server_nanos: a,
                end_server_nanos: b,
                input,
            });
        }
        out
    }

    /// `x̂(now + d)` by the mode's rule with `model`, `d` = [`Dynamics::input_delay_secs`]
    /// (0 for most models): the state a command sent now will meet when it acts. Under
    /// an input delay the dynamics at `t` are driven by the command applied at `t − d`,
    /// so the roll-forward from the sample at `t_s` uses the mode's input signal over
    /// `[t_s − d, now)`, shifted by `d` (commands before the sample are taken as the
    /// horizon in use at it). `None` without a sample or when the newest sample is older
    /// than `max_extrapolation_secs`; mode `None` predicts nothing, delay or not.
    pub fn estimate(
        &self,
        mode: CompensationMode,
        model: &dyn Dynamics,
        now_server_nanos: Nanos,
    ) -> Option<DownlinkEstimate> {
        let sample = self.latest.as_ref()?;
        let age_secs = nanos_to_secs(now_server_nanos.saturating_sub(sample.stamp_server_nanos));
        if age_secs > self.settings.max_extrapolation_secs {
            return None;
        }
        let delay = secs_to_nanos(model.input_delay_secs().max(0.0));
        let segments = if delay > 0 {
            let earlier = DownlinkSample {
                stamp_server_nanos: sample.stamp_server_nanos.saturating_sub(delay),
                ..*sample
            };
            let mut segments = self.input_schedule(mode, &earlier, now_server_nanos);
            for seg in &mut segments {
                seg.start_server_nanos = seg.start_server_nanos.saturating_add(delay);
                seg.end_server_nanos = seg.end_server_nanos.saturating_add(delay);
            }
            segments
        } else {
            self.input_schedule(mode, sample, now_server_nanos)
        };
        let state = propagate(model, &self.nominal_params, &sample.state, &segments);
        Some(DownlinkEstimate {
            state,
            sample_stamp_server_nanos: sample.stamp_server_nanos,
            age_secs,
            command: segments.last().map_or(sample.command, |s| s.input),
        })
    }
}

/// Rolls `x0` through piecewise-constant `segments`: whole steps with `model`, the
/// remainder with the nominal flow plus the scaled residual (see the module docs). At
/// each change of the input a model's feedforward jump is applied
/// ([`crate::model::switch_command`]); `x0` is taken with the first segment's input
/// already in force (a sample taken just before a switch at its own instant misses
/// that one jump).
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
    let mut applied = segments.first().map_or_else(Input::zeros, |s| s.input);
    for seg in segments {
        x = switch_command(model, &x, &applied, &seg.input);
        applied = seg.input;
        let duration = seg
            .end_server_nanos
            .saturating_sub(seg.start_server_nanos)
            .max(0);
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
