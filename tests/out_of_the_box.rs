//! The binary as a new user starts it: `cloudpilot demo` from an empty directory, with
//! no `--web` and no `--db`, serves the dashboard built into the binary (every file
//! with its content type and caching headers, byte for byte the checkout's `web/`), and
//! `GET /metrics` that Prometheus's own checker (`promtool check metrics`, Debian's
//! `prometheus` package, installed by .ci/run) accepts.

// The helpers below are test code too; clippy's allow-unwrap-in-tests covers only #[test] fns.
#![allow(clippy::unwrap_used)]

mod binary_support;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use binary_support::{Guard, get, start};

const TOKEN: &str = "out-of-the-box-operator-token";

/// `cloudpilot demo` started in `dir` (its working directory) with nothing else; the
/// address it serves on.
fn start_demo(dir: &Path) -> (Guard, String) {
    let args = [
        "demo",
        "--uavs",
        "2",
        "--addr",
        "127.0.0.1:0",
        "--token",
        TOKEN,
    ];
    start(dir, &args, "dashboard: http://")
}

#[test]
fn demo_from_an_empty_directory_serves_the_built_in_dashboard() {
    let dir = tempfile::tempdir().unwrap();
    let (_demo, addr) = start_demo(dir.path());
    let web = Path::new(env!("CARGO_MANIFEST_DIR")).join("web");

    let mut files = vec![
        ("/".to_owned(), web.join("index.html"), "text/html"),
        (
            "/index.html".to_owned(),
            web.join("index.html"),
            "text/html",
        ),
        (
            "/css/style.css".to_owned(),
            web.join("css/style.css"),
            "text/css",
        ),
    ];
    for entry in std::fs::read_dir(web.join("js")).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_str().unwrap().to_owned();
        files.push((format!("/js/{name}"), path, "text/javascript"));
    }
    assert!(files.iter().any(|(p, _, _)| p == "/js/app.js"));
    for (path, on_disk, content_type) in &files {
        let a = get(&addr, path, &[]);
        assert_eq!(a.status, 200, "{path}");
        assert_eq!(a.body, std::fs::read(on_disk).unwrap(), "{path}");
        assert!(
            a.header("content-type").unwrap().starts_with(content_type),
            "{path}: {:?}",
            a.header("content-type")
        );
        assert_eq!(a.header("cache-control"), Some("no-cache"), "{path}");
        let etag = a.header("etag").unwrap().to_owned();
        assert!(etag.starts_with('"') && etag.ends_with('"'), "{etag}");
        // Revalidation: the same tag is not modified, another one gets the file again.
        let again = get(&addr, path, &[("If-None-Match", &etag)]);
        assert_eq!(again.status, 304, "{path}");
        assert!(again.body.is_empty());
        assert_eq!(again.header("etag"), Some(etag.as_str()));
        let other = get(&addr, path, &[("If-None-Match", "\"0123\"")]);
        assert_eq!(other.status, 200, "{path}");
    }
    let index = get(&addr, "/", &[]);
    let css = get(&addr, "/css/style.css", &[]);
    assert_ne!(index.header("etag"), css.header("etag"));

    for path in [
        "/package.json",
        "/README.md",
        "/tests/harness.mjs",
        "/js/nothing.js",
    ] {
        assert_eq!(get(&addr, path, &[]).status, 404, "{path}");
    }
    // The flight log went where it was started, as `--db`'s default says.
    assert!(dir.path().join("cloudpilot.db").exists());
}

/// The sample lines of a text exposition: `name{labels}` → value.
fn samples(text: &str) -> BTreeMap<String, f64> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .map(|l| {
            let (name, value) = l.rsplit_once(' ').unwrap();
            (name.to_owned(), value.parse().unwrap())
        })
        .collect()
}

