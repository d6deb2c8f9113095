//! No import circles: the library's files, as a graph of which file's code names which other
//! file's items (through `use` and inline `crate::` / `super::` paths, re-exports followed to the
//! file that defines the item), must have no cycle. Test modules (`#[cfg(test)] mod ...`) are left
//! out: like dev-dependencies, nothing imports them.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// One source file of the library: its module path and its code without comments, strings and
/// test modules.
struct SourceFile {
    module: Vec<String>,
    code: String,
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .expect("readable source folder")
        .map(|e| e.expect("a folder entry").path())
        .collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The module path of a file under `src/` (`src/sim/mod.rs` -> `["sim"]`).
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let relative = file.strip_prefix(src).expect("under src");
    let mut parts: Vec<String> = relative
        .with_extension("")
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    if parts.last().is_some_and(|p| p == "mod" || p == "lib") {
        parts.pop();
    }
    parts
}

/// The code with comments and string literals blanked (paths in them are not imports).
fn strip_comments_and_strings(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
            i += 2;
            while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                i += 1;
            }
            i += 2;
        } else if b[i] == b'"' {
            // A raw string `r#"..."#` is rare here; a plain one ends at an unescaped quote.
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if b[i] == b'\'' && b.get(i + 2) == Some(&b'\'') {
            // A char literal such as '{' (lifetimes have no closing quote).
            i += 3;
        } else if b[i] == b'\'' && b.get(i + 1) == Some(&b'\\') {
            i += 2;
            while i < b.len() && b[i] != b'\'' {
                i += 1;
            }
            i += 1;
        } else {
            out.push(b[i] as char);
            i += 1;
        }
    }
    out
}

/// The code without `#[cfg(test)] mod name { ... }` blocks.
fn strip_test_modules(code: &str) -> String {
    let mut out = String::new();
    let mut rest = code;
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        let after = &rest[at + "#[cfg(test)]".len()..];
        let trimmed = after.trim_start();
        let is_mod = trimmed.starts_with("mod ") || trimmed.starts_with("pub mod ");
        let Some(open) = after.find(['{', ';']).filter(|_| is_mod) else {
            rest = after;
            continue;
        };
        if after.as_bytes()[open] == b';' {
            rest = &after[open + 1..];
            continue;
        }
        let mut depth = 0;
        let mut end = after.len();
        for (k, ch) in after[open..].char_indices() {
            match ch {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + k + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        rest = &after[end..];
    }
    out.push_str(rest);
    out
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// Expands a use tree (`a::{b, c::{d, e as f}, g::*}`) into its paths.
fn expand_use_tree(tree: &str) -> Vec<Vec<String>> {
    fn split_top(s: &str) -> Vec<&str> {
        let mut parts = Vec::new();
        let (mut depth, mut start) = (0, 0);
        for (i, ch) in s.char_indices() {
            match ch {
                '{' => depth += 1,
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    parts.push(&s[start..i]);
                    start = i + 1;
                }
                _ => {}
            }
        }
        parts.push(&s[start..]);
        parts
    }
    // `x as y` names x; then whitespace goes.
    let mut words: Vec<&str> = Vec::new();
    let mut tokens = tree.split_whitespace();
    while let Some(t) = tokens.next() {
        if t == "as" {
            let alias = tokens.next().unwrap_or("");
            words.push(alias.trim_start_matches(is_ident));
        } else {
            words.push(t);
        }
    }
    let tree = words.concat();
    let mut out = Vec::new();
    for part in split_top(&tree) {
        if part.is_empty() {
            continue;
        }
        if let Some(brace) = part.find('{') {
            let prefix: Vec<String> = part[..brace]
                .split("::")
                .filter(|s| !s.is_empty())
                .map(String::from)
                .collect();
            let inner = &part[brace + 1..part.len() - 1];
            for rest in expand_use_tree(inner) {
                let mut path = prefix.clone();
                path.extend(rest.into_iter().filter(|s| s != "self"));
                out.push(path);
            }
        } else {
            out.push(
                part.split("::")
                    .filter(|s| !s.is_empty())
                    .map(String::from)
                    .collect(),
            );
        }
    }
    out
}

/// Every `use` statement of the code: (is it `pub use`, its expanded paths, its byte span).
fn use_statements(code: &str) -> Vec<(bool, Vec<Vec<String>>, std::ops::Range<usize>)> {
    let mut out = Vec::new();
    let bytes = code.as_bytes();
    let mut i = 0;
    while let Some(k) = code[i..].find("use ") {
        let at = i + k;
        i = at + 4;
        let before = code[..at].trim_end();
        let starts_item = at == 0
            || !is_ident(bytes[at - 1] as char)
                && (before.is_empty()
                    || before.ends_with(';')
                    || before.ends_with('}')
                    || before.ends_with('{')
                    || before.ends_with(']')
                    || before.ends_with("pub")
                    || before.ends_with(')'));
        if !starts_item {
            continue;
        }
        let public = before.ends_with("pub") || before.ends_with("pub(crate)");
        let Some(end) = code[at..].find(';') else {
            break;
        };
        out.push((
            public,
            expand_use_tree(&code[at + 4..at + end]),
            at..at + end,
        ));
        i = at + end;
    }
    out
}

/// Paths outside `use` statements (blank them first) that start with `crate::`, `super::` or
/// one of `children::`, the file's own child modules.
fn inline_paths(code: &str, children: &[String]) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let starts = ["crate".to_string(), "super".to_string()]
        .into_iter()
        .chain(children.iter().cloned())
        .map(|s| s + "::");
    for start in starts {
        let mut i = 0;
        while let Some(k) = code[i..].find(start.as_str()) {
            let at = i + k;
            i = at + start.len();
            if at > 0 && matches!(code.as_bytes()[at - 1], b':')
                || at > 0 && is_ident(code.as_bytes()[at - 1] as char)
            {
                continue;
            }
            let mut path = Vec::new();
            let mut rest = &code[at..];
            loop {
                let len = rest.find(|c: char| !is_ident(c)).unwrap_or(rest.len());
                if len == 0 {
                    break;
                }
                path.push(rest[..len].to_string());
                rest = &rest[len..];
                match rest.strip_prefix("::") {
                    Some(r) if r.starts_with(is_ident) => rest = r,
                    _ => break,
                }
            }
            out.push(path);
        }
    }
    out
}

