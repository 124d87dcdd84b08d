//! The `.rs` files of a source tree, each with the module path it defines.

use std::path::{Path, PathBuf};

/// A module path below the crate root, e.g. `["sim", "plant"]`; the root is empty.
pub type ModPath = Vec<String>;

/// One source file.
#[derive(Debug, Clone)]
pub struct SourceFile {
    /// Path relative to the tree, e.g. `sim/plant/mod.rs`.
    pub rel: String,
    pub module: ModPath,
    pub text: String,
}

/// The repository root (the top-level crate's manifest directory).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The module a file at `rel` (relative to the crate's `src`) defines: `lib.rs` and
/// `mod.rs` stand for their directory.
pub fn module_of(rel: &Path) -> ModPath {
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    match last.as_str() {
        "lib.rs" | "mod.rs" => {}
        other => parts.push(other.trim_end_matches(".rs").to_string()),
    }
    parts
}

/// `a::b` as a module path.
pub fn parse_mod_path(path: &str) -> ModPath {
    path.split("::")
        .filter(|s| !s.is_empty())
        .map(str::to_owned)
        .collect()
}

/// Every `.rs` file below `dir` (sorted), except `main.rs` at its top: the binary is a
/// crate of its own.
pub fn library_files(dir: &Path) -> Vec<SourceFile> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }
    let mut paths = Vec::new();
    walk(dir, &mut paths);
    paths.sort();
    paths
        .into_iter()
        .filter(|p| p != &dir.join("main.rs"))
        .map(|p| {
            let rel = p.strip_prefix(dir).unwrap().to_path_buf();
            SourceFile {
                module: module_of(&rel),
                rel: rel.to_string_lossy().into_owned(),
                text: std::fs::read_to_string(&p).unwrap(),
            }
        })
        .collect()
}

/// Files written inline, for the checker's own tests: `(path relative to src, text)`.
pub fn fixture_files(files: &[(&str, &str)]) -> Vec<SourceFile> {
    files
        .iter()
        .map(|(rel, text)| SourceFile {
            rel: rel.to_string(),
            module: module_of(Path::new(rel)),
            text: text.to_string(),
        })
        .collect()
}
