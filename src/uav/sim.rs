//! A simulated UAV flying over a real WebSocket: the core's `UavClient` and truth
//! `Plant`, with an emulated network delay each way (the core's `sim::network::Link`
//! driven by the real clock). Used by `cloudpilot uav`, `cloudpilot demo`, the service
//! benchmark and the integration tests.
//!
//! Clocks: "true" time is monotonic time since the runner started; the UAV's clock is
//! true time plus `uav_clock_offset_secs`, so clock sync has real work to do. The
//! inner loop runs at `client.inner_loop_hz`; the plant is advanced by the real time
//! elapsed between steps.
//!
//! A shard ([`run_shard`]) flies many UAVs on one timer: one task steps all of them
//! each inner-loop tick, and each UAV's socket is read by a task woken only when a
//! message arrives. One UAV ([`run_sim_uav`]) is a shard of one.

use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_util::sync::CancellationToken;

use crate::core::{Nanos, nanos_to_secs, secs_to_nanos};
use crate::model::{Input, State};
use crate::ncs::messages;
use crate::ncs::uav_client::{UavClient, UavClientError, UavClientSettings};
use crate::sim::network::{Link, LinkSettings, LinkSettingsError};
use crate::sim::plant::{Plant, PlantError, PlantSettings};

/// Settings of one simulated UAV.
#[derive(Debug, Clone, PartialEq)]
pub struct SimUavSettings {
    /// Server base URL, `ws://host:port` (the runner appends `/ws/uav/{id}`).
    pub server_url: String,
    /// The UAV id.
    pub uav_id: String,
    /// The UAV's token.
    pub token: String,
    /// Emulated server → UAV link (delay, jitter, loss). Default: perfect.
    pub uplink: LinkSettings,
    /// Emulated UAV → server link. Default: perfect.
    pub downlink: LinkSettings,
    /// The truth plant (hidden effects). Default: nominal, no effects.
    pub plant: PlantSettings,
    /// Initial true state `[x, y, vx, vy]`. Default: at rest at the origin.
    pub initial_state: [f64; 4],
    /// The UAV client (its `uav_id` is overwritten with `uav_id`).
    pub client: UavClientSettings,
    /// UAV clock minus true time, s. Default 3.7 (anything: clock sync removes it).
    pub uav_clock_offset_secs: f64,
    /// Seed of the links and the plant's measurement noise.
    pub seed: u64,
    /// Wait before reconnecting after a lost connection, s. Default 0.2.
    pub reconnect_delay_secs: f64,
    /// True times at which the runner drops its connection on purpose (tests of
    /// session resumption), s since start. Default none.
    pub disconnect_at_secs: Vec<f64>,
    /// Interval of the recorded true track, s. Default 0.1.
    pub record_every_secs: f64,
}

impl Default for SimUavSettings {
    fn default() -> Self {
        Self {
            server_url: "ws://127.0.0.1:8080".into(),
            uav_id: "uav-1".into(),
            token: String::new(),
            uplink: LinkSettings::perfect(),
            downlink: LinkSettings::perfect(),
            plant: PlantSettings::default(),
            initial_state: [0.0; 4],
            client: UavClientSettings::default(),
            uav_clock_offset_secs: 3.7,
            seed: 1,
            reconnect_delay_secs: 0.2,
            disconnect_at_secs: Vec::new(),
            record_every_secs: 0.1,
        }
    }
}