/// The library's import graph.
struct Graph {
    files: BTreeMap<Vec<String>, SourceFile>,
}

impl Graph {
    fn load(src: &Path) -> Self {
        let mut paths = Vec::new();
        rust_files(src, &mut paths);
        let files = paths
            .iter()
            // The binary (main.rs and its cli.rs) is a crate of its own on top of the library.
            .filter(|p| !p.ends_with("main.rs") && !p.ends_with("cli.rs"))
            .map(|p| {
                let text = std::fs::read_to_string(p).expect("readable source");
                let module = module_of(src, p);
                let code = strip_test_modules(&strip_comments_and_strings(&text));
                (module.clone(), SourceFile { module, code })
            })
            .collect();
        Self { files }
    }

    /// A path as written in `module`'s file, made absolute (module segments from the crate root).
    fn absolute(&self, module: &[String], path: &[String]) -> Option<Vec<String>> {
        let first = path.first()?;
        let mut base: Vec<String> = match first.as_str() {
            "crate" => Vec::new(),
            "self" => module.to_vec(),
            "super" => {
                let mut m = module.to_vec();
                let mut rest = path;
                while rest.first().is_some_and(|s| s == "super") {
                    m.pop()?;
                    rest = &rest[1..];
                }
                m.extend(rest.iter().cloned());
                return Some(m);
            }
            // A child module named directly (`use track::TargetTrack` in control/mod.rs).
            name => {
                let mut child = module.to_vec();
                child.push(name.to_string());
                if !self.files.contains_key(&child) {
                    return None;
                }
                module.to_vec()
            }
        };
        let skip = usize::from(matches!(first.as_str(), "crate" | "self"));
        base.extend(path[skip..].iter().cloned());
        Some(base)
    }

    /// The file that defines what an absolute path names: the deepest module on the path, or,
    /// where the next segment is an item that module re-exports, the file it re-exports it from.
    fn resolve(&self, path: &[String], depth: usize) -> Option<Vec<String>> {
        let mut module: Vec<String> = Vec::new();
        for segment in path {
            let mut child = module.clone();
            child.push(segment.clone());
            if self.files.contains_key(&child) {
                module = child;
                continue;
            }
            if depth < 8
                && let Some(target) = self.re_export(&module, segment, depth)
            {
                return Some(target);
            }
            break;
        }
        Some(module)
    }

    /// Where `module` re-exports `name` from (`pub use x::Name`, `pub use x::*`), if it does.
    fn re_export(&self, module: &[String], name: &str, depth: usize) -> Option<Vec<String>> {
        let file = self.files.get(module)?;
        for (public, paths, _) in use_statements(&file.code) {
            if !public {
                continue;
            }
            for p in paths {
                let last = p.last()?;
                if last == name || last == "*" {
                    let mut abs = self.absolute(module, &p)?;
                    if last == "*" {
                        abs.pop();
                        abs.push(name.to_string());
                    }
                    let target = self.resolve(&abs, depth + 1)?;
                    if last != "*" || target != *module {
                        return Some(target);
                    }
                }
            }
        }
        None
    }

