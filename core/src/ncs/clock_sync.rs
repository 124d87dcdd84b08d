//! Clock synchronisation between the UAV and the server, (2.6)–(2.7), done the way
//! NTP does it.
//!
//! Each exchange yields four timestamps: `t0` (UAV sends, UAV clock), `t1` (server
//! receives, server clock), `t2` (server replies, server clock), `t3` (UAV receives,
//! UAV clock). With `θ = server − uav`:
//!
//! ```text
//! offset θ̂ = ((t1 − t0) + (t2 − t3)) / 2        delay δ = (t3 − t0) − (t2 − t1)
//! ```
//!
//! `θ̂ − θ = (d_up − d_down)/2`, so a single sample is off by half the asymmetry of its
//! own two one-way delays. Queueing makes delays positive-skewed, and the samples with
//! the smallest round trip are the ones whose one-way delays are both closest to the
//! propagation floor, hence the least asymmetric (the error is at most half the delay's
//! excess over the floor). So, like NTP's clock filter, samples are preferred by low
//! delay — softly: every sample of the last [`ClockSyncSettings::history_len`] is
//! weighted by the inverse square of its error bound (plus a scale that widens when the
//! delay noise looks symmetric rather than queueing-like, see the code), so several
//! near-floor samples average out their residual asymmetries. The offset is the
//! weighted mean; once the history spans [`ClockSyncSettings::min_drift_span_secs`] the
//! clocks' rate difference (drift) is fitted too, `θ(t) = θ_ref + drift·(t − t_ref)`, by
//! weighted least squares. Before [`ClockSyncSettings::min_samples`] samples the state
//! is [`ClockSyncState::NeedsMoreSamples`].
//!
//! The client sends requests in a burst (every `burst_interval_secs`) until it has an
//! estimate, then re-syncs every `resync_interval_secs`.
//!
//! Limits: a constant asymmetry of the propagation delays (the floor) is invisible to
//! any two-way method; the error is then bounded by `asymmetry / 2`.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::{NANOS_PER_SEC, Nanos, secs_to_nanos};

use super::messages::{ServerToUav, UavToServer};

/// Clock-sync settings (UAV side).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClockSyncSettings {
    /// Interval between requests until the first estimate, s. Default 0.05.
    pub burst_interval_secs: f64,
    /// Interval between requests once synced, s. Default 0.5.
    pub resync_interval_secs: f64,
    /// Samples needed for a first estimate. Default 4.
    pub min_samples: usize,
    /// Length of the clock filter window: its minimum-delay sample is the estimate's
    /// reference time and reported delay. Default 8 (NTP's clock filter length).
    pub filter_window: usize,
    /// Samples kept for the drift fit. Default 128 (≈ 1 min at 0.5 s re-sync).
    pub history_len: usize,
    /// Time the history must span before a drift is fitted, s. Default 10.
    pub min_drift_span_secs: f64,
    /// Requests without a reply after this long are forgotten, s. Default 10.
    pub request_timeout_secs: f64,
    /// Error floor in the drift fit's weights `1/((δᵢ − δ_min)/2 + floor)²`, s.
    /// Default 0.5e-3: samples within a millisecond of the best count about equally.
    pub weight_floor_secs: f64,
    /// A fitted drift beyond ±this is refused (the estimate falls back to no drift),
    /// ppm. Default 500 (crystal oscillators are within ±100).
    pub max_drift_ppm: f64,
}

impl Default for ClockSyncSettings {
    fn default() -> Self {
        Self {
            burst_interval_secs: 0.05,
            resync_interval_secs: 0.5,
            min_samples: 4,
            filter_window: 8,
            history_len: 128,
            min_drift_span_secs: 10.0,
            request_timeout_secs: 10.0,
            weight_floor_secs: 0.5e-3,
            max_drift_ppm: 500.0,
        }
    }
}

/// Invalid clock-sync settings.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid clock-sync setting `{field}`: {reason}")]
pub struct ClockSyncSettingsError {
    /// The field.
    pub field: &'static str,
    /// The rule it breaks.
    pub reason: &'static str,
}

