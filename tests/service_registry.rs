//! The UAV registry survives a restart: a server started on the database of a stopped
//! one lists the same UAVs, accepts their old tokens and flies each UAV the trajectory
//! and compensation mode it was given before the restart (in a new flight).

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use std::sync::Arc;

use cloudpilot::service::ServiceConfig;
use cloudpilot::trajectory::Trajectory;
use cloudpilot::uav::sim::{SimUavReport, SimUavSettings, run_sim_uav};
use service_support::*;
use tokio_util::sync::CancellationToken;

fn config() -> ServiceConfig {
    ServiceConfig::default()
}

const CIRCLE: Trajectory = Trajectory::Circle {
    center_x_m: 1.0,
    center_y_m: -0.5,
    radius_m: 0.5,
    period_secs: 10.0,
    phase_rad: 0.0,
};

async fn fly(s: &Server, token: &str, secs: f64) -> SimUavReport {
    let cancel = CancellationToken::new();
    let run = tokio::spawn(run_sim_uav(
        SimUavSettings {
            server_url: format!("ws://{}", s.addr),
            uav_id: "r1".into(),
            token: token.into(),
            initial_state: [1.5, -0.5, 0.0, 0.0],
            ..SimUavSettings::default()
        },
        cancel.clone(),
    ));
    tokio::time::sleep(std::time::Duration::from_secs_f64(secs)).await;
    cancel.cancel();
    run.await.unwrap().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn registrations_assignments_and_tokens_survive_a_restart() {
    let s = Server::start(config(), feedback_factory()).await;
    let reg = http(
        s.addr,
        "POST",
        "/api/uavs",
        Some(OPERATOR),
        Some(r#"{"id":"r1"}"#),
    )
    .await;
    assert_eq!(reg.status, 201);
    let token = reg.json()["token"].as_str().unwrap().to_owned();
    let reg2 = http(
        s.addr,
        "POST",
        "/api/uavs",
        Some(OPERATOR),
        Some(r#"{"id":"r2","token":"token-r2-0123456789","priority":3}"#),
    )
    .await;
    assert_eq!(reg2.status, 201);
    // Priorities: set at registration (r2) or later (r1); re-registering without one
    // keeps it; a bad body is a 422 and an unknown UAV a 404, changing nothing.
    let prio = |id: &str, body: &'static str| {
        let path = format!("/api/uavs/{id}/priority");
        let addr = s.addr;
        async move { http(addr, "PUT", &path, Some(OPERATOR), Some(body)).await }
    };
    assert_eq!(prio("r1", r#"{"priority":-2}"#).await.status, 204);
    assert_eq!(prio("r1", r#"{"priority":"high"}"#).await.status, 422);
    assert_eq!(prio("r1", r#"{"priority":1,"x":0}"#).await.status, 422);
    assert_eq!(prio("nobody", r#"{"priority":1}"#).await.status, 404);
    let again = http(
        s.addr,
        "POST",
        "/api/uavs",
        Some(OPERATOR),
        Some(r#"{"id":"r2","token":"token-r2-0123456789"}"#),
    )
    .await;
    assert_eq!(again.status, 201);
    let put = http(
        s.addr,
        "PUT",
        "/api/uavs/r1/trajectory",
        Some(OPERATOR),
        Some(&serde_json::to_string(&CIRCLE).unwrap()),
    )
    .await;
    assert_eq!(put.status, 204);
    let cmd = http(
        s.addr,
        "POST",
        "/api/uavs/r1/command",
        Some(OPERATOR),
        Some(r#"{"command":"compensation","mode":"none"}"#),
    )
    .await;
    assert_eq!(cmd.status, 204);
    let before = fly(&s, &token, 2.0).await;
    assert!(before.horizons_received > 5, "{before:?}");
    let (store, dir, db_path) = s.stop().await;
    store.close().await;

    let s = Server::start_on(
        dir,
        db_path,
        config(),
        feedback_factory(),
        Arc::new(cloudpilot::viz::NoViz),
    )
    .await;
    let uavs = http(s.addr, "GET", "/api/uavs", Some(OPERATOR), None)
        .await
        .json();
    let ids: Vec<&str> = uavs
        .as_array()
        .unwrap()
        .iter()
        .map(|u| u["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["r1", "r2"]);
    assert_eq!(
        (uavs[0]["priority"].clone(), uavs[1]["priority"].clone()),
        (serde_json::json!(-2), serde_json::json!(3))
    );
    let r1 = &uavs[0];
    assert_eq!(r1["session"]["compensation"], "none");
    assert_eq!(
        r1["session"]["trajectory"],
        serde_json::to_value(&CIRCLE).unwrap()
    );
    assert_eq!(r1["connected"], false);
    assert!(r1["flight_id"].is_null(), "{r1}");

    // The old tokens still open the UAVs' sockets, and only their own.
    let url = s.ws_url("/ws/uav/r2");
    assert_eq!(ws_connect(&url, Some(&token)).await.err(), Some(403));
    assert!(ws_connect(&url, Some("token-r2-0123456789")).await.is_ok());

    let after = fly(&s, &token, 3.0).await;
    assert!(after.horizons_received > 10, "{after:?}");
    s.state.log().flush().await.unwrap();
    let flights = http(s.addr, "GET", "/api/flights", Some(OPERATOR), None)
        .await
        .json();
    let r1_flights: Vec<i64> = flights
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["uav_id"] == "r1")
        .map(|f| f["id"].as_i64().unwrap())
        .collect();
    // A new flight after the restart; the registry names it as the newest.
    assert_eq!(r1_flights.len(), 2, "{flights}");
    let newest = *r1_flights.iter().max().unwrap();
    let records = s.state.store().registered_uavs().await.unwrap();
    assert_eq!(records[0].last_flight_id, Some(newest));
    let samples = http(
        s.addr,
        "GET",
        &format!("/api/flights/{newest}/samples"),
        Some(OPERATOR),
        None,
    )
    .await
    .json();
    let rows = samples.as_array().unwrap();
    assert!(rows.len() > 10, "{} samples", rows.len());
    // Every desired position of the new flight lies on the circle assigned before
    // the restart (the session did not fall back to the factory's hover).
    for row in rows {
        let dx = row["desired_x"].as_f64().unwrap() - 1.0;
        let dy = row["desired_y"].as_f64().unwrap() + 0.5;
        let r = (dx * dx + dy * dy).sqrt();
        assert!(
            (r - 0.5).abs() < 1e-9,
            "desired point off the circle: {row}"
        );
    }
    s.stop().await;
}

/// A fleet registered in one batch: every UAV is in the database and its token opens
/// its socket; a batch with one bad entry (another UAV's token) registers none of it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_batch_registers_every_uav_or_none() {
    let s = Server::start(config(), feedback_factory()).await;
    let tokens: Vec<(String, String)> = (0..40)
        .map(|n| (format!("f{n}"), format!("token-f{n}-0123456789")))
        .collect();
    let batch: Vec<(&str, &str)> = tokens
        .iter()
        .map(|(id, t)| (id.as_str(), t.as_str()))
        .collect();
    s.state.register_uavs(&batch).await.unwrap();
    let stored = s.state.store().registered_uavs().await.unwrap();
    assert_eq!(stored.len(), 40);
    assert!(
        ws_connect(&s.ws_url("/ws/uav/f17"), Some("token-f17-0123456789"))
            .await
            .is_ok()
    );
    assert_eq!(
        ws_connect(&s.ws_url("/ws/uav/f17"), Some("token-f18-0123456789"))
            .await
            .err(),
        Some(403)
    );

    // g1 would take f3's token (and g2 g1's, within the batch): refused, nothing kept.
    for bad in [
        vec![("g0", "token-g0-0123456789"), ("g1", "token-f3-0123456789")],
        vec![("g1", "token-g1-0123456789"), ("g2", "token-g1-0123456789")],
        vec![
            ("g3", "token-g3-0123456789"),
            ("../g4", "token-g4-0123456789"),
        ],
    ] {
        let refused = s.state.register_uavs(&bad).await.unwrap_err();
        assert!(
            matches!(
                refused,
                cloudpilot::service::ApiError::Conflict(_)
                    | cloudpilot::service::ApiError::BadRequest(_)
            ),
            "{refused:?}"
        );
    }
    let stored = s.state.store().registered_uavs().await.unwrap();
    assert_eq!(
        stored.len(),
        40,
        "a refused batch registered some of its UAVs"
    );
    let listed = http(s.addr, "GET", "/api/uavs", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(listed.as_array().unwrap().len(), 40, "{listed}");
    s.stop().await;
}
