//! No import cycles between the modules of any crate of the workspace.
//!
//! Each source file is a module (`src/a/mod.rs` and `src/a.rs` are `a`, `src/a/b.rs` is `a::b`); every path
//! through `crate::` or `super::` in its non-test code (everything before its first `#[cfg(test)]`) is an edge
//! to the longest module that path names. `mod x;` declarations are not edges. A strongly connected component of
//! more than one module is a cycle: two files that import each other through any chain. Comments, strings and
//! character literals are skipped by a small lexer, so a doc link or a message that names a path is not an edge.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The crates whose library and binary sources are checked.
const CRATES: &[&str] = &[
    "geodesy",
    "planner",
    "mavedge",
    "vehicle-emu",
    "companion",
    "faultrelay",
];

/// Module path of a source file below `src/`, and whether it is a directory module (`mod.rs`, `lib.rs`,
/// `main.rs`), whose `super` is one level further up than a file module's.
fn module_of(src: &Path, file: &Path) -> (Vec<String>, bool) {
    let rel = file.strip_prefix(src).unwrap();
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs").to_string();
    match stem.as_str() {
        "mod" => (parts, true),
        "lib" | "main" if parts.is_empty() => (parts, true),
        _ => {
            parts.push(stem);
            (parts, false)
        }
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The source with comments, string and char literals blanked out, up to the first `#[cfg(test)]`.
fn code_of(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if c == b'/' && b.get(i + 1) == Some(&b'*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
            out.push(' ');
        } else if c == b'r'
            && (b.get(i + 1) == Some(&b'"') || b.get(i + 1) == Some(&b'#'))
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'))
        {
            // Raw string r"…" or r#"…"#.
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&b'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&b'"') {
                out.push(c as char);
                i += 1;
                continue;
            }
            j += 1;
            loop {
                if j >= b.len() {
                    break;
                }
                if b[j] == b'"' && (0..hashes).all(|k| b.get(j + 1 + k) == Some(&b'#')) {
                    j += 1 + hashes;
                    break;
                }
                j += 1;
            }
            i = j;
            out.push_str("\"\"");
        } else if c == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
        } else if c == b'\'' {
            // A char literal ('a', '\n', '\u{1F}') or a lifetime ('a).
            if b.get(i + 1) == Some(&b'\\') {
                let mut j = i + 2;
                while j < b.len() && b[j] != b'\'' {
                    j += 1;
                }
                i = j + 1;
                out.push_str("' '");
            } else {
                // A multi-byte char is at most 4 bytes.
                let close = (2..=5).find(|k| b.get(i + k) == Some(&b'\''));
                match close {
                    Some(k)
                        if k <= 5
                            && std::str::from_utf8(&b[i + 1..i + k])
                                .is_ok_and(|s| s.chars().count() == 1) =>
                    {
                        i += k + 1;
                        out.push_str("' '");
                    }
                    _ => {
                        out.push('\'');
                        i += 1;
                    }
                }
            }
        } else {
            out.push(c as char);
            i += 1;
        }
    }
    match out.find("#[cfg(test)]") {
        Some(k) => out[..k].to_string(),
        None => out,
    }
}

/// Every path of a use tree starting at `s` (just after `crate::` or `super::`), with `{a, b::{c}}` groups
/// expanded; segments are identifiers (and `self`, which ends the path).
fn paths_at(s: &str) -> Vec<Vec<String>> {
    fn tree(s: &[u8], i: &mut usize, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
        loop {
            while *i < s.len() && s[*i].is_ascii_whitespace() {
                *i += 1;
            }
            if *i < s.len() && s[*i] == b'{' {
                *i += 1;
                loop {
                    let mut p = prefix.clone();
                    tree(s, i, &mut p, out);
                    while *i < s.len() && s[*i].is_ascii_whitespace() {
                        *i += 1;
                    }
                    if *i < s.len() && s[*i] == b',' {
                        *i += 1;
                        continue;
                    }
                    if *i < s.len() && s[*i] == b'}' {
                        *i += 1;
                    }
                    return;
                }
            }
            let start = *i;
            while *i < s.len() && (s[*i].is_ascii_alphanumeric() || s[*i] == b'_') {
                *i += 1;
            }
            if *i == start {
                out.push(prefix.clone());
                return;
            }
            let seg = String::from_utf8_lossy(&s[start..*i]).into_owned();
            if seg != "self" {
                prefix.push(seg);
            }
            if s[*i..].starts_with(b"::") {
                *i += 2;
                continue;
            }
            out.push(prefix.clone());
            return;
        }
    }
    let mut out = Vec::new();
    let mut i = 0;
    tree(s.as_bytes(), &mut i, &mut Vec::new(), &mut out);
    out
}

