//! An emulated one-way network link: random delay, jitter, reordering, loss and outages.
//!
//! A [`Link`] carries packets of any type `T` in one direction. Each packet sent at true
//! time `t` is either lost (at random with [`LinkSettings::loss_probability`], or because
//! `t` falls inside an [`Outage`]) or scheduled to arrive at `t + delay`, where
//!
//! `delay = max(min_delay_secs, D + J)`, `D ~ N(delay_mean_secs, delay_std_secs²)`
//! truncated to `D >= 0` (by rejection, so it is a true truncated normal, not a clamp),
//! `J ~ U[0, jitter_secs)`.
//!
//! Delays are independent per packet, so reordering happens naturally: a packet
//! overtakes an earlier one when its delay is shorter by more than the send interval.
//! Packets with equal arrival times are delivered in send order.
//!
//! Every packet consumes the same random draws whether or not it is lost, so two links
//! with the same seed that differ only in their outage windows deliver exactly the same
//! packets at the same times apart from the ones sent inside the windows.
//!
//! ```
//! use cloudpilot_core::sim::network::{Link, LinkSettings};
//!
//! let mut link = Link::new(LinkSettings::thesis(), 7)?;
//! link.send(0, "a");
//! link.send(10_000_000, "b"); // 10 ms later
//! assert!(link.deliver_due(0).is_empty()); // nothing arrives instantly
//! let arrived = link.deliver_due(5_000_000_000); // everything is in by t = 5 s
//! assert_eq!(arrived.len(), 2);
//! assert_eq!(link.stats().delivered, 2);
//! # Ok::<(), cloudpilot_core::sim::network::LinkSettingsError>(())
//! ```

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::sim::event_queue::EventQueue;
use crate::{Nanos, nanos_to_secs, secs_to_nanos};

/// A window of true time during which the link is down: every packet sent at a true
/// time in `[start_secs, end_secs)` is lost. Packets already in flight when the window
/// opens still arrive (the outage models the sender's uplink going dark).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Outage {
    /// Start of the window (inclusive), true time in seconds.
    pub start_secs: f64,
    /// End of the window (exclusive), true time in seconds; must exceed `start_secs`.
    pub end_secs: f64,
}

/// Settings of one emulated link direction. Validated once by [`Link::new`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkSettings {
    /// Mean of the normal delay before truncation, seconds (>= 0). Thesis: 0.5 s.
    pub delay_mean_secs: f64,
    /// Standard deviation of the normal delay before truncation, seconds (>= 0).
    /// Thesis: 0.1 s. With 0 (and no jitter) the delay is constant and nothing reorders.
    pub delay_std_secs: f64,
    /// Width of an extra uniform jitter `U[0, jitter_secs)` added to each delay, seconds
    /// (>= 0). Default 0.
    pub jitter_secs: f64,
    /// Probability in `[0, 1]` that a packet is dropped at random. Default 0.
    pub loss_probability: f64,
    /// Windows of true time in which every sent packet is lost. Default none.
    pub outages: Vec<Outage>,
    /// Floor on the total delay, seconds (>= 0), e.g. a propagation minimum. Default 0.
    pub min_delay_secs: f64,
}

impl Default for LinkSettings {
    /// The perfect link (see [`LinkSettings::perfect`]).
    fn default() -> Self {
        Self::perfect()
    }
}

impl LinkSettings {
    /// Zero delay, no jitter, no loss, no outages: packets arrive the instant they are sent.
    pub fn perfect() -> Self {
        Self {
            delay_mean_secs: 0.0,
            delay_std_secs: 0.0,
            jitter_secs: 0.0,
            loss_probability: 0.0,
            outages: Vec::new(),
            min_delay_secs: 0.0,
        }
    }

    /// The thesis's link: delay ~ N(0.5 s, (0.1 s)²) truncated at 0, nothing else.
    pub fn thesis() -> Self {
        Self::normal(0.5, 0.1)
    }

    /// A link with delay ~ N(mean, std²) truncated at 0 and nothing else (seconds).
    pub fn normal(delay_mean_secs: f64, delay_std_secs: f64) -> Self {
        Self {
            delay_mean_secs,
            delay_std_secs,
            ..Self::perfect()
        }
    }

    /// A link with a constant delay (seconds) and nothing else.
    pub fn constant(delay_secs: f64) -> Self {
        Self::normal(delay_secs, 0.0)
    }

    /// Checks every field; [`Link::new`] calls this.
    pub fn validate(&self) -> Result<(), LinkSettingsError> {
        let non_negative = [
            ("delay_mean_secs", self.delay_mean_secs),
            ("delay_std_secs", self.delay_std_secs),
            ("jitter_secs", self.jitter_secs),
            ("min_delay_secs", self.min_delay_secs),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(LinkSettingsError::NotFiniteNonNegative { field, value });
            }
        }
        if !(0.0..=1.0).contains(&self.loss_probability) {
            return Err(LinkSettingsError::LossProbability {
                value: self.loss_probability,
            });
        }
        for (index, outage) in self.outages.iter().enumerate() {
            let ok = outage.start_secs.is_finite()
                && outage.end_secs.is_finite()
                && outage.start_secs < outage.end_secs;
            if !ok {
                return Err(LinkSettingsError::Outage {
                    index,
                    start_secs: outage.start_secs,
                    end_secs: outage.end_secs,
                });
            }
        }
        Ok(())
    }
}

