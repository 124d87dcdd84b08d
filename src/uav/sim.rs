//! A simulated UAV flying over a real WebSocket: the core's `UavClient` and truth
//! `Plant`, with an emulated network delay each way (the core's `sim::network::Link`
//! driven by the real clock). Used by `cloudpilot uav`, `cloudpilot demo`, the service
//! benchmark and the integration tests.
//!
//! Clocks: "true" time is monotonic time since the runner started; the UAV's clock is
//! true time plus `uav_clock_offset_secs`, so clock sync has real work to do. The
//! inner loop runs at `client.inner_loop_hz`; the plant is advanced by the real time
//! elapsed between steps.

use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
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
    match tokio_tungstenite::connect_async(req).await {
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

/// Flies until `cancel` fires; reconnects whenever the connection drops.
pub async fn run_sim_uav(
    settings: SimUavSettings,
    cancel: CancellationToken,
) -> Result<SimUavReport, SimUavError> {
    let mut client_settings = settings.client.clone();
    client_settings.uav_id = settings.uav_id.clone();
    let inner_period_secs = 1.0 / client_settings.inner_loop_hz;
    let mut client = UavClient::new(client_settings)?;
    let mut uplink: Link<String> = Link::new(settings.uplink.clone(), settings.seed)?;
    let mut downlink: Link<String> =
        Link::new(settings.downlink.clone(), settings.seed.wrapping_add(1))?;
    let s0 = settings.initial_state;
    let mut plant = Plant::new(
        settings.plant,
        State::new(s0[0], s0[1], s0[2], s0[3]),
        settings.seed.wrapping_add(2),
    )?;
    let offset_nanos = secs_to_nanos(settings.uav_clock_offset_secs);
    let start = Instant::now();
    let true_nanos = || start.elapsed().as_nanos() as Nanos;

    let mut report = SimUavReport::default();
    let mut command = Input::zeros();
    let mut ws: Option<Ws> = None;
    let mut next_connect_nanos: Nanos = 0;
    let mut disconnects = settings.disconnect_at_secs.clone();
    disconnects.sort_by(f64::total_cmp);
    let mut disconnects = disconnects.into_iter().peekable();
    let mut next_record_nanos: Nanos = 0;
    let mut interval = tokio::time::interval(Duration::from_secs_f64(inner_period_secs));
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);

    loop {
        // (Re)connect when due. Connecting is awaited here: the plant does not fly
        // while the TCP handshake runs (a few ms on loopback), which is fine for a sim.
        if ws.is_none() && true_nanos() >= next_connect_nanos {
            if let Some(socket) = connect(&settings).await? {
                ws = Some(socket);
                report.connections += 1;
                for msg in client.connect(true_nanos() + offset_nanos) {
                    downlink.send(true_nanos(), messages::to_json(&msg));
                }
            } else {
                next_connect_nanos = true_nanos() + secs_to_nanos(settings.reconnect_delay_secs);
            }
        }
        let frame = async {
            match ws.as_mut() {
                Some(w) => w.next().await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            _ = cancel.cancelled() => break,
            got = frame => match got {
                Some(Ok(Message::Text(text))) => {
                    uplink.send(true_nanos(), text.as_str().to_owned());
                }
                Some(Ok(Message::Close(_))) | Some(Err(_)) | None => {
                    ws = None;
                    next_connect_nanos = true_nanos() + secs_to_nanos(settings.reconnect_delay_secs);
                }
                Some(Ok(_)) => {}
            },
            _ = interval.tick() => {
                let now_true = true_nanos();
                let now_uav = now_true + offset_nanos;
                for text in uplink.deliver_due(now_true) {
                    if text.contains("\"type\":\"horizon\"") {
                        report.horizons_received += 1;
                    }
                    if let Err(e) = client.on_text(&text, now_uav) {
                        report.last_server_error = Some(format!("unreadable server message: {e}"));
                    }
                }
                if let Some((_, message)) = client.last_error() {
                    report.last_server_error = Some(message.clone());
                }
                let dt = (nanos_to_secs(now_true) - plant.time_secs()).max(0.0);
                plant.advance(dt, &command)?;
                let measured = plant.measure();
                let tick = client.on_tick(now_uav, &measured);
                command = tick.uplink.command;
                for msg in tick.outgoing {
                    downlink.send(now_true, messages::to_json(&msg));
                }
                let due = downlink.deliver_due(now_true);
                if let Some(w) = ws.as_mut() {
                    for text in due {
                        if w.send(Message::Text(text.into())).await.is_err() {
                            ws = None;
                            next_connect_nanos = now_true + secs_to_nanos(settings.reconnect_delay_secs);
                            break;
                        }
                    }
                }
                report.inner_steps += 1;
                if now_true >= next_record_nanos {
                    let t = plant.true_state();
                    report.track.push((nanos_to_secs(now_true), [t[0], t[1], t[2], t[3]]));
                    next_record_nanos = now_true + secs_to_nanos(settings.record_every_secs);
                }
                if disconnects.peek().is_some_and(|at| nanos_to_secs(now_true) >= *at) {
                    disconnects.next();
                    if let Some(mut w) = ws.take() {
                        let _ = w.close(None).await;
                    }
                    next_connect_nanos = now_true + secs_to_nanos(settings.reconnect_delay_secs);
                }
            }
        }
    }
    if let Some(mut w) = ws.take() {
        let _ = w.close(None).await;
    }
    report.clock_offset_secs = client
        .clock()
        .offset_nanos_at(true_nanos() + offset_nanos)
        .map(nanos_to_secs);
    Ok(report)
}
