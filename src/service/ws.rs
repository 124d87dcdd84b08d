//! The WebSocket endpoints: `/ws/uav/{id}` (a UAV's link to its session),
//! `/ws/operator` (live operator stream) and `/ws/replay/{flight_id}` (a stored
//! flight in the operator format).
//!
//! Axum's graceful shutdown does not wait for upgraded connections, so each
//! connection runs under the service's `TaskTracker` and watches its
//! `CancellationToken`: on shutdown it sends a Close frame (1001) and ends.

use std::time::Duration;

use axum::extract::State;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::response::Response;
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use tokio::sync::broadcast::error::RecvError;
use tokio::sync::mpsc;

use crate::store::{Flight, LogRecord};

use super::access::{UpgradeCredentials, UpgradeOperator};
use super::control::Refusal;
use super::error::ApiError;
use super::extract::{ApiPath, ApiQuery};
use super::limits::Full;
use super::metrics::SocketKind;
use super::operator::OperatorMsg;
use super::session::SessionCmd;
use super::state::AppState;

/// WebSocket close code for a normal close (here: an idle UAV socket).
const CLOSE_NORMAL: u16 = 1000;
/// WebSocket close code for "going away" (server shutdown).
const CLOSE_GOING_AWAY: u16 = 1001;
/// WebSocket close code for a policy violation (here: no `hello` in time).
const CLOSE_POLICY: u16 = 1008;
/// WebSocket close code for "message too big" (a frame over `max_frame_bytes`).
const CLOSE_TOO_BIG: u16 = 1009;

fn close_frame(code: u16, reason: String) -> Message {
    Message::Close(Some(CloseFrame {
        code,
        reason: reason.into(),
    }))
}

/// Whether a read failed because a frame or message was over the size limit.
fn is_too_big(e: axum::Error) -> bool {
    use tokio_tungstenite::tungstenite::Error;
    e.into_inner()
        .downcast::<Error>()
        .is_ok_and(|e| matches!(*e, Error::Capacity(_)))
}

/// Whether a text frame is the protocol's `hello` (valid or not: the session answers
/// a bad one; the connection only needs to know the UAV started the protocol).
fn is_hello(text: &str) -> bool {
    #[derive(Deserialize)]
    struct Tag {
        #[serde(rename = "type")]
        kind: String,
    }
    serde_json::from_str::<Tag>(text).is_ok_and(|t| t.kind == "hello")
}

/// The Close frame every connection gets when the server shuts down.
fn going_away() -> Message {
    close_frame(CLOSE_GOING_AWAY, "server shutting down".into())
}

