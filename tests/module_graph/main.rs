//! The shape of the source tree, checked from the sources themselves:
//! - no import circles between the files of `src/` or of `core/src/` (`graph` says what
//!   counts as an import); in the core, no circle between its top-level modules and no
//!   arrow from `model` up to `sim`;
//! - ARCHITECTURE.md's crate map lists every module that exists and only those (`map`).
//!
//! A circle means two files cannot be understood, tested or moved one without the other.

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

mod graph;
mod map;
mod parse;
mod source;

use std::collections::BTreeSet;

use graph::Graph;
use source::{ModPath, fixture_files, library_files, repo_root};

fn m(path: &str) -> ModPath {
    source::parse_mod_path(path)
}

fn fixture(files: &[(&str, &str)]) -> Graph {
    Graph::build(fixture_files(files))
}

fn described(circles: &[graph::Circle]) -> Vec<String> {
    circles.iter().map(ToString::to_string).collect()
}

#[test]
fn the_checker_sees_circles_through_private_modules_and_ignores_facades() {
    // `b` names the queue through `a`'s re-export of its private child: a circle.
    let g = fixture(&[
        ("lib.rs", "pub mod a; pub mod b;"),
        (
            "a/mod.rs",
            "mod queue;\npub use queue::Queue;\nuse crate::b::Link;",
        ),
        ("a/queue.rs", "pub struct Queue;"),
        (
            "b.rs",
            "use crate::a::Queue; // crate::nothing\npub struct Link;",
        ),
    ]);
    let circles = described(&g.circles());
    assert_eq!(circles.len(), 1, "{circles:?}");
    assert!(circles[0].contains("b.rs -> a/mod.rs"), "{circles:?}");
    // The same with a public child is no circle: `b` depends on the child's file only,
    // and a private module that is named directly is a file like any other.
    let g = fixture(&[
        ("lib.rs", "pub mod a; pub mod b;"),
        (
            "a/mod.rs",
            "pub mod queue;\npub use queue::Queue;\nuse crate::b::Link;",
        ),
        ("a/queue.rs", "pub struct Queue;"),
        ("b.rs", "use crate::a::Queue;\npub struct Link;"),
    ]);
    assert!(g.circles().is_empty(), "{:?}", described(&g.circles()));
    let g = fixture(&[
        ("lib.rs", "pub mod a;"),
        ("a/mod.rs", "pub mod k; mod fast;\npub struct In;"),
        ("a/k.rs", "use super::In;"),
        ("a/fast.rs", "use super::k::Kernel;"),
    ]);
    assert!(g.circles().is_empty(), "{:?}", described(&g.circles()));
    // A child using its parent's item while the parent uses the child is a circle, and
    // inline test modules resolve `super` from their own scope.
    let g = fixture(&[
        ("lib.rs", "pub mod m;"),
        ("m/mod.rs", "pub mod c;\npub struct E;\nfn f() { c::g(); }"),
        (
            "m/c.rs",
            "use super::E;\npub fn g() {}\n#[cfg(test)]\nmod tests { use super::*; }",
        ),
    ]);
    assert_eq!(g.circles().len(), 1, "{:?}", described(&g.circles()));
    // Paths in comments and strings are not imports.
    let g = fixture(&[
        ("lib.rs", "pub mod m; pub mod s;"),
        (
            "m.rs",
            "/// [`crate::s::X`]\nfn f() { let _ = \"crate::s::X\"; /* crate::s::X */ }",
        ),
        ("s.rs", "pub struct X;"),
    ]);
    assert!(g.arrows("m", "s").is_empty(), "{:?}", g.arrows("m", "s"));
}

#[test]
fn the_parser_finds_circles_through_super_re_exports_and_inline_paths() {
    // A child that uses an item its parent defines, while the parent re-exports it.
    let parent_child = fixture(&[
        ("lib.rs", "pub mod store;"),
        (
            "store/mod.rs",
            "mod error; pub mod records; pub struct Store; pub use records::Sample;",
        ),
        ("store/error.rs", "pub struct StoreError;"),
        (
            "store/records.rs",
            "use super::Store; pub struct Sample; // super::nothing\n",
        ),
    ]);
    let members: Vec<Vec<ModPath>> = parent_child
        .circles()
        .into_iter()
        .map(|c| c.members)
        .collect();
    assert_eq!(members, vec![vec![m("store"), m("store::records")]]);
    // Siblings through a re-export, one of them only by an inline path in code.
    let siblings = fixture(&[
        ("lib.rs", "pub mod service;"),
        (
            "service/mod.rs",
            "pub mod session; pub mod state; pub use state::Shared;",
        ),
        (
            "service/session.rs",
            "use crate::service::Shared; fn f() { let s = \"super::state\"; }",
        ),
        (
            "service/state.rs",
            "fn g() { super::session::spawn(); } /* crate::x */",
        ),
    ]);
    let members: Vec<Vec<ModPath>> = siblings.circles().into_iter().map(|c| c.members).collect();
    assert_eq!(
        members,
        vec![vec![m("service::session"), m("service::state")]]
    );
    // No circle: tests inside a file, paths into other crates, a one-way chain.
    let clean = fixture(&[
        (
            "lib.rs",
            "pub mod a; pub mod b; pub use cloudpilot_core as core;",
        ),
        (
            "a.rs",
            "use crate::b::B; use crate::core::Nanos; mod tests { use super::*; }",
        ),
        (
            "b.rs",
            "pub struct B; fn h<'a>(x: &'a str) -> char { 'a' } mod tests { use super::B; }",
        ),
    ]);
    let edges = clean.imports();
    assert!(clean.circles().is_empty(), "{edges:?}");
    assert_eq!(edges[&m("a")], BTreeSet::from([m("b")]));
    assert!(edges[&m("b")].is_empty());
}

