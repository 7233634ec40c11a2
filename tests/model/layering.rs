//! The one-way module graph (docs/architecture.md, "Layout"): every `crate::…` path of shipped
//! code under `src/` (test modules left out) goes from a room to a room the layering allows.
//!
//! A room is a top-level module of the library (`src/<room>.rs` or `src/<room>/`); the command
//! line (`src/main.rs`, `src/cli/`) is the room `cli`. Comments and string literals are blanked
//! before the paths are read, so a path in a doc comment is not an edge; grouped uses
//! (`use crate::{a::x, b::{y, z}}`), uses over several lines and paths in expressions all are.
//! `super::` paths that climb out of their room count too.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The layers, bottom up: a room uses only rooms of lower layers. `vmp-protocol` is its own
/// crate below all of them (it cannot name these rooms at all).
const LAYERS: &[&[&str]] = &[
    &["kinematics", "sys", "error"],
    &["config"],
    &["sim"],
    &["recording", "telemetry"],
    &["batch", "server", "client"],
    &["web", "shadow", "bench", "cueing"],
    &["cli"],
];

/// Edges between rooms of one layer that the layering allows, each with its reason (also in
/// docs/architecture.md).
const SIDEWAYS: &[(&str, &str, &str)] = &[
    // The bench drives `vmp shadow` (bench-serve --through-shadow) and reads the live pages.
    (
        "bench",
        "shadow",
        "bench-serve --through-shadow runs the shadow it measures",
    ),
    (
        "bench",
        "web",
        "bench-serve opens live pages without a browser (web::client)",
    ),
];

/// Edges the layering does not allow yet, each to be removed by the work named (issue 21).
/// The test fails when one of them is gone, so that the list only shrinks.
/// (None left: the daemon reaches the live view through `telemetry`'s `LiveSource`.)
const PENDING: &[(&str, &str, &str)] = &[];

fn layer(room: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&room))
}

fn allowed(from: &str, to: &str) -> bool {
    if from == to {
        return true;
    }
    match (layer(from), layer(to)) {
        (Some(a), Some(b)) if b < a => true,
        (Some(a), Some(b)) if a == b => SIDEWAYS.iter().any(|&(f, t, _)| f == from && t == to),
        _ => false,
    }
}

/// One `crate::` (or climbing `super::`) path: where it is and the room it names.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct Edge {
    file: String,
    line: usize,
    from: String,
    to: String,
}

/// The source with comments, string and character literals blanked (newlines kept, so that
/// byte offsets keep their lines) and `#[cfg(test)]` items removed.
fn shipped_code(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let blank = |out: &mut Vec<u8>, c: u8| out.push(if c == b'\n' { b'\n' } else { b' ' });
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                blank(&mut out, b[i]);
                i += 1;
            }
        } else if c == b'/' && b.get(i + 1) == Some(&b'*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    out.extend_from_slice(b"  ");
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    out.extend_from_slice(b"  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    blank(&mut out, b[i]);
                    i += 1;
                }
            }
        } else if c == b'r'
            && (b.get(i + 1) == Some(&b'"') || b.get(i + 1) == Some(&b'#'))
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'))
        {
            // A raw string r"…" or r#"…"#.
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&b'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&b'"') {
                out.push(c);
                i += 1;
                continue;
            }
            let close: Vec<u8> = std::iter::once(b'"')
                .chain(std::iter::repeat_n(b'#', hashes))
                .collect();
            let end = (j + 1..b.len())
                .find(|&k| b[k..].starts_with(&close))
                .map_or(b.len(), |k| k + close.len());
            for &x in &b[i..end] {
                blank(&mut out, x);
            }
            i = end;
        } else if c == b'"' {
            blank(&mut out, c);
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    blank(&mut out, b[i]);
                    i += 1;
                }
                if i < b.len() {
                    blank(&mut out, b[i]);
                    i += 1;
                }
            }
            if i < b.len() {
                blank(&mut out, b[i]);
                i += 1;
            }
        } else if c == b'\'' {
            // A character literal ('x', '\n', '\u{..}'), or a lifetime ('a): a lifetime is
            // kept as it is.
            let end = if b.get(i + 1) == Some(&b'\\') {
                (i + 2..b.len()).find(|&k| b[k] == b'\'').map(|k| k + 1)
            } else {
                let ch = src[i + 1..].chars().next().map_or(1, char::len_utf8);
                (b.get(i + 1 + ch) == Some(&b'\'')).then_some(i + 2 + ch)
            };
            match end {
                Some(end) => {
                    for &x in &b[i..end] {
                        blank(&mut out, x);
                    }
                    i = end;
                }
                None => {
                    out.push(c);
                    i += 1;
                }
            }
        } else {
            out.push(c);
            i += 1;
        }
    }
    let code = String::from_utf8_lossy(&out).into_owned();
    without_test_items(&code)
}

