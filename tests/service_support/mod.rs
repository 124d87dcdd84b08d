//! Shared fixtures for the service integration tests: a real server on
//! 127.0.0.1:0 with a real SQLite file, a minimal HTTP/1.1 client and WebSocket
//! helpers (tokio-tungstenite), the MPC session factory, and [`stub`], a stand-in
//! session for tests of the plumbing.
#![allow(dead_code, clippy::unwrap_used)] // test fixtures: a failed setup should panic

pub mod stub;

use std::net::SocketAddr;
use std::sync::Arc;

use cloudpilot::service::{self, AppState, ServiceConfig, SessionFactory};
use cloudpilot::store::{LogWriter, Store, WriterSettings};
use futures_util::{SinkExt, StreamExt};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::task::JoinHandle;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};
use tokio_util::sync::CancellationToken;

pub const OPERATOR: &str = "operator-secret";

pub struct Server {
    pub addr: SocketAddr,
    pub state: AppState,
    pub shutdown: CancellationToken,
    pub handle: JoinHandle<std::io::Result<()>>,
    pub db_path: std::path::PathBuf,
    pub dir: tempfile::TempDir,
}

impl Server {
    pub async fn start(config: ServiceConfig, factory: Arc<dyn SessionFactory>) -> Server {
        Self::start_with_viz(config, factory, Arc::new(cloudpilot::viz::NoViz)).await
    }

    pub async fn start_with_viz(
        config: ServiceConfig,
        factory: Arc<dyn SessionFactory>,
        viz: Arc<dyn cloudpilot::viz::VizSink>,
    ) -> Server {
        let dir = tempfile::tempdir().unwrap();
        let db_path = dir.path().join("flights.db");
        Self::start_on(dir, db_path, config, factory, viz).await
    }

    /// A server on an existing (or new) database file, with the UAV registry it holds
    /// restored, as a restarted server would.
    pub async fn start_on(
        dir: tempfile::TempDir,
        db_path: std::path::PathBuf,
        config: ServiceConfig,
        factory: Arc<dyn SessionFactory>,
        viz: Arc<dyn cloudpilot::viz::VizSink>,
    ) -> Server {
        Self::start_custom(
            dir,
            db_path,
            config,
            factory,
            viz,
            WriterSettings::default(),
        )
        .await
    }

    /// Like [`Server::start_on`], with the log writer's settings.
    pub async fn start_custom(
        dir: tempfile::TempDir,
        db_path: std::path::PathBuf,
        config: ServiceConfig,
        factory: Arc<dyn SessionFactory>,
        viz: Arc<dyn cloudpilot::viz::VizSink>,
        writer: WriterSettings,
    ) -> Server {
        let store = Store::open(&db_path).await.unwrap();
        let (log, _writer) = LogWriter::spawn(store.clone(), writer);
        let state = AppState::with_viz(config, store, log, OPERATOR, factory, viz);
        state.restore_registry().await.unwrap();
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let shutdown = CancellationToken::new();
        let handle = tokio::spawn(service::serve(listener, state.clone(), shutdown.clone()));
        Server {
            addr,
            state,
            shutdown,
            handle,
            db_path,
            dir,
        }
    }

    pub async fn stop(self) -> (Store, tempfile::TempDir, std::path::PathBuf) {
        self.shutdown.cancel();
        self.handle.await.unwrap().unwrap();
        (self.state.store().clone(), self.dir, self.db_path)
    }

    pub fn ws_url(&self, path: &str) -> String {
        format!("ws://{}{}", self.addr, path)
    }
}

/// An HTTP answer.
#[derive(Debug)]
pub struct Answer {
    pub status: u16,
    pub headers: String,
    pub body: String,
}

impl Answer {
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.body))
    }
}

/// One HTTP/1.1 request (`Connection: close`), read to the end.
pub async fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<&str>,
) -> Answer {
    let mut stream = TcpStream::connect(addr).await.unwrap();
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n");
    if let Some(t) = token {
        req.push_str(&format!("Authorization: Bearer {t}\r\n"));
    }
    if let Some(b) = body {
        req.push_str(&format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            b.len()
        ));
    }
    req.push_str("\r\n");
    if let Some(b) = body {
        req.push_str(b);
    }
    stream.write_all(req.as_bytes()).await.unwrap();
    let mut raw = Vec::new();
    stream.read_to_end(&mut raw).await.unwrap();
    let text = String::from_utf8(raw).unwrap();
    let (head, rest) = text.split_once("\r\n\r\n").unwrap();
    let status: u16 = head.split(' ').nth(1).unwrap().parse().unwrap();
    let body = if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        dechunk(rest)
    } else {
        rest.to_owned()
    };
    Answer {
        status,
        headers: head.to_owned(),
        body,
    }
}

