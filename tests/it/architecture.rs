//! The architecture test (after rust-analyzer's tidy tests): reads every source file of the daemon and of the
//! solve crate, builds the import graph between top-level modules, and fails on a cycle between them or on an
//! import against the layers that ARCHITECTURE.md lists (the block after its `layers:` marker).
//!
//! An import is any path `crate::m…`, `mocapd::m…` or `mocap_solve::m…` outside comments (a `use`, or a path
//! written inline), and `super::…` that climbs out of a top-level module (the crate root's children). Paths
//! through the transitional re-exports in `src/lib.rs` (`pub use formats::bvh`) count as imports of the module
//! they name. The solve crate is one node (`solve`); the cargo manifests already keep it below the daemon.
//!
//! A layer may import the layers below it and its own layer, as long as no cycle forms; nothing imports `cli`.
//! [`ALLOWED`] lists the imports that break the rules today, each with the helper who removes it; an entry that no
//! longer matches an import fails the test, so the list only shrinks.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Imports (from → to, top-level modules) that break the rules, and who removes them. Empty: a new entry needs
/// a reason and an owner, and an entry that no import matches fails the test.
const ALLOWED: &[(&str, &str, &str)] = &[];

/// The repository root.
fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Module → layer (0 = the top) from ARCHITECTURE.md: the fenced block after the line holding `layers:`, one line
/// per layer from the top, `name: module module …`.
fn layers() -> BTreeMap<String, (usize, String)> {
    let doc = std::fs::read_to_string(root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let after = doc
        .split_once("<!-- layers:")
        .expect("ARCHITECTURE.md has a `<!-- layers: -->` marker before its layer block")
        .1;
    let block = after
        .split_once("```")
        .and_then(|(_, rest)| rest.split_once('\n'))
        .and_then(|(_, rest)| rest.split_once("```"))
        .expect("a fenced block after the layers marker")
        .0;
    let mut out = BTreeMap::new();
    for (rank, line) in block.lines().filter(|l| !l.trim().is_empty()).enumerate() {
        let (layer, modules) = line
            .split_once(':')
            .unwrap_or_else(|| panic!("layer line without `name:`: {line:?}"));
        for m in modules.split_whitespace() {
            let m = m.trim_end_matches('/');
            let old = out.insert(m.to_string(), (rank, layer.trim().to_string()));
            assert!(old.is_none(), "{m} is in two layers of ARCHITECTURE.md");
        }
    }
    out
}

/// The Rust files below `dir`, sorted; build output (`target/`) and hidden folders are not source.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        let name = p.file_name().unwrap().to_string_lossy();
        if p.is_dir() {
            if name != "target" && !name.starts_with('.') {
                rust_files(&p, out);
            }
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The text of `src` without comments and string literals (so that doc examples and messages are not imports).
fn code_only(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i..].starts_with(b"/*") {
            i += 2;
            while i < b.len() && !b[i..].starts_with(b"*/") {
                i += 1;
            }
            i += 2;
        } else if b[i] == b'"' && (i == 0 || b[i - 1] != b'\'') {
            // A string literal (raw strings, r"…" and r#"…"#, end at their own quote too).
            let hashes = if i > 0 && b[i - 1] == b'#' {
                b[..i].iter().rev().take_while(|c| **c == b'#').count()
            } else {
                0
            };
            i += 1;
            while i < b.len() {
                if b[i] == b'\\' && hashes == 0 {
                    i += 2;
                    continue;
                }
                if b[i] == b'"' && b[i + 1..].iter().take(hashes).all(|c| *c == b'#') {
                    i += 1 + hashes;
                    break;
                }
                i += 1;
            }
            out.push_str("\"\"");
        } else {
            let c = src[i..].chars().next().unwrap();
            out.push(c);
            i += c.len_utf8();
        }
    }
    out
}

fn ident_at(s: &str) -> &str {
    let end = s
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    &s[..end]
}

