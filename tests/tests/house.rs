//! The shape of the code: no circle between modules, and no source file too long to hold one job.
//!
//! **Circles.** Each crate's `src/**/*.rs` is read for the paths it names inside the crate
//! (`use crate::…`, `super::…`, `self::…`, a child module's name, and `crate::…` in expressions),
//! comments and string literals left out. A path is resolved to the module file that defines what
//! it names, through the `use` declarations of a module (`pub use` re-exports included), so that
//! a re-export does not hide where a thing lives. Then, at every level of the module tree (the
//! top-level modules under `src/`, the submodules of `experiments/`, `drives/`, `protocol/`,
//! `can_node/`, …), each child with everything under it is one node, and a path from one child's
//! files to another's is an edge. A cycle among the children of any module fails the test, named
//! with a path that makes each edge. A module and its own parent may name each other (a parent
//! declares and re-exports its children; a child reads what its parent defines): that is not a
//! circle between modules.
//!
//! **Length.** No `.rs` file of the workspace is over [`MAX_LINES`] lines, except the explicit
//! [`GENERATED`] table data and the [`PENDING_SPLIT`] files.
//!
//! The checks are tested on planted sources below, so that a parser that finds nothing cannot
//! pass for a clean tree.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is in the workspace")
        .to_path_buf()
}

/// The crates whose module graphs are checked: their `src/` folders.
const CRATES: [&str; 5] = [
    "hal/src",
    "firmware/src",
    "firmware/linux/src",
    "firmware/log/src",
    "host-sim/src",
];

/// The most lines a source file may have.
const MAX_LINES: usize = 1_000;

/// Files over [`MAX_LINES`] because they are generated or table data, each with why. Empty: no
/// source file is.
const GENERATED: [(&str, &str); 0] = [];

/// Files over [`MAX_LINES`] that are to be split along their jobs, by whoever is editing them.
/// Each must exist, so that a moved file is noticed; remove an entry once its file is split.
const PENDING_SPLIT: [&str; 0] = [];

// ---------------------------------------------------------------------------------------------
// Tokens: Rust source without comments and literals.

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    /// `::`
    Path,
    Punct(char),
}

/// The tokens of `src` with their 1-based lines. Comments, strings, byte strings, raw strings
/// and character literals are dropped; lifetimes are dropped; numbers are dropped.
fn tokens(src: &str) -> Vec<(Tok, usize)> {
    let c: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let (mut i, mut line) = (0, 1);
    // Skips to the end of a string that opened before `i` with `hashes` `#`s (raw) or none.
    let skip_string = |i: &mut usize, line: &mut usize, raw: Option<usize>| {
        while *i < c.len() {
            match (c[*i], raw) {
                ('\n', _) => *line += 1,
                ('\\', None) => *i += 1,
                ('"', None) => {
                    *i += 1;
                    return;
                }
                ('"', Some(h))
                    if c[*i + 1..].iter().take(h).filter(|&&x| x == '#').count() == h =>
                {
                    *i += 1 + h;
                    return;
                }
                _ => {}
            }
            *i += 1;
        }
    };
    while i < c.len() {
        let ch = c[i];
        let next = c.get(i + 1).copied();
        if ch == '\n' {
            line += 1;
            i += 1;
        } else if ch.is_whitespace() {
            i += 1;
        } else if ch == '/' && next == Some('/') {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if ch == '/' && next == Some('*') {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    if c[i] == '\n' {
                        line += 1;
                    }
                    i += 1;
                }
            }
        } else if ch == '"' {
            i += 1;
            skip_string(&mut i, &mut line, None);
        } else if (ch == 'r' || ch == 'b') && raw_string_start(&c, i).is_some() {
            let (open, hashes) = raw_string_start(&c, i).unwrap();
            i = open + 1;
            skip_string(&mut i, &mut line, hashes);
        } else if ch == '\'' {
            // A character literal ('a', '\n', '\u{3bb}', 'λ') or a lifetime ('a).
            if next == Some('\\') {
                i += 2;
                while i < c.len() && c[i] != '\'' {
                    i += 1;
                }
                i += 1;
            } else if c.get(i + 2) == Some(&'\'') {
                i += 3;
            } else {
                i += 1;
                while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                    i += 1;
                }
            }
        } else if ch.is_ascii_digit() {
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_' || c[i] == '.') {
                // `0..n`: a range, not a number's point.
                if c[i] == '.' && c.get(i + 1) == Some(&'.') {
                    break;
                }
                i += 1;
            }
        } else if ch.is_alphabetic() || ch == '_' {
            let start = i;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            let word: String = c[start..i].iter().collect();
            out.push((Tok::Ident(word.trim_start_matches("r#").to_string()), line));
        } else if ch == ':' && next == Some(':') {
            out.push((Tok::Path, line));
            i += 2;
        } else {
            out.push((Tok::Punct(ch), line));
            i += 1;
        }
    }
    out
}

