//! The demo sets its fleet up before any UAV flies: a flying UAV's flight log keeps
//! SQLite's write lock busy, and a fleet registered one UAV at a time behind it timed
//! out (`setting up uav-480: internal error`, a registration waiting over the 5 s busy
//! timeout, at 500 UAVs on the 2-core machine). Every registration is recorded before
//! the first flight starts, every UAV waits hovering at its start point, and every one
//! is given its trajectory once it flies.

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

use std::time::Duration;

use cloudpilot::demo::{Demo, DemoGrid};
use cloudpilot::service::launch::ServerSettings;
use cloudpilot::trajectory::TrajectoryLimits;

const UAVS: usize = 30;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_is_registered_and_assigned_before_any_uav_flies() {
    let dir = tempfile::tempdir().unwrap();
    let settings = ServerSettings {
        trajectory_limits: TrajectoryLimits {
            geofence_half_width_m: DemoGrid::for_fleet(UAVS).geofence_half_width_m(),
            ..TrajectoryLimits::default()
        },
        ..ServerSettings::loopback(dir.path().join("demo.db"), "demo-setup-operator-token")
    };
    let demo = Demo::start(&settings, UAVS).await.unwrap();
    let store = demo.server().state().store().clone();
    let registered = store.registered_uavs().await.unwrap();
    assert_eq!(registered.len(), UAVS);
    for uav in demo.uavs() {
        let record = registered.iter().find(|r| r.id == uav.id).unwrap();
        let start = uav.trajectory.sample(0.0);
        assert!(
            matches!(record.trajectory, Some(cloudpilot::trajectory::Trajectory::Hover { x_m, y_m })
                if x_m == start[0] && y_m == start[1]),
            "{} waits at its start point: {:?}",
            uav.id,
            record.trajectory
        );
    }
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    let flights = loop {
        let flights = store.list_flights().await.unwrap();
        if flights.len() == UAVS {
            break flights;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "{} of {UAVS} UAVs started a flight",
            flights.len()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let last_registered = registered
        .iter()
        .map(|u| u.registered_at_unix_ms)
        .max()
        .unwrap();
    let first_flight = flights.iter().map(|f| f.started_at_unix_ms).min().unwrap();
    assert!(
        last_registered <= first_flight,
        "a UAV was registered {} ms after the first flight started",
        last_registered - first_flight
    );
    // Each waited at its start point; once it flies it is given its trajectory.
    let state = demo.server().state();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let waiting: Vec<&str> = demo
            .uavs()
            .iter()
            .filter(|u| {
                let status = state.uav_status(&u.id).unwrap();
                status.session.trajectory.as_ref() != Some(&u.trajectory)
            })
            .map(|u| u.id.as_str())
            .collect();
        if waiting.is_empty() {
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "not given their trajectories: {waiting:?}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    demo.stop().await.unwrap();
}