/// `code` with every item under `#[cfg(test)]` blanked (its lines kept).
fn without_test_items(code: &str) -> String {
    let mut b = code.as_bytes().to_vec();
    let mut from = 0;
    while let Some(at) = code[from..].find("#[cfg(test)]").map(|k| k + from) {
        // The item ends at its first `;` outside braces, or at the brace closing its body.
        let mut depth = 0usize;
        let mut end = code.len();
        for (k, &c) in code.as_bytes().iter().enumerate().skip(at) {
            match c {
                b'{' => depth += 1,
                b'}' => {
                    depth = depth.saturating_sub(1);
                    if depth == 0 {
                        end = k + 1;
                        break;
                    }
                }
                b';' if depth == 0 => {
                    end = k + 1;
                    break;
                }
                _ => {}
            }
        }
        for c in &mut b[at..end] {
            if *c != b'\n' {
                *c = b' ';
            }
        }
        from = end;
    }
    String::from_utf8_lossy(&b).into_owned()
}

/// The first path segments named by the use tree or path that starts at `code[0..]`: `x` for
/// `x::…`, every group member's for `{a::x, b::{y, z}}`.
fn first_segments(code: &str) -> Vec<String> {
    let code = code.trim_start();
    if let Some(group) = code.strip_prefix('{') {
        let mut names = Vec::new();
        let mut depth = 0usize;
        let mut start = 0;
        for (k, c) in group.char_indices() {
            match c {
                '{' => depth += 1,
                '}' if depth == 0 => {
                    names.extend(first_segments(&group[start..k]));
                    break;
                }
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    names.extend(first_segments(&group[start..k]));
                    start = k + 1;
                }
                _ => {}
            }
        }
        return names;
    }
    let ident: String = code
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect();
    if ident.is_empty() || ident == "self" {
        Vec::new()
    } else {
        vec![ident]
    }
}

/// The module path of a file under `src/`: `a/b.rs` and `a/b/mod.rs` are `[a, b]`.
fn module_path(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    parts
}

/// The room of a file under `src/`.
fn room_of(rel: &Path) -> String {
    let top = module_path(rel).first().cloned().unwrap_or_default();
    match top.as_str() {
        "main" | "cli" => "cli".into(),
        _ => top,
    }
}

/// Every edge of one file's shipped code: `crate::` paths and `super::` paths that leave the
/// file's room.
fn edges(rel: &Path, src: &str) -> Vec<Edge> {
    let code = shipped_code(src);
    let from = room_of(rel);
    let file = Path::new("src").join(rel).display().to_string();
    let line_of = |at: usize| code[..at].matches('\n').count() + 1;
    let is_start = |at: usize| {
        at == 0 || {
            let p = code.as_bytes()[at - 1];
            !(p.is_ascii_alphanumeric() || p == b'_' || p == b':')
        }
    };
    let mut out = Vec::new();
    for (at, _) in code.match_indices("crate::") {
        if !is_start(at) {
            continue;
        }
        for to in first_segments(&code[at + "crate::".len()..]) {
            out.push(Edge {
                file: file.clone(),
                line: line_of(at),
                from: from.clone(),
                to,
            });
        }
    }
    // `super::…::x`: climbing out of the file's module. The crate root is above a room's top
    // module, so a path that climbs that far names another room.
    let module = module_path(rel);
    for (at, _) in code.match_indices("super::") {
        if !is_start(at) {
            continue;
        }
        let mut rest = &code[at..];
        let mut up = 0;
        while let Some(r) = rest.strip_prefix("super::") {
            up += 1;
            rest = r.trim_start();
        }
        if up < module.len() {
            continue;
        }
        for to in first_segments(rest) {
            out.push(Edge {
                file: file.clone(),
                line: line_of(at),
                from: from.clone(),
                to,
            });
        }
    }
    // The crate root's own declarations (`pub mod x;`) and the binary's `vmp::` paths are not
    // edges between rooms.
    out.retain(|e| e.from != "lib");
    out
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

fn all_edges() -> Vec<Edge> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    assert!(
        files.len() > 20,
        "found only {} files under src/",
        files.len()
    );
    let mut all = Vec::new();
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
        let rel = path.strip_prefix(&src).unwrap_or(&path);
        all.extend(edges(rel, &text));
    }
    all
}

