//! The import graph between the files of one crate.
//!
//! Every path a file names (see `parse`) is resolved to the file that *defines* what it
//! names: the deepest file module on the path, and for a name that module only
//! re-exports (`pub use`), the file the name comes from. Two rules make the graph
//! strict rather than lenient:
//! - a `pub use` is an import like any other: a re-export ties the re-exporting file to
//!   the file it re-exports, so a parent `mod.rs` that re-exports a child and defines
//!   something the child uses is a circle;
//! - a name re-exported from a private module (`mod queue; pub use queue::Queue;`)
//!   resolves to the re-exporting file: the private module is its parent's
//!   implementation, and outside code can reach it only through the parent.
//!
//! Paths into other crates (std, tokio, `cloudpilot_core` and names re-exported from
//! it) are not edges.

use std::collections::{BTreeMap, BTreeSet};

use crate::parse::{FileFacts, Reference, facts};
use crate::source::{ModPath, SourceFile};

/// Files that import one another in a circle, and the imports inside it.
#[derive(Debug)]
pub struct Circle {
    /// The files' module paths, sorted.
    pub members: Vec<ModPath>,
    /// `from.rs -> to.rs (from.rs:line)` for each import between members.
    pub imports: Vec<String>,
}

impl std::fmt::Display for Circle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<String> = self.members.iter().map(|m| display(m)).collect();
        write!(
            f,
            "circle between [{}]:\n    {}",
            names.join(", "),
            self.imports.join("\n    ")
        )
    }
}

fn display(module: &[String]) -> String {
    if module.is_empty() {
        "crate".into()
    } else {
        module.join("::")
    }
}

pub struct Graph {
    files: Vec<SourceFile>,
    by_module: BTreeMap<ModPath, usize>,
    /// Whether each file's module is reachable from outside its parent: it and every
    /// module above it are declared `pub` (or `pub(..)`).
    public: Vec<bool>,
    /// Re-exports per file: bound name → the absolute path it stands for, `None` for a
    /// name from another crate.
    reexports: Vec<BTreeMap<String, Option<ModPath>>>,
    /// Imports between files, with where the first one is written: (from, to) → "rel:line".
    edges: BTreeMap<(usize, usize), String>,
}

impl Graph {
    pub fn build(files: Vec<SourceFile>) -> Graph {
        let by_module: BTreeMap<ModPath, usize> = files
            .iter()
            .enumerate()
            .map(|(i, f)| (f.module.clone(), i))
            .collect();
        let facts: Vec<FileFacts> = files.iter().map(|f| facts(&f.module, &f.text)).collect();
        let declared_pub = |module: &[String]| match module.split_last() {
            Some((name, parent)) => by_module
                .get(parent)
                .is_none_or(|&p| facts[p].children.get(name).copied().unwrap_or(true)),
            None => true,
        };
        let public: Vec<bool> = files
            .iter()
            .map(|f| (1..=f.module.len()).all(|n| declared_pub(&f.module[..n])))
            .collect();
        let is_module = |p: &[String]| by_module.contains_key(p);
        let reexports: Vec<BTreeMap<String, Option<ModPath>>> = facts
            .iter()
            .map(|f| {
                f.references
                    .iter()
                    .filter_map(|r| {
                        let name = r.reexport.clone()?;
                        Some((name, absolute(&r.scope, &r.segments, &is_module)))
                    })
                    .collect()
            })
            .collect();
        let mut g = Graph {
            files,
            by_module,
            public,
            reexports,
            edges: BTreeMap::new(),
        };
        for (i, f) in facts.iter().enumerate() {
            for r in &f.references {
                g.add_edge(i, r);
            }
        }
        g
    }

    fn add_edge(&mut self, from: usize, r: &Reference) {
        let Some(abs) = absolute(&r.scope, &r.segments, &|p| self.by_module.contains_key(p)) else {
            return;
        };
        if let Some(to) = self.defining_file(&abs, 0)
            && to != from
        {
            let at = format!("{}:{}", self.files[from].rel, r.line);
            self.edges.entry((from, to)).or_insert(at);
        }
    }

    /// The file that defines what the absolute `path` names, `None` for another crate.
    fn defining_file(&self, path: &[String], hops: usize) -> Option<usize> {
        let (len, &file) = (0..=path.len())
            .rev()
            .find_map(|n| self.by_module.get(&path[..n]).map(|f| (n, f)))?;
        if hops < 16
            && let Some(item) = path.get(len)
            && let Some(target) = self.reexports[file].get(item)
        {
            let mut next = target.clone()?;
            next.extend(path[len + 1..].iter().cloned());
            if next != path {
                match self.defining_file(&next, hops + 1) {
                    None => return None,
                    Some(found) if self.public[found] => return Some(found),
                    Some(_) => {}
                }
            }
        }
        Some(file)
    }