/// Why [`LinkSettings`] were rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkSettingsError {
    /// A duration field was negative, NaN or infinite.
    #[error("{field} must be finite and >= 0, got {value}")]
    NotFiniteNonNegative {
        /// The field's name.
        field: &'static str,
        /// The rejected value, seconds.
        value: f64,
    },
    /// The loss probability was outside `[0, 1]` (or NaN).
    #[error("loss_probability must be in [0, 1], got {value}")]
    LossProbability {
        /// The rejected value.
        value: f64,
    },
    /// An outage window was not finite or did not have `start_secs < end_secs`.
    #[error(
        "outage {index} must have finite start_secs < end_secs, got [{start_secs}, {end_secs})"
    )]
    Outage {
        /// Position of the window in `outages`.
        index: usize,
        /// Its start, seconds.
        start_secs: f64,
        /// Its end, seconds.
        end_secs: f64,
    },
}

/// Why a packet was lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LossCause {
    /// Dropped at random with [`LinkSettings::loss_probability`].
    Random,
    /// Sent inside an [`Outage`] window.
    Outage,
}

/// What happened to a packet handed to [`Link::send`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SendOutcome {
    /// The packet is in flight and arrives at this true time (ns).
    Scheduled {
        /// True time of arrival, nanoseconds.
        arrival_true_nanos: Nanos,
    },
    /// The packet will never arrive.
    Lost(LossCause),
}

/// A delivered packet with its timing (true time).
#[derive(Debug, Clone, PartialEq)]
pub struct Delivery<T> {
    /// The packet.
    pub packet: T,
    /// Position of the packet in the send order of this link (0 for the first packet
    /// ever sent, counting lost packets too).
    pub send_index: u64,
    /// True time at which it was sent, nanoseconds.
    pub sent_true_nanos: Nanos,
    /// True time at which it arrived, nanoseconds (>= `sent_true_nanos`).
    pub arrival_true_nanos: Nanos,
}

impl<T> Delivery<T> {
    /// The packet's delay through the link, nanoseconds.
    pub fn delay_nanos(&self) -> Nanos {
        self.arrival_true_nanos - self.sent_true_nanos
    }
}

/// Counters and delay samples of one link since it was created.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkStats {
    /// Packets handed to [`Link::send`].
    pub sent: u64,
    /// Packets delivered so far.
    pub delivered: u64,
    /// Packets dropped at random.
    pub lost_random: u64,
    /// Packets dropped because they were sent inside an outage window.
    pub lost_outage: u64,
    /// Delivered packets that arrived after a packet sent later than them had already
    /// been delivered (RFC 4737's "reordered" packets).
    pub reordered: u64,
    /// Observed delay of every delivered packet, nanoseconds, in delivery order.
    pub delay_samples_nanos: Vec<Nanos>,
}

impl LinkStats {
    /// All lost packets (random and outage).
    pub fn lost(&self) -> u64 {
        self.lost_random + self.lost_outage
    }

    /// Packets sent but neither delivered nor lost yet.
    pub fn in_flight(&self) -> u64 {
        self.sent - self.delivered - self.lost()
    }

    /// Sample mean of the observed delays, seconds; `None` before the first delivery.
    pub fn delay_mean_secs(&self) -> Option<f64> {
        let n = self.delay_samples_nanos.len();
        if n == 0 {
            return None;
        }
        let sum: f64 = self
            .delay_samples_nanos
            .iter()
            .map(|&d| nanos_to_secs(d))
            .sum();
        Some(sum / n as f64)
    }

    /// Sample standard deviation (n − 1 denominator) of the observed delays, seconds;
    /// `None` with fewer than two deliveries.
    pub fn delay_std_secs(&self) -> Option<f64> {
        let n = self.delay_samples_nanos.len();
        if n < 2 {
            return None;
        }
        let mean = self.delay_mean_secs()?;
        let sum_sq: f64 = self
            .delay_samples_nanos
            .iter()
            .map(|&d| (nanos_to_secs(d) - mean).powi(2))
            .sum();
        Some((sum_sq / (n - 1) as f64).sqrt())
    }
}

/// A packet on the wire.
#[derive(Debug, Clone)]
struct InFlight<T> {
    packet: T,
    send_index: u64,
    sent_true_nanos: Nanos,
}

