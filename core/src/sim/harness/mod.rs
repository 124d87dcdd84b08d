//! The discrete-event, virtual-time engine that runs a server party and a UAV party
//! against each other through two emulated links, each party on its own drifting clock.
//!
//! # Model
//!
//! - **True time** (`true_nanos`) is the simulation's time; only the harness, the links
//!   and simulation-only code (such as the truth plant wrapper) see it.
//! - Each **party** implements [`Party`]: a pure state machine that is told about
//!   wakeups and incoming messages, reads only its **local clock**
//!   ([`Ctx::local_nanos`], from its [`PartyClock`]) and sends messages with
//!   [`Ctx::send`]. It asks for its next wakeup in its local time
//!   ([`Party::next_wakeup_local`]); the harness converts that to true time through the
//!   party's clock (the first true nanosecond at which the clock reads at least that).
//! - Messages the **server** sends travel on the **uplink** ([`Link<S::Out>`], server →
//!   UAV); messages the **UAV** sends travel on the **downlink** (UAV → server). A
//!   message sent at true time `t` is handed to its link at `t`.
//! - Everything happens through one [`EventQueue`] keyed on (true time, insertion order),
//!   so events at equal times run in the order they were scheduled and a run is fully
//!   reproducible. There is no wall clock anywhere.
//!
//! After every callback the harness asks the party again for [`Party::next_wakeup_local`]
//! and (re)schedules it, so a message may move a party's next wakeup earlier or later.
//! A wakeup at a local time already past fires at the current true time. A party that,
//! right after being woken at local wakeup `w`, asks again for a wakeup `<= w` would spin
//! forever at one instant; [`Harness::run_until`] reports that as
//! [`HarnessError::WakeupStalled`].
//!
//! # Several UAVs
//!
//! A [`Harness`] runs one server–UAV pair. In the thesis's Experiment 2 each UAV has its
//! own server session and its own links, and nothing couples the pairs during flight, so
//! run one `Harness` per UAV to the same end time (each with its own seeds and clocks) and
//! compare the recorded trajectories afterwards. To interleave several pairs (e.g. to
//! record a joint log in time order), advance them in common steps with
//! [`Harness::run_until`].
//!
//! # Example: ping-pong
//!
//! The server pings once per local second and measures the round trip on its own clock;
//! the UAV answers every ping at once.
//!
//! ```
//! use cloudpilot_core::Nanos;
//! use cloudpilot_core::sim::harness::{Ctx, Endpoint, Harness, Party, PartyClock};
//! use cloudpilot_core::sim::network::{Link, LinkSettings};
//!
//! const SEC: Nanos = 1_000_000_000;
//!
//! struct Pinger { next_ping_local: Nanos, sent_local: Vec<Nanos>, rtts_nanos: Vec<Nanos> }
//! struct Ponger;
//!
//! impl Party for Pinger {
//!     type In = u32;  // pong: the ping's number
//!     type Out = u32; // ping number
//!     fn next_wakeup_local(&self) -> Option<Nanos> { Some(self.next_ping_local) }
//!     fn on_wakeup(&mut self, ctx: &mut Ctx<'_, u32>) {
//!         ctx.send(self.sent_local.len() as u32);
//!         self.sent_local.push(ctx.local_nanos());
//!         self.next_ping_local += SEC;
//!     }
//!     fn on_message(&mut self, pong: u32, ctx: &mut Ctx<'_, u32>) {
//!         self.rtts_nanos.push(ctx.local_nanos() - self.sent_local[pong as usize]);
//!     }
//! }
//!
//! impl Party for Ponger {
//!     type In = u32;
//!     type Out = u32;
//!     fn next_wakeup_local(&self) -> Option<Nanos> { None } // purely reactive
//!     fn on_wakeup(&mut self, _ctx: &mut Ctx<'_, u32>) {}
//!     fn on_message(&mut self, ping: u32, ctx: &mut Ctx<'_, u32>) { ctx.send(ping); }
//! }
//!
//! let server = Endpoint {
//!     party: Pinger { next_ping_local: 0, sent_local: vec![], rtts_nanos: vec![] },
//!     clock: PartyClock::ideal(),
//!     outgoing: Link::new(LinkSettings::constant(0.3), 1)?, // uplink
//! };
//! let uav = Endpoint {
//!     party: Ponger,
//!     clock: PartyClock::new(2 * SEC, 50.0)?, // 2 s ahead, gains 50 µs/s
//!     outgoing: Link::new(LinkSettings::constant(0.2), 2)?, // downlink
//! };
//! let mut harness = Harness::new(server, uav)?;
//! harness.run_until(10 * SEC)?;
//! assert_eq!(harness.server().rtts_nanos.len(), 10); // pings at 0..=9 s returned
//! assert!(harness.server().rtts_nanos.iter().all(|&rtt| rtt == SEC / 2));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod clock;