/// The first segments of the paths after each `prefix::` in `code` (`prefix::{a::x, b}` gives a and b).
fn first_segments(code: &str, prefix: &str) -> Vec<String> {
    let mut out = Vec::new();
    let pat = format!("{prefix}::");
    let mut from = 0;
    while let Some(k) = code[from..].find(&pat) {
        let at = from + k;
        from = at + pat.len();
        let before = code[..at].chars().next_back();
        if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
            continue; // `foo_crate::` or `a::crate::`: not this prefix
        }
        let rest = code[from..].trim_start();
        if let Some(group) = rest.strip_prefix('{') {
            // A brace group: its top-level items.
            let mut depth = 0;
            let mut item = String::new();
            for c in group.chars() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        out.push(ident_at(item.trim()).to_string());
                        item.clear();
                        continue;
                    }
                    _ => {}
                }
                item.push(c);
            }
            out.push(ident_at(item.trim()).to_string());
        } else {
            out.push(ident_at(rest).to_string());
        }
    }
    out.retain(|s| !s.is_empty() && s != "self");
    out
}

/// The re-exports of the daemon's root (`pub use formats::{bvh, …}`, `pub use mocap_solve::{…}`): alias → module.
fn root_aliases(lib: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for stmt in code_only(lib).split(';') {
        let Some(path) = stmt
            .find("pub use ")
            .filter(|k| *k == 0 || stmt[..*k].ends_with(char::is_whitespace))
            .map(|k| stmt[k + "pub use ".len()..].trim())
        else {
            continue;
        };
        let Some((head, tail)) = path.split_once("::") else {
            continue;
        };
        let target = if head == "mocap_solve" { "solve" } else { head };
        let names: Vec<&str> = match tail.trim().strip_prefix('{') {
            Some(g) => g.trim_end_matches('}').split(',').collect(),
            None => vec![tail],
        };
        for n in names {
            let n = n.trim();
            let alias = n.rsplit(" as ").next().unwrap_or(n);
            if !alias.is_empty() {
                out.insert(ident_at(alias).to_string(), target.to_string());
            }
        }
    }
    out
}

/// Imports between top-level modules: (from, to) → the files that make them.
type Edges = BTreeMap<(String, String), Vec<String>>;

/// The top-level modules and the imports between them.
fn import_graph() -> (BTreeSet<String>, Edges) {
    let lib = std::fs::read_to_string(root().join("src/lib.rs")).unwrap();
    let aliases = root_aliases(&lib);
    let mut modules: BTreeSet<String> = BTreeSet::new();
    for line in code_only(&lib).lines() {
        let s = line.trim();
        let s = s.strip_prefix("pub ").unwrap_or(s);
        if let Some(m) = s.strip_prefix("mod ") {
            modules.insert(ident_at(m.trim()).to_string());
        }
    }
    modules.insert("solve".into());
    let resolve = |name: &str| -> Option<String> {
        if modules.contains(name) {
            Some(name.to_string())
        } else {
            aliases.get(name).cloned()
        }
    };
    let mut edges = Edges::new();
    let mut files = Vec::new();
    rust_files(&root().join("src"), &mut files);
    rust_files(&root().join("solve/src"), &mut files);
    for f in files {
        let rel = f
            .strip_prefix(root())
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let code = code_only(&std::fs::read_to_string(&f).unwrap());
        let parts: Vec<&str> = rel.trim_end_matches(".rs").split('/').collect();
        let (from, targets) = if parts[0] == "solve" {
            // The solve crate: one node; `crate::` stays inside it, `mocapd::` would climb out.
            ("solve".to_string(), first_segments(&code, "mocapd"))
        } else if parts.len() == 2 {
            // src/lib.rs, src/main.rs (the root and the binary) or a top-level file src/m.rs.
            match parts[1] {
                "lib" => continue,
                "main" => ("main".to_string(), first_segments(&code, "mocapd")),
                m => (m.to_string(), first_segments(&code, "crate")),
            }
        } else {
            let m = parts[1].to_string();
            let mut t = first_segments(&code, "crate");
            // `super::` from src/m/a.rs climbs out of `m` with two steps, from src/m/a/b.rs with three.
            let depth = parts.len() - 2;
            t.extend(first_segments(
                &code,
                "super::".repeat(depth + 1).trim_end_matches("::"),
            ));
            (m, t)
        };
        let mut targets = targets;
        if from != "solve" {
            targets.extend(
                first_segments(&code, "mocap_solve")
                    .iter()
                    .map(|_| "solve".to_string()),
            );
        }
        for t in targets {
            let Some(to) = resolve(&t) else {
                continue; // a crate-root item (`crate::skeleton_json`) or an std path
            };
            if to != from {
                edges
                    .entry((from.clone(), to))
                    .or_default()
                    .push(rel.clone());
            }
        }
    }
    for v in edges.values_mut() {
        v.sort();
        v.dedup();
    }
    (modules, edges)
}

