//! The pure-core rule: `cloudpilot-core` (model, mpc, ncs, sim, discrepancy, trajectory)
//! never depends on an async runtime, a web framework, a database or rerun, and never
//! reads a clock or does I/O of its own. The crate boundary enforces the dependency
//! half at compile time; this test guards the manifest and the sources against drift.

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

const FORBIDDEN_CRATES: &[&str] = &[
    "tokio",
    "axum",
    "sqlx",
    "rerun",
    "tungstenite",
    "tokio-tungstenite",
    "hyper",
    "tower",
];

/// Things the core must not call: clocks, threads, sockets, files.
const FORBIDDEN_SOURCE: &[&str] = &[
    "tokio::",
    "axum::",
    "sqlx::",
    "rerun::",
    "re_sdk",
    "Instant::now",
    "SystemTime",
    "std::thread",
    "std::net",
    "std::fs",
];

fn core_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("core")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("core source dir is readable") {
        let path = entry.expect("dir entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn core_manifest_has_no_io_dependencies() {
    let manifest = std::fs::read_to_string(core_dir().join("Cargo.toml")).unwrap();
    // Only the normal [dependencies] table matters: dev-dependencies never reach users.
    let deps: Vec<&str> = manifest
        .split("\n[")
        .filter(|section| section.starts_with("dependencies]"))
        .flat_map(|section| section.lines().skip(1))
        .filter_map(|line| line.split(['=', '.']).next())
        .map(str::trim)
        .filter(|name| !name.is_empty() && !name.starts_with('#'))
        .collect();
    assert!(
        deps.contains(&"nalgebra"),
        "parsed the dependency table: {deps:?}"
    );
    for name in FORBIDDEN_CRATES {
        assert!(!deps.contains(name), "cloudpilot-core depends on `{name}`");
    }
}

#[test]
fn core_sources_own_no_clock_thread_or_io() {
    let mut files = Vec::new();
    rust_files(&core_dir().join("src"), &mut files);
    assert!(files.len() > 3, "found the core sources");
    let mut offences = Vec::new();
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for pattern in FORBIDDEN_SOURCE {
                if code.contains(pattern) {
                    offences.push(format!("{}:{}: {}", file.display(), n + 1, line.trim()));
                }
            }
        }
    }
    assert!(
        offences.is_empty(),
        "the pure core reaches for I/O or a clock:\n{}",
        offences.join("\n")
    );
}
