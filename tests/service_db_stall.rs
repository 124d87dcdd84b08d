//! A database stall at a UAV's first connect loses nothing: another connection holds
//! the database's write lock for 6 s (longer than SQLite's busy timeout) while a
//! simulated UAV connects and flies. The session flies at once under its real flight
//! id, and when the lock is released the flight's row and every sample since the
//! connect are written.

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use std::time::Duration;

use cloudpilot::service::ServiceConfig;
use cloudpilot::uav::sim::{SimUavSettings, run_sim_uav};
use service_support::*;
use sqlx::Connection;
use tokio_util::sync::CancellationToken;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_locked_database_at_first_connect_delays_the_flight_log_but_loses_nothing() {
    let s = Server::start(ServiceConfig::default(), feedback_factory()).await;
    s.state
        .register_uav("s", "token-s-0123456789")
        .await
        .unwrap();

    // Another process's transaction holds the write lock.
    let url = format!("sqlite://{}", s.db_path.display());
    let mut other = sqlx::SqliteConnection::connect(&url).await.unwrap();
    sqlx::query("BEGIN EXCLUSIVE")
        .execute(&mut other)
        .await
        .unwrap();
    let locked_at = tokio::time::Instant::now();

    let cancel = CancellationToken::new();
    let sim = tokio::spawn(run_sim_uav(
        SimUavSettings {
            server_url: format!("ws://{}", s.addr),
            uav_id: "s".into(),
            token: "token-s-0123456789".into(),
            initial_state: [0.3, 0.0, 0.0, 0.0],
            ..SimUavSettings::default()
        },
        cancel.clone(),
    ));
    tokio::time::sleep(Duration::from_secs(2)).await;
    // Mid-stall: the session is flying under a real flight id.
    let uav = http(s.addr, "GET", "/api/uavs/s", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(uav["connected"], true, "{uav}");
    let flight_id = uav["flight_id"]
        .as_i64()
        .expect("a flight id during the stall");
    assert!(flight_id > 0, "{uav}");

    tokio::time::sleep_until(locked_at + Duration::from_secs(6)).await;
    sqlx::query("COMMIT").execute(&mut other).await.unwrap();
    other.close().await.unwrap();
    tokio::time::sleep(Duration::from_secs(4)).await;
    cancel.cancel();
    let report = sim.await.unwrap().unwrap();
    // Control went on through the stall: 10 Hz horizons for ~10 s, minus start-up.
    assert!(report.horizons_received > 80, "{report:?}");
    s.state.log().flush().await.unwrap();

    let flights = s.state.store().list_flights().await.unwrap();
    assert_eq!(flights.len(), 1, "{flights:?}");
    assert_eq!(flights[0].id, flight_id);
    let samples = s
        .state
        .store()
        .samples(flight_id, None, None)
        .await
        .unwrap();
    // Telemetry at 20 Hz for ~10 s: the samples of the stall are there, from the start.
    assert!(samples.len() > 150, "{} samples", samples.len());
    assert!(
        samples[0].t_secs < 1.0,
        "first sample at {} s",
        samples[0].t_secs
    );
    let stalled = samples.iter().filter(|x| x.t_secs < 5.0).count();
    assert!(stalled > 70, "{stalled} samples in the first 5 s");
    let metrics = http(s.addr, "GET", "/api/metrics", Some(OPERATOR), None)
        .await
        .json();
    assert_eq!(metrics["log_failed"], 0, "{metrics}");
    assert_eq!(metrics["log_dropped"], 0, "{metrics}");
    // The registry names the flight as the UAV's newest.
    let records = s.state.store().registered_uavs().await.unwrap();
    assert_eq!(records[0].last_flight_id, Some(flight_id));
    s.stop().await;
}
