//! A swarm of simulated UAVs (`cloudpilot swarm`): the load generator the service
//! benchmark runs as a separate process, so the server's own CPU is measured apart
//! from the load's.
//!
//! The fleet is cut into shards ([`crate::uav::sim::run_shard`]): each shard is one
//! task stepping its UAVs' plants and clients on one 100 Hz timer, so the cost of the
//! load is the simulation itself, not a task wake-up per UAV per inner-loop tick.
//! UAV `n` of a swarm starts on the circle [`fleet_circle`] gives it, the trajectory
//! the benchmark assigns it.

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_util::sync::CancellationToken;

use crate::demo::DemoGrid;
use crate::sim::network::LinkSettings;
use crate::trajectory::Trajectory;
use crate::uav::sim::{SimUavSettings, run_shard};

/// A UAV of the swarm: its id and token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SwarmUav {
    /// The UAV id.
    pub id: String,
    /// Its token.
    pub token: String,
}

/// Settings of a swarm.
#[derive(Debug, Clone, PartialEq)]
pub struct SwarmSettings {
    /// Server base URL, `ws://host:port`.
    pub server_url: String,
    /// The UAVs; UAV `n` starts where [`fleet_circle`]`(n, uavs.len())` starts.
    pub uavs: Vec<SwarmUav>,
    /// Emulated one-way delay of each link, s. Default 0.01.
    pub link_delay_secs: f64,
    /// UAVs per shard (one task each). Default 250.
    pub uavs_per_shard: usize,
}

impl Default for SwarmSettings {
    fn default() -> Self {
        Self {
            server_url: "ws://127.0.0.1:8080".into(),
            uavs: Vec::new(),
            link_delay_secs: 0.01,
            uavs_per_shard: 250,
        }
    }
}

/// Why a swarm could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum SwarmError {
    /// A line of the token file is not `ID TOKEN`.
    #[error("token file line {line}: expected `ID TOKEN`")]
    TokenLine {
        /// 1-based line number.
        line: usize,
    },
    /// The server URL is not `ws://host:port`.
    #[error("bad server URL `{0}`: expected ws://host:port")]
    Url(String),
    /// Registering a UAV through the REST API failed.
    #[error("registering {uav}: {reason}")]
    Register {
        /// The UAV id.
        uav: String,
        /// What went wrong.
        reason: String,
    },
    /// A setting is out of range.
    #[error("{0}")]
    Settings(&'static str),
}

/// What a swarm did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SwarmReport {
    /// UAVs flown.
    pub uavs: usize,
    /// Shards (tasks) they were flown on.
    pub shards: usize,
    /// Connections opened, over all UAVs.
    pub connections: u64,
    /// Inner-loop steps, over all UAVs.
    pub inner_steps: u64,
    /// Horizons received, over all UAVs.
    pub horizons_received: u64,
    /// UAVs that could not fly on, with why.
    pub failed: Vec<String>,
}

/// The circle UAV `n` of a swarm of `fleet` flies (radius 0.5 m, period 10 s, phase
/// `0.37 n`), centred on its own cell of the demo's grid so that no two UAVs of the
/// swarm come within the separation minimum, and the state it starts in (at rest on
/// it). The grid's geofence ([`DemoGrid::geofence_half_width_m`]) holds every circle.
pub fn fleet_circle(n: usize, fleet: usize) -> (Trajectory, [f64; 4]) {
    let [cx, cy] = DemoGrid::for_fleet(fleet).center_m(n);
    let phase = n as f64 * 0.37;
    let circle = Trajectory::Circle {
        center_x_m: cx,
        center_y_m: cy,
        radius_m: 0.5,
        period_secs: 10.0,
        phase_rad: phase,
    };
    (
        circle,
        [cx + 0.5 * phase.cos(), cy + 0.5 * phase.sin(), 0.0, 0.0],
    )
}