#[test]
fn the_checker_sees_circles_between_top_level_modules_without_file_circles() {
    // `b::low` uses `a`, `a` uses `b::high`: no two files import each other, but the
    // modules `a` and `b` do.
    let g = fixture(&[
        ("lib.rs", "pub mod a; pub mod b;"),
        ("a.rs", "use crate::b::high::H; pub struct A;"),
        ("b/mod.rs", "pub mod high; pub mod low;"),
        ("b/high.rs", "pub struct H;"),
        ("b/low.rs", "use crate::a::A;"),
    ]);
    assert!(g.circles().is_empty(), "{:?}", described(&g.circles()));
    let circles = described(&g.top_level_circles());
    assert_eq!(circles.len(), 1, "{circles:?}");
    assert!(circles[0].contains("b -> a (b/low.rs:1)"), "{circles:?}");
}

#[test]
fn core_files_import_without_circles_and_model_never_imports_sim() {
    let g = Graph::build(library_files(&repo_root().join("core/src")));
    // The parser must actually see the graph: some imports every layer has.
    assert!(g.edge_count() > 100, "only {} edges parsed", g.edge_count());
    assert!(
        !g.arrows("sim", "model").is_empty() && !g.arrows("mpc", "model").is_empty(),
        "known arrows were not parsed"
    );
    let mut problems = described(&g.circles());
    problems.extend(described(&g.top_level_circles()));
    let up = g.arrows("model", "sim");
    if !up.is_empty() {
        problems.push(format!("model imports sim:\n    {}", up.join("\n    ")));
    }
    assert!(
        problems.is_empty(),
        "import graph of core/src:\n{}",
        problems.join("\n")
    );
}

#[test]
fn no_import_circles_between_the_files_of_src() {
    let g = Graph::build(library_files(&repo_root().join("src")));
    let edges = g.imports();
    // The parser sees the imports (a parser that saw none would pass vacuously).
    assert!(
        edges[&m("service::rest")].contains(&m("service::state")),
        "rest.rs imports the service state: {:?}",
        edges[&m("service::rest")]
    );
    let circles = described(&g.circles());
    assert!(
        circles.is_empty(),
        "import circles between files of src/ (each group imports itself):\n{}",
        circles.join("\n\n")
    );
}

#[test]
fn the_map_reader_finds_rows_children_and_what_is_missing() {
    let markdown = "# x\n## Crate map\n### `a` (`src`)\n| module | holds |\n|---|---|\n\
        | `m` | one `Type`, `kid` (a child), `gone` (no file), `f` (a child too), `g`: a word |\n\
        | `n::deep`, `main.rs` | pipes \\| escaped, `x` (a child of n::deep) |\n\
        ## Other\n| `outside` | not in the map |\n";
    let tables = map::tables(markdown);
    assert_eq!(tables.keys().collect::<Vec<_>>(), ["src"]);
    let table = &tables["src"];
    assert_eq!(table.rows.len(), 2, "{:?}", table.rows);
    assert_eq!(table.rows[1].0, ["n::deep", "main.rs"]);
    assert!(
        table.rows[1].1.contains("pipes | escaped"),
        "{:?}",
        table.rows[1]
    );
    assert_eq!(map::listed_children(&table.rows[0].1), ["kid", "gone", "f"]);
    let modules: Vec<ModPath> = [
        "",
        "m",
        "m::kid",
        "m::f",
        "n",
        "n::deep",
        "n::deep::x",
        "n::other",
        "p",
    ]
    .iter()
    .map(|p| m(p))
    .collect();
    let (unlisted, missing) = map::mismatches(table, &modules);
    assert_eq!(unlisted, [m("n::other"), m("p")]);
    assert_eq!(missing, ["`gone` in the row of `m`"]);
    let (_, missing) = map::mismatches(table, &[m("m")]);
    assert!(
        missing.contains(&"row `n::deep`".to_string()),
        "{missing:?}"
    );
}

#[test]
fn the_crate_map_lists_every_module_and_only_modules_that_exist() {
    let root = repo_root();
    let markdown = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let tables = map::tables(&markdown);
    let mut problems = Vec::new();
    for dir in ["core/src", "src"] {
        let Some(table) = tables.get(dir) else {
            problems.push(format!("no crate-map table for `{dir}`"));
            continue;
        };
        let tree = root.join(dir);
        let modules: Vec<ModPath> = library_files(&tree).into_iter().map(|f| f.module).collect();
        // Sanity: the reader found the rows (an empty table would list nothing).
        assert!(
            table.rows.len() > 10,
            "{dir}: only {} rows read",
            table.rows.len()
        );
        let (unlisted, missing) = map::mismatches(table, &modules);
        for module in unlisted {
            problems.push(format!(
                "{dir}: module `{}` is not in the map",
                module.join("::")
            ));
        }
        for name in missing {
            problems.push(format!("{dir}: {name} does not exist"));
        }
        let names: Vec<&String> = table.rows.iter().flat_map(|(names, _)| names).collect();
        for name in names.iter().filter(|n| map::row_module(n).is_none()) {
            if !tree.join(name).exists() && !root.join(name).exists() {
                problems.push(format!("{dir}: `{name}` does not exist"));
            }
        }
        if tree.join("main.rs").exists() && !names.iter().any(|n| *n == "main.rs") {
            problems.push(format!("{dir}: `main.rs` is not in the map"));
        }
    }
    assert!(
        problems.is_empty(),
        "ARCHITECTURE.md's crate map:\n{}",
        problems.join("\n")
    );
}