pub use clock::{ClockError, MAX_ABS_DRIFT_PPM, PartyClock};

use crate::Nanos;
use crate::sim::event_queue::EventQueue;
use crate::sim::network::{Link, SendOutcome};

/// One side of the conversation as the harness sees it: a pure state machine.
///
/// Adapters around the server's `Session` and the UAV's `UavClient` implement this. The
/// harness calls the methods; the party never sees true time except through
/// [`Ctx::true_nanos`], which is reserved for simulation-only adapters.
pub trait Party {
    /// Messages this party receives.
    type In;
    /// Messages this party sends.
    type Out;

    /// The local time (this party's clock, ns) at which it next wants
    /// [`Party::on_wakeup`], or `None` for no wakeup. Asked after every callback (and once
    /// at [`Harness::new`]); should be cheap and must not change without a callback.
    fn next_wakeup_local(&self) -> Option<Nanos>;

    /// The wakeup asked for has come: `ctx.local_nanos()` is at least the requested time
    /// (equal, unless the party's clock skipped that reading or the request was already
    /// past). Afterwards the party must ask for a later wakeup, or none.
    fn on_wakeup(&mut self, ctx: &mut Ctx<'_, Self::Out>);

    /// A message has arrived over the incoming link.
    fn on_message(&mut self, msg: Self::In, ctx: &mut Ctx<'_, Self::Out>);
}

/// What a party may see and do during a callback.
#[derive(Debug)]
pub struct Ctx<'a, M> {
    local_nanos: Nanos,
    true_nanos: Nanos,
    outbox: &'a mut Vec<M>,
}

impl<'a, M> Ctx<'a, M> {
    /// A context for a callback at `true_nanos` when the party's clock reads
    /// `local_nanos`, collecting sent messages into `outbox`. The harness builds these;
    /// it is public so that adapters can be unit-tested without a harness.
    pub fn new(local_nanos: Nanos, true_nanos: Nanos, outbox: &'a mut Vec<M>) -> Self {
        Self {
            local_nanos,
            true_nanos,
            outbox,
        }
    }

    /// The party's own clock reading now, nanoseconds. This is the only time control
    /// logic may use (stamps, timers, delay estimates).
    pub fn local_nanos(&self) -> Nanos {
        self.local_nanos
    }

    /// The true simulation time now, nanoseconds. **Simulation-only**: for adapters that
    /// model physics or record ground truth (the truth plant wrapper, loggers). Control
    /// logic must never read it; a real UAV or server has no such clock.
    pub fn true_nanos(&self) -> Nanos {
        self.true_nanos
    }

    /// Sends `msg` on the party's outgoing link, leaving now (this callback's true time).
    /// Messages sent in one callback enter the link in call order.
    pub fn send(&mut self, msg: M) {
        self.outbox.push(msg);
    }
}

/// Which party of a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// The cloud side; sends on the uplink.
    Server,
    /// The UAV side; sends on the downlink.
    Uav,
}

/// A party with its clock and the link its messages leave on, as handed to
/// [`Harness::new`].
#[derive(Debug, Clone)]
pub struct Endpoint<P: Party> {
    /// The state machine (adapter).
    pub party: P,
    /// Its clock against true time.
    pub clock: PartyClock,
    /// The link carrying what it sends (uplink for the server, downlink for the UAV).
    pub outgoing: Link<P::Out>,
}

