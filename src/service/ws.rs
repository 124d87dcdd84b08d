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
use super::clock::unix_ms;
use super::control::Refusal;
use super::error::ApiError;
use super::extract::{ApiPath, ApiQuery};
use super::inbound_budget::{self, SharedBudget, Verdict};
use super::limits::Full;
use super::metrics::SocketKind;
use super::operator::{Listener, OperatorMsg};
use super::operator_subscription::{
    self, MAX_OPERATOR_MESSAGE_BYTES, SubscribeError, Subscription,
};
use super::operator_summary::FleetSummary;
use super::session::SessionCmd;
use super::state::AppState;

/// WebSocket close code for a normal close (here: an idle UAV socket).
const CLOSE_NORMAL: u16 = 1000;
/// WebSocket close code for "going away" (server shutdown).
const CLOSE_GOING_AWAY: u16 = 1001;
/// WebSocket close code for a policy violation (here: no `hello` in time, or frames
/// over the inbound budget for too long).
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

/// How long a socket waits for the peer's Close after sending its own.
const CLOSE_REPLY_WAIT: Duration = Duration::from_secs(1);

/// The rest of the closing handshake after our Close frame: what the peer still sends
/// is read (and dropped) until its Close answers ours, or [`CLOSE_REPLY_WAIT`] passes.
/// A socket closed with unread data makes the kernel send a reset, which can reach the
/// peer before our Close frame does.
async fn await_close_reply<S>(stream: &mut S)
where
    S: futures_util::Stream<Item = Result<Message, axum::Error>> + Unpin,
{
    let _ = tokio::time::timeout(CLOSE_REPLY_WAIT, async {
        while let Some(Ok(msg)) = stream.next().await {
            if matches!(msg, Message::Close(_)) {
                break;
            }
        }
    })
    .await;
}

