//! Bookkeeping of the limits at the service's edge: open connections (in total and
//! per client address), open sockets per UAV, and failed authentications per address;
//! the settings of each UAV socket's inbound budget (`inbound_budget`).
//! Each count is held by a guard that gives it back when dropped, so a connection
//! that ends in any way (close, error, panic of its task) frees its place.
//!
//! The settings are `ServiceConfig`'s; the HTTP server (`http_server`) and the
//! access checks (`access`) consult this.

use std::collections::HashMap;
use std::hash::Hash;
use std::net::IpAddr;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use super::inbound_budget::BudgetSettings;

/// Most client addresses whose failed authentications are remembered at once; past it
/// the ones not locked out are forgotten first, so an address flood costs bounded memory.
const MAX_TRACKED_ADDRESSES: usize = 65_536;

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // The counts stay consistent under a panic (each update is one statement).
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The limits at the service's edge, with defaults a legitimate fleet stays far inside.
/// `cloudpilot serve` sets them with its `--max-connections`, ... flags.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeLimits {
    /// Largest request body a REST route reads, bytes; past it the answer is 413.
    /// A route may set a limit of its own. Default 1 MiB.
    pub max_body_bytes: usize,
    /// Open TCP connections (HTTP and WebSocket) at most; past it a new connection is
    /// answered 503 and closed. Default 4096.
    pub max_connections: usize,
    /// Open TCP connections from one client address at most (503 past it). Default
    /// 256 (a NAT may hide a fleet behind one address).
    pub max_connections_per_ip: usize,
    /// Open sockets of one UAV at most (429 past it). Default 2: the one attached and
    /// a reconnect replacing it.
    pub max_sockets_per_uav: usize,
    /// Time a connection has to deliver a request's headers; also how long an idle
    /// keep-alive connection stays open. Default 10 s.
    pub header_timeout: Duration,
    /// Time a UAV socket has to send its `hello` before it is closed (1008). Default 10 s.
    pub hello_timeout: Duration,
    /// A UAV socket with no frame for this long is closed (1000); the session stays
    /// and a reconnect resumes it. Default 10 s (telemetry comes at ≥ 10 Hz).
    pub uav_idle_timeout: Duration,
    /// Wrong tokens from one address within `auth_failure_window` that lock it out.
    /// Default 20.
    pub auth_failures: u32,
    /// Window the wrong tokens are counted in. Default 60 s.
    pub auth_failure_window: Duration,
    /// How long a locked-out address is answered 429 (with `Retry-After`). Default 60 s.
    pub auth_lockout: Duration,
    /// Frames per second one UAV may send (over all its sockets), sustained; past it
    /// (and past the burst) frames are dropped unread. Default 200 (a UAV at 100 Hz telemetry with
    /// clock sync sends about 101).
    pub uav_inbound_rate_hz: f64,
    /// Frames one UAV may send at once after a quiet spell (a backlog after a
    /// network stall). Default 400 (4 s of 100 Hz telemetry).
    pub uav_inbound_burst: u32,
    /// Dropped frames within `uav_inbound_abuse_window` past which the UAV's socket is
    /// closed (1008). Default 1000.
    pub uav_inbound_abuse_drops: u32,
    /// Window the dropped frames are counted in. Default 10 s.
    pub uav_inbound_abuse_window: Duration,
}

/// Shortest time between two `inbound_dropped` events of one UAV.
pub const INBOUND_REPORT_EVERY: Duration = Duration::from_secs(1);

impl EdgeLimits {
    /// The inbound budget of each UAV.
    pub fn inbound_budget(&self) -> BudgetSettings {
        BudgetSettings {
            rate_hz: self.uav_inbound_rate_hz,
            burst: self.uav_inbound_burst,
            abuse_drops: self.uav_inbound_abuse_drops,
            abuse_window: self.uav_inbound_abuse_window,
            report_every: INBOUND_REPORT_EVERY,
        }
    }
}

impl Default for EdgeLimits {
    fn default() -> Self {
        Self {
            max_body_bytes: 1024 * 1024,
            max_connections: 4096,
            max_connections_per_ip: 256,
            max_sockets_per_uav: 2,
            header_timeout: Duration::from_secs(10),
            hello_timeout: Duration::from_secs(10),
            uav_idle_timeout: Duration::from_secs(10),
            auth_failures: 20,
            auth_failure_window: Duration::from_secs(60),
            auth_lockout: Duration::from_secs(60),
            uav_inbound_rate_hz: 200.0,
            uav_inbound_burst: 400,
            uav_inbound_abuse_drops: 1000,
            uav_inbound_abuse_window: Duration::from_secs(10),
        }
    }
}