/// Why a harness could not be built or could not go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HarnessError {
    /// A party's clock failed validation.
    #[error("{role:?} clock: {source}")]
    Clock {
        /// Whose clock.
        role: Role,
        /// What was wrong.
        source: ClockError,
    },
    /// A party, just woken for `fired_local_nanos`, asked again for a wakeup at
    /// `requested_local_nanos <= fired_local_nanos`: it would spin at one instant forever.
    #[error(
        "{role:?} asked for wakeup at local {requested_local_nanos} ns right after the one at {fired_local_nanos} ns"
    )]
    WakeupStalled {
        /// Which party.
        role: Role,
        /// The wakeup it had just been given (local ns).
        fired_local_nanos: Nanos,
        /// What it asked for next (local ns).
        requested_local_nanos: Nanos,
    },
}

/// Counters of a harness run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HarnessStats {
    /// Events processed (wakeups plus deliveries; superseded wakeups are not counted).
    pub events: u64,
    /// Wakeups given to the server.
    pub server_wakeups: u64,
    /// Wakeups given to the UAV.
    pub uav_wakeups: u64,
    /// Messages delivered to the server (downlink arrivals).
    pub server_messages: u64,
    /// Messages delivered to the UAV (uplink arrivals).
    pub uav_messages: u64,
}

/// A queued happening. Wakeups carry a generation so that a rescheduled wakeup
/// supersedes the old queue entry without searching the heap.
#[derive(Debug, Clone, Copy)]
enum Event {
    Wakeup { role: Role, generation: u64 },
    Arrival { to: Role },
}

/// The harness's view of one party's wakeup.
#[derive(Debug, Clone, Copy, Default)]
struct WakeState {
    /// The local time currently queued, if any.
    scheduled_local: Option<Nanos>,
    /// Generation of the live queue entry; older entries are stale.
    generation: u64,
}

/// Borrowed pieces of one side, so one generic function can serve both roles.
struct Side<'a, P: Party> {
    role: Role,
    party: &'a mut P,
    clock: &'a PartyClock,
    wake: &'a mut WakeState,
    outgoing: &'a mut Link<P::Out>,
}

/// A server–UAV pair driven in virtual time through an uplink and a downlink.
///
/// True time starts at 0. See the [module docs](self) for the model and an example.
#[derive(Debug)]
pub struct Harness<S, U>
where
    S: Party,
    U: Party<In = S::Out, Out = S::In>,
{
    server: S,
    uav: U,
    server_clock: PartyClock,
    uav_clock: PartyClock,
    uplink: Link<S::Out>,
    downlink: Link<U::Out>,
    server_wake: WakeState,
    uav_wake: WakeState,
    queue: EventQueue<Event>,
    now_true_nanos: Nanos,
    stats: HarnessStats,
}