    /// Per file, the other files its code names.
    fn edges(&self) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
        let mut edges = BTreeMap::new();
        for (module, file) in &self.files {
            let mut targets = BTreeSet::new();
            let uses = use_statements(&file.code);
            let mut rest = file.code.clone();
            for (_, _, span) in &uses {
                rest.replace_range(span.clone(), &" ".repeat(span.len()));
            }
            let children: Vec<String> = self
                .files
                .keys()
                .filter(|m| m.len() == module.len() + 1 && m.starts_with(module))
                .map(|m| m[module.len()].clone())
                .collect();
            let paths = uses
                .into_iter()
                .flat_map(|(_, p, _)| p)
                .chain(inline_paths(&rest, &children));
            for path in paths {
                let Some(abs) = self.absolute(module, &path) else {
                    continue;
                };
                if let Some(target) = self.resolve(&abs, 0)
                    && target != *module
                    && !target.is_empty()
                {
                    targets.insert(target);
                }
            }
            edges.insert(file.module.clone(), targets);
        }
        edges
    }
}

/// Strongly connected components with more than one file (Tarjan), each sorted.
fn cycles(edges: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Vec<Vec<Vec<String>>> {
    struct State<'a> {
        edges: &'a BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        index: BTreeMap<&'a Vec<String>, usize>,
        low: BTreeMap<&'a Vec<String>, usize>,
        stack: Vec<&'a Vec<String>>,
        on_stack: BTreeSet<&'a Vec<String>>,
        next: usize,
        out: Vec<Vec<Vec<String>>>,
    }
    fn visit<'a>(s: &mut State<'a>, v: &'a Vec<String>) {
        s.index.insert(v, s.next);
        s.low.insert(v, s.next);
        s.next += 1;
        s.stack.push(v);
        s.on_stack.insert(v);
        let edges = s.edges;
        for w in edges.get(v).into_iter().flatten() {
            if !edges.contains_key(w) {
                continue;
            }
            if !s.index.contains_key(w) {
                visit(s, w);
                let lw = s.low[w];
                let lv = s.low.get_mut(v).expect("visited");
                *lv = (*lv).min(lw);
            } else if s.on_stack.contains(w) {
                let iw = s.index[w];
                let lv = s.low.get_mut(v).expect("visited");
                *lv = (*lv).min(iw);
            }
        }
        if s.low[v] == s.index[v] {
            let mut component = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                component.push(w.clone());
                if w == v {
                    break;
                }
            }
            if component.len() > 1 {
                component.sort();
                s.out.push(component);
            }
        }
    }
    let mut s = State {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in edges.keys() {
        if !s.index.contains_key(v) {
            visit(&mut s, v);
        }
    }
    s.out
}

fn name(module: &[String]) -> String {
    if module.is_empty() {
        "crate".into()
    } else {
        module.join("::")
    }
}

#[test]
fn the_library_has_no_import_cycle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let graph = Graph::load(&src);
    let edges = graph.edges();
    let found = cycles(&edges);
    let described: Vec<String> = found
        .iter()
        .map(|c| {
            let members: BTreeSet<&Vec<String>> = c.iter().collect();
            let inner: Vec<String> = c
                .iter()
                .flat_map(|m| {
                    edges[m]
                        .iter()
                        .filter(|t| members.contains(t))
                        .map(move |t| format!("{} -> {}", name(m), name(t)))
                })
                .collect();
            inner.join(", ")
        })
        .collect();
    assert!(
        found.is_empty(),
        "{} import cycle(s):\n{}",
        found.len(),
        described.join("\n")
    );
}

#[test]
fn the_checker_finds_a_cycle_and_follows_re_exports() {
    // Two files that import each other, one through its parent's re-export.
    let module = |m: &str| m.split("::").map(String::from).collect::<Vec<_>>();
    let file = |m: &str, code: &str| {
        (
            module(m),
            SourceFile {
                module: module(m),
                code: strip_test_modules(&strip_comments_and_strings(code)),
            },
        )
    };
    let graph = Graph {
        files: [
            file(
                "a",
                "pub mod b; pub mod c; pub use c::Thing; fn f() { c::h(); }",
            ),
            file("a::b", "use super::Thing; // crate::a::c in a comment\n"),
            file("a::c", "pub struct Thing; fn f() { crate::a::b::g(); }"),
            file(
                "d",
                "#[cfg(test)]\nmod tests { use crate::a::b::x; }\nuse crate::a::{b::{self, y}, c};",
            ),
        ]
        .into_iter()
        .collect(),
    };
    let edges = graph.edges();
    assert_eq!(
        edges[&module("a::b")],
        [module("a::c")].into_iter().collect()
    );
    assert_eq!(edges[&module("a")], [module("a::c")].into_iter().collect());
    assert_eq!(
        edges[&module("d")],
        [module("a::b"), module("a::c")].into_iter().collect()
    );
    let found = cycles(&edges);
    assert_eq!(found, vec![vec![module("a::b"), module("a::c")]]);
}