/// Why a simulated UAV could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimUavError {
    /// Bad link settings.
    #[error("link settings: {0}")]
    Link(#[from] LinkSettingsError),
    /// Bad plant settings, or the plant failed.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// Bad client settings.
    #[error("UAV client: {0}")]
    Client(#[from] UavClientError),
    /// The server refused the connection (bad token, wrong UAV): retrying won't help.
    #[error("the server refused the connection with HTTP {0}")]
    Refused(u16),
    /// The URL is not a WebSocket URL.
    #[error("bad server URL: {0}")]
    Url(String),
}

/// What a run did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimUavReport {
    /// Connections opened (1 + reconnects).
    pub connections: u32,
    /// Inner-loop steps run.
    pub inner_steps: u64,
    /// Horizons received (delivered through the emulated uplink).
    pub horizons_received: u64,
    /// The true track `(true time s, [x, y, vx, vy])`, every `record_every_secs`.
    pub track: Vec<(f64, [f64; 4])>,
    /// The last error message the server sent, if any.
    pub last_server_error: Option<String>,
    /// The UAV's final clock-offset estimate (server − uav), s.
    pub clock_offset_secs: Option<f64>,
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;
type WsSink = futures_util::stream::SplitSink<Ws, Message>;

/// The client's WebSocket read buffer, bytes. tungstenite zero-fills the free part of
/// its read buffer on every read (128 KiB by default); the server's messages are a few
/// hundred bytes, so a small buffer saves that work without limiting message size.
pub const READ_BUFFER_BYTES: usize = 4096;

async fn connect(settings: &SimUavSettings) -> Result<Option<Ws>, SimUavError> {
    let url = format!(
        "{}/ws/uav/{}",
        settings.server_url.trim_end_matches('/'),
        settings.uav_id
    );
    let mut req = url
        .as_str()
        .into_client_request()
        .map_err(|e| SimUavError::Url(e.to_string()))?;
    let auth = format!("Bearer {}", settings.token)
        .parse()
        .map_err(|_| SimUavError::Url("the token is not a valid header value".into()))?;
    req.headers_mut().insert("authorization", auth);
    let config = WebSocketConfig::default().read_buffer_size(READ_BUFFER_BYTES);
    match tokio_tungstenite::connect_async_with_config(req, Some(config), true).await {
        Ok((ws, _)) => Ok(Some(ws)),
        Err(tokio_tungstenite::tungstenite::Error::Http(resp))
            if matches!(resp.status().as_u16(), 401 | 403) =>
        {
            Err(SimUavError::Refused(resp.status().as_u16()))
        }
        Err(e) => {
            tracing::debug!(error = %e, "UAV connect failed; will retry");
            Ok(None)
        }
    }
}

/// One simulated UAV without its socket: the truth plant, the UAV client and the two
/// emulated links, stepped by whoever holds it (a shard steps many on one timer).
struct SimUav {
    client: UavClient,
    uplink: Link<String>,
    downlink: Link<String>,
    plant: Plant,
    command: Input,
    offset_nanos: Nanos,
    record_every_nanos: Nanos,
    next_record_nanos: Nanos,
    /// Planned disconnects, true ns, latest first (popped from the end).
    disconnects_nanos: Vec<Nanos>,
    report: SimUavReport,
}

/// What one inner-loop step hands to the socket.
struct Step {
    /// Messages the emulated downlink delivers now, in order.
    send: Vec<String>,
    /// A planned disconnect is due: close the connection.
    disconnect: bool,
}

impl SimUav {
    fn new(settings: &SimUavSettings) -> Result<Self, SimUavError> {
        let mut client_settings = settings.client.clone();
        client_settings.uav_id = settings.uav_id.clone();
        let client = UavClient::new(client_settings)?;
        let uplink = Link::new(settings.uplink.clone(), settings.seed)?;
        let downlink = Link::new(settings.downlink.clone(), settings.seed.wrapping_add(1))?;
        let s0 = settings.initial_state;
        let plant = Plant::new(
            settings.plant,
            State::new(s0[0], s0[1], s0[2], s0[3]),
            settings.seed.wrapping_add(2),
        )?;
        let mut disconnects_nanos: Vec<Nanos> = settings
            .disconnect_at_secs
            .iter()
            .map(|&s| secs_to_nanos(s))
            .collect();
        disconnects_nanos.sort_unstable_by(|a, b| b.cmp(a));
        Ok(Self {
            client,
            uplink,
            downlink,
            plant,
            command: Input::zeros(),
            offset_nanos: secs_to_nanos(settings.uav_clock_offset_secs),
            record_every_nanos: secs_to_nanos(settings.record_every_secs),
            next_record_nanos: 0,
            disconnects_nanos,
            report: SimUavReport::default(),
        })
    }

    /// A connection was opened at true time `now_true`: the client says hello.
    fn on_connected(&mut self, now_true: Nanos) {
        self.report.connections += 1;
        for msg in self.client.connect(now_true + self.offset_nanos) {
            self.downlink.send(now_true, messages::to_json(&msg));
        }
    }

    /// A server message arrived at the socket at true time `at_true`; the emulated
    /// uplink delivers it later.
    fn on_server_text(&mut self, at_true: Nanos, text: String) {
        self.uplink.send(at_true, text);
    }

    /// One inner-loop step at true time `now_true`.
    fn step(&mut self, now_true: Nanos) -> Result<Step, SimUavError> {
        let now_uav = now_true + self.offset_nanos;
        for text in self.uplink.deliver_due(now_true) {
            if text.contains("\"type\":\"horizon\"") {
                self.report.horizons_received += 1;
            }
            if let Err(e) = self.client.on_text(&text, now_uav) {
                self.report.last_server_error = Some(format!("unreadable server message: {e}"));
            }
        }
        if let Some((_, message)) = self.client.last_error() {
            self.report.last_server_error = Some(message.clone());
        }
        let dt = (nanos_to_secs(now_true) - self.plant.time_secs()).max(0.0);
        self.plant.advance(dt, &self.command)?;
        let measured = self.plant.measure();
        let tick = self.client.on_tick(now_uav, &measured);
        self.command = tick.uplink.command;
        for msg in tick.outgoing {
            self.downlink.send(now_true, messages::to_json(&msg));
        }
        let send = self.downlink.deliver_due(now_true);
        self.report.inner_steps += 1;
        if now_true >= self.next_record_nanos {
            let t = self.plant.true_state();
            self.report
                .track
                .push((nanos_to_secs(now_true), [t[0], t[1], t[2], t[3]]));
            self.next_record_nanos = now_true + self.record_every_nanos;
        }
        let disconnect = self
            .disconnects_nanos
            .last()
            .is_some_and(|&at| now_true >= at);
        if disconnect {
            self.disconnects_nanos.pop();
        }
        Ok(Step { send, disconnect })
    }

    fn finish(mut self, now_true: Nanos) -> SimUavReport {
        self.report.clock_offset_secs = self
            .client
            .clock()
            .offset_nanos_at(now_true + self.offset_nanos)
            .map(nanos_to_secs);
        self.report
    }
}

/// What a UAV's connection task tells its shard.
enum LinkEvent {
    /// A connection is open; the shard sends through this half.
    Connected(WsSink),
    /// A text message arrived at true time `.0`.
    Text(Nanos, String),
    /// The connection closed or failed; the task reconnects after the delay.
    Lost,
    /// The server refused the UAV (or its URL is bad): it cannot fly on.
    Fatal(SimUavError),
}

/// Connects (and reconnects after `reconnect_delay_secs`) one UAV and forwards what
/// arrives to its shard. Woken only by the socket, never by the inner loop.
async fn connection_task(
    index: usize,
    settings: SimUavSettings,
    start: Instant,
    events: mpsc::UnboundedSender<(usize, LinkEvent)>,
    cancel: CancellationToken,
) {
    let reconnect = Duration::from_secs_f64(settings.reconnect_delay_secs.max(0.0));
    loop {
        let opened = tokio::select! {
            _ = cancel.cancelled() => return,
            opened = connect(&settings) => opened,
        };
        match opened {
            Err(e) => {
                let _ = events.send((index, LinkEvent::Fatal(e)));
                return;
            }
            Ok(None) => {}
            Ok(Some(ws)) => {
                let (sink, mut stream) = ws.split();
                if events.send((index, LinkEvent::Connected(sink))).is_err() {
                    return;
                }
                loop {
                    let got = tokio::select! {
                        _ = cancel.cancelled() => return,
                        got = stream.next() => got,
                    };
                    match got {
                        Some(Ok(Message::Text(text))) => {
                            let at = start.elapsed().as_nanos() as Nanos;
                            if events
                                .send((index, LinkEvent::Text(at, text.as_str().to_owned())))
                                .is_err()
                            {
                                return;
                            }
                        }
                        Some(Ok(Message::Close(_))) | Some(Err(_)) | None => break,
                        Some(Ok(_)) => {}
                    }
                }
                if events.send((index, LinkEvent::Lost)).is_err() {
                    return;
                }
            }
        }
        tokio::select! {
            _ = cancel.cancelled() => return,
            _ = tokio::time::sleep(reconnect) => {}
        }
    }
}

/// A UAV of a shard: its simulation, the sending half of its connection, and how it
/// ended if it did.
struct Member {
    uav: SimUav,
    sink: Option<WsSink>,
    ended: Option<SimUavError>,
}

/// Flies every UAV of `fleet` until `cancel` fires, on one timer: each inner-loop
/// tick steps all of them in turn. Each UAV's socket is read by its own connection
/// task (woken only when a message arrives); the shard sends. Returns one result per
/// UAV, in order: a UAV that cannot fly on (refused, plant failure) stops alone.
pub async fn run_shard(
    fleet: Vec<SimUavSettings>,
    cancel: CancellationToken,
) -> Vec<Result<SimUavReport, SimUavError>> {
    let start = Instant::now();
    let true_nanos = || start.elapsed().as_nanos() as Nanos;
    let links = cancel.child_token();
    let (events_tx, mut events) = mpsc::unbounded_channel();
    let mut members = Vec::with_capacity(fleet.len());
    let mut failed: Vec<Option<SimUavError>> = Vec::with_capacity(fleet.len());
    let mut tasks = tokio::task::JoinSet::new();
    let mut inner_hz: f64 = 0.0;
    for (index, settings) in fleet.into_iter().enumerate() {
        match SimUav::new(&settings) {
            Ok(uav) => {
                inner_hz = inner_hz.max(settings.client.inner_loop_hz);
                members.push(Some(Member {
                    uav,
                    sink: None,
                    ended: None,
                }));
                failed.push(None);
                tasks.spawn(connection_task(
                    index,
                    settings,
                    start,
                    events_tx.clone(),
                    links.clone(),
                ));
            }
            Err(e) => {
                members.push(None);
                failed.push(Some(e));
            }
        }
    }
    drop(events_tx);
    if inner_hz > 0.0 {
        let mut interval = tokio::time::interval(Duration::from_secs_f64(1.0 / inner_hz));
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                _ = cancel.cancelled() => break,
                _ = interval.tick() => {}
            }
            let now_true = true_nanos();
            while let Ok((index, event)) = events.try_recv() {
                let Some(Some(m)) = members.get_mut(index) else {
                    continue;
                };
                match event {
                    LinkEvent::Connected(sink) => {
                        m.sink = Some(sink);
                        m.uav.on_connected(now_true);
                    }
                    LinkEvent::Text(at, text) => m.uav.on_server_text(at, text),
                    LinkEvent::Lost => m.sink = None,
                    LinkEvent::Fatal(e) => m.ended = Some(e),
                }
            }
            let mut flying = 0;
            for m in members.iter_mut().flatten() {
                if m.ended.is_some() {
                    continue;
                }
                flying += 1;
                let step = match m.uav.step(now_true) {
                    Ok(step) => step,
                    Err(e) => {
                        m.ended = Some(e);
                        m.sink = None;
                        continue;
                    }
                };
                if let Some(sink) = m.sink.as_mut() {
                    for text in step.send {
                        if sink.send(Message::Text(text.into())).await.is_err() {
                            m.sink = None;
                            break;
                        }
                    }
                }
                if step.disconnect
                    && let Some(mut sink) = m.sink.take()
                {
                    let _ = sink.close().await;
                }
            }
            if flying == 0 {
                break;
            }
        }
    }
    for m in members.iter_mut().flatten() {
        if let Some(mut sink) = m.sink.take() {
            let _ = sink.close().await;
        }
    }
    links.cancel();
    while tasks.join_next().await.is_some() {}
    let now_true = true_nanos();
    members
        .into_iter()
        .zip(failed)
        .map(|(member, failed)| match (member, failed) {
            (_, Some(e)) => Err(e),
            (Some(m), None) => match m.ended {
                Some(e) => Err(e),
                None => Ok(m.uav.finish(now_true)),
            },
            (None, None) => Err(SimUavError::Url("no such UAV".into())),
        })
        .collect()
}

/// Flies until `stop` completes (or the UAV cannot fly on: a refused connection, a
/// plant failure); reconnects whenever the connection drops.
pub async fn fly_until(
    settings: SimUavSettings,
    stop: impl std::future::Future<Output = ()>,
) -> Result<SimUavReport, SimUavError> {
    let cancel = CancellationToken::new();
    let flying = run_sim_uav(settings, cancel.clone());
    tokio::pin!(flying);
    tokio::select! {
        ended = &mut flying => return ended,
        _ = stop => cancel.cancel(),
    }
    flying.await
}

/// Flies until `cancel` fires (a shard of one); reconnects whenever the connection
/// drops.
pub async fn run_sim_uav(
    settings: SimUavSettings,
    cancel: CancellationToken,
) -> Result<SimUavReport, SimUavError> {
    run_shard(vec![settings], cancel)
        .await
        .pop()
        .unwrap_or_else(|| Err(SimUavError::Url("no such UAV".into())))
}