/// Reads a token file: one `ID TOKEN` per line (blank lines and `#` comments skipped).
pub fn parse_token_file(text: &str) -> Result<Vec<SwarmUav>, SwarmError> {
    let mut uavs = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut words = line.split_whitespace();
        match (words.next(), words.next(), words.next()) {
            (Some(id), Some(token), None) => uavs.push(SwarmUav {
                id: id.to_owned(),
                token: token.to_owned(),
            }),
            _ => return Err(SwarmError::TokenLine { line: i + 1 }),
        }
    }
    Ok(uavs)
}

/// The token file of `uavs`, as [`parse_token_file`] reads it.
pub fn token_file(uavs: &[SwarmUav]) -> String {
    uavs.iter()
        .map(|u| format!("{} {}\n", u.id, u.token))
        .collect()
}

/// `host:port` of a `ws://host:port` URL.
fn http_authority(server_url: &str) -> Result<String, SwarmError> {
    let rest = server_url
        .strip_prefix("ws://")
        .ok_or_else(|| SwarmError::Url(server_url.to_owned()))?;
    let authority = rest.trim_end_matches('/');
    if authority.is_empty() || authority.contains('/') {
        return Err(SwarmError::Url(server_url.to_owned()));
    }
    Ok(authority.to_owned())
}

/// One HTTP/1.1 request (`Connection: close`) with a JSON body; the status and body.
async fn http_json(
    authority: &str,
    method: &str,
    path: &str,
    operator_token: &str,
    body: &str,
) -> std::io::Result<(u16, String)> {
    let mut stream = tokio::net::TcpStream::connect(authority).await?;
    let request = format!(
        "{method} {path} HTTP/1.1\r\nHost: {authority}\r\nAuthorization: Bearer {operator_token}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(request.as_bytes()).await?;
    let mut answer = Vec::new();
    stream.read_to_end(&mut answer).await?;
    let answer = String::from_utf8_lossy(&answer);
    let status = answer
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let body = answer
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_owned())
        .unwrap_or_default();
    Ok((status, body))
}

/// Registers `count` UAVs `{prefix}-{n}` through the REST API with the operator's
/// token and assigns each its [`fleet_circle`]; returns their ids and tokens.
pub async fn register_fleet(
    server_url: &str,
    operator_token: &str,
    prefix: &str,
    count: usize,
) -> Result<Vec<SwarmUav>, SwarmError> {
    let authority = http_authority(server_url)?;
    let mut uavs = Vec::with_capacity(count);
    for n in 0..count {
        let id = format!("{prefix}-{n}");
        let failed = |reason: String| SwarmError::Register {
            uav: id.clone(),
            reason,
        };
        let body = serde_json::json!({ "id": id }).to_string();
        let (status, answer) = http_json(&authority, "POST", "/api/uavs", operator_token, &body)
            .await
            .map_err(|e| failed(e.to_string()))?;
        if status != 201 {
            return Err(failed(format!("HTTP {status}: {answer}")));
        }
        let token = serde_json::from_str::<serde_json::Value>(&answer)
            .ok()
            .and_then(|v| v.get("token").and_then(|t| t.as_str()).map(str::to_owned))
            .ok_or_else(|| failed(format!("no token in the answer: {answer}")))?;
        let (circle, _) = fleet_circle(n, count);
        let body = serde_json::to_string(&circle).map_err(|e| failed(e.to_string()))?;
        let path = format!("/api/uavs/{id}/trajectory");
        let (status, answer) = http_json(&authority, "PUT", &path, operator_token, &body)
            .await
            .map_err(|e| failed(e.to_string()))?;
        if status != 204 {
            return Err(failed(format!(
                "assigning its circle: HTTP {status}: {answer}"
            )));
        }
        uavs.push(SwarmUav { id, token });
    }
    Ok(uavs)
}

