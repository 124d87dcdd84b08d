//! The crate map of ARCHITECTURE.md, read as data: one table per crate under
//! `## Crate map`, one row per module (or several, comma-separated), and in a row's
//! second cell its child modules named in backticks.
//!
//! A module counts as listed when it is a row, a parent of a row (`ncs` for
//! `ncs::session`), or a child named in its parent's row as `` `child` (what it holds) ``
//! ("`kernel` (SE-ARD)"); a backticked lowercase name followed by ` (` is always read
//! as a child, so it must exist. A row that is a file or a directory (`main.rs`, `web/`)
//! names that path.

use std::collections::BTreeMap;

use crate::source::{ModPath, parse_mod_path};

/// One crate's table: each row's names and the text of its second cell.
#[derive(Debug, Default)]
pub struct Table {
    pub rows: Vec<(Vec<String>, String)>,
}

/// The crate-map tables of `markdown`, keyed by the source directory in their heading
/// (`### \`cloudpilot\` (\`src\`)` → `src`).
pub fn tables(markdown: &str) -> BTreeMap<String, Table> {
    let mut out: BTreeMap<String, Table> = BTreeMap::new();
    let mut in_map = false;
    let mut current: Option<String> = None;
    for line in markdown.lines() {
        if let Some(heading) = line.strip_prefix("## ") {
            in_map = heading.trim() == "Crate map";
            current = None;
            continue;
        }
        if !in_map {
            continue;
        }
        if let Some(heading) = line.strip_prefix("### ") {
            current = backticked(heading).last().cloned();
            if let Some(dir) = &current {
                out.entry(dir.clone()).or_default();
            }
            continue;
        }
        let (Some(dir), Some(row)) = (&current, line.strip_prefix('|')) else {
            continue;
        };
        let cells = cells(row);
        let [names, holds, ..] = cells.as_slice() else {
            continue;
        };
        let names = backticked(names);
        if names.is_empty() {
            continue;
        }
        if let Some(table) = out.get_mut(dir) {
            table.rows.push((names, holds.clone()));
        }
    }
    out
}

/// The cells of a table row (after its leading `|`), split at unescaped `|`.
fn cells(row: &str) -> Vec<String> {
    let mut out = vec![String::new()];
    let mut chars = row.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\\' if chars.peek() == Some(&'|') => {
                out.last_mut().unwrap().push('|');
                chars.next();
            }
            '|' => out.push(String::new()),
            _ => out.last_mut().unwrap().push(c),
        }
    }
    out.into_iter().map(|c| c.trim().to_string()).collect()
}

/// The spans between backticks.
fn backticked(text: &str) -> Vec<String> {
    text.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

/// The names a cell lists as children: `` `name` `` directly followed by ` (`, where
/// the name is a lowercase identifier.
pub fn listed_children(holds: &str) -> Vec<String> {
    let parts: Vec<&str> = holds.split('`').collect();
    let mut out = Vec::new();
    for k in (1..parts.len()).step_by(2) {
        let name = parts[k];
        let after = parts.get(k + 1).copied().unwrap_or("");
        let is_ident = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
        if is_ident && after.starts_with(" (") {
            out.push(name.to_string());
        }
    }
    out
}

/// A table row's name as a module path, `None` for a file or directory row.
pub fn row_module(name: &str) -> Option<ModPath> {
    (!name.ends_with(".rs") && !name.ends_with('/')).then(|| parse_mod_path(name))
}

/// What a table says about a tree whose modules are `modules`: the modules it does
/// not list, and the modules or children it names that do not exist.
pub fn mismatches(table: &Table, modules: &[ModPath]) -> (Vec<ModPath>, Vec<String>) {
    let rows: Vec<(ModPath, &String)> = table
        .rows
        .iter()
        .flat_map(|(names, holds)| {
            names
                .iter()
                .filter_map(|n| row_module(n))
                .map(move |m| (m, holds))
        })
        .collect();
    let is_row = |m: &ModPath| rows.iter().any(|(r, _)| r == m);
    let is_parent_of_row = |m: &ModPath| {
        rows.iter()
            .any(|(r, _)| r.len() > m.len() && r.starts_with(m))
    };
    let child_of_row = |m: &ModPath| {
        m.split_last().is_some_and(|(name, parent)| {
            rows.iter()
                .any(|(r, holds)| r == parent && listed_children(holds).contains(name))
        })
    };
    let unlisted = modules
        .iter()
        .filter(|m| !m.is_empty() && !is_row(m) && !is_parent_of_row(m) && !child_of_row(m))
        .cloned()
        .collect();
    let mut missing = Vec::new();
    for (row, holds) in &rows {
        if !modules.contains(row) {
            missing.push(format!("row `{}`", row.join("::")));
        }
        for child in listed_children(holds) {
            let path = [row.clone(), vec![child.clone()]].concat();
            if !modules.contains(&path) {
                missing.push(format!("`{child}` in the row of `{}`", row.join("::")));
            }
        }
    }
    (unlisted, missing)
}