fn dechunk(mut s: &str) -> String {
    let mut out = String::new();
    while let Some((size, rest)) = s.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap();
        if n == 0 {
            break;
        }
        out.push_str(&rest[..n]);
        s = &rest[n + 2..];
    }
    out
}

pub type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

/// Opens a WebSocket with `Authorization: Bearer <token>`; `Err(status)` if the
/// server refused the upgrade.
pub async fn ws_connect(url: &str, token: Option<&str>) -> Result<Ws, u16> {
    let mut req = url.into_client_request().unwrap();
    if let Some(t) = token {
        req.headers_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
    }
    match tokio_tungstenite::connect_async(req).await {
        Ok((ws, _)) => Ok(ws),
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => Err(resp.status().as_u16()),
        Err(e) => panic!("websocket connect failed: {e}"),
    }
}

pub async fn send_text(ws: &mut Ws, text: &str) {
    ws.send(Message::Text(text.into())).await.unwrap();
}

/// The next text frame as JSON (panics after 10 s so a broken test fails instead
/// of hanging; this is a liveness guard, not a timing assertion).
pub async fn next_json(ws: &mut Ws) -> serde_json::Value {
    loop {
        let msg = tokio::time::timeout(std::time::Duration::from_secs(10), ws.next())
            .await
            .expect("no message within 10 s")
            .expect("stream ended")
            .expect("websocket error");
        match msg {
            Message::Text(t) => return serde_json::from_str(t.as_str()).unwrap(),
            Message::Close(c) => panic!("closed: {c:?}"),
            _ => continue,
        }
    }
}

/// The next message whose `type` is `ty`, skipping others.
pub async fn next_of_type(ws: &mut Ws, ty: &str) -> serde_json::Value {
    loop {
        let v = next_json(ws).await;
        if v["type"] == ty {
            return v;
        }
    }
}

/// A factory of real sessions with a cheap feedback planner instead of the MPC (the
/// core's session, clock sync and compensation as in service), hovering at the origin
/// until told otherwise.
pub fn feedback_factory() -> Arc<cloudpilot::service::ncs_session::NcsFactory> {
    use cloudpilot::model::Dynamics;
    use cloudpilot::model::nominal::{NominalModel, NominalParams};
    let nominal = NominalParams::default();
    let model: Arc<dyn Dynamics> = Arc::new(NominalModel::new(nominal, 0.1).unwrap());
    Arc::new(cloudpilot::service::ncs_session::NcsFactory {
        settings: cloudpilot::ncs::session::SessionSettings::default(),
        nominal,
        model,
        planner: Arc::new(|| Box::new(cloudpilot::ncs::planner::FeedbackPlanner::default())),
        initial_trajectory: cloudpilot::trajectory::Trajectory::Hover { x_m: 0.0, y_m: 0.0 },
        learning: None,
    })
}

/// A factory of real sessions: the thesis's MPC on the nominal model, hovering at the
/// origin until told otherwise, with `learning` (or none).
pub fn mpc_factory(
    learning: Option<cloudpilot::service::learning::LearningConfig>,
) -> Arc<cloudpilot::service::ncs_session::NcsFactory> {
    Arc::new(cloudpilot::service::ncs_session::NcsFactory::mpc(None, learning).unwrap())
}

/// XY RMSE of stored positions (`GET /api/flights/{id}/samples` JSON) against the
/// stored desired positions over `from_secs ≤ t`, and how many samples that is (an
/// independent check of the server's own RMSE).
pub fn rmse_from(samples: &serde_json::Value, from_secs: f64) -> (f64, usize) {
    let rows: Vec<_> = samples
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["t_secs"].as_f64().unwrap() >= from_secs)
        .collect();
    let sum: f64 = rows
        .iter()
        .map(|s| {
            let ex = s["x"].as_f64().unwrap() - s["desired_x"].as_f64().unwrap();
            let ey = s["y"].as_f64().unwrap() - s["desired_y"].as_f64().unwrap();
            ex * ex + ey * ey
        })
        .sum();
    ((sum / rows.len() as f64).sqrt(), rows.len())
}

/// Wall-clock now, Unix ms (to compare with the flight log's start and end times).
pub fn unix_ms_now() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis() as i64
}