/// Flies the swarm until `cancel` fires: one task per shard.
pub async fn run_swarm(
    settings: &SwarmSettings,
    cancel: CancellationToken,
) -> Result<SwarmReport, SwarmError> {
    if settings.uavs_per_shard == 0 {
        return Err(SwarmError::Settings("a shard must hold at least one UAV"));
    }
    if !(settings.link_delay_secs.is_finite() && settings.link_delay_secs >= 0.0) {
        return Err(SwarmError::Settings(
            "the link delay must be a number of seconds, not negative",
        ));
    }
    let link = LinkSettings::constant(settings.link_delay_secs);
    let fleet: Vec<SimUavSettings> = settings
        .uavs
        .iter()
        .enumerate()
        .map(|(n, uav)| SimUavSettings {
            server_url: settings.server_url.clone(),
            uav_id: uav.id.clone(),
            token: uav.token.clone(),
            uplink: link.clone(),
            downlink: link.clone(),
            initial_state: fleet_circle(n, settings.uavs.len()).1,
            seed: n as u64 + 1,
            ..SimUavSettings::default()
        })
        .collect();
    let mut shards = Vec::new();
    for chunk in fleet.chunks(settings.uavs_per_shard) {
        shards.push(tokio::spawn(run_shard(chunk.to_vec(), cancel.clone())));
    }
    let mut report = SwarmReport {
        uavs: fleet.len(),
        shards: shards.len(),
        ..SwarmReport::default()
    };
    let mut ids = fleet.iter().map(|s| s.uav_id.as_str());
    for shard in shards {
        match shard.await {
            Ok(results) => {
                for result in results {
                    let id = ids.next().unwrap_or("?");
                    match result {
                        Ok(r) => {
                            report.connections += u64::from(r.connections);
                            report.inner_steps += r.inner_steps;
                            report.horizons_received += r.horizons_received;
                        }
                        Err(e) => report.failed.push(format!("{id}: {e}")),
                    }
                }
            }
            Err(e) => report.failed.push(format!("a shard panicked: {e}")),
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_files_round_trip_and_bad_lines_are_named() {
        let uavs = vec![
            SwarmUav {
                id: "a-1".into(),
                token: "tok-aaaaaaaaaaaaaaaa".into(),
            },
            SwarmUav {
                id: "b-2".into(),
                token: "tok-bbbbbbbbbbbbbbbb".into(),
            },
        ];
        let text = format!("# fleet\n\n{}", token_file(&uavs));
        assert_eq!(parse_token_file(&text).unwrap(), uavs);
        let err = parse_token_file("a-1 tok\nb-2\n").unwrap_err();
        assert!(matches!(err, SwarmError::TokenLine { line: 2 }), "{err}");
        let err = parse_token_file("a-1 tok extra\n").unwrap_err();
        assert!(matches!(err, SwarmError::TokenLine { line: 1 }), "{err}");
    }

    #[test]
    fn the_http_authority_is_read_from_a_ws_url_only() {
        assert_eq!(
            http_authority("ws://127.0.0.1:80/").unwrap(),
            "127.0.0.1:80"
        );
        assert!(http_authority("http://127.0.0.1:80").is_err());
        assert!(http_authority("ws://h:1/path").is_err());
    }

    #[test]
    fn each_uav_starts_on_its_circle_in_its_own_cell() {
        for (n, fleet) in [(0, 1), (1, 2), (7, 10), (1999, 2000)] {
            let (circle, s0) = fleet_circle(n, fleet);
            let start = circle.sample(0.0);
            assert!((start[0] - s0[0]).abs() < 1e-9 && (start[1] - s0[1]).abs() < 1e-9);
            let limits = crate::trajectory::TrajectoryLimits {
                geofence_half_width_m: DemoGrid::for_fleet(fleet).geofence_half_width_m(),
                ..crate::trajectory::TrajectoryLimits::default()
            };
            assert_eq!(circle.validate(&limits), Ok(()), "{n} of {fleet}");
        }
        // Neighbours are a cell apart: their 0.5 m circles are 1.5 m apart at least.
        let centre = |n| match fleet_circle(n, 9).0 {
            Trajectory::Circle {
                center_x_m,
                center_y_m,
                ..
            } => [center_x_m, center_y_m],
            _ => unreachable!(),
        };
        let (a, b) = (centre(0), centre(1));
        assert!((a[0] - b[0]).hypot(a[1] - b[1]) >= crate::demo::CELL_PITCH_M - 1e-9);
    }
}