    /// How many imports between distinct files were found.
    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }

    /// Each file's module → the modules of the files it imports from.
    pub fn imports(&self) -> BTreeMap<ModPath, BTreeSet<ModPath>> {
        let mut out: BTreeMap<ModPath, BTreeSet<ModPath>> = self
            .files
            .iter()
            .map(|f| (f.module.clone(), BTreeSet::new()))
            .collect();
        for &(a, b) in self.edges.keys() {
            out.entry(self.files[a].module.clone())
                .or_default()
                .insert(self.files[b].module.clone());
        }
        out
    }

    /// The strongly connected components of more than one file.
    pub fn circles(&self) -> Vec<Circle> {
        let adjacent: BTreeMap<usize, BTreeSet<usize>> =
            self.edges.keys().fold(BTreeMap::new(), |mut adj, &(a, b)| {
                adj.entry(a).or_insert_with(BTreeSet::new).insert(b);
                adj
            });
        components(self.files.len(), &adjacent)
            .into_iter()
            .map(|component| {
                let mut members: Vec<ModPath> = component
                    .iter()
                    .map(|&c| self.files[c].module.clone())
                    .collect();
                members.sort();
                let imports = self
                    .edges
                    .iter()
                    .filter(|((a, b), _)| component.contains(a) && component.contains(b))
                    .map(|((a, b), at)| {
                        format!("{} -> {} ({at})", self.files[*a].rel, self.files[*b].rel)
                    })
                    .collect();
                Circle { members, imports }
            })
            .collect()
    }

    /// The circles between the crate's top-level modules (each file counted as the
    /// top-level module it is in; the crate root's own file is left out).
    pub fn top_level_circles(&self) -> Vec<Circle> {
        let top: Vec<Option<&String>> = self.files.iter().map(|f| f.module.first()).collect();
        let names: Vec<&String> = top
            .iter()
            .flatten()
            .copied()
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect();
        let index = |name: &String| names.iter().position(|n| *n == name);
        let mut adjacent: BTreeMap<usize, BTreeSet<usize>> = BTreeMap::new();
        let mut at: BTreeMap<(usize, usize), &String> = BTreeMap::new();
        for ((a, b), line) in &self.edges {
            if let (Some(ta), Some(tb)) = (top[*a], top[*b])
                && ta != tb
                && let (Some(ia), Some(ib)) = (index(ta), index(tb))
            {
                adjacent.entry(ia).or_default().insert(ib);
                at.entry((ia, ib)).or_insert(line);
            }
        }
        components(names.len(), &adjacent)
            .into_iter()
            .map(|component| Circle {
                members: component.iter().map(|&c| vec![names[c].clone()]).collect(),
                imports: at
                    .iter()
                    .filter(|((a, b), _)| component.contains(a) && component.contains(b))
                    .map(|((a, b), line)| format!("{} -> {} ({line})", names[*a], names[*b]))
                    .collect(),
            })
            .collect()
    }

    /// Imports from a file under the top-level module `from` to one under `to`.
    pub fn arrows(&self, from: &str, to: &str) -> Vec<String> {
        let under =
            |i: usize, top: &str| self.files[i].module.first().map(String::as_str) == Some(top);
        self.edges
            .iter()
            .filter(|((a, b), _)| under(*a, from) && under(*b, to))
            .map(|((a, b), at)| format!("{} -> {} ({at})", self.files[*a].rel, self.files[*b].rel))
            .collect()
    }
}

/// The absolute module path a path written in `scope` names, `None` for another crate's.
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
            let child = [scope, &segments[..1]].concat();
            if !is_module(&child) {
                return None;
            }
            return Some([scope, segments].concat());
        }
    };
    let mut rest = &segments[1..];
    while rest.first().is_some_and(|s| s == "super") {
        base.pop();
        rest = &rest[1..];
    }
    base.extend(rest.iter().cloned());
    Some(base)
}

/// The strongly connected components of more than one node of a graph on `0..n`.
fn components(n: usize, adjacent: &BTreeMap<usize, BTreeSet<usize>>) -> Vec<BTreeSet<usize>> {
    let reach = |from: usize| {
        let mut seen = BTreeSet::new();
        let mut stack = vec![from];
        while let Some(node) = stack.pop() {
            for &next in adjacent.get(&node).into_iter().flatten() {
                if seen.insert(next) {
                    stack.push(next);
                }
            }
        }
        seen
    };
    let reachable: Vec<BTreeSet<usize>> = (0..n).map(reach).collect();
    let mut done = BTreeSet::new();
    let mut out = Vec::new();
    for a in 0..n {
        if done.contains(&a) {
            continue;
        }
        let component: BTreeSet<usize> = (0..n)
            .filter(|&b| b == a || (reachable[a].contains(&b) && reachable[b].contains(&a)))
            .collect();
        done.extend(component.iter().copied());
        if component.len() > 1 {
            out.push(component);
        }
    }
    out
}