/// The strongly connected components of more than one module (Tarjan).
fn cycles(nodes: &BTreeSet<String>, edges: &BTreeSet<(String, String)>) -> Vec<Vec<String>> {
    struct T<'a> {
        adj: BTreeMap<&'a str, Vec<&'a str>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on: BTreeSet<&'a str>,
        out: Vec<Vec<String>>,
    }
    fn visit<'a>(t: &mut T<'a>, v: &'a str) {
        let i = t.index.len();
        t.index.insert(v, i);
        t.low.insert(v, i);
        t.stack.push(v);
        t.on.insert(v);
        for w in t.adj.get(v).cloned().unwrap_or_default() {
            if !t.index.contains_key(w) {
                visit(t, w);
                let l = t.low[w].min(t.low[v]);
                t.low.insert(v, l);
            } else if t.on.contains(w) {
                let l = t.index[w].min(t.low[v]);
                t.low.insert(v, l);
            }
        }
        if t.low[v] == t.index[v] {
            let mut c = Vec::new();
            loop {
                let w = t.stack.pop().unwrap();
                t.on.remove(w);
                c.push(w.to_string());
                if w == v {
                    break;
                }
            }
            if c.len() > 1 {
                c.sort();
                t.out.push(c);
            }
        }
    }
    let mut t = T {
        adj: BTreeMap::new(),
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        out: Vec::new(),
    };
    for (a, b) in edges {
        t.adj.entry(a.as_str()).or_default().push(b.as_str());
    }
    for n in nodes {
        if !t.index.contains_key(n.as_str()) {
            visit(&mut t, n.as_str());
        }
    }
    t.out
}

