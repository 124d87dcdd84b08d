//! What a Rust file says about modules and paths, read from its tokens: the child
//! modules it declares, and every path it names (`use` declarations and paths in code
//! that start with `crate::`, `super::`, `self::` or a child module's name). Comments,
//! string and character literals, lifetimes and numbers never count as paths.

use std::collections::BTreeMap;

use crate::source::ModPath;

#[derive(Debug, Clone, PartialEq)]
pub enum Tok {
    Ident(String),
    PathSep,
    Punct(char),
}

/// A token and the line it starts on.
#[derive(Debug, Clone)]
pub struct Token {
    pub tok: Tok,
    pub line: usize,
}

/// Rust source as the tokens that matter for paths. A literal becomes one
/// `Punct('"')`; comments, lifetimes and numbers are dropped.
pub fn tokens(src: &str) -> Vec<Token> {
    let c: Vec<char> = src.chars().collect();
    let at = |j: usize| c.get(j).copied().unwrap_or('\0');
    let lines_in = |from: usize, to: usize| {
        c[from..to.min(c.len())]
            .iter()
            .filter(|&&x| x == '\n')
            .count()
    };
    let mut out = Vec::new();
    let mut line = 1;
    let mut i = 0;
    while i < c.len() {
        let ch = c[i];
        let start = i;
        if ch == '\n' {
            line += 1;
            i += 1;
            continue;
        }
        if ch.is_whitespace() {
            i += 1;
            continue;
        }
        if ch == '/' && at(i + 1) == '/' {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
            continue;
        }
        if ch == '/' && at(i + 1) == '*' {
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
            line += lines_in(start, i);
            continue;
        }
        let tok = if ch == '"' {
            i = skip_string(&c, i + 1);
            Tok::Punct('"')
        } else if let Some(end) = raw_or_byte_string_end(&c, i) {
            i = end;
            Tok::Punct('"')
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
                // A lifetime or label: its name is not a path.
                i += 1;
                while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                    i += 1;
                }
                continue;
            }
            Tok::Punct('"')
        } else if ch.is_alphabetic() || ch == '_' {
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            Tok::Ident(c[start..i].iter().collect())
        } else if ch.is_ascii_digit() {
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            continue;
        } else if ch == ':' && at(i + 1) == ':' {
            i += 2;
            Tok::PathSep
        } else {
            i += 1;
            Tok::Punct(ch)
        };
        out.push(Token { tok, line });
        line += lines_in(start, i);
    }
    out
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

/// For `b".."`, `r".."`, `r#".."#`, `br#".."#` starting at `i`: the index past it.
fn raw_or_byte_string_end(c: &[char], i: usize) -> Option<usize> {
    let at = |j: usize| c.get(j).copied().unwrap_or('\0');
    // Only at the start of a token: `bar"` is an identifier followed by a string.
    if !(c[i] == 'r' || c[i] == 'b') || (i > 0 && (c[i - 1].is_alphanumeric() || c[i - 1] == '_')) {
        return None;
    }
    let mut j = i + 1;
    if c[i] == 'b' && at(j) == 'r' {
        j += 1;
    }
    let raw = j > i + 1 || c[i] == 'r';
    let mut hashes = 0;
    while raw && at(j) == '#' {
        hashes += 1;
        j += 1;
    }
    if at(j) != '"' {
        return None;
    }
    j += 1;
    if !raw {
        return Some(skip_string(c, j));
    }
    while j < c.len() {
        if c[j] == '"' && (1..=hashes).all(|h| at(j + h) == '#') {
            return Some(j + 1 + hashes);
        }
        j += 1;
    }
    Some(j)
}

/// A path named in a file.
#[derive(Debug, Clone)]
pub struct Reference {
    /// The module the path is written in: the file's module plus any inline modules
    /// around it (`mod tests { .. }`), so `super` inside them is the file's module.
    pub scope: ModPath,
    pub segments: Vec<String>,
    /// For a file-level `pub use`: the name it binds (a glob binds none).
    pub reexport: Option<String>,
    pub line: usize,
}

/// What one file declares and names.
#[derive(Debug, Default)]
pub struct FileFacts {
    /// `mod name;` at file level (child files), and whether each is `pub` or `pub(..)`.
    pub children: BTreeMap<String, bool>,
    pub references: Vec<Reference>,
}

fn ident(toks: &[Token], i: usize) -> Option<&str> {
    match toks.get(i).map(|t| &t.tok) {
        Some(Tok::Ident(s)) => Some(s),
        _ => None,
    }
}

fn punct(toks: &[Token], i: usize) -> Option<char> {
    match toks.get(i).map(|t| &t.tok) {
        Some(Tok::Punct(p)) => Some(*p),
        _ => None,
    }
}

/// Whether the item keyword at `toks[i]` is `pub` or `pub(..)`.
fn is_pub(toks: &[Token], i: usize) -> bool {
    i >= 1 && (ident(toks, i - 1) == Some("pub") || punct(toks, i - 1) == Some(')'))
}

