//! docs/operations.md's tested commands, run as written: the backup block (the block
//! after `<!-- tested: backup -->`) against the database of a flying `cloudpilot demo`,
//! the copies checked by SQLite and restored by a `cloudpilot serve` that lists the
//! flight; the demo stops on SIGTERM with exit 0 as the doc says.

#![cfg(unix)]
#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod binary_support;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use binary_support::{get, start};

const TOKEN: &str = "operations-doc-operator-token";

/// `GET path` with the operator token: status and body.
fn get_operator(addr: &str, path: &str) -> (u16, String) {
    let a = get(addr, path, &[("Authorization", &format!("Bearer {TOKEN}"))]);
    (a.status, a.text())
}

/// The binary with `args` on `db` and a free port; its address.
fn start_on(args: &[&str], db: &Path, prefix: &str) -> (binary_support::Guard, String) {
    let dir = db.parent().unwrap();
    let db = db.to_str().unwrap();
    let all: Vec<&str> = args
        .iter()
        .copied()
        .chain(["--addr", "127.0.0.1:0", "--token", TOKEN, "--db", db])
        .collect();
    start(dir, &all, prefix)
}

/// The fenced block after `marker` in docs/operations.md.
fn tested_block(marker: &str) -> String {
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/operations.md"))
            .unwrap();
    let after = doc.split_once(marker).expect("the marker is in the doc").1;
    let block = after.split_once("```sh\n").unwrap().1;
    block.split_once("```").unwrap().0.to_owned()
}

fn sqlite(db: &Path, sql: &str) -> String {
    let out = Command::new("sqlite3").arg(db).arg(sql).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap().trim().to_owned()
}

#[test]
fn the_documented_backup_of_a_live_database_restores_its_flights() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("live.db");
    let backup = dir.path().join("backup.db");
    let (mut demo, addr) = start_on(&["demo", "--uavs", "1"], &db, "dashboard: http://");

    // Until the flight log has rows, so the backup is taken while the writer writes.
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (status, text) = get_operator(&addr, "/metrics");
        assert_eq!(status, 200);
        let written = text
            .lines()
            .find_map(|l| l.strip_prefix("cloudpilot_log_rows_written_total "))
            .map_or(0.0, |v| v.parse::<f64>().unwrap());
        if written >= 50.0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the demo logged nothing:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }

    let block = tested_block("<!-- tested: backup -->");
    assert!(
        block.contains(".backup") && block.contains("VACUUM INTO"),
        "{block}"
    );
    let run = Command::new("sh")
        .args(["-e", "-c", &block])
        .env("DB", &db)
        .env("BACKUP", &backup)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "{block}\n{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines, ["ok", "1"], "integrity_check, then the flights");

    // Both copies are whole databases with the flight's samples.
    let compact = dir.path().join("backup.db.compact");
    for copy in [&backup, &compact] {
        assert_eq!(sqlite(copy, "PRAGMA integrity_check"), "ok");
        let samples: u64 = sqlite(copy, "SELECT count(*) FROM samples")
            .parse()
            .unwrap();
        assert!(samples > 0, "{copy:?}");
    }

    // The doc's stop: SIGTERM, exit 0.
    let kill = Command::new("kill")
        .args(["-TERM", &demo.0.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(status) = demo.0.try_wait().unwrap() {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "the demo did not stop on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(status.success(), "{status:?}");

    // The restore: a server on the copy lists the flight.
    let (_serve, addr) = start_on(&["serve"], &backup, "serving on http://");
    let (status, body) = get_operator(&addr, "/api/flights");
    assert_eq!(status, 200, "{body}");
    let flights: Vec<serde_json::Value> = serde_json::from_str(&body).unwrap();
    assert_eq!(flights.len(), 1, "{body}");
    assert_eq!(flights[0]["uav_id"], "uav-1");
}