/// One direction of an emulated network link carrying packets of type `T`.
///
/// All times are true (simulation) time in nanoseconds; the link knows nothing of the
/// parties' clocks. Seeded with [`ChaCha8Rng`]: the same settings, seed and send
/// sequence give the same deliveries on every machine.
#[derive(Debug, Clone)]
pub struct Link<T> {
    settings: LinkSettings,
    outages_nanos: Vec<(Nanos, Nanos)>,
    rng: ChaCha8Rng,
    in_flight: EventQueue<InFlight<T>>,
    next_send_index: u64,
    /// Highest send index delivered so far, for reorder detection.
    max_delivered_index: Option<u64>,
    stats: LinkStats,
}

impl<T> Link<T> {
    /// A link with the given settings and RNG seed.
    pub fn new(settings: LinkSettings, seed: u64) -> Result<Self, LinkSettingsError> {
        settings.validate()?;
        let outages_nanos = settings
            .outages
            .iter()
            .map(|o| (secs_to_nanos(o.start_secs), secs_to_nanos(o.end_secs)))
            .collect();
        Ok(Self {
            settings,
            outages_nanos,
            rng: ChaCha8Rng::seed_from_u64(seed),
            in_flight: EventQueue::new(),
            next_send_index: 0,
            max_delivered_index: None,
            stats: LinkStats::default(),
        })
    }

    /// The link's (validated) settings.
    pub fn settings(&self) -> &LinkSettings {
        &self.settings
    }

    /// Counters and delay samples so far.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// Sends `packet` at true time `now_true_nanos`: draws its fate and, unless it is
    /// lost, schedules its arrival. Sends should come in non-decreasing time order (the
    /// harness guarantees this); the link itself does not require it.
    pub fn send(&mut self, now_true_nanos: Nanos, packet: T) -> SendOutcome {
        let send_index = self.next_send_index;
        self.next_send_index += 1;
        self.stats.sent += 1;

        // Draw everything for every packet, lost or not, so that the random stream (and
        // hence every other packet's fate) does not depend on outages or losses.
        let randomly_lost = self.rng.random::<f64>() < self.settings.loss_probability;
        let delay_secs = self.draw_delay_secs();

        let in_outage = self
            .outages_nanos
            .iter()
            .any(|&(start, end)| start <= now_true_nanos && now_true_nanos < end);
        if in_outage {
            self.stats.lost_outage += 1;
            return SendOutcome::Lost(LossCause::Outage);
        }
        if randomly_lost {
            self.stats.lost_random += 1;
            return SendOutcome::Lost(LossCause::Random);
        }
        let arrival_true_nanos = now_true_nanos.saturating_add(secs_to_nanos(delay_secs));
        self.in_flight.push(
            arrival_true_nanos,
            InFlight {
                packet,
                send_index,
                sent_true_nanos: now_true_nanos,
            },
        );
        SendOutcome::Scheduled { arrival_true_nanos }
    }

    /// `max(min_delay, TruncNormal(mean, std; >= 0) + U[0, jitter))`, seconds.
    fn draw_delay_secs(&mut self) -> f64 {
        let s = &self.settings;
        // Rejection sampling: validation guarantees mean >= 0, so each draw is accepted
        // with probability >= 1/2 and the loop ends quickly.
        let base_secs = loop {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            let candidate = s.delay_mean_secs + s.delay_std_secs * z;
            if candidate >= 0.0 {
                break candidate;
            }
        };
        let jitter_secs = s.jitter_secs * self.rng.random::<f64>();
        (base_secs + jitter_secs).max(s.min_delay_secs)
    }

    /// True time of the next arrival, if any packet is in flight.
    pub fn next_delivery_nanos(&self) -> Option<Nanos> {
        self.in_flight.peek_time()
    }

    /// Number of packets in flight.
    pub fn in_flight_len(&self) -> usize {
        self.in_flight.len()
    }

    /// Delivers the earliest packet if it has arrived by `now_true_nanos` (arrival time
    /// order; send order among equal arrival times) and updates the statistics.
    pub fn pop_due(&mut self, now_true_nanos: Nanos) -> Option<Delivery<T>> {
        let (arrival_true_nanos, wire) = self.in_flight.pop_due(now_true_nanos)?;
        let delivery = Delivery {
            packet: wire.packet,
            send_index: wire.send_index,
            sent_true_nanos: wire.sent_true_nanos,
            arrival_true_nanos,
        };
        self.stats.delivered += 1;
        self.stats.delay_samples_nanos.push(delivery.delay_nanos());
        match self.max_delivered_index {
            Some(max) if delivery.send_index < max => self.stats.reordered += 1,
            _ => self.max_delivered_index = Some(delivery.send_index),
        }
        Some(delivery)
    }

    /// Delivers every packet that has arrived by `now_true_nanos`, in arrival order.
    pub fn deliver_due(&mut self, now_true_nanos: Nanos) -> Vec<T> {
        std::iter::from_fn(|| self.pop_due(now_true_nanos))
            .map(|delivery| delivery.packet)
            .collect()
    }
}