impl ClockSyncSettings {
    /// Checks the settings once.
    pub fn validate(&self) -> Result<(), ClockSyncSettingsError> {
        let positive = |field, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ClockSyncSettingsError {
                    field,
                    reason: "must be finite and > 0",
                })
            }
        };
        positive("burst_interval_secs", self.burst_interval_secs)?;
        positive("resync_interval_secs", self.resync_interval_secs)?;
        positive("min_drift_span_secs", self.min_drift_span_secs)?;
        positive("request_timeout_secs", self.request_timeout_secs)?;
        positive("weight_floor_secs", self.weight_floor_secs)?;
        positive("max_drift_ppm", self.max_drift_ppm)?;
        if self.min_samples == 0 || self.filter_window == 0 || self.history_len < self.filter_window
        {
            return Err(ClockSyncSettingsError {
                field: "min_samples/filter_window/history_len",
                reason: "need min_samples ≥ 1, filter_window ≥ 1, history_len ≥ filter_window",
            });
        }
        Ok(())
    }
}

/// One completed exchange.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClockSample {
    /// UAV send time, UAV clock.
    pub t0_uav_nanos: Nanos,
    /// Server receive time, server clock.
    pub t1_server_nanos: Nanos,
    /// Server send time, server clock.
    pub t2_server_nanos: Nanos,
    /// UAV receive time, UAV clock.
    pub t3_uav_nanos: Nanos,
}

impl ClockSample {
    /// `θ̂ = ((t1 − t0) + (t2 − t3)) / 2`, server − uav, ns.
    pub fn offset_nanos(&self) -> f64 {
        // In f64: the server's stamps come off the wire and may be anything.
        ((self.t1_server_nanos as f64 - self.t0_uav_nanos as f64)
            + (self.t2_server_nanos as f64 - self.t3_uav_nanos as f64))
            / 2.0
    }

    /// `δ = (t3 − t0) − (t2 − t1)`, the round trip minus the server's hold time, ns.
    pub fn delay_nanos(&self) -> Nanos {
        self.t3_uav_nanos
            .saturating_sub(self.t0_uav_nanos)
            .saturating_sub(self.t2_server_nanos.saturating_sub(self.t1_server_nanos))
    }

    /// Midpoint of the exchange on the UAV clock, where the offset sample belongs.
    pub fn mid_uav_nanos(&self) -> Nanos {
        self.t0_uav_nanos
            .saturating_add(self.t3_uav_nanos.saturating_sub(self.t0_uav_nanos) / 2)
    }
}

/// The current clock model: `server = uav + offset_nanos + drift·(uav − ref_uav_nanos)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClockEstimate {
    /// Offset `server − uav` at `ref_uav_nanos`, ns.
    pub offset_nanos: f64,
    /// Rate difference `d(server − uav)/d(uav)`, dimensionless (1e-6 = 1 ppm).
    pub drift: f64,
    /// Reference time of the model, UAV clock.
    pub ref_uav_nanos: Nanos,
    /// Smallest delay in the last filter window, ns.
    pub best_delay_nanos: Nanos,
    /// Samples held.
    pub samples: usize,
    /// Whether `drift` was fitted (false: drift assumed 0 so far).
    pub drift_fitted: bool,
}

impl ClockEstimate {
    /// `server − uav` at UAV time `uav_nanos`, ns.
    pub fn offset_at(&self, uav_nanos: Nanos) -> f64 {
        self.offset_nanos + self.drift * uav_nanos.saturating_sub(self.ref_uav_nanos) as f64
    }

    /// A UAV-clock time on the server clock.
    pub fn to_server_nanos(&self, uav_nanos: Nanos) -> Nanos {
        uav_nanos.saturating_add(self.offset_at(uav_nanos).round() as Nanos)
    }

    /// A server-clock time on the UAV clock (the exact inverse of the linear model).
    pub fn to_uav_nanos(&self, server_nanos: Nanos) -> Nanos {
        // s = u + θ + d(u − r)  ⇒  u − r = (s − r − θ)/(1 + d)
        let rel = server_nanos.saturating_sub(self.ref_uav_nanos) as f64 - self.offset_nanos;
        self.ref_uav_nanos
            .saturating_add((rel / (1.0 + self.drift)).round() as Nanos)
    }