/// Where a raw or byte string starting at `i` opens (its `"`), and its `#` count for a raw one.
fn raw_string_start(c: &[char], i: usize) -> Option<(usize, Option<usize>)> {
    // Not the tail of an identifier: `bar"` cannot occur, but `attr` followed by `#` can.
    if i > 0 && (c[i - 1].is_alphanumeric() || c[i - 1] == '_') {
        return None;
    }
    let mut j = i;
    if c[j] == 'b' {
        j += 1;
        if c.get(j) == Some(&'"') {
            return Some((j, None));
        }
        if c.get(j) == Some(&'\'') {
            return None;
        }
    }
    if c.get(j) != Some(&'r') {
        return None;
    }
    j += 1;
    let mut hashes = 0;
    while c.get(j) == Some(&'#') {
        hashes += 1;
        j += 1;
    }
    (c.get(j) == Some(&'"')).then_some((j, Some(hashes)))
}

// ---------------------------------------------------------------------------------------------
// The paths a file names.

/// A path a file names, as written, from the module it is written in (inline modules included).
#[derive(Debug, Clone)]
struct Named {
    /// The module the path is written in: the file's module and any inline `mod x { … }`.
    from: Vec<String>,
    /// The path's segments.
    segments: Vec<String>,
    /// Written in a `use` declaration of the file's own module (not an inline one): a name the
    /// module makes visible. With the name it binds.
    binds: Option<String>,
    line: usize,
}

/// Parses a use tree at `t[*i..]` with `prefix`, pushing each leaf path and the name it binds.
fn use_tree(
    t: &[(Tok, usize)],
    i: &mut usize,
    prefix: Vec<String>,
    out: &mut Vec<(Vec<String>, String)>,
) {
    let mut path = prefix;
    loop {
        match t.get(*i).map(|x| &x.0) {
            Some(Tok::Ident(w)) => {
                path.push(w.clone());
                *i += 1;
                if t.get(*i).map(|x| &x.0) == Some(&Tok::Path) {
                    *i += 1;
                    continue;
                }
                // A leaf: `name`, `name as alias`, `self`.
                let mut bound = path.last().cloned().unwrap_or_default();
                if t.get(*i).map(|x| &x.0) == Some(&Tok::Ident("as".into())) {
                    if let Some((Tok::Ident(alias), _)) = t.get(*i + 1) {
                        bound = alias.clone();
                    }
                    *i += 2;
                }
                if path.last().map(String::as_str) == Some("self") {
                    path.pop();
                    if let Some(last) = path.last()
                        && bound == "self"
                    {
                        bound = last.clone();
                    }
                }
                out.push((path, bound));
                return;
            }
            Some(Tok::Punct('*')) => {
                *i += 1;
                out.push((path, "*".into()));
                return;
            }
            Some(Tok::Punct('{')) => {
                *i += 1;
                loop {
                    match t.get(*i).map(|x| &x.0) {
                        Some(Tok::Punct('}')) => {
                            *i += 1;
                            return;
                        }
                        Some(Tok::Punct(',')) => *i += 1,
                        None => return,
                        _ => use_tree(t, i, path.clone(), out),
                    }
                }
            }
            _ => return,
        }
    }
}

