//! The core's import graph has no circles and no arrow from `model` up to `sim`.
//!
//! Every file of `core/src` is parsed for the paths it names: `use` declarations and
//! `crate::…`, `super::…`, `self::…` and child-module paths in code (comments and string
//! literals are stripped first). Each path is resolved to the file that *defines* the
//! item, following `pub use` re-exports, so a module's facade (`pub use child::X` in its
//! `mod.rs`) is a name, not a dependency; a `pub use` of something outside the
//! re-exporting module is a dependency like any other import.
//!
//! A re-export of a private module's item (`mod queue; pub use queue::Queue;`) resolves
//! to the re-exporting file: the private module is its parent's implementation, and
//! outside code can only reach it through the parent.

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A module path below the crate root, e.g. `["sim", "plant"]`.
type ModPath = Vec<String>;

/// One source file as the checker sees it.
#[derive(Debug, Clone)]
struct SourceFile {
    /// Path relative to `core/src`, e.g. `sim/plant/mod.rs`.
    rel: String,
    module: ModPath,
    code: String,
}

/// A path named in a file, with the line it is on.
#[derive(Debug, Clone)]
struct Reference {
    /// Module path of the scope the path is written in (the file's module plus any
    /// inline modules such as `mod tests`).
    scope: ModPath,
    segments: Vec<String>,
    /// From a `pub use`: a re-export, not a use of the item by this file.
    reexport: bool,
    line: usize,
}