    /// Drift in parts per million.
    pub fn drift_ppm(&self) -> f64 {
        self.drift * 1e6
    }
}

/// Whether an estimate exists yet.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum ClockSyncState {
    /// Fewer than `min_samples` exchanges so far.
    NeedsMoreSamples {
        /// Samples held.
        have: usize,
        /// Samples needed.
        need: usize,
    },
    /// Synchronised.
    Synced(ClockEstimate),
}

/// What happened to a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplyOutcome {
    /// Used as a sample.
    Accepted,
    /// Not a reply to an outstanding request (duplicate, timed out, forged).
    Unsolicited,
    /// Timestamps inconsistent (t3 < t0, t2 < t1, or negative delay).
    Inconsistent,
}

/// The UAV side of clock sync: decides when to ask, filters the answers, converts times.
#[derive(Debug, Clone)]
pub struct ClockSyncClient {
    settings: ClockSyncSettings,
    samples: VecDeque<ClockSample>,
    next_seq: u64,
    outstanding: VecDeque<(u64, Nanos)>,
    last_request_uav_nanos: Option<Nanos>,
    estimate: Option<ClockEstimate>,
}

impl ClockSyncClient {
    /// A client with no samples.
    pub fn new(settings: ClockSyncSettings) -> Result<Self, ClockSyncSettingsError> {
        settings.validate()?;
        Ok(Self {
            settings,
            samples: VecDeque::new(),
            next_seq: 0,
            outstanding: VecDeque::new(),
            last_request_uav_nanos: None,
            estimate: None,
        })
    }

    /// The settings.
    pub fn settings(&self) -> &ClockSyncSettings {
        &self.settings
    }

    /// A request if one is due at `now_uav_nanos` (burst before the first estimate,
    /// then every `resync_interval_secs`).
    pub fn poll(&mut self, now_uav_nanos: Nanos) -> Option<UavToServer> {
        let interval = if self.estimate.is_some() {
            self.settings.resync_interval_secs
        } else {
            self.settings.burst_interval_secs
        };
        let due = self
            .last_request_uav_nanos
            .is_none_or(|last| now_uav_nanos.saturating_sub(last) >= secs_to_nanos(interval));
        if !due {
            return None;
        }
        Some(self.request(now_uav_nanos))
    }

    /// A request now, regardless of the schedule.
    pub fn request(&mut self, now_uav_nanos: Nanos) -> UavToServer {
        let timeout = secs_to_nanos(self.settings.request_timeout_secs);
        self.outstanding
            .retain(|(_, t0)| now_uav_nanos.saturating_sub(*t0) < timeout);
        let seq = self.next_seq;
        self.next_seq += 1;
        self.outstanding.push_back((seq, now_uav_nanos));
        // Bound memory if replies never come.
        while self.outstanding.len() > 64 {
            self.outstanding.pop_front();
        }
        self.last_request_uav_nanos = Some(now_uav_nanos);
        UavToServer::ClockSyncRequest {
            seq,
            t0_uav_nanos: now_uav_nanos,
        }
    }

    /// Handles a `clock_sync_reply` received at `t3_uav_nanos`. Other messages are
    /// ignored ([`ReplyOutcome::Unsolicited`]).
    pub fn on_reply(&mut self, reply: &ServerToUav, t3_uav_nanos: Nanos) -> ReplyOutcome {
        let ServerToUav::ClockSyncReply {
            seq,
            t0_uav_nanos,
            t1_server_nanos,
            t2_server_nanos,
        } = *reply
        else {
            return ReplyOutcome::Unsolicited;
        };
        let Some(pos) = self
            .outstanding
            .iter()
            .position(|&(s, t0)| s == seq && t0 == t0_uav_nanos)
        else {
            return ReplyOutcome::Unsolicited;
        };
        self.outstanding.remove(pos);
        let sample = ClockSample {
            t0_uav_nanos,
            t1_server_nanos,
            t2_server_nanos,
            t3_uav_nanos,
        };
        if t3_uav_nanos < t0_uav_nanos
            || t2_server_nanos < t1_server_nanos
            || sample.delay_nanos() < 0
        {
            return ReplyOutcome::Inconsistent;
        }
        self.add_sample(sample);
        ReplyOutcome::Accepted
    }