/// Why a connection or socket was not admitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Full {
    /// All places are taken.
    Total(usize),
    /// This key (client address, UAV) holds its maximum.
    PerKey(usize),
}

#[derive(Debug)]
struct Counts<K> {
    total: usize,
    per_key: HashMap<K, usize>,
}

/// Places for things open at once (connections, sockets): at most `max_total`, at
/// most `max_per_key` per key. Each place is a guard that gives it back when dropped.
#[derive(Debug)]
pub struct Places<K: Hash + Eq + Clone> {
    max_total: usize,
    max_per_key: usize,
    counts: Arc<Mutex<Counts<K>>>,
}

/// One taken place; given back on drop.
#[derive(Debug)]
pub struct Place<K: Hash + Eq + Clone> {
    key: K,
    counts: Arc<Mutex<Counts<K>>>,
}

impl<K: Hash + Eq + Clone> Drop for Place<K> {
    fn drop(&mut self) {
        let mut c = lock(&self.counts);
        c.total = c.total.saturating_sub(1);
        if let Some(n) = c.per_key.get_mut(&self.key) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                c.per_key.remove(&self.key);
            }
        }
    }
}

impl<K: Hash + Eq + Clone> Places<K> {
    /// At most `max_total` places, `max_per_key` of them for one key.
    pub fn new(max_total: usize, max_per_key: usize) -> Self {
        Self {
            max_total,
            max_per_key,
            counts: Arc::new(Mutex::new(Counts {
                total: 0,
                per_key: HashMap::new(),
            })),
        }
    }

    /// A place for `key`, or which limit is reached.
    pub fn admit(&self, key: &K) -> Result<Place<K>, Full> {
        let mut c = lock(&self.counts);
        if c.total >= self.max_total {
            return Err(Full::Total(self.max_total));
        }
        let n = c.per_key.entry(key.clone()).or_insert(0);
        if *n >= self.max_per_key {
            return Err(Full::PerKey(self.max_per_key));
        }
        *n += 1;
        c.total += 1;
        Ok(Place {
            key: key.clone(),
            counts: self.counts.clone(),
        })
    }

    /// Places taken now.
    pub fn taken(&self) -> usize {
        lock(&self.counts).total
    }
}

/// Open TCP connections, keyed by client address.
pub type Connections = Places<IpAddr>;

/// Open sockets, keyed by UAV id (no total beyond the connection cap).
pub type UavSockets = Places<String>;

/// Settings of [`AuthThrottle`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrottleSettings {
    /// Failed authentications from one address that trigger the lockout.
    pub failures: u32,
    /// Window the failures are counted in.
    pub window: Duration,
    /// How long the address is then answered 429.
    pub lockout: Duration,
}

#[derive(Debug, Clone, Copy)]
struct Failures {
    count: u32,
    since: Instant,
    locked_until: Option<Instant>,
}

/// Failed authentications per client address: after `failures` within `window`, the
/// address is locked out for `lockout` (every request that needs a token is answered
/// 429 with `Retry-After`, right token or not, so guessing gains nothing). Other
/// addresses are unaffected.
#[derive(Debug)]
pub struct AuthThrottle {
    settings: ThrottleSettings,
    by_address: Mutex<HashMap<IpAddr, Failures>>,
}

impl AuthThrottle {
    /// A throttle with these settings.
    pub fn new(settings: ThrottleSettings) -> Self {
        Self {
            settings,
            by_address: Mutex::new(HashMap::new()),
        }
    }

    /// If `address` is locked out at `now`: how long until it may try again.
    pub fn locked_out(&self, address: IpAddr, now: Instant) -> Option<Duration> {
        let map = lock(&self.by_address);
        let until = map.get(&address)?.locked_until?;
        (until > now).then(|| until - now)
    }

