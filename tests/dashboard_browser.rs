//! The dashboard's browser tests (`web/tests/*.test.mjs`: node:test + playwright-core
//! driving Debian's chromium) against this build's `cloudpilot demo`, so that
//! `cargo test` runs every test there is. They need chromium, node and
//! `web/node_modules` (`.ci/setup-browser` installs all three; `.ci/run` calls it).
//! Set `CLOUDPILOT_SKIP_BROWSER=1` to leave them out on a machine without a browser.

use std::path::Path;
use std::process::Command;

#[test]
fn dashboard_browser_tests_pass_against_the_real_demo() {
    if std::env::var_os("CLOUDPILOT_SKIP_BROWSER").is_some() {
        eprintln!("browser tests skipped: CLOUDPILOT_SKIP_BROWSER is set");
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let missing: Vec<&str> = [
        (Path::new("/usr/bin/chromium").exists(), "/usr/bin/chromium"),
        (
            root.join("web/node_modules/playwright-core").exists(),
            "web/node_modules (npm ci)",
        ),
        (
            Command::new("node").arg("--version").output().is_ok(),
            "node",
        ),
    ]
    .into_iter()
    .filter(|(ok, _)| !ok)
    .map(|(_, what)| what)
    .collect();
    assert!(
        missing.is_empty(),
        "the browser tests need {}: run .ci/setup-browser (or set CLOUDPILOT_SKIP_BROWSER=1)",
        missing.join(", ")
    );
    let tests: Vec<_> = std::fs::read_dir(root.join("web/tests"))
        .expect("web/tests exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with(".test.mjs"))
        .collect();
    assert!(
        tests.len() >= 2,
        "expected the dashboard and API test files"
    );
    let out = Command::new("node")
        .arg("--test")
        .args(&tests)
        .current_dir(root)
        .env("CLOUDPILOT_BIN", env!("CARGO_BIN_EXE_cloudpilot"))
        .output()
        .expect("node runs");
    let report = String::from_utf8_lossy(&out.stdout);
    eprintln!("{report}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "browser tests failed (report above)");
    // node:test's summary (TAP `# pass 18` when piped, `ℹ pass 18` on a terminal):
    // every test ran and passed, none skipped.
    let count = |key: &str| {
        report.lines().find_map(|l| {
            let l = l.trim();
            l.strip_prefix(&format!("# {key} "))
                .or_else(|| l.strip_prefix(&format!("ℹ {key} ")))
                .and_then(|n| n.trim().parse::<u32>().ok())
        })
    };
    assert_eq!(count("fail"), Some(0), "{report}");
    assert!(count("pass").unwrap_or(0) >= 18, "{report}");
    assert_eq!(count("skipped"), Some(0), "{report}");
}
