//! Live GP learning over real WebSockets: the thesis's UAV (N(0.5, 0.1) s delays each
//! way, Experiment 1's hidden effects) flown by the real MPC against a real server, once
//! with live GP learning switched on by the operator and once without, side by side.
//! The learning session refits in the background and swaps the model in; it must
//! track the way Experiment 1's case (c) does, clearly better than case (b).
//! Runs in real time (~50 s).

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use cloudpilot::ncs::learning::OnlineSettings;
use cloudpilot::service::ServiceConfig;
use cloudpilot::service::learning::{LearningConfig, RefitPool};
use cloudpilot::sim::experiment::thesis::thesis_effects;
use cloudpilot::sim::network::LinkSettings;
use cloudpilot::sim::plant::PlantSettings;
use cloudpilot::trajectory::Trajectory;
use cloudpilot::uav::sim::{SimUavSettings, run_sim_uav};
use service_support::*;
use tokio_util::sync::CancellationToken;

async fn command(s: &Server, uav: &str, body: &str) -> u16 {
    http(
        s.addr,
        "POST",
        &format!("/api/uavs/{uav}/command"),
        Some(OPERATOR),
        Some(body),
    )
    .await
    .status
}

async fn status(s: &Server, uav: &str) -> serde_json::Value {
    http(
        s.addr,
        "GET",
        &format!("/api/uavs/{uav}"),
        Some(OPERATOR),
        None,
    )
    .await
    .json()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_gp_learning_tracks_like_experiment_1_case_c() {
    let s = Server::start(
        ServiceConfig::default(),
        mpc_factory(Some(LearningConfig {
            settings: OnlineSettings::default(),
            pool: RefitPool::new(1, 8).unwrap(),
            start_enabled: false,
        })),
    )
    .await;
    let cancel = CancellationToken::new();
    let uavs = ["learning", "nominal"];
    let mut runs = Vec::new();
    for (i, id) in uavs.iter().enumerate() {
        let token = format!("token-{id}-0123456789");
        s.state.register_uav(id, &token).await.unwrap();
        let cx = -1.0 + 2.0 * i as f64;
        let circle = Trajectory::Circle {
            center_x_m: cx,
            center_y_m: 0.0,
            radius_m: 0.5,
            period_secs: 10.0,
            phase_rad: 0.0,
        };
        s.state.assign_trajectory(id, circle).await.unwrap();
        let settings = SimUavSettings {
            server_url: format!("ws://{}", s.addr),
            uav_id: id.to_string(),
            token,
            uplink: LinkSettings::thesis(),
            downlink: LinkSettings::thesis(),
            plant: PlantSettings::with_effects(thesis_effects()),
            initial_state: [cx + 0.5, 0.0, 0.0, 0.0],
            seed: 40 + i as u64,
            ..SimUavSettings::default()
        };
        runs.push(tokio::spawn(run_sim_uav(settings, cancel.clone())));
    }
    // Without a learner configured for it the command would be refused; here it is on.
    assert_eq!(
        command(
            &s,
            "learning",
            r#"{"command":"gp_learning","enabled":true}"#
        )
        .await,
        204
    );
    assert_eq!(status(&s, "learning").await["session"]["gp_learning"], true);
    assert_eq!(status(&s, "nominal").await["session"]["gp_learning"], false);

    tokio::time::sleep(std::time::Duration::from_secs(48)).await;

    let learning = status(&s, "learning").await;
    assert_eq!(learning["session"]["model"], "nominal+gp", "{learning}");
    assert_eq!(status(&s, "nominal").await["session"]["model"], "nominal");

    // Turning learning off flies the base model again, at once.
    assert_eq!(
        command(
            &s,
            "learning",
            r#"{"command":"gp_learning","enabled":false}"#
        )
        .await,
        204
    );
    let off = status(&s, "learning").await;
    assert_eq!(off["session"]["model"], "nominal", "{off}");
    assert_eq!(off["session"]["gp_learning"], false);

    cancel.cancel();
    for r in runs {
        r.await.unwrap().unwrap();
    }
    s.state.log().flush().await.unwrap();

    // The service's metrics saw both sessions' ticks and the log's rows.
    let metrics = http(s.addr, "GET", "/api/metrics", Some(OPERATOR), None).await;
    assert_eq!(metrics.status, 200);
    let m = metrics.json();
    assert_eq!(m["sessions"], 2);
    // ~48 s at 10 Hz for two sessions, all but the first few ticks with a horizon.
    assert!(m["horizons"].as_u64().unwrap() > 800, "{m}");
    assert!(m["ticks"].as_u64().unwrap() >= m["horizons"].as_u64().unwrap());
    let lat = &m["tick_to_horizon"];
    let (p50, p99, max) = (
        lat["p50_us"].as_f64().unwrap(),
        lat["p99_us"].as_f64().unwrap(),
        lat["max_us"].as_f64().unwrap(),
    );
    assert!(0.0 < p50 && p50 <= p99 && p99 <= max, "{m}");
    assert!(m["log_written"].as_u64().unwrap() > 1000, "{m}");
    assert_eq!(
        http(s.addr, "GET", "/api/metrics", None, None).await.status,
        401
    );

    let mut rmse = std::collections::BTreeMap::new();
    for id in uavs {
        let flight_id = status(&s, id).await["flight_id"].as_i64().unwrap();
        let samples = http(
            s.addr,
            "GET",
            &format!("/api/flights/{flight_id}/samples?from=25&to=46"),
            Some(OPERATOR),
            None,
        )
        .await
        .json();
        let (r, n) = rmse_from(&samples, 25.0);
        assert!(n > 120, "{id}: {n} samples");
        rmse.insert(id, r);
        let events = s.state.store().events(flight_id).await.unwrap();
        let refits: Vec<_> = events.iter().filter(|e| e.kind == "gp_refit").collect();
        if id == "learning" {
            // First refit after 15 s of data, then every 10 s: 15, 25, 35, 45.
            assert!(refits.len() >= 2, "{id}: {} refits", refits.len());
            let pairs = refits[0].detail["report"]["pairs"].as_u64().unwrap();
            // 15 s at the 0.1 s model step is 150 pairs; telemetry overtaken on the
            // N(0.5, 0.1) link is not logged, and the runs split at the holes it leaves.
            assert!(pairs >= 100, "first refit on {pairs} pairs");
        } else {
            assert!(refits.is_empty(), "{id} never learned");
        }
    }
    eprintln!("XY RMSE 25–46 s: {rmse:?}");
    // Experiment 1 (the same plant and delays in virtual time): case (b) 0.081 m,
    // case (c) 0.018 m; the thesis's Table 5.1 has (b) 0.095, (c) 0.062.
    assert!(
        rmse["learning"] < 0.5 * rmse["nominal"],
        "learning {:.4} m vs nominal {:.4} m",
        rmse["learning"],
        rmse["nominal"]
    );
    assert!(
        rmse["learning"] < 0.05,
        "learning {:.4} m",
        rmse["learning"]
    );
    s.stop().await;
}