    /// Adds a completed exchange directly (for callers that run their own transport).
    pub fn add_sample(&mut self, sample: ClockSample) {
        self.samples.push_back(sample);
        while self.samples.len() > self.settings.history_len {
            self.samples.pop_front();
        }
        self.estimate = self.compute_estimate();
    }

    fn compute_estimate(&self) -> Option<ClockEstimate> {
        if self.samples.len() < self.settings.min_samples {
            return None;
        }
        let samples = &self.samples;
        // The clock filter's pick: the minimum-delay sample of the last window; the
        // model is referenced to its time and reports its delay.
        let window_start = samples.len().saturating_sub(self.settings.filter_window);
        let best = samples
            .iter()
            .skip(window_start)
            .min_by_key(|s| s.delay_nanos())
            .copied()?;
        let ref_uav_nanos = best.mid_uav_nanos();
        // Weights: a sample's offset error is at most half its delay excess over the
        // floor, |θ̂ᵢ − θ| ≤ (δᵢ − δ_floor)/2 (the least delay held stands in for the
        // floor), so sample i gets weight 1/((δᵢ − δ_floor)/2 + σ0)². How hard to lean
        // on the near-floor samples depends on the delay noise: with queueing (positive
        // skew) the near-floor samples are nearly symmetric and a small σ0 is right; with
        // symmetric noise (e.g. Gaussian) a low round trip says nothing about the
        // asymmetry and a plain average of many samples is better. So σ0 is chosen from
        // a ladder (the floor setting, the lower-quartile and median delay excess, ∞ =
        // equal weights) by the smallest leave-one-out (HC3) standard error of the
        // estimate at the newest sample.
        let mut delays: Vec<Nanos> = samples.iter().map(|p| p.delay_nanos()).collect();
        delays.sort_unstable();
        let floor = delays[0] as f64;
        let ts: Vec<f64> = samples
            .iter()
            .map(|p| (p.mid_uav_nanos() - ref_uav_nanos) as f64)
            .collect();
        let ys: Vec<f64> = samples.iter().map(|p| p.offset_nanos()).collect();
        let excess: Vec<f64> = samples
            .iter()
            .map(|p| (p.delay_nanos() as f64 - floor) / 2.0)
            .collect();
        let t_eval = ts.last().copied().unwrap_or(0.0);
        let span = samples
            .back()
            .zip(samples.front())
            .map(|(l, f)| (l.mid_uav_nanos() - f.mid_uav_nanos()) as f64 / NANOS_PER_SEC)
            .unwrap_or(0.0);
        let fit_drift = samples.len() > self.settings.filter_window
            && span >= self.settings.min_drift_span_secs;
        let half = |q: usize| (delays[q] as f64 - floor) / 2.0;
        let ladder = [
            self.settings.weight_floor_secs * NANOS_PER_SEC,
            half(delays.len() / 4),
            half(delays.len() / 2),
            f64::INFINITY,
        ];
        let mut best_fit: Option<(f64, f64, f64, bool)> = None; // (se, offset, drift, fitted)
        for sigma0 in ladder {
            let ws: Vec<f64> = excess
                .iter()
                .map(|e| {
                    if sigma0.is_finite() {
                        1.0 / (e + sigma0.max(1.0)).powi(2)
                    } else {
                        1.0
                    }
                })
                .collect();
            let Some(fit) = weighted_fit(&ts, &ys, &ws, t_eval, fit_drift) else {
                continue;
            };
            let (se, a, b) = fit;
            let (drift, fitted) = if fit_drift && b.abs() <= self.settings.max_drift_ppm * 1e-6 {
                (b, true)
            } else {
                (0.0, false)
            };
            let (se, a) = if fit_drift && !fitted {
                // Refused drift: fall back to the weighted mean for this σ0.
                match weighted_fit(&ts, &ys, &ws, t_eval, false) {
                    Some((se, a, _)) => (se, a),
                    None => continue,
                }
            } else {
                (se, a)
            };
            if best_fit.is_none_or(|(best_se, ..)| se < best_se) {
                best_fit = Some((se, a, drift, fitted));
            }
        }
        let (_, offset_nanos, drift, drift_fitted) = best_fit?;
        Some(ClockEstimate {
            offset_nanos,
            drift,
            ref_uav_nanos,
            best_delay_nanos: best.delay_nanos(),
            samples: samples.len(),
            drift_fitted,
        })
    }