impl<S, U> Harness<S, U>
where
    S: Party,
    U: Party<In = S::Out, Out = S::In>,
{
    /// Builds the pair at true time 0, validating both clocks, and schedules both
    /// parties' first wakeups.
    pub fn new(server: Endpoint<S>, uav: Endpoint<U>) -> Result<Self, HarnessError> {
        server
            .clock
            .validate()
            .map_err(|source| HarnessError::Clock {
                role: Role::Server,
                source,
            })?;
        uav.clock.validate().map_err(|source| HarnessError::Clock {
            role: Role::Uav,
            source,
        })?;
        let mut harness = Self {
            server: server.party,
            uav: uav.party,
            server_clock: server.clock,
            uav_clock: uav.clock,
            uplink: server.outgoing,
            downlink: uav.outgoing,
            server_wake: WakeState::default(),
            uav_wake: WakeState::default(),
            queue: EventQueue::new(),
            now_true_nanos: 0,
            stats: HarnessStats::default(),
        };
        harness.refresh_wakeups();
        Ok(harness)
    }

    /// Splits the borrows of `self` into the two sides and the queue.
    fn sides(&mut self) -> (Side<'_, S>, Side<'_, U>, &mut EventQueue<Event>) {
        (
            Side {
                role: Role::Server,
                party: &mut self.server,
                clock: &self.server_clock,
                wake: &mut self.server_wake,
                outgoing: &mut self.uplink,
            },
            Side {
                role: Role::Uav,
                party: &mut self.uav,
                clock: &self.uav_clock,
                wake: &mut self.uav_wake,
                outgoing: &mut self.downlink,
            },
            &mut self.queue,
        )
    }

    /// Processes, in order, every event at a true time `<= end_true_nanos`, then sets the
    /// current time to `end_true_nanos` (if it is later than now). Events an earlier
    /// event schedules at or before `end_true_nanos` are processed too. An error means a
    /// party adapter is buggy; the run cannot meaningfully go on after it.
    pub fn run_until(&mut self, end_true_nanos: Nanos) -> Result<(), HarnessError> {
        while let Some(time) = self.queue.peek_time() {
            if time > end_true_nanos {
                break;
            }
            self.step()?;
        }
        self.now_true_nanos = self.now_true_nanos.max(end_true_nanos);
        Ok(())
    }

    /// Processes the single earliest event and returns its true time, or `None` if
    /// nothing is queued. Superseded wakeups are skipped silently.
    pub fn step(&mut self) -> Result<Option<Nanos>, HarnessError> {
        let Some((time, event)) = self.queue.pop() else {
            return Ok(None);
        };
        // Never move backwards: a past-due wakeup is queued at `now`, never before it.
        self.now_true_nanos = self.now_true_nanos.max(time);
        let now = self.now_true_nanos;
        let (server, uav, queue) = self.sides();
        let processed = match event {
            Event::Wakeup {
                role: Role::Server,
                generation,
            } => wake(server, queue, now, generation)?,
            Event::Wakeup {
                role: Role::Uav,
                generation,
            } => wake(uav, queue, now, generation)?,
            Event::Arrival { to: Role::Uav } => match server.outgoing.pop_due(now) {
                Some(delivery) => {
                    deliver(uav, queue, now, delivery.packet);
                    true
                }
                None => false,
            },
            Event::Arrival { to: Role::Server } => match uav.outgoing.pop_due(now) {
                Some(delivery) => {
                    deliver(server, queue, now, delivery.packet);
                    true
                }
                None => false,
            },
        };
        if processed {
            self.stats.events += 1;
            match event {
                Event::Wakeup {
                    role: Role::Server, ..
                } => self.stats.server_wakeups += 1,
                Event::Wakeup {
                    role: Role::Uav, ..
                } => self.stats.uav_wakeups += 1,
                Event::Arrival { to: Role::Server } => self.stats.server_messages += 1,
                Event::Arrival { to: Role::Uav } => self.stats.uav_messages += 1,
            }
        }
        Ok(Some(time))
    }

    /// The current true time, nanoseconds.
    pub fn now_true_nanos(&self) -> Nanos {
        self.now_true_nanos
    }

    /// The true time of the next queued event (possibly a superseded wakeup), if any.
    pub fn next_event_true_nanos(&self) -> Option<Nanos> {
        self.queue.peek_time()
    }

    /// Event counters so far.
    pub fn stats(&self) -> HarnessStats {
        self.stats
    }

    /// The server party.
    pub fn server(&self) -> &S {
        &self.server
    }

    /// The server party, mutably (e.g. to change a setpoint between runs). The harness
    /// re-reads its wakeup only after its next callback or [`Self::refresh_wakeups`].
    pub fn server_mut(&mut self) -> &mut S {
        &mut self.server
    }

    /// The UAV party.
    pub fn uav(&self) -> &U {
        &self.uav
    }

    /// The UAV party, mutably. The harness re-reads its wakeup only after its next
    /// callback or [`Self::refresh_wakeups`].
    pub fn uav_mut(&mut self) -> &mut U {
        &mut self.uav
    }

    /// Re-reads both parties' [`Party::next_wakeup_local`] and reschedules what changed.
    /// Call it after changing a party through [`Self::server_mut`] or [`Self::uav_mut`]
    /// in a way that moves its wakeup.
    pub fn refresh_wakeups(&mut self) {
        let now = self.now_true_nanos;
        let (server, uav, queue) = self.sides();
        reschedule(server, queue, now);
        reschedule(uav, queue, now);
    }

    /// The server's clock.
    pub fn server_clock(&self) -> &PartyClock {
        &self.server_clock
    }

    /// The UAV's clock.
    pub fn uav_clock(&self) -> &PartyClock {
        &self.uav_clock
    }

    /// The uplink (server → UAV), e.g. for its statistics.
    pub fn uplink(&self) -> &Link<S::Out> {
        &self.uplink
    }

    /// The downlink (UAV → server), e.g. for its statistics.
    pub fn downlink(&self) -> &Link<U::Out> {
        &self.downlink
    }

    /// Takes the pair apart: `(server, uav)`.
    pub fn into_parties(self) -> (S, U) {
        (self.server, self.uav)
    }
}