fn upgrade_or_400(
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Result<WebSocketUpgrade, ApiError> {
    ws.map_err(|e| ApiError::BadRequest(format!("expected a WebSocket upgrade: {e}")))
}

/// `GET /ws/uav/{id}`: the UAV endpoint. Authenticated with that UAV's own token
/// before the upgrade (401 / 403 as JSON, no upgrade).
pub async fn uav_ws(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    credentials: UpgradeCredentials,
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    credentials.require_uav(&state, &id)?;
    let ws = upgrade_or_400(ws)?;
    if state.shutdown_token().is_cancelled() {
        return Err(ApiError::Unavailable("the service is shutting down".into()));
    }
    let place = state.shared.uav_sockets.admit(&id).map_err(|full| {
        let n = match full {
            Full::Total(n) | Full::PerKey(n) => n,
        };
        ApiError::TooManyRequests {
            message: format!(
                "this UAV holds its maximum of {n} open sockets; close one or wait for \
                     the server to drop it"
            ),
            retry_after_secs: 1,
        }
    })?;
    let config = state.config();
    let tracker = state.shared.tracker.clone();
    Ok(ws
        // Past the frame limit the WebSocket layer fails the read; the connection
        // task then sends the 1009 close itself.
        .max_message_size(config.max_frame_bytes)
        .max_frame_size(config.max_frame_bytes)
        .on_upgrade(move |socket| {
            tracker.track_future(async move {
                let open = state.shared.tasks.metrics.socket_opened(SocketKind::Uav);
                uav_connection(state, id, socket).await;
                drop((place, open));
            })
        }))
}

async fn uav_connection(state: AppState, id: String, socket: WebSocket) {
    let Some(handle) = state.handle(&id) else {
        return;
    };
    let shared = &state.shared;
    let cancel = state.shutdown_token();
    let clock = state.clock();
    let conn_id = shared
        .next_conn_id
        .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let (out_tx, mut out_rx) = mpsc::channel::<String>(shared.config.uav_send_queue);
    if handle
        .tx
        .send(SessionCmd::Attach {
            conn_id,
            out: out_tx,
        })
        .await
        .is_err()
    {
        return;
    }
    let (mut sink, mut stream) = socket.split();
    let config = &shared.config;
    let max_bytes = config.max_message_bytes;
    let opened = tokio::time::Instant::now();
    let mut hello_due = Some(opened + config.edge.hello_timeout);
    let mut idle_due = opened + config.edge.uav_idle_timeout;
    loop {
        let due = hello_due.map_or(idle_due, |h| h.min(idle_due));
        tokio::select! {
            _ = cancel.cancelled() => {
                let _ = sink.send(going_away()).await;
                break;
            }
            _ = tokio::time::sleep_until(due) => {
                let close = if hello_due.is_some_and(|h| h <= due) {
                    close_frame(CLOSE_POLICY, format!(
                        "no hello within {} s of connecting", config.edge.hello_timeout.as_secs_f64()
                    ))
                } else {
                    close_frame(CLOSE_NORMAL, format!(
                        "idle: no message for {} s; reconnect to resume the session",
                        config.edge.uav_idle_timeout.as_secs_f64()
                    ))
                };
                let _ = sink.send(close).await;
                break;
            }
            out = out_rx.recv() => {
                // `None`: a newer connection of this UAV replaced this one.
                let Some(text) = out else { break };
                if sink.send(Message::Text(text.into())).await.is_err() {
                    break;
                }
            }
            frame = stream.next() => {
                let received_nanos = clock.now_nanos();
                idle_due = tokio::time::Instant::now() + config.edge.uav_idle_timeout;
                match frame {
                    None => break,
                    Some(Err(e)) => {
                        if is_too_big(e) {
                            let _ = sink.send(close_frame(CLOSE_TOO_BIG, format!(
                                "frame over {} bytes; reconnect and send smaller messages",
                                config.max_frame_bytes
                            ))).await;
                        }
                        break;
                    }
                    Some(Ok(Message::Text(text))) => {
                        if text.len() > max_bytes {
                            let err = shared.factory.error_text(
                                Refusal::TooLarge,
                                &format!("message of {} bytes exceeds the limit of {max_bytes} bytes", text.len()),
                            );
                            if sink.send(Message::Text(err.into())).await.is_err() {
                                break;
                            }
                            continue;
                        }
                        if hello_due.is_some() && is_hello(text.as_str()) {
                            hello_due = None;
                        }
                        let cmd = SessionCmd::Inbound {
                            conn_id,
                            received_nanos,
                            text: text.as_str().to_owned(),
                        };
                        if handle.tx.send(cmd).await.is_err() {
                            break;
                        }
                    }
                    Some(Ok(Message::Binary(_))) => {
                        let err = shared.factory.error_text(
                            Refusal::BinaryFrame,
                            "binary frames are not part of the protocol; send JSON text frames",
                        );
                        if sink.send(Message::Text(err.into())).await.is_err() {
                            break;
                        }
                    }
                    Some(Ok(Message::Close(_))) => break,
                    // Pings are answered by the WebSocket layer itself.
                    Some(Ok(_)) => {}
                }
            }
        }
    }
    let _ = handle.tx.send(SessionCmd::Detach { conn_id }).await;
}

/// `GET /ws/operator`: every UAV's samples, horizons and events, live. Starts with
/// a `fleet` message and repeats it every second (link stats change continuously).
pub async fn operator_ws(
    _: UpgradeOperator,
    State(state): State<AppState>,
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let ws = upgrade_or_400(ws)?;
    let tracker = state.shared.tracker.clone();
    Ok(ws.on_upgrade(move |socket| {
        tracker.track_future(async move {
            let _open = state
                .shared
                .tasks
                .metrics
                .socket_opened(SocketKind::Operator);
            operator_connection(state, socket).await;
        })
    }))
}

async fn operator_connection(state: AppState, socket: WebSocket) {
    let cancel = state.shutdown_token();
    let mut rx = state.operators().subscribe();
    let (mut sink, mut stream) = socket.split();
    let mut fleet_every = tokio::time::interval(Duration::from_secs(1));
    loop {
        let msg = tokio::select! {
            _ = cancel.cancelled() => {
                let _ = sink.send(going_away()).await;
                break;
            }
            _ = fleet_every.tick() => OperatorMsg::Fleet { uavs: state.fleet_status() }.to_json(),
            got = rx.recv() => match got {
                Ok(text) => text.to_string(),
                Err(RecvError::Lagged(skipped)) => OperatorMsg::Lagged { skipped }.to_json(),
                Err(RecvError::Closed) => break,
            },
            frame = stream.next() => match frame {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                // Operators only listen here; commands go through REST.
                Some(Ok(_)) => continue,
            },
        };
        if sink.send(Message::Text(msg.into())).await.is_err() {
            break;
        }
    }
}

/// Query of `/ws/replay/{flight_id}`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct ReplayQuery {
    /// Playback speed (1 = real time), in [`MIN_REPLAY_SPEED`, `MAX_REPLAY_SPEED`].
    /// Default 1.
    pub speed: Option<f64>,
}