#[test]
fn demo_metrics_pass_promtool_and_count_the_flying_fleet() {
    let dir = tempfile::tempdir().unwrap();
    let (_demo, addr) = start_demo(dir.path());
    let bearer = format!("Bearer {TOKEN}");

    let refused = get(&addr, "/metrics", &[]);
    assert_eq!(refused.status, 401);
    let wrong = get(
        &addr,
        "/metrics",
        &[("Authorization", "Bearer wrong-token-wrong-token")],
    );
    assert_eq!(wrong.status, 401);

    // Until both UAVs fly: linked, horizons sent, delays estimated.
    let deadline = Instant::now() + Duration::from_secs(90);
    let (text, values) = loop {
        let a = get(&addr, "/metrics", &[("Authorization", &bearer)]);
        assert_eq!(a.status, 200);
        assert_eq!(
            a.header("content-type"),
            Some("text/plain; version=0.0.4; charset=utf-8")
        );
        let text = a.text();
        let values = samples(&text);
        let flying = values.get("cloudpilot_links_up") == Some(&2.0)
            && values["cloudpilot_horizons_sent_total"] >= 20.0
            && ["uav-1", "uav-2"].iter().all(|u| {
                values.contains_key(&format!(
                    "cloudpilot_uav_uplink_delay_seconds{{uav=\"{u}\"}}"
                ))
            });
        if flying {
            break (text, values);
        }
        assert!(Instant::now() < deadline, "the demo never flew:\n{text}");
        std::thread::sleep(Duration::from_millis(250));
    };
    assert!(!text.contains(TOKEN), "the token leaked into /metrics");

    let mut promtool = Command::new("promtool")
        .args(["check", "metrics"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("promtool (Debian's `prometheus` package; .ci/run installs it)");
    promtool
        .stdin
        .take()
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let checked = promtool.wait_with_output().unwrap();
    assert!(
        checked.status.success(),
        "promtool check metrics: {}{}\n{text}",
        String::from_utf8_lossy(&checked.stdout),
        String::from_utf8_lossy(&checked.stderr)
    );

    assert_eq!(values["cloudpilot_sessions"], 2.0);
    for u in ["uav-1", "uav-2"] {
        assert_eq!(
            values[&format!("cloudpilot_uav_link_up{{uav=\"{u}\"}}")],
            1.0
        );
        // The demo's links delay each way by 0.3-0.5 s on average (src/demo.rs).
        let tau_u = values[&format!("cloudpilot_uav_uplink_delay_seconds{{uav=\"{u}\"}}")];
        let tau_d = values[&format!("cloudpilot_uav_downlink_delay_seconds{{uav=\"{u}\"}}")];
        assert!(
            tau_u > 0.0 && tau_u < 1.0 && tau_d > 0.0 && tau_d < 1.0,
            "{u}: {tau_u} {tau_d}"
        );
    }
    // Every horizon sent is one tick-to-horizon and one solve observation, counted in
    // that order after the tick and the horizon (a scrape may fall in between).
    let ticks = values["cloudpilot_ticks_total"];
    let horizons = values["cloudpilot_horizons_sent_total"];
    let latencies = values["cloudpilot_tick_to_horizon_seconds_count"];
    let solves = values["cloudpilot_solve_seconds_count"];
    assert_eq!(
        latencies,
        values["cloudpilot_tick_to_horizon_seconds_bucket{le=\"+Inf\"}"]
    );
    assert_eq!(
        solves,
        values["cloudpilot_solve_seconds_bucket{le=\"+Inf\"}"]
    );
    assert!(
        0.0 < solves && solves <= latencies && latencies <= horizons && horizons <= ticks,
        "{solves} {latencies} {horizons} {ticks}"
    );
    assert!(values["cloudpilot_solve_seconds_sum"] > 0.0);
    assert_eq!(
        values["cloudpilot_websocket_connections{kind=\"uav\"}"],
        2.0
    );
    assert!(values["cloudpilot_log_rows_written_total"] > 0.0);
    assert_eq!(values["cloudpilot_log_rows_dropped_total"], 0.0);
}