#[test]
fn every_crate_path_goes_down_the_layering() {
    let all = all_edges();
    let mut unknown = BTreeSet::new();
    let mut wrong = Vec::new();
    let mut pending_seen = BTreeSet::new();
    for e in &all {
        for room in [&e.from, &e.to] {
            if layer(room).is_none() {
                unknown.insert(format!("{room} ({}:{})", e.file, e.line));
            }
        }
        if allowed(&e.from, &e.to) {
            continue;
        }
        if let Some(p) = PENDING
            .iter()
            .position(|&(f, t, _)| f == e.from && t == e.to)
        {
            pending_seen.insert(p);
            continue;
        }
        wrong.push(format!("{}:{}: {} → {}", e.file, e.line, e.from, e.to));
    }
    assert!(
        unknown.is_empty(),
        "rooms the layering does not place (add them to LAYERS and docs/architecture.md): {unknown:?}"
    );
    assert!(
        wrong.is_empty(),
        "edges the layering does not allow (docs/architecture.md, \"Layout\"):\n{}",
        wrong.join("\n")
    );
    let gone: Vec<_> = PENDING
        .iter()
        .enumerate()
        .filter(|(i, _)| !pending_seen.contains(i))
        .map(|(_, (f, t, why))| format!("{f} → {t} ({why})"))
        .collect();
    assert!(
        gone.is_empty(),
        "pending edges that are gone: take them off PENDING: {gone:?}"
    );
}

#[test]
fn grouped_multi_line_and_expression_paths_are_edges() {
    let src = "//! Doc: crate::web is not an edge.\n\
               use crate::{config::Platform, sim::{Sim,\n    Snapshot}};\n\
               use crate::kinematics as k;\n\
               fn f() { let s = \"crate::server\"; let c = '\"'; crate::recording::header(3); }\n\
               fn g<'a>(x: &'a str) -> &'a str { crate::batch::run(x) }\n\
               /* crate::shadow */\n\
               #[cfg(test)]\nmod tests { use crate::bench; }\n\
               fn h() { super::server::x(); }\n";
    let got: Vec<(usize, String)> = edges(Path::new("web/replay.rs"), src)
        .into_iter()
        .map(|e| (e.line, e.to))
        .collect();
    assert_eq!(
        got,
        [
            (2, "config".to_string()),
            (2, "sim".to_string()),
            (4, "kinematics".to_string()),
            (5, "recording".to_string()),
            (6, "batch".to_string()),
        ]
    );
    // From a room's top module, `super::` is the crate root: another room.
    let top: Vec<String> = edges(Path::new("web/mod.rs"), "use super::server::X;\n")
        .into_iter()
        .map(|e| e.to)
        .collect();
    assert_eq!(top, ["server"]);
}

#[test]
fn the_layering_refuses_upward_and_unlisted_sideways_edges() {
    assert!(allowed("sim", "config"));
    assert!(!allowed("config", "sim"));
    assert!(!allowed("server", "web"));
    assert!(!allowed("batch", "server"));
    assert!(allowed("bench", "shadow"));
    assert!(!allowed("shadow", "bench"));
    assert!(allowed("cli", "web"));
    assert!(!allowed("nowhere", "config"));
}