/// Slowest replay speed accepted: a day of flight then replays in 100 days, still a
/// representable pause between messages.
pub const MIN_REPLAY_SPEED: f64 = 0.01;
/// Fastest replay speed accepted.
pub const MAX_REPLAY_SPEED: f64 = 1000.0;

/// `GET /ws/replay/{flight_id}?speed=`: the stored flight's samples, horizons and
/// events in time order, in the operator message format, paced at `speed`× real
/// time, then `replay_end` and a normal close.
pub async fn replay_ws(
    _: UpgradeOperator,
    State(state): State<AppState>,
    ApiPath(flight_id): ApiPath<i64>,
    ApiQuery(query): ApiQuery<ReplayQuery>,
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let speed = query.speed.unwrap_or(1.0);
    if !(MIN_REPLAY_SPEED..=MAX_REPLAY_SPEED).contains(&speed) {
        return Err(ApiError::BadRequest(format!(
            "`speed` must be a number in [{MIN_REPLAY_SPEED}, {MAX_REPLAY_SPEED}] (1 = real time)"
        )));
    }
    let flight = state
        .store()
        .get_flight(flight_id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no flight {flight_id}")))?;
    let records = replay_records(&state, &flight).await?;
    let ws = upgrade_or_400(ws)?;
    let tracker = state.shared.tracker.clone();
    Ok(ws.on_upgrade(move |socket| {
        tracker.track_future(async move {
            let _open = state.shared.tasks.metrics.socket_opened(SocketKind::Replay);
            replay_connection(state, flight, records, speed, socket).await;
        })
    }))
}

/// A stored flight as one time-ordered list (samples before horizons before events
/// at equal times, matching the order a live tick emits them).
pub async fn replay_records(state: &AppState, flight: &Flight) -> Result<Vec<LogRecord>, ApiError> {
    let store = state.store();
    let mut records: Vec<(f64, u8, LogRecord)> = Vec::new();
    for s in store.samples(flight.id, None, None).await? {
        records.push((s.t_secs, 0, LogRecord::Sample(s)));
    }
    for h in store.horizons(flight.id).await? {
        records.push((h.t_secs, 1, LogRecord::Horizon(h)));
    }
    for e in store.events(flight.id).await? {
        records.push((e.t_secs, 2, LogRecord::Event(e)));
    }
    // Stable: rows of one kind keep their stored order.
    records.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    Ok(records.into_iter().map(|(_, _, r)| r).collect())
}

async fn replay_connection(
    state: AppState,
    flight: Flight,
    records: Vec<LogRecord>,
    speed: f64,
    socket: WebSocket,
) {
    let (mut sink, mut stream) = socket.split();
    let cancel = state.shutdown_token();
    let started = tokio::time::Instant::now();
    let t0 = records.first().map_or(0.0, record_t_secs);
    for record in &records {
        // Saturates: a stored time that makes no representable pause plays at once
        // rather than panicking the connection.
        let pause = Duration::try_from_secs_f64(((record_t_secs(record) - t0) / speed).max(0.0))
            .unwrap_or(Duration::ZERO);
        let due = started + pause;
        let sleep = tokio::time::sleep_until(due);
        tokio::pin!(sleep);
        loop {
            tokio::select! {
                _ = cancel.cancelled() => {
                    let _ = sink.send(going_away()).await;
                    return;
                }
                _ = &mut sleep => break,
                frame = stream.next() => match frame {
                    None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                    Some(Ok(_)) => {}
                },
            }
        }
        let msg = match record {
            LogRecord::Sample(s) => OperatorMsg::sample(&flight.uav_id, s),
            LogRecord::Horizon(h) => OperatorMsg::horizon(&flight.uav_id, h),
            LogRecord::Event(e) => OperatorMsg::event(&flight.uav_id, e),
        };
        if sink
            .send(Message::Text(msg.to_json().into()))
            .await
            .is_err()
        {
            return;
        }
    }
    let end = OperatorMsg::ReplayEnd {
        flight_id: flight.id,
    };
    let _ = sink.send(Message::Text(end.to_json().into())).await;
    let _ = sink.send(Message::Close(None)).await;
}

fn record_t_secs(r: &LogRecord) -> f64 {
    match r {
        LogRecord::Sample(s) => s.t_secs,
        LogRecord::Horizon(h) => h.t_secs,
        LogRecord::Event(e) => e.t_secs,
    }
}
