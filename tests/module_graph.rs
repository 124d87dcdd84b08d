//! No import circles between the files of `src/`: if file A uses something of file B, B
//! must not (directly or through other files) use something of A. A circle means two
//! files cannot be understood, tested or moved one without the other.
//!
//! The rule the parser below applies, so that what counts as an import is explicit:
//! - an import is every `use` declaration (`pub use` too: a re-export ties the file to
//!   the one it re-exports) and every path in code that starts with `crate::`,
//!   `super::`, `self::` or the name of a child module of the file;
//! - a path names the file of the deepest module it reaches; a name that module only
//!   re-exports (`pub use`) is followed to the file it comes from;
//! - inline modules (`mod tests { use super::*; }`) belong to their file; paths into
//!   other crates (std, tokio, `cloudpilot_core` and its re-exports) are not edges.
//!
//! `main.rs` is its own crate (the binary) and is left out.

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    PathSep,
    Open,
    Close,
    Semi,
    Comma,
    Star,
    Other,
}

/// Rust source as the tokens that matter for paths: comments, string and character
/// literals, lifetimes and numbers are dropped or reduced to `Other`.
fn tokens(src: &str) -> Vec<Tok> {
    let c: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    let at = |j: usize| c.get(j).copied().unwrap_or('\0');
    while i < c.len() {
        let ch = c[i];
        if ch.is_whitespace() {
            i += 1;
        } else if ch == '/' && at(i + 1) == '/' {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if ch == '/' && at(i + 1) == '*' {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && at(i + 1) == '*' {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && at(i + 1) == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if ch == '"' {
            i = skip_string(&c, i + 1);
            out.push(Tok::Other);
        } else if (ch == 'r' || ch == 'b') && is_raw_or_byte_string(&c, i) {
            // b"..", r"..", r#".."#, br#".."#
            let mut j = i + 1;
            if ch == 'b' && at(j) == 'r' {
                j += 1;
            }
            let raw = ch == 'r' || at(i + 1) == 'r';
            let mut hashes = 0;
            while at(j) == '#' {
                hashes += 1;
                j += 1;
            }
            // at(j) == '"'
            j += 1;
            if raw {
                loop {
                    if j >= c.len() {
                        break;
                    }
                    if c[j] == '"' && (1..=hashes).all(|h| at(j + h) == '#') {
                        j += 1 + hashes;
                        break;
                    }
                    j += 1;
                }
            } else {
                j = skip_string(&c, j);
            }
            i = j;
            out.push(Tok::Other);
        } else if ch == '\'' {
            if at(i + 1) == '\\' {
                // '\n', '\'', '\u{..}': the escaped character, then up to the quote.
                let mut j = i + 3;
                while j < c.len() && c[j] != '\'' {
                    j += 1;
                }
                i = j + 1;
            } else if at(i + 2) == '\'' {
                i += 3;
            } else {
                // A lifetime or label: skip the quote, its name is not a path.
                i += 1;
                while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                    i += 1;
                }
            }
            out.push(Tok::Other);
        } else if ch.is_alphabetic() || ch == '_' {
            let start = i;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            out.push(Tok::Ident(c[start..i].iter().collect()));
        } else if ch.is_ascii_digit() {
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            out.push(Tok::Other);
        } else if ch == ':' && at(i + 1) == ':' {
            out.push(Tok::PathSep);
            i += 2;
        } else {
            out.push(match ch {
                '{' => Tok::Open,
                '}' => Tok::Close,
                ';' => Tok::Semi,
                ',' => Tok::Comma,
                '*' => Tok::Star,
                _ => Tok::Other,
            });
            i += 1;
        }
    }
    out
}

fn is_raw_or_byte_string(c: &[char], i: usize) -> bool {
    let at = |j: usize| c.get(j).copied().unwrap_or('\0');
    // Only at the start of a token: `bar"` is an identifier followed by a string.
    if i > 0 && (c[i - 1].is_alphanumeric() || c[i - 1] == '_') {
        return false;
    }
    let mut j = i + 1;
    if c[i] == 'b' && at(j) == 'r' {
        j += 1;
    }
    let raw = c[i] == 'r' || j > i + 1;
    if raw {
        while at(j) == '#' {
            j += 1;
        }
    }
    at(j) == '"'
}

/// Index just past the closing quote of a string whose body starts at `i`.
fn skip_string(c: &[char], mut i: usize) -> usize {
    while i < c.len() {
        match c[i] {
            '\\' => i += 2,
            '"' => return i + 1,
            _ => i += 1,
        }
    }
    i
}

/// One `use` path: its segments (`self` inside braces is dropped, a glob ends at the
/// module), and the name it binds when it is re-exported.
#[derive(Debug, Clone)]
struct UsePath {
    segments: Vec<String>,
    binds: Option<String>,
}

/// Parses a use tree starting at `toks[i]`; returns the paths and the index after it.
fn use_tree(toks: &[Tok], mut i: usize, prefix: &[String], out: &mut Vec<UsePath>) -> usize {
    let mut segments = prefix.to_vec();
    loop {
        match toks.get(i) {
            Some(Tok::Ident(name)) if name == "self" && !prefix.is_empty() => {
                // `a::{self, b}`: the module `a` itself.
                i += 1;
                let binds = bound_name(toks, &mut i).or_else(|| prefix.last().cloned());
                out.push(UsePath { segments, binds });
                return i;
            }
            Some(Tok::Ident(name)) => {
                segments.push(name.clone());
                i += 1;
            }
            Some(Tok::Star) => {
                out.push(UsePath {
                    segments,
                    binds: None,
                });
                return i + 1;
            }
            Some(Tok::Open) => {
                i += 1;
                loop {
                    match toks.get(i) {
                        Some(Tok::Close) => return i + 1,
                        Some(Tok::Comma) => i += 1,
                        None => return i,
                        _ => i = use_tree(toks, i, &segments, out),
                    }
                }
            }
            _ => return i,
        }
        match toks.get(i) {
            Some(Tok::PathSep) => i += 1,
            _ => {
                let binds = bound_name(toks, &mut i).or_else(|| segments.last().cloned());
                out.push(UsePath { segments, binds });
                return i;
            }
        }
    }
}

/// `as name` after a use path, if there.
fn bound_name(toks: &[Tok], i: &mut usize) -> Option<String> {
    if toks.get(*i) == Some(&Tok::Ident("as".into()))
        && let Some(Tok::Ident(alias)) = toks.get(*i + 1)
    {
        *i += 2;
        return Some(alias.clone());
    }
    None
}

/// What one file says about modules and paths.
#[derive(Debug, Default)]
struct FileFacts {
    /// Every import: the path as written and the inline-module depth it is written at.
    imports: Vec<(Vec<String>, usize)>,
    /// `pub use` re-exports at file level: bound name → path as written.
    reexports: BTreeMap<String, Vec<String>>,
    /// `mod name;` declarations at file level (child files).
    children: BTreeSet<String>,
}

fn facts(src: &str) -> FileFacts {
    let toks = tokens(src);
    let mut f = FileFacts::default();
    // Children first: a path may name a child declared further down the file.
    let mut depth = 0usize;
    let mut inline: Vec<usize> = Vec::new();
    for w in toks.windows(3) {
        if let [Tok::Ident(m), Tok::Ident(name), Tok::Semi] = w
            && m == "mod"
            && inline.is_empty()
        {
            f.children.insert(name.clone());
        }
        // Track braces only to know whether `mod x;` is at file level.
        match &w[0] {
            Tok::Open => depth += 1,
            Tok::Close => {
                depth = depth.saturating_sub(1);
                if inline.last() == Some(&depth) {
                    inline.pop();
                }
            }
            _ => {}
        }
        if let [Tok::Ident(m), Tok::Ident(_), Tok::Open] = w
            && m == "mod"
        {
            inline.push(depth);
        }
    }
    let mut depth = 0usize;
    // Brace depth at which each enclosing inline module opened.
    let mut inline: Vec<usize> = Vec::new();
    let mut i = 0;
    while i < toks.len() {
        match &toks[i] {
            Tok::Open => depth += 1,
            Tok::Close => {
                depth = depth.saturating_sub(1);
                if inline.last() == Some(&depth) {
                    inline.pop();
                }
            }
            Tok::Ident(kw) if kw == "mod" => {
                if let (Some(Tok::Ident(_)), Some(Tok::Open)) = (toks.get(i + 1), toks.get(i + 2)) {
                    inline.push(depth);
                    depth += 1;
                    i += 3;
                    continue;
                }
            }
            Tok::Ident(kw) if kw == "use" => {
                let public = i > 0 && is_pub_before(&toks, i);
                let mut paths = Vec::new();
                i = use_tree(&toks, i + 1, &[], &mut paths);
                for p in paths {
                    if public
                        && inline.is_empty()
                        && let Some(name) = &p.binds
                    {
                        f.reexports.insert(name.clone(), p.segments.clone());
                    }
                    f.imports.push((p.segments, inline.len()));
                }
                continue;
            }
            Tok::Ident(first)
                if toks.get(i + 1) == Some(&Tok::PathSep)
                    && (i == 0 || toks[i - 1] != Tok::PathSep)
                    && (matches!(first.as_str(), "crate" | "super" | "self")
                        || f.children.contains(first)) =>
            {
                let mut segments = vec![first.clone()];
                let mut j = i + 1;
                while toks.get(j) == Some(&Tok::PathSep) {
                    match toks.get(j + 1) {
                        Some(Tok::Ident(s)) => {
                            segments.push(s.clone());
                            j += 2;
                        }
                        _ => break,
                    }
                }
                f.imports.push((segments, inline.len()));
                i = j;
                continue;
            }
            _ => {}
        }
        i += 1;
    }
    f
}

/// Whether the `use` at `toks[i]` is `pub use` or `pub(...) use`.
fn is_pub_before(toks: &[Tok], i: usize) -> bool {
    match &toks[i - 1] {
        Tok::Ident(p) => p == "pub",
        // `pub(crate) use`: `pub`, `(`, `crate`, `)` reduce to Ident, Other, Ident, Other.
        Tok::Other => {
            i >= 4 && toks[i - 4] == Tok::Ident("pub".into()) && matches!(toks[i - 3], Tok::Other)
        }
        _ => false,
    }
}

/// The files of one crate: module path → facts.
struct Crate {
    files: BTreeMap<Vec<String>, FileFacts>,
}

impl Crate {
    fn new(sources: &[(Vec<String>, String)]) -> Self {
        Self {
            files: sources
                .iter()
                .map(|(m, src)| (m.clone(), facts(src)))
                .collect(),
        }
    }

    /// The absolute module path of `path` written in `module` at inline depth
    /// `inline`; `None` for a path into another crate.
    fn absolute(&self, module: &[String], inline: usize, path: &[String]) -> Option<Vec<String>> {
        let first = path.first()?;
        let mut rest = &path[1..];
        let mut base: Vec<String> = match first.as_str() {
            "crate" => Vec::new(),
            "self" => module.to_vec(),
            "super" => {
                // Inside `mod tests { .. }`, `super` is the file's own module.
                if inline > 0 {
                    module.to_vec()
                } else {
                    module[..module.len().checked_sub(1)?].to_vec()
                }
            }
            name if self
                .files
                .get(module)
                .is_some_and(|f| f.children.contains(name)) =>
            {
                rest = path;
                module.to_vec()
            }
            _ => return None,
        };
        while rest.first().is_some_and(|s| s == "super") {
            base.pop();
            rest = &rest[1..];
        }
        base.extend(rest.iter().cloned());
        Some(base)
    }

    /// The file (module path) an absolute path lands in, following re-exports.
    fn resolve(&self, path: &[String], hops: usize) -> Option<Vec<String>> {
        let mut file: Vec<String> = Vec::new();
        let mut n = 0;
        while n < path.len() && self.files.contains_key(&path[..=n]) {
            n += 1;
            file = path[..n].to_vec();
        }
        let facts = self.files.get(&file)?;
        if let Some(name) = path.get(n)
            && let Some(target) = facts.reexports.get(name)
            && hops < 16
        {
            // Relative to the re-exporting file; `None`: another crate.
            let target = self.absolute(&file, 0, target)?;
            let mut full = target;
            full.extend(path[n + 1..].iter().cloned());
            return self.resolve(&full, hops + 1);
        }
        Some(file)
    }

    /// file → files it imports from.
    fn edges(&self) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
        let mut out: BTreeMap<_, BTreeSet<_>> = BTreeMap::new();
        for (module, f) in &self.files {
            let targets = out.entry(module.clone()).or_default();
            for (path, inline) in &f.imports {
                let Some(abs) = self.absolute(module, *inline, path) else {
                    continue;
                };
                if let Some(target) = self.resolve(&abs, 0)
                    && &target != module
                {
                    targets.insert(target);
                }
            }
        }
        out
    }
}

/// The strongly connected components with more than one file (Tarjan).
fn circles(edges: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Vec<Vec<Vec<String>>> {
    struct Walk<'a> {
        edges: &'a BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        index: BTreeMap<&'a Vec<String>, usize>,
        low: BTreeMap<&'a Vec<String>, usize>,
        stack: Vec<&'a Vec<String>>,
        on_stack: BTreeSet<&'a Vec<String>>,
        out: Vec<Vec<Vec<String>>>,
    }
    impl<'a> Walk<'a> {
        fn visit(&mut self, v: &'a Vec<String>) {
            let n = self.index.len();
            self.index.insert(v, n);
            self.low.insert(v, n);
            self.stack.push(v);
            self.on_stack.insert(v);
            let edges = self.edges;
            for w in edges.get(v).into_iter().flatten() {
                if !self.index.contains_key(w) {
                    self.visit(w);
                    let lw = self.low[w];
                    let lv = self.low.get_mut(v).unwrap();
                    *lv = (*lv).min(lw);
                } else if self.on_stack.contains(w) {
                    let iw = self.index[w];
                    let lv = self.low.get_mut(v).unwrap();
                    *lv = (*lv).min(iw);
                }
            }
            if self.low[v] == self.index[v] {
                let mut scc = Vec::new();
                while let Some(w) = self.stack.pop() {
                    self.on_stack.remove(w);
                    scc.push(w.clone());
                    if w == v {
                        break;
                    }
                }
                if scc.len() > 1 {
                    scc.sort();
                    self.out.push(scc);
                }
            }
        }
    }
    let mut walk = Walk {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in edges.keys() {
        if !walk.index.contains_key(v) {
            walk.visit(v);
        }
    }
    walk.out
}

fn name(module: &[String]) -> String {
    if module.is_empty() {
        "lib.rs".into()
    } else {
        module.join("/")
    }
}

fn crate_sources(src: &Path) -> Vec<(Vec<String>, String)> {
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
    let mut files = Vec::new();
    walk(src, &mut files);
    files.sort();
    files
        .into_iter()
        .filter(|p| p != &src.join("main.rs"))
        .map(|p| {
            let rel = p.strip_prefix(src).unwrap().with_extension("");
            let mut module: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            if module.last().is_some_and(|m| m == "mod" || m == "lib") {
                module.pop();
            }
            let text = std::fs::read_to_string(&p).unwrap();
            (module, text)
        })
        .collect()
}

fn m(path: &str) -> Vec<String> {
    path.split('/')
        .filter(|s| !s.is_empty())
        .map(str::to_owned)
        .collect()
}

#[test]
fn no_import_circles_between_the_files_of_src() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let krate = Crate::new(&crate_sources(&src));
    let edges = krate.edges();
    // The parser sees the imports (a parser that saw none would pass vacuously).
    assert!(
        edges[&m("service/rest")].contains(&m("service/state")),
        "rest.rs imports the service state: {:?}",
        edges[&m("service/rest")]
    );
    let found = circles(&edges);
    let report: Vec<String> = found
        .iter()
        .map(|scc| {
            let members: BTreeSet<&Vec<String>> = scc.iter().collect();
            scc.iter()
                .map(|f| {
                    let into: Vec<String> = edges[f]
                        .iter()
                        .filter(|t| members.contains(t))
                        .map(|t| name(t))
                        .collect();
                    format!("  {} → {}", name(f), into.join(", "))
                })
                .collect::<Vec<_>>()
                .join("\n")
        })
        .collect();
    assert!(
        found.is_empty(),
        "import circles between files of src/ (each group imports itself):\n{}",
        report.join("\n\n")
    );
}

#[test]
fn the_parser_finds_circles_through_super_re_exports_and_inline_paths() {
    let files = |list: &[(&str, &str)]| -> Vec<(Vec<String>, String)> {
        list.iter().map(|(p, s)| (m(p), s.to_string())).collect()
    };
    // A child that uses an item its parent defines, while the parent re-exports it.
    let parent_child = Crate::new(&files(&[
        ("", "pub mod store;"),
        (
            "store",
            "mod error; pub mod records; pub struct Store; pub use records::Sample;",
        ),
        ("store/error", "pub struct StoreError;"),
        (
            "store/records",
            "use super::Store; pub struct Sample; // super::nothing\n",
        ),
    ]));
    assert_eq!(
        circles(&parent_child.edges()),
        vec![vec![m("store"), m("store/records")]]
    );
    // Siblings through a re-export, one of them only by an inline path in code.
    let siblings = Crate::new(&files(&[
        ("", "pub mod service;"),
        (
            "service",
            "pub mod session; pub mod state; pub use state::Shared;",
        ),
        (
            "service/session",
            "use crate::service::Shared; fn f() { let s = \"super::state\"; }",
        ),
        (
            "service/state",
            "fn g() { super::session::spawn(); } /* crate::x */",
        ),
    ]));
    assert_eq!(
        circles(&siblings.edges()),
        vec![vec![m("service/session"), m("service/state")]]
    );
    // No circle: tests inside a file, paths into other crates, a one-way chain.
    let clean = Crate::new(&files(&[
        ("", "pub mod a; pub mod b; pub use cloudpilot_core as core;"),
        (
            "a",
            "use crate::b::B; use crate::core::Nanos; mod tests { use super::*; }",
        ),
        (
            "b",
            "pub struct B; fn h<'a>(x: &'a str) -> char { 'a' } mod tests { use super::B; }",
        ),
    ]));
    let edges = clean.edges();
    assert!(circles(&edges).is_empty(), "{edges:?}");
    assert_eq!(edges[&m("a")], BTreeSet::from([m("b")]));
    assert!(edges[&m("b")].is_empty());
}