#[test]
fn top_level_modules_import_down_the_layers_without_cycles() {
    let layers = layers();
    let (modules, edges) = import_graph();
    let mut problems = Vec::new();
    let allowed: BTreeSet<(String, String)> = ALLOWED
        .iter()
        .map(|(a, b, _)| (a.to_string(), b.to_string()))
        .collect();
    for m in &modules {
        if !layers.contains_key(m) {
            problems.push(format!("module {m} is in no layer of ARCHITECTURE.md"));
        }
    }
    for ((from, to), files) in &edges {
        if allowed.contains(&(from.clone(), to.clone())) {
            continue;
        }
        let (Some((lf, nf)), Some((lt, nt))) = (layers.get(from), layers.get(to)) else {
            if from != "main" {
                problems.push(format!(
                    "{from} → {to}: a module outside the layers ({files:?})"
                ));
            }
            continue;
        };
        if to == "cli" {
            problems.push(format!("{from} → cli: nothing imports the CLI ({files:?})"));
        } else if lt < lf {
            problems.push(format!(
                "{from} ({nf}) → {to} ({nt}): imports go down the layers, not up ({files:?})"
            ));
        }
    }
    let kept: BTreeSet<(String, String)> = edges
        .keys()
        .filter(|e| !allowed.contains(*e))
        .cloned()
        .collect();
    for c in cycles(&modules, &kept) {
        let inside: Vec<String> = kept
            .iter()
            .filter(|(a, b)| c.contains(a) && c.contains(b))
            .map(|(a, b)| format!("{a} → {b} {:?}", edges[&(a.clone(), b.clone())]))
            .collect();
        problems.push(format!(
            "import cycle between {}: {}",
            c.join(", "),
            inside.join("; ")
        ));
    }
    for (from, to, owner) in ALLOWED {
        if !edges.contains_key(&(from.to_string(), to.to_string())) {
            problems.push(format!(
                "ALLOWED lists {from} → {to} ({owner}), which no file imports any more: remove the entry"
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "the module graph breaks ARCHITECTURE.md:\n  {}",
        problems.join("\n  ")
    );
}

#[test]
fn the_graph_sees_imports_and_cycles() {
    // The parser on known text: a grouped use, an inline path, a comment and a string that are not imports.
    let code = code_only(
        "use crate::{a::X, b};\n// crate::c::Y\nlet s = \"crate::d\";\nlet v = crate::e::f();\nmy_crate::g();",
    );
    assert_eq!(first_segments(&code, "crate"), ["a", "b", "e"]);
    let nodes: BTreeSet<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
    let e = |v: &[(&str, &str)]| -> BTreeSet<(String, String)> {
        v.iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect()
    };
    assert!(cycles(&nodes, &e(&[("a", "b"), ("b", "c")])).is_empty());
    assert_eq!(
        cycles(&nodes, &e(&[("a", "b"), ("b", "c"), ("c", "a")])),
        vec![vec!["a".to_string(), "b".into(), "c".into()]]
    );
    // And the real tree: the graph has the modules and imports it must have.
    let (modules, edges) = import_graph();
    assert!(modules.contains("retarget") && modules.contains("solve"));
    assert!(edges.contains_key(&("retarget".to_string(), "solve".to_string())));
}

/// The project's file size rule: no Rust file over this many lines (split it into submodules).
const MAX_LINES: usize = 700;

/// Every Rust file of the repository: the daemon (`src/`, `tests/`), every workspace crate (`solve/`,
/// `drivers/`), the benches and examples, and the fuzz workspace; build output (`target/`) is not source.
fn every_rust_file() -> Vec<PathBuf> {
    let mut out = Vec::new();
    for d in [
        "src", "tests", "solve", "drivers", "benches", "examples", "fuzz",
    ] {
        let d = root().join(d);
        if d.is_dir() {
            rust_files(&d, &mut out);
        }
    }
    out
}

#[test]
fn every_rust_file_in_every_crate_is_documented_and_within_the_line_limit() {
    let files = every_rust_file();
    // The walk reaches every crate: a file the rule must see in each.
    for must in [
        "src/lib.rs",
        "tests/it/main.rs",
        "solve/src/lib.rs",
        "drivers/src/lib.rs",
        "drivers/tests/it/main.rs",
    ] {
        assert!(
            files.iter().any(|f| f.ends_with(must)),
            "the line rule does not see {must}"
        );
    }
    let undocumented: Vec<String> = files
        .iter()
        .filter(|f| !std::fs::read_to_string(f).unwrap().starts_with("//!"))
        .map(|f| f.strip_prefix(root()).unwrap().display().to_string())
        .collect();
    assert!(
        undocumented.is_empty(),
        "files that do not start with a `//!` line saying what the module is:\n  {}",
        undocumented.join("\n  ")
    );
    let long: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let n = std::fs::read_to_string(f).unwrap().lines().count();
            (n > MAX_LINES)
                .then(|| format!("{} ({n} lines)", f.strip_prefix(root()).unwrap().display()))
        })
        .collect();
    assert!(
        long.is_empty(),
        "files over {MAX_LINES} lines (split them into submodules):\n  {}",
        long.join("\n  ")
    );
}