    /// The state of the estimate.
    pub fn state(&self) -> ClockSyncState {
        match self.estimate {
            Some(e) => ClockSyncState::Synced(e),
            None => ClockSyncState::NeedsMoreSamples {
                have: self.samples.len(),
                need: self.settings.min_samples,
            },
        }
    }

    /// The estimate, if synced.
    pub fn estimate(&self) -> Option<&ClockEstimate> {
        self.estimate.as_ref()
    }

    /// A UAV time on the server clock; `None` before the first estimate.
    pub fn to_server_nanos(&self, uav_nanos: Nanos) -> Option<Nanos> {
        self.estimate.map(|e| e.to_server_nanos(uav_nanos))
    }

    /// A server time on the UAV clock; `None` before the first estimate.
    pub fn to_uav_nanos(&self, server_nanos: Nanos) -> Option<Nanos> {
        self.estimate.map(|e| e.to_uav_nanos(server_nanos))
    }

    /// The offset `server − uav` at `uav_nanos`, rounded, ns.
    pub fn offset_nanos_at(&self, uav_nanos: Nanos) -> Option<Nanos> {
        self.estimate
            .map(|e| e.offset_at(uav_nanos).round() as Nanos)
    }
}

/// The server side of an exchange: stamp `t1` (receive) and `t2` (send). A live service
/// should pass the receive time as `t1` and stamp `t2` as late as it can before sending.
pub fn clock_sync_reply(
    request: &UavToServer,
    t1_server_nanos: Nanos,
    t2_server_nanos: Nanos,
) -> Option<ServerToUav> {
    match *request {
        UavToServer::ClockSyncRequest { seq, t0_uav_nanos } => Some(ServerToUav::ClockSyncReply {
            seq,
            t0_uav_nanos,
            t1_server_nanos,
            t2_server_nanos,
        }),
        _ => None,
    }
}

/// Weighted fit of `y = a + b·t` (or `y = a` when `with_slope` is false) with the
/// leave-one-out (HC3) standard error of the fitted value at `t_eval`. Returns
/// `(se, a, b)`; `None` if degenerate.
fn weighted_fit(
    ts: &[f64],
    ys: &[f64],
    ws: &[f64],
    t_eval: f64,
    with_slope: bool,
) -> Option<(f64, f64, f64)> {
    let wsum: f64 = ws.iter().sum();
    if wsum.is_nan() || wsum <= 0.0 || ts.len() < 2 {
        return None;
    }
    let tm = ws.iter().zip(ts).map(|(w, t)| w * t).sum::<f64>() / wsum;
    let ym = ws.iter().zip(ys).map(|(w, y)| w * y).sum::<f64>() / wsum;
    let (b, sxx) = if with_slope {
        let sxx: f64 = ws.iter().zip(ts).map(|(w, t)| w * (t - tm).powi(2)).sum();
        if sxx.is_nan() || sxx <= 0.0 {
            return None;
        }
        let sxy: f64 = ws
            .iter()
            .zip(ts.iter().zip(ys))
            .map(|(w, (t, y))| w * (t - tm) * (y - ym))
            .sum();
        (sxy / sxx, sxx)
    } else {
        (0.0, f64::INFINITY)
    };
    let a = ym - b * tm;
    // The fitted value at t_eval is Σ cᵢ yᵢ; its variance ≈ Σ cᵢ² (rᵢ/(1 − hᵢ))².
    let mut var = 0.0;
    for ((t, y), w) in ts.iter().zip(ys).zip(ws) {
        let c = w / wsum + (t_eval - tm) * w * (t - tm) / sxx;
        let h = w / wsum + w * (t - tm).powi(2) / sxx;
        let r = y - (a + b * t);
        let loo = r / (1.0 - h).max(1e-3);
        var += c * c * loo * loo;
    }
    Some((var.sqrt(), a, b))
}