    /// Records a failed authentication from `address` at `now`.
    pub fn failed(&self, address: IpAddr, now: Instant) {
        let s = self.settings;
        let mut map = lock(&self.by_address);
        if map.len() >= MAX_TRACKED_ADDRESSES && !map.contains_key(&address) {
            map.retain(|_, f| f.locked_until.is_some_and(|t| t > now));
            if map.len() >= MAX_TRACKED_ADDRESSES {
                return;
            }
        }
        let f = map.entry(address).or_insert(Failures {
            count: 0,
            since: now,
            locked_until: None,
        });
        let lockout_over = f.locked_until.is_some_and(|t| t <= now);
        if lockout_over || now.saturating_duration_since(f.since) > s.window {
            *f = Failures {
                count: 0,
                since: now,
                locked_until: None,
            };
        }
        f.count = f.count.saturating_add(1);
        if f.count >= s.failures {
            f.locked_until = now.checked_add(s.lockout);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::inbound_budget::{InboundBudget, Verdict};

    /// The default budget against a legitimate UAV at 100 Hz telemetry with clock sync
    /// at 1 Hz over 10 minutes, with network jitter, and a 2 s stall whose backlog
    /// arrives at once: not one frame dropped.
    #[test]
    fn the_default_budget_never_drops_a_legitimate_uav() {
        let s = EdgeLimits::default().inbound_budget();
        let t0 = Instant::now();
        let mut b = InboundBudget::new(s, t0);
        let mut arrivals = Vec::new();
        for i in 0..60_000u64 {
            let sent_ms = i * 10;
            // Deterministic jitter of 0–9 ms.
            let jitter_ms = (i * 7919) % 10;
            arrivals.push(sent_ms + jitter_ms);
            if i % 100 == 0 {
                arrivals.push(sent_ms + 3);
            }
        }
        // A stall from 300 s to 302 s: everything sent then arrives at 302 s.
        for a in &mut arrivals {
            if (300_000..302_000).contains(a) {
                *a = 302_000;
            }
        }
        arrivals.sort_unstable();
        for a in arrivals {
            assert_eq!(
                b.on_frame(t0 + Duration::from_millis(a)),
                Verdict::Admit,
                "dropped at {a} ms"
            );
        }
        assert_eq!(b.dropped(), 0);
    }

    #[test]
    fn places_are_given_back_on_drop() {
        let c = Connections::new(3, 2);
        let a: IpAddr = "10.0.0.1".parse().unwrap();
        let b: IpAddr = "10.0.0.2".parse().unwrap();
        let a1 = c.admit(&a).unwrap();
        let _a2 = c.admit(&a).unwrap();
        assert_eq!(c.admit(&a).unwrap_err(), Full::PerKey(2));
        let _b1 = c.admit(&b).unwrap();
        assert_eq!(c.admit(&b).unwrap_err(), Full::Total(3));
        drop(a1);
        assert_eq!(c.taken(), 2);
        assert!(c.admit(&b).is_ok());

        let u = UavSockets::new(usize::MAX, 1);
        let s = u.admit(&"x".to_owned()).unwrap();
        assert_eq!(u.admit(&"x".to_owned()).unwrap_err(), Full::PerKey(1));
        assert!(u.admit(&"y".to_owned()).is_ok());
        drop(s);
        assert!(u.admit(&"x".to_owned()).is_ok());
    }

    #[test]
    fn lockout_after_k_failures_in_the_window_then_expires() {
        let t = AuthThrottle::new(ThrottleSettings {
            failures: 3,
            window: Duration::from_secs(10),
            lockout: Duration::from_secs(30),
        });
        let a: IpAddr = "10.0.0.1".parse().unwrap();
        let b: IpAddr = "10.0.0.2".parse().unwrap();
        let t0 = Instant::now();
        t.failed(a, t0);
        t.failed(a, t0 + Duration::from_secs(1));
        assert_eq!(t.locked_out(a, t0 + Duration::from_secs(1)), None);
        t.failed(a, t0 + Duration::from_secs(2));
        assert_eq!(
            t.locked_out(a, t0 + Duration::from_secs(2)),
            Some(Duration::from_secs(30))
        );
        assert_eq!(t.locked_out(b, t0 + Duration::from_secs(2)), None);
        assert_eq!(t.locked_out(a, t0 + Duration::from_secs(33)), None);
        // Failures spread wider than the window never lock out.
        for i in 0..10 {
            t.failed(b, t0 + Duration::from_secs(11 * i));
        }
        assert_eq!(t.locked_out(b, t0 + Duration::from_secs(99)), None);
    }
}
