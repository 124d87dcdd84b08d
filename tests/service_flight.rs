//! Flying over real WebSockets: simulated UAVs (UavClient + truth plant + emulated
//! delays) against a real server with real ncs sessions, on 127.0.0.1:0 with a real
//! SQLite file. These tests run in real time (~15 s each).

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use std::sync::Arc;

use cloudpilot::service::ServiceConfig;
use cloudpilot::sim::network::LinkSettings;
use cloudpilot::trajectory::Trajectory;
use cloudpilot::uav::sim::{SimUavSettings, run_sim_uav};
use cloudpilot::viz::{MemoryViz, VizSink};
use service_support::*;
use tokio_util::sync::CancellationToken;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn several_uavs_fly_circles_over_websockets_and_one_reconnects() {
    // Everything the session tasks hand to the visualisation sink (rerun's feed).
    let viz = Arc::new(MemoryViz::new());
    let s = Server::start_with_viz(ServiceConfig::default(), feedback_factory(), viz.clone()).await;
    let cancel = CancellationToken::new();
    let cases = [
        ("near", LinkSettings::constant(0.02), vec![]),
        ("thesis", LinkSettings::thesis(), vec![]),
        ("flaky", LinkSettings::constant(0.05), vec![6.0]),
    ];
    let mut runs = Vec::new();
    for (i, (id, link, disconnects)) in cases.iter().enumerate() {
        let token = format!("token-{id}-0123456789");
        s.state.register_uav(id, &token).await.unwrap();
        let circle = Trajectory::Circle {
            center_x_m: -2.0 + 2.0 * i as f64,
            center_y_m: 0.0,
            radius_m: 0.5,
            period_secs: 10.0,
            phase_rad: 0.0,
        };
        let body = serde_json::to_string(&circle).unwrap();
        let put = http(
            s.addr,
            "PUT",
            &format!("/api/uavs/{id}/trajectory"),
            Some(OPERATOR),
            Some(&body),
        )
        .await;
        assert_eq!(put.status, 204);
        let settings = SimUavSettings {
            server_url: format!("ws://{}", s.addr),
            uav_id: id.to_string(),
            token,
            uplink: link.clone(),
            downlink: link.clone(),
            initial_state: [-2.0 + 2.0 * i as f64 + 0.5, 0.0, 0.0, 0.0],
            seed: 10 + i as u64,
            disconnect_at_secs: disconnects.clone(),
            ..SimUavSettings::default()
        };
        runs.push(tokio::spawn(run_sim_uav(settings, cancel.clone())));
    }
    tokio::time::sleep(std::time::Duration::from_secs(15)).await;
    cancel.cancel();
    let mut reports = Vec::new();
    for r in runs {
        reports.push(r.await.unwrap().unwrap());
    }
    s.state.log().flush().await.unwrap();

    for (report, (id, _, disconnects)) in reports.iter().zip(cases.iter()) {
        assert_eq!(report.connections as usize, 1 + disconnects.len(), "{id}");
        assert!(
            report.horizons_received > 50,
            "{id}: {} horizons",
            report.horizons_received
        );
        // After a reconnect, telemetry still in the emulated downlink from before the
        // drop may reach the new socket ahead of `hello`: refused, harmlessly.
        let benign = report.last_server_error.as_deref()
            == Some("unexpected message: telemetry before hello")
            && !disconnects.is_empty();
        assert!(
            report.last_server_error.is_none() || benign,
            "{id}: {:?}",
            report.last_server_error
        );
    }
    let flights = http(s.addr, "GET", "/api/flights", Some(OPERATOR), None)
        .await
        .json();
    // One flight per UAV: the reconnect resumed its session (and its flight).
    assert_eq!(flights.as_array().unwrap().len(), 3);
    for f in flights.as_array().unwrap() {
        let id = f["id"].as_i64().unwrap();
        let uav = f["uav_id"].as_str().unwrap();
        let samples = http(
            s.addr,
            "GET",
            &format!("/api/flights/{id}/samples"),
            Some(OPERATOR),
            None,
        )
        .await
        .json();
        // Skip the convergence from the start point; a 0.5 m circle at 0.31 m/s.
        let (rmse, n) = rmse_from(&samples, 5.0);
        assert!(n > 50, "{uav}: {n} samples");
        let limit = match uav {
            "thesis" => 0.15,
            _ => 0.08,
        };
        assert!(
            rmse < limit,
            "{uav}: tracking RMSE {rmse:.3} m over {n} samples"
        );
        let status = http(
            s.addr,
            "GET",
            &format!("/api/uavs/{uav}"),
            Some(OPERATOR),
            None,
        )
        .await
        .json();
        let tau_d = status["session"]["tau_d_secs"].as_f64().unwrap();
        // τd is the mean of the last 64 measured delays, each offset by the clock-sync
        // error. With random delays each way the sync error is not zero (the
        // asymmetry of the chosen exchanges; the core's tests bound it by ~15 ms under
        // N(0.5, 0.1)), so the thesis link's tolerance is 4 standard errors of the
        // window mean plus 30 ms of sync error; the constant links keep 50 ms.
        let (want, tolerance) = match uav {
            "near" => (0.02, 0.05),
            "thesis" => (0.5, 4.0 * 0.1 / 64f64.sqrt() + 0.03),
            _ => (0.05, 0.05),
        };
        assert!(
            (tau_d - want).abs() < tolerance,
            "{uav}: τd {tau_d} vs {want} ± {tolerance}"
        );
    }
    // The visualisation feed: every UAV's assigned path, and a frame per logged
    // sample with the newest predicted horizon.
    let paths = viz.paths();
    let frames = viz.frames();
    for (i, (id, _, _)) in cases.iter().enumerate() {
        let path: Vec<_> = paths.iter().filter(|p| p.uav_id == *id).collect();
        assert_eq!(path.len(), 1, "{id}: one assigned path");
        let cx = -2.0 + 2.0 * i as f64;
        assert!(
            path[0]
                .points
                .iter()
                .all(|q| ((q[0] - cx).hypot(q[1]) - 0.5).abs() < 1e-9),
            "{id}: the path is the assigned circle"
        );
        let mine: Vec<_> = frames.iter().filter(|f| f.uav_id == *id).collect();
        // ~15 s of 20 Hz telemetry; on the N(0.5, 0.1) link about half arrives behind
        // a newer one and is not logged (the session keeps the newest state).
        let least = if *id == "thesis" { 100 } else { 200 };
        assert!(mine.len() > least, "{id}: {} frames", mine.len());
        // H = 20 predicted positions (the default SessionSettings horizon).
        let with_horizon = mine.iter().filter(|f| f.horizon_xy.len() == 20).count();
        assert!(
            with_horizon as f64 > 0.9 * mine.len() as f64,
            "{id}: {with_horizon} of {} frames carry the 20-point horizon (first: {:?})",
            mine.len(),
            mine.iter().map(|f| f.horizon_xy.len()).max()
        );
        for f in &mine {
            let e = (f.position_xy[0] - f.desired_xy[0]).hypot(f.position_xy[1] - f.desired_xy[1]);
            assert!((f.tracking_error_m - e).abs() < 1e-12);
        }
    }
    assert_eq!(viz.dropped_messages(), 0);
    s.stop().await;
}