/// Module-level import graph of one crate: module → modules it names.
fn graph(crate_dir: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let src = crate_dir.join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    let mods: Vec<(PathBuf, Vec<String>, bool)> = files
        .iter()
        .map(|f| {
            let (m, dir) = module_of(&src, f);
            (f.clone(), m, dir)
        })
        .collect();
    // The binary (main.rs) is its own root: it reaches the library through the crate's name, not `crate::`.
    let known: BTreeSet<Vec<String>> = mods
        .iter()
        .filter(|(f, _, _)| !f.ends_with("main.rs"))
        .map(|(_, m, _)| m.clone())
        .collect();
    let name = |m: &[String]| {
        if m.is_empty() {
            "crate".to_string()
        } else {
            m.join("::")
        }
    };
    let resolve = |p: &[String]| -> Option<Vec<String>> {
        (0..=p.len())
            .rev()
            .map(|k| p[..k].to_vec())
            .find(|m| known.contains(m))
    };
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (file, module, is_dir) in &mods {
        if file.ends_with("main.rs") && module.is_empty() {
            continue;
        }
        let text = std::fs::read_to_string(file).unwrap();
        let code = code_of(&text);
        let from = name(module);
        let edges = g.entry(from.clone()).or_default();
        for (k, _) in code.match_indices("::") {
            // The word ending just before "::".
            let head_start = code[..k]
                .rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .map_or(0, |j| j + 1);
            let head = &code[head_start..k];
            if head_start > 0 && code[..head_start].ends_with("::") {
                continue; // a later segment of some path
            }
            let base: Vec<String> = match head {
                "crate" => Vec::new(),
                "super" => {
                    // `super` of a file module is its parent; of a directory module, the parent's parent.
                    let mut m = module.clone();
                    if *is_dir {
                        m.pop();
                    }
                    m.pop();
                    // Chained `super::super::`.
                    let mut rest = &code[k + 2..];
                    while let Some(r) = rest.strip_prefix("super::") {
                        m.pop();
                        rest = r;
                    }
                    m
                }
                _ => continue,
            };
            let mut rest = &code[k + 2..];
            while let Some(r) = rest.strip_prefix("super::") {
                rest = r;
            }
            for p in paths_at(rest) {
                let full: Vec<String> = base.iter().cloned().chain(p).collect();
                if let Some(target) = resolve(&full) {
                    let to = name(&target);
                    if to != from {
                        edges.insert(to);
                    }
                }
            }
        }
    }
    g
}

/// Strongly connected components of more than one module (Tarjan).
fn cycles(g: &BTreeMap<String, BTreeSet<String>>) -> Vec<BTreeSet<String>> {
    struct T<'a> {
        g: &'a BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on: BTreeSet<&'a str>,
        next: usize,
        out: Vec<BTreeSet<String>>,
    }
    fn visit<'a>(t: &mut T<'a>, v: &'a str) {
        t.index.insert(v, t.next);
        t.low.insert(v, t.next);
        t.next += 1;
        t.stack.push(v);
        t.on.insert(v);
        if let Some(ws) = t.g.get(v) {
            for w in ws {
                let w = w.as_str();
                if !t.index.contains_key(w) {
                    visit(t, w);
                    let l = t.low[v].min(t.low[w]);
                    t.low.insert(v, l);
                } else if t.on.contains(w) {
                    let l = t.low[v].min(t.index[w]);
                    t.low.insert(v, l);
                }
            }
        }
        if t.low[v] == t.index[v] {
            let mut scc = BTreeSet::new();
            while let Some(w) = t.stack.pop() {
                t.on.remove(w);
                scc.insert(w.to_string());
                if w == v {
                    break;
                }
            }
            if scc.len() > 1 {
                t.out.push(scc);
            }
        }
    }
    let mut t = T {
        g,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in g.keys() {
        if !t.index.contains_key(v.as_str()) {
            visit(&mut t, v);
        }
    }
    t.out
}

/// Cycles known on main and being removed (issue 17): each must go, and none may be added.
const KNOWN: &[&str] = &[];

#[test]
fn no_module_imports_itself_through_others() {
    let root = common::repo_root();
    let mut found = Vec::new();
    for c in CRATES {
        let g = graph(&root.join(c));
        assert!(!g.is_empty(), "{c}: no modules found");
        for scc in cycles(&g) {
            found.push(format!(
                "{c}: {}",
                scc.into_iter().collect::<Vec<_>>().join(" <-> ")
            ));
        }
    }
    let new: Vec<&String> = found
        .iter()
        .filter(|f| !KNOWN.contains(&f.as_str()))
        .collect();
    assert!(
        new.is_empty(),
        "import cycles between modules:\n{}",
        new.iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join("\n")
    );
    for k in KNOWN {
        assert!(
            found.iter().any(|f| f == k),
            "the known cycle `{k}` is gone: remove it from KNOWN"
        );
    }
}

#[test]
fn the_checker_sees_a_cycle_and_groups_and_ignores_comments() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    std::fs::create_dir_all(src.join("a")).unwrap();
    std::fs::write(src.join("lib.rs"), "pub mod a;\npub mod b;\npub mod c;\n").unwrap();
    std::fs::write(
        src.join("a/mod.rs"),
        "pub mod x;\nuse crate::{b::Thing, c};\n// crate::c::Other in a comment\n",
    )
    .unwrap();
    std::fs::write(src.join("a/x.rs"), "use super::super::c::Z;\n").unwrap();
    std::fs::write(
        src.join("b.rs"),
        "pub struct Thing;\nconst S: &str = \"crate::a::nothing\";\n#[cfg(test)]\nmod t { use crate::a; }\n",
    )
    .unwrap();
    std::fs::write(src.join("c.rs"), "fn f() -> crate::a::Y { todo!() }\n").unwrap();
    let g = graph(dir.path());
    assert_eq!(
        g["a"],
        ["b", "c"]
            .iter()
            .map(|s| s.to_string())
            .collect::<BTreeSet<_>>()
    );
    assert_eq!(g["a::x"], ["c".to_string()].into_iter().collect());
    assert!(g["b"].is_empty(), "strings and test code are not edges");
    let found = cycles(&g);
    assert_eq!(found.len(), 1);
    assert_eq!(
        found[0],
        ["a", "c"].iter().map(|s| s.to_string()).collect(),
        "a::x reaches the cycle but nothing reaches it back"
    );
}