/// One `use` path: its segments (a glob ends at the module, `a::{self}` is `a`), and
/// the name it binds (its last segment or its `as` alias; none for a glob).
struct UsePath {
    segments: Vec<String>,
    binds: Option<String>,
}

/// Parses the use tree at `toks[i]` below `prefix`; returns the index after it.
fn use_tree(toks: &[Token], mut i: usize, prefix: &[String], out: &mut Vec<UsePath>) -> usize {
    let mut segments = prefix.to_vec();
    loop {
        match toks.get(i).map(|t| &t.tok) {
            Some(Tok::Ident(name)) if name == "self" && !prefix.is_empty() => {
                i += 1;
                let binds = alias(toks, &mut i).or_else(|| prefix.last().cloned());
                out.push(UsePath { segments, binds });
                return i;
            }
            Some(Tok::Ident(name)) => {
                segments.push(name.clone());
                i += 1;
            }
            Some(Tok::Punct('*')) => {
                out.push(UsePath {
                    segments,
                    binds: None,
                });
                return i + 1;
            }
            Some(Tok::Punct('{')) => {
                i += 1;
                loop {
                    match toks.get(i).map(|t| &t.tok) {
                        Some(Tok::Punct('}')) => return i + 1,
                        Some(Tok::Punct(',')) => i += 1,
                        None => return i,
                        _ => i = use_tree(toks, i, &segments, out),
                    }
                }
            }
            _ => return i,
        }
        if toks.get(i).map(|t| &t.tok) == Some(&Tok::PathSep) {
            i += 1;
        } else {
            let binds = alias(toks, &mut i).or_else(|| segments.last().cloned());
            out.push(UsePath { segments, binds });
            return i;
        }
    }
}

/// `as name` after a use path, if there.
fn alias(toks: &[Token], i: &mut usize) -> Option<String> {
    if ident(toks, *i) == Some("as")
        && let Some(name) = ident(toks, *i + 1)
    {
        *i += 2;
        return Some(name.to_string());
    }
    None
}

/// The facts of the file `module` whose source is `src`.
pub fn facts(module: &[String], src: &str) -> FileFacts {
    let toks = tokens(src);
    let mut f = FileFacts::default();
    // Children first: code may name a child declared further down the file.
    let mut depth = 0usize;
    let mut inline: Vec<usize> = Vec::new();
    for k in 0..toks.len() {
        match punct(&toks, k) {
            Some('{') => depth += 1,
            Some('}') => {
                depth = depth.saturating_sub(1);
                if inline.last() == Some(&depth) {
                    inline.pop();
                }
            }
            _ => {}
        }
        if ident(&toks, k) == Some("mod")
            && let Some(name) = ident(&toks, k + 1)
        {
            match punct(&toks, k + 2) {
                Some(';') if inline.is_empty() => {
                    f.children.insert(name.to_string(), is_pub(&toks, k));
                }
                Some('{') => inline.push(depth),
                _ => {}
            }
        }
    }
    // Then the paths, each in the scope of the inline modules around it.
    let mut depth = 0usize;
    let mut inline: Vec<(String, usize)> = Vec::new();
    let scope = |inline: &[(String, usize)]| {
        let mut s = module.to_vec();
        s.extend(inline.iter().map(|(n, _)| n.clone()));
        s
    };
    let mut k = 0;
    while k < toks.len() {
        let line = toks[k].line;
        match &toks[k].tok {
            Tok::Punct('{') => depth += 1,
            Tok::Punct('}') => {
                depth = depth.saturating_sub(1);
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
            }
            Tok::Ident(w) if w == "mod" => {
                if let (Some(name), Some('{')) = (ident(&toks, k + 1), punct(&toks, k + 2)) {
                    inline.push((name.to_string(), depth));
                    depth += 1;
                    k += 3;
                    continue;
                }
            }
            Tok::Ident(w) if w == "use" => {
                let public = is_pub(&toks, k) && inline.is_empty();
                let mut paths = Vec::new();
                k = use_tree(&toks, k + 1, &[], &mut paths);
                for p in paths {
                    f.references.push(Reference {
                        scope: scope(&inline),
                        segments: p.segments,
                        reexport: if public { p.binds } else { None },
                        line,
                    });
                }
                continue;
            }
            Tok::Ident(first)
                if toks.get(k + 1).map(|t| &t.tok) == Some(&Tok::PathSep)
                    && !(k >= 1 && toks[k - 1].tok == Tok::PathSep)
                    && (matches!(first.as_str(), "crate" | "super" | "self")
                        || f.children.contains_key(first)) =>
            {
                let mut segments = vec![first.clone()];
                let mut j = k + 1;
                while toks.get(j).map(|t| &t.tok) == Some(&Tok::PathSep)
                    && let Some(next) = ident(&toks, j + 1)
                {
                    segments.push(next.to_string());
                    j += 2;
                }
                f.references.push(Reference {
                    scope: scope(&inline),
                    segments,
                    reexport: None,
                    line,
                });
                k = j;
                continue;
            }
            _ => {}
        }
        k += 1;
    }
    f
}