fn upgrade_or_400(
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Result<WebSocketUpgrade, ApiError> {
    ws.map_err(|e| ApiError::BadRequest(format!("expected a WebSocket upgrade: {e}")))
}

/// A UAV socket's read buffer, bytes. tungstenite zero-fills the free part of its read
/// buffer on every read (128 KiB by default, most of a busy server's CPU); a UAV's
/// messages are a few hundred bytes, and a larger frame still reads whole (the buffer
/// grows for it, up to the frame limit).
const UAV_READ_BUFFER_BYTES: usize = 4096;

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
    if let Some(wait) = state
        .shared
        .inbound_budgets
        .locked_out(&id, std::time::Instant::now())
    {
        return Err(ApiError::TooManyRequests {
            message: "this UAV's socket was closed for sending over its inbound budget; \
                      reconnect after Retry-After and send at most the budget's rate"
                .into(),
            retry_after_secs: wait.as_secs_f64().ceil() as u64,
        });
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
        .read_buffer_size(UAV_READ_BUFFER_BYTES)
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
    let budget = shared
        .inbound_budgets
        .of(&id, config.edge.inbound_budget(), opened.into_std());
    loop {
        let due = hello_due.map_or(idle_due, |h| h.min(idle_due));
        tokio::select! {
            _ = cancel.cancelled() => {
                if sink.send(going_away()).await.is_ok() {
                    await_close_reply(&mut stream).await;
                }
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
                // `None`: the session is gone. Either the service is shutting down (the
                // session task ends on the same token, and this branch can win the race
                // against `cancelled()`), so the UAV still gets its 1001; or a newer
                // connection of this UAV replaced this one.
                let Some(text) = out else {
                    if cancel.is_cancelled() && sink.send(going_away()).await.is_ok() {
                        await_close_reply(&mut stream).await;
                    }
                    break;
                };
                if sink.send(Message::Text(text.into())).await.is_err() {
                    break;
                }
            }
            frame = stream.next() => {
                let received_nanos = clock.now_nanos();
                idle_due = tokio::time::Instant::now() + config.edge.uav_idle_timeout;
                if matches!(frame, Some(Ok(Message::Text(_) | Message::Binary(_)))) {
                    match draw_budget(&budget, &state, &handle.tx) {
                        Verdict::Admit => {}
                        Verdict::Drop => continue,
                        Verdict::Close => {
                            let dropped = take_unreported(&budget);
                            let _ = handle.tx.send(SessionCmd::InboundDropped { dropped, closed: true }).await;
                            tracing::warn!(uav = %id, dropped, "UAV socket closed: over its inbound budget");
                            let _ = sink.send(close_frame(CLOSE_POLICY, format!(
                                "more than {} frames over the budget of {} per second within {} s; \
                                 send at most that rate and reconnect",
                                config.edge.uav_inbound_abuse_drops,
                                config.edge.uav_inbound_rate_hz,
                                config.edge.uav_inbound_abuse_window.as_secs_f64()
                            ))).await;
                            break;
                        }
                    }
                }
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
    // Drops not reported yet (none was due) are reported as the socket ends.
    let dropped = take_unreported(&budget);
    if dropped > 0 {
        let cmd = SessionCmd::InboundDropped {
            dropped,
            closed: false,
        };
        let _ = handle.tx.send(cmd).await;
    }
    let _ = handle.tx.send(SessionCmd::Detach { conn_id }).await;
}

/// Draws one frame from the UAV's budget. A dropped frame is counted in the
/// metrics and reported to the session when a report is due (never waiting: a full
/// session queue delays the report, the count stays).
fn draw_budget(
    budget: &SharedBudget,
    state: &AppState,
    session: &mpsc::Sender<SessionCmd>,
) -> Verdict {
    let now = std::time::Instant::now();
    let mut budget = inbound_budget::lock(budget);
    let verdict = budget.on_frame(now);
    if verdict == Verdict::Admit {
        return verdict;
    }
    state.shared.tasks.metrics.record_inbound_dropped();
    if verdict == Verdict::Drop
        && let Some(dropped) = budget.report_due(now)
        && session
            .try_send(SessionCmd::InboundDropped {
                dropped,
                closed: false,
            })
            .is_ok()
    {
        budget.reported(dropped, now);
    }
    verdict
}

/// The drops not reported yet, marked reported.
fn take_unreported(budget: &SharedBudget) -> u64 {
    let mut budget = inbound_budget::lock(budget);
    let dropped = budget.unreported();
    budget.reported(dropped, std::time::Instant::now());
    dropped
}

/// Query of `/ws/operator`.
#[derive(Debug, Clone, Deserialize)]
pub struct OperatorQuery {
    /// `all` (default): every message until the listener subscribes; `summary`: start
    /// subscribed with nothing selected (summaries, events and faults).
    pub stream: Option<String>,
}

/// `GET /ws/operator?stream=all|summary`: the live operator stream
/// (docs/operator-stream.md). Unsubscribed, every UAV's samples, horizons and events,
/// with a `fleet` message every second (link stats change continuously); after a
/// `subscribe` (or with `stream=summary`), a compact `summary` of every UAV and the
/// `status` of the selected ones every summary period, the selected UAVs' samples and
/// horizons, and every event and fault.
pub async fn operator_ws(
    _: UpgradeOperator,
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<OperatorQuery>,
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let start = match query.stream.as_deref() {
        None | Some("all") => None,
        Some("summary") => Some(Subscription::default()),
        Some(other) => {
            return Err(ApiError::BadRequest(format!(
                "`stream` = `{other}`: expected `all` or `summary`"
            )));
        }
    };
    let ws = upgrade_or_400(ws)?.max_message_size(MAX_OPERATOR_MESSAGE_BYTES * 2);
    let tracker = state.shared.tracker.clone();
    Ok(ws.on_upgrade(move |socket| {
        tracker.track_future(async move {
            let _open = state
                .shared
                .tasks
                .metrics
                .socket_opened(SocketKind::Operator);
            operator_connection(state, socket, start).await;
        })
    }))
}

/// The messages a listener gets every period: the fleet (firehose), or the summary and
/// the selected UAVs' statuses (subscribed).
fn periodic(state: &AppState, listener: &Listener) -> Vec<String> {
    if !listener.is_subscribed() {
        return vec![
            OperatorMsg::Fleet {
                uavs: state.fleet_status(),
            }
            .to_json(),
        ];
    }
    let config = state.config();
    let summary = FleetSummary::of(
        &state.fleet_status(),
        unix_ms(),
        config.limits.geofence_half_width_m,
        config.tracking_alarm_m,
    );
    let mut out = vec![OperatorMsg::Summary(summary).to_json()];
    let selected: Vec<_> = listener
        .selected()
        .filter_map(|id| state.uav_status(id))
        .collect();
    if !selected.is_empty() {
        out.push(OperatorMsg::Status { uavs: selected }.to_json());
    }
    out
}

fn summary_interval(period_secs: f64) -> tokio::time::Interval {
    let mut every = tokio::time::interval(Duration::from_secs_f64(period_secs));
    // A listener that was slow gets the next summary, not a burst of missed ones.
    every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    every
}

/// Applies a subscription: the answer, and the new period's ticker (whose first tick,
/// at once, sends a summary).
fn subscribe(listener: &mut Listener, sub: Subscription) -> (String, tokio::time::Interval) {
    let answer = OperatorMsg::Subscribed {
        uavs: sub.uavs.iter().cloned().collect(),
        summary_period_secs: sub.summary_period_secs,
    }
    .to_json();
    listener.select(sub.uavs);
    (answer, summary_interval(sub.summary_period_secs))
}

async fn operator_connection(state: AppState, socket: WebSocket, start: Option<Subscription>) {
    let cancel = state.shutdown_token();
    let mut listener = state.operators().subscribe();
    let (mut sink, mut stream) = socket.split();
    let mut every = summary_interval(1.0);
    if let Some(sub) = start {
        let (answer, ticker) = subscribe(&mut listener, sub);
        every = ticker;
        if sink.send(Message::Text(answer.into())).await.is_err() {
            return;
        }
    }
    loop {
        let out = tokio::select! {
            _ = cancel.cancelled() => {
                if sink.send(going_away()).await.is_ok() {
                    await_close_reply(&mut stream).await;
                }
                break;
            }
            _ = every.tick() => periodic(&state, &listener),
            got = listener.rx.recv() => match got {
                Ok(msg) if listener.wants(&msg) => vec![msg.json.to_string()],
                Ok(_) => continue,
                // A subscribed listener that cannot keep up loses its selection, not
                // the summaries: it is told, and may subscribe again.
                Err(RecvError::Lagged(skipped)) if listener.is_subscribed() => {
                    listener.select(Default::default());
                    vec![OperatorMsg::Degraded { skipped }.to_json()]
                }
                Err(RecvError::Lagged(skipped)) => vec![OperatorMsg::Lagged { skipped }.to_json()],
                Err(RecvError::Closed) => break,
            },
            frame = stream.next() => match frame {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                // Commands go through REST; the stream takes only `subscribe`.
                Some(Ok(Message::Text(text))) => match operator_subscription::parse(&text) {
                    Ok(sub) => {
                        let (answer, ticker) = subscribe(&mut listener, sub);
                        every = ticker;
                        vec![answer]
                    }
                    Err(e) => vec![refused(&e)],
                },
                Some(Ok(Message::Binary(_))) => vec![refused(&SubscribeError::BadMessage(
                    "binary frames are not messages of this stream; send JSON text".into(),
                ))],
                Some(Ok(_)) => continue,
            },
        };
        for msg in out {
            if sink.send(Message::Text(msg.into())).await.is_err() {
                return;
            }
        }
    }
}

fn refused(e: &SubscribeError) -> String {
    OperatorMsg::Error {
        code: e.code().into(),
        message: e.to_string(),
    }
    .to_json()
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
                    if sink.send(going_away()).await.is_ok() {
                        await_close_reply(&mut stream).await;
                    }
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