/// The paths `src` names, written in module `module`.
fn named_paths(module: &[String], src: &str) -> Vec<Named> {
    let t = tokens(src);
    let mut out = Vec::new();
    let mut depth = 0usize;
    // Inline modules open: (name, the brace depth inside them).
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut pending_mod: Option<String> = None;
    let mut i = 0;
    while i < t.len() {
        let from: Vec<String> = module
            .iter()
            .cloned()
            .chain(inline.iter().map(|(n, _)| n.clone()))
            .collect();
        let line = t[i].1;
        match &t[i].0 {
            Tok::Punct('{') => {
                depth += 1;
                if let Some(name) = pending_mod.take() {
                    inline.push((name, depth));
                }
                i += 1;
            }
            Tok::Punct('}') => {
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
                depth = depth.saturating_sub(1);
                i += 1;
            }
            Tok::Punct(';') => {
                pending_mod = None;
                i += 1;
            }
            Tok::Ident(w) if w == "mod" => {
                if let Some((Tok::Ident(name), _)) = t.get(i + 1) {
                    pending_mod = Some(name.clone());
                }
                i += 2;
            }
            Tok::Ident(w) if w == "use" => {
                i += 1;
                // `use ::x` is an external crate.
                let mut leaves = Vec::new();
                use_tree(&t, &mut i, Vec::new(), &mut leaves);
                for (segments, bound) in leaves {
                    out.push(Named {
                        from: from.clone(),
                        segments,
                        binds: (inline.is_empty() && depth == 0).then_some(bound),
                        line,
                    });
                }
            }
            Tok::Ident(w) if matches!(w.as_str(), "crate" | "super" | "self") => {
                // A path in an expression or a type, unless it continues one (`a::super`).
                let continues = i > 0 && t[i - 1].0 == Tok::Path;
                let mut segments = vec![w.clone()];
                i += 1;
                while t.get(i).map(|x| &x.0) == Some(&Tok::Path) {
                    match t.get(i + 1) {
                        Some((Tok::Ident(s), _)) => {
                            segments.push(s.clone());
                            i += 2;
                        }
                        _ => break,
                    }
                }
                if !continues && segments.len() > 1 {
                    out.push(Named {
                        from,
                        segments,
                        binds: None,
                        line,
                    });
                }
            }
            _ => i += 1,
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// The module graph.

/// One crate's sources: file (relative to `src/`) → text.
type Sources = BTreeMap<String, String>;

/// The module a file defines: `lib.rs` and `main.rs` the root, `a/mod.rs` and `a.rs` `a`,
/// `a/b.rs` `a::b`.
fn module_of(file: &str) -> Vec<String> {
    let stem = file.strip_suffix(".rs").unwrap_or(file);
    let mut parts: Vec<String> = stem.split('/').map(str::to_string).collect();
    if parts.last().map(String::as_str) == Some("mod") {
        parts.pop();
    }
    if parts.len() == 1 && (parts[0] == "lib" || parts[0] == "main") {
        parts.clear();
    }
    parts
}

/// An edge and what makes it: "file:line names a::b::C".
#[derive(Debug, Clone)]
struct Evidence(String);

/// The crate's dependencies between module files, each with the first path that makes it.
fn file_dependencies(sources: &Sources) -> BTreeMap<(Vec<String>, Vec<String>), Evidence> {
    let modules: BTreeSet<Vec<String>> = sources.keys().map(|f| module_of(f)).collect();
    let named: Vec<(String, Vec<Named>)> = sources
        .iter()
        .map(|(f, src)| (f.clone(), named_paths(&module_of(f), src)))
        .collect();
    // The names each module makes visible with its `use` declarations: name → absolute path.
    let mut bindings: BTreeMap<Vec<String>, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    for (file, paths) in &named {
        let module = module_of(file);
        for n in paths {
            if let (Some(bound), Some(abs)) = (&n.binds, absolute(&modules, &n.from, &n.segments))
                && bound != "*"
            {
                bindings
                    .entry(module.clone())
                    .or_default()
                    .insert(bound.clone(), abs);
            }
        }
    }
    let mut deps = BTreeMap::new();
    for (file, paths) in &named {
        let module = module_of(file);
        for n in paths {
            let Some(abs) = absolute(&modules, &n.from, &n.segments) else {
                continue;
            };
            let target = defining_module(&modules, &bindings, &abs, 0);
            if target != module {
                deps.entry((module.clone(), target)).or_insert_with(|| {
                    Evidence(format!("{file}:{} names {}", n.line, n.segments.join("::")))
                });
            }
        }
    }
    deps
}

/// The absolute path (from the crate root) of `segments` written in module `from`, if it names
/// something of this crate.
fn absolute(
    modules: &BTreeSet<Vec<String>>,
    from: &[String],
    segments: &[String],
) -> Option<Vec<String>> {
    let first = segments.first()?;
    let mut base: Vec<String> = match first.as_str() {
        "crate" => Vec::new(),
        "self" => from.to_vec(),
        "super" => {
            let supers = segments.iter().take_while(|s| *s == "super").count();
            let mut base = from.to_vec();
            base.truncate(from.len().checked_sub(supers)?);
            base.extend(segments[supers..].iter().cloned());
            return Some(base);
        }
        // A child module of the module the path is written in (or of its file's module).
        _ => {
            let mut child = from.to_vec();
            child.push(first.clone());
            if !modules.contains(&child) {
                return None;
            }
            from.to_vec()
        }
    };
    let skip = usize::from(matches!(first.as_str(), "crate" | "self"));
    base.extend(segments[skip..].iter().cloned());
    Some(base)
}

/// The module file that defines what `abs` names: its longest prefix that is a module, followed
/// through that module's `use` bindings when the next segment is a name it imports.
fn defining_module(
    modules: &BTreeSet<Vec<String>>,
    bindings: &BTreeMap<Vec<String>, BTreeMap<String, Vec<String>>>,
    abs: &[String],
    hops: usize,
) -> Vec<String> {
    let mut len = abs.len();
    while len > 0 && !modules.contains(&abs[..len].to_vec()) {
        len -= 1;
    }
    let module = abs[..len].to_vec();
    if hops < 8
        && let Some(target) = abs
            .get(len)
            .and_then(|name| bindings.get(&module).and_then(|b| b.get(name)))
    {
        let mut next = target.clone();
        next.extend(abs[len + 1..].iter().cloned());
        if next != abs {
            return defining_module(modules, bindings, &next, hops + 1);
        }
    }
    module
}

/// Every cycle among the children of a module, as "a → b → a" with the evidence of each edge.
fn cycles(sources: &Sources) -> Vec<String> {
    let deps = file_dependencies(sources);
    // Per parent module: child → child → evidence.
    let mut levels: BTreeMap<Vec<String>, BTreeMap<String, BTreeMap<String, Evidence>>> =
        BTreeMap::new();
    for ((from, to), evidence) in &deps {
        let common = from.iter().zip(to).take_while(|(a, b)| a == b).count();
        // A module and its ancestor: not a circle between modules.
        if common == from.len() || common == to.len() {
            continue;
        }
        levels
            .entry(from[..common].to_vec())
            .or_default()
            .entry(from[common].clone())
            .or_default()
            .entry(to[common].clone())
            .or_insert_with(|| evidence.clone());
    }
    let mut found = Vec::new();
    for (parent, graph) in &levels {
        for (cycle, component) in graph_cycles(graph) {
            let name = |m: &String| {
                parent
                    .iter()
                    .chain(std::iter::once(m))
                    .cloned()
                    .collect::<Vec<_>>()
                    .join("::")
            };
            let mut text = cycle.iter().map(name).collect::<Vec<_>>().join(" → ");
            text.push_str(&format!(" → {}", name(&cycle[0])));
            if component.len() > cycle.len() {
                let all: Vec<String> = component.iter().map(name).collect();
                text.push_str(&format!(" (one of the circles among {})", all.join(", ")));
            }
            for (k, a) in cycle.iter().enumerate() {
                let b = &cycle[(k + 1) % cycle.len()];
                text.push_str(&format!(
                    "\n    {} → {}: {}",
                    name(a),
                    name(b),
                    graph[a][b].0
                ));
            }
            found.push(text);
        }
    }
    found
}

/// Each strongly connected component of more than one node, with a shortest cycle through its
/// first node.
fn graph_cycles(
    graph: &BTreeMap<String, BTreeMap<String, Evidence>>,
) -> Vec<(Vec<String>, BTreeSet<String>)> {
    let nodes: BTreeSet<&String> = graph
        .keys()
        .chain(graph.values().flat_map(|m| m.keys()))
        .collect();
    let reach = |from: &String| -> BTreeSet<String> {
        let mut seen = BTreeSet::new();
        let mut stack = vec![from.clone()];
        while let Some(n) = stack.pop() {
            for next in graph.get(&n).into_iter().flat_map(|m| m.keys()) {
                if seen.insert(next.clone()) {
                    stack.push(next.clone());
                }
            }
        }
        seen
    };
    let mut done: BTreeSet<String> = BTreeSet::new();
    let mut out = Vec::new();
    for &n in &nodes {
        if done.contains(n) || !reach(n).contains(n) {
            continue;
        }
        // The component: the nodes n reaches that reach n.
        let component: BTreeSet<String> = reach(n)
            .into_iter()
            .filter(|m| reach(m).contains(n))
            .collect();
        done.extend(component.iter().cloned());
        // A shortest cycle through n, by breadth-first search inside the component.
        let mut previous: BTreeMap<String, String> = BTreeMap::new();
        let mut queue = std::collections::VecDeque::from([n.clone()]);
        'search: while let Some(m) = queue.pop_front() {
            for next in graph.get(&m).into_iter().flat_map(|x| x.keys()) {
                if !component.contains(next) {
                    continue;
                }
                if next == n {
                    previous.insert(n.clone(), m.clone());
                    break 'search;
                }
                if !previous.contains_key(next) {
                    previous.insert(next.clone(), m.clone());
                    queue.push_back(next.clone());
                }
            }
        }
        let mut cycle = vec![n.clone()];
        let mut at = previous[n].clone();
        while &at != n {
            cycle.push(at.clone());
            at = previous[&at].clone();
        }
        cycle[1..].reverse();
        out.push((cycle, component));
    }
    out
}

// ---------------------------------------------------------------------------------------------
// The files.

/// Every `.rs` file under `dir`, relative to `dir`, outside `target` folders.
fn rust_files(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let path = e.path();
            let name = e.file_name().to_string_lossy().to_string();
            if path.is_dir() {
                if !(name.starts_with('.') || name == "target" || name.starts_with("target-")) {
                    stack.push(path);
                }
            } else if name.ends_with(".rs") {
                let rel = path
                    .strip_prefix(dir)
                    .unwrap()
                    .to_string_lossy()
                    .replace('\\', "/");
                out.push(rel);
            }
        }
    }
    out.sort();
    out
}