/// Handles a wakeup event; returns whether it was live (not superseded).
fn wake<P: Party>(
    side: Side<'_, P>,
    queue: &mut EventQueue<Event>,
    now_true_nanos: Nanos,
    generation: u64,
) -> Result<bool, HarnessError> {
    if generation != side.wake.generation {
        return Ok(false);
    }
    let Some(fired_local_nanos) = side.wake.scheduled_local.take() else {
        return Ok(false);
    };
    let mut outbox = Vec::new();
    let mut ctx = Ctx::new(
        side.clock.local_from_true(now_true_nanos),
        now_true_nanos,
        &mut outbox,
    );
    side.party.on_wakeup(&mut ctx);
    if let Some(requested_local_nanos) = side.party.next_wakeup_local()
        && requested_local_nanos <= fired_local_nanos
    {
        return Err(HarnessError::WakeupStalled {
            role: side.role,
            fired_local_nanos,
            requested_local_nanos,
        });
    }
    finish_callback(side, queue, now_true_nanos, outbox);
    Ok(true)
}

/// Hands a delivered message to a party.
fn deliver<P: Party>(
    side: Side<'_, P>,
    queue: &mut EventQueue<Event>,
    now_true_nanos: Nanos,
    msg: P::In,
) {
    let mut outbox = Vec::new();
    let mut ctx = Ctx::new(
        side.clock.local_from_true(now_true_nanos),
        now_true_nanos,
        &mut outbox,
    );
    side.party.on_message(msg, &mut ctx);
    finish_callback(side, queue, now_true_nanos, outbox);
}

/// Puts a callback's messages on the party's outgoing link and reschedules its wakeup.
fn finish_callback<P: Party>(
    side: Side<'_, P>,
    queue: &mut EventQueue<Event>,
    now_true_nanos: Nanos,
    outbox: Vec<P::Out>,
) {
    let to = match side.role {
        Role::Server => Role::Uav,
        Role::Uav => Role::Server,
    };
    for msg in outbox {
        if let SendOutcome::Scheduled { arrival_true_nanos } =
            side.outgoing.send(now_true_nanos, msg)
        {
            // One arrival event per scheduled packet. Events of one link pop in
            // (arrival, send order), the same order the link delivers in, so each event
            // pops exactly its own packet.
            queue.push(arrival_true_nanos, Event::Arrival { to });
        }
    }
    reschedule(side, queue, now_true_nanos);
}

/// Queues the party's requested wakeup if it changed; a changed request supersedes the
/// queued one by bumping the generation.
fn reschedule<P: Party>(side: Side<'_, P>, queue: &mut EventQueue<Event>, now_true_nanos: Nanos) {
    let requested = side.party.next_wakeup_local();
    if requested == side.wake.scheduled_local {
        return;
    }
    side.wake.generation += 1;
    side.wake.scheduled_local = requested;
    if let Some(local_nanos) = requested {
        let at_true_nanos = side.clock.true_from_local(local_nanos).max(now_true_nanos);
        queue.push(
            at_true_nanos,
            Event::Wakeup {
                role: side.role,
                generation: side.wake.generation,
            },
        );
    }
}