/// Removes comments and the contents of string and char literals, keeping newlines
/// (so line numbers survive).
fn strip_comments_and_strings(src: &str) -> String {
    let chars: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    let keep_newlines = |out: &mut String, s: &[char]| {
        for c in s {
            if *c == '\n' {
                out.push('\n');
            }
        }
    };
    while i < chars.len() {
        let c = chars[i];
        let next = chars.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let start = i;
            let mut depth = 0;
            while i < chars.len() {
                if chars[i] == '/' && chars.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if chars[i] == '*' && chars.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
            keep_newlines(&mut out, &chars[start..i.min(chars.len())]);
        } else if c == 'r' && (next == Some('#') || next == Some('"')) && {
            // A raw string r"…" or r#"…"#, not an identifier ending in r.
            let prev_ident = i > 0 && (chars[i - 1].is_alphanumeric() || chars[i - 1] == '_');
            let mut j = i + 1;
            while chars.get(j) == Some(&'#') {
                j += 1;
            }
            !prev_ident && chars.get(j) == Some(&'"')
        } {
            let start = i;
            let mut hashes = 0;
            i += 1;
            while chars[i] == '#' {
                hashes += 1;
                i += 1;
            }
            i += 1; // the opening quote
            loop {
                if i >= chars.len() {
                    break;
                }
                if chars[i] == '"' && (1..=hashes).all(|h| chars.get(i + h) == Some(&'#')) {
                    i += 1 + hashes;
                    break;
                }
                i += 1;
            }
            out.push_str("\"\"");
            keep_newlines(&mut out, &chars[start..i.min(chars.len())]);
        } else if c == '"' {
            let start = i;
            i += 1;
            while i < chars.len() && chars[i] != '"' {
                if chars[i] == '\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
            keep_newlines(&mut out, &chars[start..i.min(chars.len())]);
        } else if c == '\'' {
            // A char literal ('a', '\n', '\u{1F600}') or a lifetime ('a).
            if next == Some('\\') {
                i += 2;
                while i < chars.len() && chars[i] != '\'' {
                    i += 1;
                }
                i += 1;
                out.push_str("' '");
            } else if chars.get(i + 2) == Some(&'\'') {
                i += 3;
                out.push_str("' '");
            } else {
                out.push('\'');
                i += 1;
            }
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

#[derive(Debug, Clone, PartialEq)]
enum Token {
    Ident(String),
    PathSep,
    Punct(char),
}

fn tokenize(code: &str) -> Vec<(Token, usize)> {
    let chars: Vec<char> = code.chars().collect();
    let mut out = Vec::new();
    let mut line = 1;
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c == '\n' {
            line += 1;
            i += 1;
        } else if c.is_whitespace() {
            i += 1;
        } else if c.is_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            let word: String = chars[start..i].iter().collect();
            out.push((Token::Ident(word), line));
        } else if c.is_ascii_digit() {
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
        } else if c == ':' && chars.get(i + 1) == Some(&':') {
            out.push((Token::PathSep, line));
            i += 2;
        } else {
            out.push((Token::Punct(c), line));
            i += 1;
        }
    }
    out
}

fn ident(t: Option<&(Token, usize)>) -> Option<&str> {
    match t {
        Some((Token::Ident(s), _)) => Some(s),
        _ => None,
    }
}

/// Expands the use tree starting at `tokens[*i]` into full paths (an `as` rename keeps
/// the original path; a glob keeps its prefix).
fn parse_use_tree(tokens: &[(Token, usize)], i: &mut usize, prefix: &[String]) -> Vec<ModPath> {
    let mut path = prefix.to_vec();
    let mut out = Vec::new();
    loop {
        match tokens.get(*i) {
            Some((Token::Ident(s), _)) if s == "as" => {
                *i += 2; // `as name`
                out.push(path);
                return out;
            }
            Some((Token::Ident(s), _)) => {
                path.push(s.clone());
                *i += 1;
            }
            Some((Token::PathSep, _)) => *i += 1,
            Some((Token::Punct('*'), _)) => {
                *i += 1;
                out.push(path);
                return out;
            }
            Some((Token::Punct('{'), _)) => {
                *i += 1;
                loop {
                    match tokens.get(*i) {
                        Some((Token::Punct('}'), _)) => {
                            *i += 1;
                            return out;
                        }
                        Some((Token::Punct(','), _)) => *i += 1,
                        None => return out,
                        _ => out.extend(parse_use_tree(tokens, i, &path)),
                    }
                }
            }
            _ => {
                out.push(path);
                return out;
            }
        }
    }
}

/// The child modules a file declares with `mod name;`, and whether each is public.
fn declared_children(tokens: &[(Token, usize)]) -> BTreeMap<String, bool> {
    let mut out = BTreeMap::new();
    for k in 0..tokens.len() {
        if ident(tokens.get(k)) == Some("mod")
            && let Some(name) = ident(tokens.get(k + 1))
            && tokens.get(k + 2).map(|t| &t.0) == Some(&Token::Punct(';'))
        {
            let public = k >= 1
                && (ident(tokens.get(k - 1)) == Some("pub")
                    || tokens.get(k - 1).map(|t| &t.0) == Some(&Token::Punct(')')));
            out.insert(name.to_string(), public);
        }
    }
    out
}

/// Every path `file` names, with the scope it is written in.
fn references(file: &SourceFile, children: &BTreeSet<String>) -> Vec<Reference> {
    let tokens = tokenize(&file.code);
    let mut out = Vec::new();
    // Inline modules (`mod tests { … }`): (name, brace depth at which it closes).
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut depth = 0usize;
    let mut k = 0;
    let scope_of = |inline: &[(String, usize)]| {
        let mut s = file.module.clone();
        s.extend(inline.iter().map(|(n, _)| n.clone()));
        s
    };
    while k < tokens.len() {
        let (tok, line) = &tokens[k];
        match tok {
            Token::Punct('{') => {
                depth += 1;
                k += 1;
            }
            Token::Punct('}') => {
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
                depth = depth.saturating_sub(1);
                k += 1;
            }
            Token::Ident(w) if w == "mod" => {
                if let Some(name) = ident(tokens.get(k + 1))
                    && tokens.get(k + 2).map(|t| &t.0) == Some(&Token::Punct('{'))
                {
                    depth += 1;
                    inline.push((name.to_string(), depth));
                    k += 3;
                } else {
                    k += 1;
                }
            }
            Token::Ident(w) if w == "use" => {
                let reexport = k >= 1
                    && (ident(tokens.get(k - 1)) == Some("pub")
                        || tokens.get(k - 1).map(|t| &t.0) == Some(&Token::Punct(')')));
                let mut i = k + 1;
                let scope = scope_of(&inline);
                for segments in parse_use_tree(&tokens, &mut i, &[]) {
                    out.push(Reference {
                        scope: scope.clone(),
                        segments,
                        reexport,
                        line: *line,
                    });
                }
                k = i;
            }
            Token::Ident(w)
                if (w == "crate" || w == "super" || w == "self" || children.contains(w))
                    && tokens.get(k + 1).map(|t| &t.0) == Some(&Token::PathSep)
                    && !(k >= 1 && tokens[k - 1].0 == Token::PathSep) =>
            {
                let mut segments = vec![w.clone()];
                let mut i = k + 1;
                while tokens.get(i).map(|t| &t.0) == Some(&Token::PathSep)
                    && let Some(next) = ident(tokens.get(i + 1))
                {
                    segments.push(next.to_string());
                    i += 2;
                }
                out.push(Reference {
                    scope: scope_of(&inline),
                    segments,
                    reexport: false,
                    line: *line,
                });
                k = i;
            }
            _ => k += 1,
        }
    }
    out
}

/// The absolute module path a reference names, or `None` for another crate's path.
fn absolute(
    scope: &[String],
    segments: &[String],
    is_module: &dyn Fn(&[String]) -> bool,
) -> Option<ModPath> {
    let first = segments.first()?;
    let mut base: ModPath = match first.as_str() {
        "crate" => Vec::new(),
        "self" => scope.to_vec(),
        "super" => scope[..scope.len().checked_sub(1)?].to_vec(),
        _ => {
            let mut child = scope.to_vec();
            child.push(first.clone());
            if !is_module(&child) {
                return None;
            }
            return Some([scope.to_vec(), segments.to_vec()].concat());
        }
    };
    let mut rest = &segments[1..];
    while rest.first().map(String::as_str) == Some("super") {
        base.pop();
        rest = &rest[1..];
    }
    base.extend(rest.iter().cloned());
    Some(base)
}

/// The import graph of a set of files.
struct Graph {
    files: Vec<SourceFile>,
    /// Module path → index into `files`.
    by_module: BTreeMap<ModPath, usize>,
    /// Whether each file's module is declared `pub` (or `pub(…)`) by its parent.
    public: Vec<bool>,
    /// Re-exports per file: item name → absolute path it stands for.
    reexports: Vec<BTreeMap<String, ModPath>>,
    /// Edges between files, with a line for the message: (from, to) → "rel:line".
    edges: BTreeMap<(usize, usize), String>,
}

impl Graph {
    fn build(files: Vec<SourceFile>) -> Graph {
        let by_module: BTreeMap<ModPath, usize> = files
            .iter()
            .enumerate()
            .map(|(i, f)| (f.module.clone(), i))
            .collect();
        let children: Vec<BTreeMap<String, bool>> = files
            .iter()
            .map(|f| declared_children(&tokenize(&f.code)))
            .collect();
        let modules: BTreeSet<ModPath> = by_module.keys().cloned().collect();
        let is_module = |p: &[String]| modules.contains(p);
        let public: Vec<bool> = files
            .iter()
            .map(|f| match f.module.split_last() {
                Some((name, parent)) => by_module
                    .get(parent)
                    .is_none_or(|&p| children[p].get(name).copied().unwrap_or(true)),
                None => true,
            })
            .collect();
        let refs: Vec<Vec<Reference>> = files
            .iter()
            .zip(&children)
            .map(|(f, c)| references(f, &c.keys().cloned().collect()))
            .collect();
        let mut reexports = vec![BTreeMap::new(); files.len()];
        for (i, rs) in refs.iter().enumerate() {
            for r in rs.iter().filter(|r| r.reexport) {
                if let (Some(abs), Some(name)) = (
                    absolute(&r.scope, &r.segments, &is_module),
                    r.segments.last(),
                ) {
                    reexports[i].insert(name.clone(), abs);
                }
            }
        }
        let mut g = Graph {
            files,
            by_module,
            public,
            reexports,
            edges: BTreeMap::new(),
        };
        for (i, rs) in refs.iter().enumerate() {
            for r in rs {
                let Some(abs) = absolute(&r.scope, &r.segments, &is_module) else {
                    continue;
                };
                // A module's facade over its own children is a name, not a dependency.
                if r.reexport && abs.starts_with(&g.files[i].module) {
                    continue;
                }
                if let Some(target) = g.defining_file(&abs, 0)
                    && target != i
                {
                    let at = format!("{}:{}", g.files[i].rel, r.line);
                    g.edges.entry((i, target)).or_insert(at);
                }
            }
        }
        g
    }

    /// The file that defines what `path` names: the deepest file module on the path,
    /// followed through its re-exports into public modules.
    fn defining_file(&self, path: &[String], hops: usize) -> Option<usize> {
        let (len, &file) = (0..=path.len())
            .rev()
            .find_map(|n| self.by_module.get(&path[..n]).map(|f| (n, f)))?;
        if hops < 16
            && let Some(item) = path.get(len)
            && let Some(target) = self.reexports[file].get(item)
        {
            let mut next = target.clone();
            next.extend(path[len + 1..].iter().cloned());
            if next != path
                && let Some(found) = self.defining_file(&next, hops + 1)
                && self.public[found]
            {
                return Some(found);
            }
        }
        Some(file)
    }

    /// Strongly connected components of the file graph with more than one file, each
    /// described by the edges inside it.
    fn circles(&self) -> Vec<String> {
        let mut adj: BTreeMap<usize, BTreeSet<usize>> = BTreeMap::new();
        for &(a, b) in self.edges.keys() {
            adj.entry(a).or_default().insert(b);
        }
        let reach = |from: usize| {
            let mut seen = BTreeSet::new();
            let mut stack = vec![from];
            while let Some(n) = stack.pop() {
                for &m in adj.get(&n).into_iter().flatten() {
                    if seen.insert(m) {
                        stack.push(m);
                    }
                }
            }
            seen
        };
        let reachable: Vec<BTreeSet<usize>> = (0..self.files.len()).map(reach).collect();
        let mut done = BTreeSet::new();
        let mut out = Vec::new();
        for n in 0..self.files.len() {
            if done.contains(&n) {
                continue;
            }
            let component: BTreeSet<usize> = (0..self.files.len())
                .filter(|&m| m == n || (reachable[n].contains(&m) && reachable[m].contains(&n)))
                .collect();
            done.extend(component.iter().copied());
            if component.len() > 1 {
                let inside: Vec<String> = self
                    .edges
                    .iter()
                    .filter(|((a, b), _)| component.contains(a) && component.contains(b))
                    .map(|((a, b), at)| {
                        format!("{} -> {} ({at})", self.files[*a].rel, self.files[*b].rel)
                    })
                    .collect();
                let names: Vec<&str> = component
                    .iter()
                    .map(|&c| self.files[c].rel.as_str())
                    .collect();
                out.push(format!(
                    "circle between [{}]:\n    {}",
                    names.join(", "),
                    inside.join("\n    ")
                ));
            }
        }
        out
    }

    /// Edges from a file under `from/` to a file under `to/`.
    fn arrows(&self, from: &str, to: &str) -> Vec<String> {
        self.edges
            .iter()
            .filter(|((a, b), _)| {
                self.files[*a].module.first().map(String::as_str) == Some(from)
                    && self.files[*b].module.first().map(String::as_str) == Some(to)
            })
            .map(|((a, b), at)| format!("{} -> {} ({at})", self.files[*a].rel, self.files[*b].rel))
            .collect()
    }
}

fn module_of(rel: &Path) -> ModPath {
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

fn core_files() -> Vec<SourceFile> {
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
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut paths = Vec::new();
    walk(&src, &mut paths);
    paths.sort();
    paths
        .into_iter()
        .map(|p| {
            let rel = p.strip_prefix(&src).unwrap().to_path_buf();
            SourceFile {
                module: module_of(&rel),
                rel: rel.to_string_lossy().into_owned(),
                code: strip_comments_and_strings(&std::fs::read_to_string(&p).unwrap()),
            }
        })
        .collect()
}

fn fixture(files: &[(&str, &str)]) -> Graph {
    Graph::build(
        files
            .iter()
            .map(|(rel, text)| SourceFile {
                rel: rel.to_string(),
                module: module_of(Path::new(rel)),
                code: strip_comments_and_strings(text),
            })
            .collect(),
    )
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
    let circles = g.circles();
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
    assert!(g.circles().is_empty(), "{:?}", g.circles());
    let g = fixture(&[
        ("lib.rs", "pub mod a;"),
        ("a/mod.rs", "pub mod k; mod fast;\npub struct In;"),
        ("a/k.rs", "use super::In;"),
        ("a/fast.rs", "use super::k::Kernel;"),
    ]);
    assert!(g.circles().is_empty(), "{:?}", g.circles());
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
    assert_eq!(g.circles().len(), 1, "{:?}", g.circles());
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
fn core_files_import_without_circles_and_model_never_imports_sim() {
    let g = Graph::build(core_files());
    // The parser must actually see the graph: some imports every layer has.
    assert!(g.edges.len() > 100, "only {} edges parsed", g.edges.len());
    assert!(
        !g.arrows("sim", "model").is_empty() && !g.arrows("mpc", "model").is_empty(),
        "known arrows were not parsed"
    );
    let mut problems = g.circles();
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