fn crate_sources(src: &str) -> Sources {
    let dir = workspace_root().join(src);
    rust_files(&dir)
        .into_iter()
        .map(|f| {
            let text = std::fs::read_to_string(dir.join(&f)).unwrap();
            (f, text)
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// The checks.

#[test]
fn no_module_circles() {
    let mut found = Vec::new();
    for src in CRATES {
        let sources = crate_sources(src);
        assert!(sources.len() > 3, "{src}: no sources found");
        for cycle in cycles(&sources) {
            found.push(format!("{src}: {cycle}"));
        }
    }
    assert!(
        found.is_empty(),
        "modules that depend on each other in a circle (move what both need into a module \
         that reads neither):\n{}",
        found.join("\n")
    );
}

#[test]
fn no_source_file_over_the_limit() {
    let root = workspace_root();
    for f in PENDING_SPLIT.iter().chain(GENERATED.iter().map(|(f, _)| f)) {
        assert!(
            root.join(f).is_file(),
            "{f}: listed in house.rs but not there"
        );
    }
    let mut long = Vec::new();
    for file in rust_files(&root) {
        let lines = std::fs::read_to_string(root.join(&file))
            .unwrap()
            .lines()
            .count();
        let excepted =
            PENDING_SPLIT.contains(&file.as_str()) || GENERATED.iter().any(|(f, _)| *f == file);
        if lines > MAX_LINES && !excepted {
            long.push(format!("{file}: {lines} lines"));
        }
    }
    assert!(
        long.is_empty(),
        "files over {MAX_LINES} lines (split them along their jobs; tests may go to a sibling \
         `tests.rs`):\n{}",
        long.join("\n")
    );
}

// ---------------------------------------------------------------------------------------------
// The checks on planted sources.

fn planted(files: &[(&str, &str)]) -> Sources {
    files
        .iter()
        .map(|(f, s)| (f.to_string(), s.to_string()))
        .collect()
}

#[test]
fn a_planted_circle_between_top_level_modules_is_found() {
    let s = planted(&[
        ("lib.rs", "pub mod a; pub mod b; pub mod c;"),
        ("a.rs", "use crate::b::Thing;\npub fn f() {}"),
        ("b.rs", "pub struct Thing;\nfn g() { crate::a::f() }"),
        ("c.rs", "use crate::a::f;"),
    ]);
    let found = cycles(&s);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].starts_with("a → b → a"), "{}", found[0]);
    assert!(
        found[0].contains("a.rs:1 names crate::b::Thing"),
        "{}",
        found[0]
    );
    assert!(
        found[0].contains("b.rs:2 names crate::a::f"),
        "{}",
        found[0]
    );
}

#[test]
fn a_circle_between_submodules_through_super_and_a_use_tree_is_found() {
    let s = planted(&[
        ("lib.rs", "pub mod exp;"),
        ("exp/mod.rs", "pub mod learn; pub mod plots;"),
        ("exp/learn.rs", "use super::{plots::{self, Plot}, other};"),
        ("exp/plots.rs", "use super::learn::Config as C;"),
    ]);
    let found = cycles(&s);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(
        found[0].starts_with("exp::learn → exp::plots → exp::learn"),
        "{}",
        found[0]
    );
}

#[test]
fn a_circle_hidden_behind_a_re_export_is_found() {
    // b names `crate::Thing`, which lib.rs re-exports from a; a names b.
    let s = planted(&[
        ("lib.rs", "pub mod a; pub mod b; pub use a::Thing;"),
        ("a.rs", "pub struct Thing; fn f() { crate::b::g() }"),
        ("b.rs", "pub fn g() { let _ = crate::Thing; }"),
    ]);
    assert_eq!(cycles(&s).len(), 1, "{:?}", cycles(&s));
}

#[test]
fn a_circle_between_whole_subtrees_is_found() {
    // No two files name each other, but the module `bus` (with its child) and `drives` do.
    let s = planted(&[
        ("lib.rs", "pub mod bus; pub mod drives;"),
        ("bus.rs", "mod send; pub use send::Sent;"),
        (
            "bus/send.rs",
            "use crate::drives::client::Client; pub struct Sent;",
        ),
        ("drives/mod.rs", "pub mod client; pub mod routed;"),
        ("drives/client.rs", "pub struct Client;"),
        ("drives/routed.rs", "use crate::bus::Sent;"),
    ]);
    let found = cycles(&s);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].starts_with("bus → drives → bus"), "{}", found[0]);
}

#[test]
fn parents_and_children_comments_strings_and_tests_make_no_circle() {
    let s = planted(&[
        ("lib.rs", "pub mod a; pub mod b; pub use a::Thing;"),
        (
            "a.rs",
            "//! See [`crate::b::g`].\nmod child;\npub use child::Thing;\nfn f() { \
             let _ = \"crate::b::g\"; let _ = r#\"crate::b::g\"#; let _ = 'c'; }\n\
             /* crate::b::g /* nested */ */\n#[cfg(test)]\nmod tests { use super::*; }",
        ),
        (
            "a/child.rs",
            "pub struct Thing; fn f<'a>(_: &'a str) { super::f() }",
        ),
        ("b.rs", "pub fn g() { let _ = crate::a::Thing; }"),
    ]);
    assert!(cycles(&s).is_empty(), "{:?}", cycles(&s));
}

#[test]
fn module_files_are_named_as_rust_names_them() {
    assert!(module_of("lib.rs").is_empty());
    assert_eq!(module_of("bus.rs"), ["bus"]);
    assert_eq!(module_of("drives/mod.rs"), ["drives"]);
    assert_eq!(
        module_of("experiments/learn/config.rs"),
        ["experiments", "learn", "config"]
    );
}
