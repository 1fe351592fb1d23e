//! The layering of src/, measured from its imports (docs/architecture.md): no module depends on
//! itself through others (at every level of the module tree: sibling files, sibling folders, a
//! folder's `mod.rs` and its files), and no layer imports a layer it does not stand on.
//!
//! An import is every path into the crate: `use crate::..`, `use super::..`, `use self::..`, a
//! `use` of a child module by name, the same paths written inline, and `hilewm::..` from the CLI.
//! A path ends at the file that defines the item, following `pub use` re-exports. A re-export
//! is a module's public face, not a use of its code, so it is no edge: a `mod.rs` that defines
//! what its files share and re-exports what they define is no circle. `mod x;` is no import.
//!
//! `cargo test --test layering -- --nocapture` prints every import between layers.
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Layers, each with the top-level modules it holds and the layers it may import.
const LAYERS: &[(&str, &[&str], &[&str])] = &[
    ("numbers", &["", "error", "tensor", "weights", "outfile", "memory"], &[]),
    ("model", &["model"], &["numbers"]),
    ("backend", &["backend"], &["numbers", "model"]),
    ("plan", &["plan"], &["numbers", "model", "backend"]),
    ("env", &["env"], &["numbers"]),
    ("data", &["data"], &["numbers", "env"]),
    ("eval", &["eval"], &["numbers", "model", "backend", "plan", "env", "data"]),
    ("cli", &[], &["numbers", "model", "backend", "plan", "env", "data", "eval"]),
];

/// The library and the binary are two crates; a module is named by its crate and path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Crate {
    Lib,
    Bin,
}

type ModPath = Vec<String>;

#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Node {
    krate: Crate,
    path: ModPath,
}

impl Node {
    fn name(&self) -> String {
        let p = self.path.join("::");
        match (self.krate, p.is_empty()) {
            (Crate::Lib, true) => "lib.rs".into(),
            (Crate::Bin, true) => "main.rs".into(),
            (Crate::Lib, false) => p,
            (Crate::Bin, false) => format!("bin::{p}"),
        }
    }

    fn layer(&self) -> &'static str {
        if self.krate == Crate::Bin {
            return "cli";
        }
        let top = self.path.first().map(String::as_str).unwrap_or("");
        LAYERS.iter().find(|(_, mods, _)| mods.contains(&top)).map(|l| l.0).unwrap_or_else(|| panic!("module {top} is in no layer of LAYERS"))
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Ident(String),
    Path, // `::`
    Punct(char),
}

/// Rust source as identifiers, `::` and punctuation with their lines; comments, strings and
/// char literals are dropped (lifetimes too), so braces count true.
fn lex(src: &str) -> Vec<(Tok, usize)> {
    let c: Vec<char> = src.chars().collect();
    let (mut i, mut line, mut out) = (0, 1, Vec::new());
    let ident_char = |ch: char| ch.is_alphanumeric() || ch == '_';
    let skip_string = |i: &mut usize, line: &mut usize, hashes: Option<usize>| {
        // at the opening quote
        *i += 1;
        while *i < c.len() {
            match (c[*i], hashes) {
                ('\\', None) => *i += 1,
                ('"', None) => break,
                ('"', Some(n)) if c[*i + 1..].iter().take(n).filter(|&&h| h == '#').count() == n => {
                    *i += n;
                    break;
                }
                ('\n', _) => *line += 1,
                _ => {}
            }
            *i += 1;
        }
        *i += 1;
    };
    while i < c.len() {
        let ch = c[i];
        if ch == '\n' {
            line += 1;
            i += 1;
        } else if ch.is_whitespace() {
            i += 1;
        } else if ch == '/' && c.get(i + 1) == Some(&'/') {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if ch == '/' && c.get(i + 1) == Some(&'*') {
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
                    line += (c[i] == '\n') as usize;
                    i += 1;
                }
            }
        } else if ch == '"' {
            skip_string(&mut i, &mut line, None);
        } else if (ch == 'r' || ch == 'b') && !c.get(i.wrapping_sub(1)).is_some_and(|&p| ident_char(p)) && {
            // raw or byte string: r"..", r#".."#, b"..", br#".."#
            let mut j = i + if ch == 'b' && c.get(i + 1) == Some(&'r') { 2 } else { 1 };
            let raw = ch == 'r' || j == i + 2;
            while raw && c.get(j) == Some(&'#') {
                j += 1;
            }
            c.get(j) == Some(&'"') && (raw || j == i + 1)
        } {
            let mut j = i + if ch == 'b' && c.get(i + 1) == Some(&'r') { 2 } else { 1 };
            let raw = ch == 'r' || j == i + 2;
            let start = j;
            while raw && c[j] == '#' {
                j += 1;
            }
            i = j;
            skip_string(&mut i, &mut line, raw.then_some(j - start));
        } else if ch == '\'' || (ch == 'b' && c.get(i + 1) == Some(&'\'')) {
            let q = if ch == 'b' { i + 1 } else { i };
            if c.get(q + 1) == Some(&'\\') {
                let mut j = q + 2;
                while j < c.len() && c[j] != '\'' {
                    j += 1;
                }
                i = j + 1;
            } else if c.get(q + 2) == Some(&'\'') {
                i = q + 3;
            } else {
                i = q + 1; // a lifetime: its name lexes as an identifier, harmless
            }
        } else if ident_char(ch) {
            let s = i;
            while i < c.len() && ident_char(c[i]) {
                i += 1;
            }
            out.push((Tok::Ident(c[s..i].iter().collect()), line));
        } else if ch == ':' && c.get(i + 1) == Some(&':') {
            out.push((Tok::Path, line));
            i += 2;
        } else {
            out.push((Tok::Punct(ch), line));
            i += 1;
        }
    }
    out
}

/// One path into the crate as written: where it was written (the logical module, inline `mod`
/// blocks included), its segments, and the name it binds when it is a `pub use`.
#[derive(Clone, Debug)]
struct Import {
    from: ModPath,
    segs: Vec<String>,
    line: usize,
    /// A `pub use`: the module's public face, followed when resolving, but no edge.
    public: bool,
    reexport: Option<String>,
}

struct File {
    node: Node,
    imports: Vec<Import>,
}

fn ident(t: Option<&(Tok, usize)>) -> Option<&str> {
    match t {
        Some((Tok::Ident(s), _)) => Some(s),
        _ => None,
    }
}

/// The paths of a `use` tree starting at `toks[*i]`, each with the name it binds.
fn use_tree(toks: &[(Tok, usize)], i: &mut usize, prefix: &[String], out: &mut Vec<(Vec<String>, Option<String>)>) {
    let mut segs = prefix.to_vec();
    loop {
        match toks.get(*i).map(|t| &t.0) {
            Some(Tok::Ident(s)) if s == "as" => {
                *i += 1;
                let alias = ident(toks.get(*i)).map(str::to_string);
                *i += 1;
                out.push((segs, alias));
                return;
            }
            Some(Tok::Ident(s)) => {
                segs.push(s.clone());
                *i += 1;
            }
            Some(Tok::Path) => *i += 1,
            Some(Tok::Punct('{')) => {
                *i += 1;
                loop {
                    match toks.get(*i).map(|t| &t.0) {
                        Some(Tok::Punct('}')) => {
                            *i += 1;
                            return;
                        }
                        Some(Tok::Punct(',')) => *i += 1,
                        None => return,
                        _ => {
                            let at = *i;
                            use_tree(toks, i, &segs, out);
                            *i = (*i).max(at + 1);
                        }
                    }
                }
            }
            Some(Tok::Punct('*')) => {
                *i += 1;
                out.push((segs, None));
                return;
            }
            _ => {
                let name = match segs.last().map(String::as_str) {
                    Some("self") => segs.get(segs.len().wrapping_sub(2)).cloned(),
                    other => other.map(str::to_string),
                };
                out.push((segs, name));
                return;
            }
        }
    }
}

/// Every import of one file; `children` are the file modules (to read `use child::X` and
/// `child::f()` as paths into the crate).
fn imports_of(src: &str, node: &Node, is_module: &dyn Fn(&ModPath) -> bool) -> Vec<Import> {
    let toks = lex(src);
    let starts = |s: &str| matches!(s, "crate" | "super" | "self") || (node.krate == Crate::Bin && s == "hilewm");
    let mut scopes: Vec<Option<String>> = Vec::new();
    let mut out = Vec::new();
    let mut i = 0;
    while i < toks.len() {
        let here: ModPath = node.path.iter().cloned().chain(scopes.iter().flatten().cloned()).collect();
        let child = |s: &str| is_module(&here.iter().cloned().chain([s.to_string()]).collect());
        let after_path = i > 0 && toks[i - 1].0 == Tok::Path;
        match &toks[i].0 {
            Tok::Punct('{') => {
                let inline_mod = i >= 2 && ident(toks.get(i - 2)) == Some("mod");
                scopes.push(if inline_mod { ident(toks.get(i - 1)).map(str::to_string) } else { None });
                i += 1;
            }
            Tok::Punct('}') => {
                scopes.pop();
                i += 1;
            }
            Tok::Ident(s) if s == "use" => {
                let public = i >= 1 && ident(toks.get(i - 1)) == Some("pub")
                    || (i >= 4 && toks[i - 1].0 == Tok::Punct(')') && (2..=5).any(|k| i >= k && ident(toks.get(i - k)) == Some("pub")));
                let line = toks[i].1;
                i += 1;
                let mut trees = Vec::new();
                use_tree(&toks, &mut i, &[], &mut trees);
                for (segs, name) in trees {
                    if segs.first().is_some_and(|s| starts(s) || child(s)) {
                        out.push(Import { from: here.clone(), segs, line, public, reexport: if public { name } else { None } });
                    }
                }
            }
            Tok::Ident(s) if !after_path && toks.get(i + 1).map(|t| &t.0) == Some(&Tok::Path) && (starts(s) || child(s)) => {
                let line = toks[i].1;
                let mut segs = vec![s.clone()];
                i += 1;
                while toks.get(i).map(|t| &t.0) == Some(&Tok::Path) {
                    match ident(toks.get(i + 1)) {
                        Some(n) => {
                            segs.push(n.to_string());
                            i += 2;
                        }
                        None => break,
                    }
                }
                out.push(Import { from: here.clone(), segs, line, public: false, reexport: None });
            }
            _ => i += 1,
        }
    }
    out
}

/// The module of every file under `src`: `a.rs` and `a/mod.rs` are `a`; a top-level module
/// that `main.rs` declares (and everything under it) belongs to the binary.
fn read_files(src: &Path) -> Vec<(Node, String, PathBuf)> {
    let mut paths = Vec::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                paths.push(p);
            }
        }
    }
    paths.sort();
    let main = std::fs::read_to_string(src.join("main.rs")).unwrap();
    let main_toks = lex(&main);
    let bin_mods: BTreeSet<String> =
        main_toks.windows(3).filter(|w| w[0].0 == Tok::Ident("mod".into()) && w[2].0 == Tok::Punct(';')).filter_map(|w| ident(Some(&w[1])).map(str::to_string)).collect();
    paths
        .into_iter()
        .map(|p| {
            let rel = p.strip_prefix(src).unwrap();
            let mut path: ModPath = rel.iter().map(|s| s.to_string_lossy().trim_end_matches(".rs").to_string()).collect();
            if matches!(path.last().map(String::as_str), Some("mod" | "lib" | "main")) {
                path.pop();
            }
            let bin = rel == Path::new("main.rs") || path.first().is_some_and(|t| bin_mods.contains(t));
            let text = std::fs::read_to_string(&p).unwrap();
            (Node { krate: if bin { Crate::Bin } else { Crate::Lib }, path }, text, rel.to_path_buf())
        })
        .collect()
}

struct Graph {
    /// edge -> where it was written (file:line `path`), the first few
    edges: BTreeMap<(Node, Node), Vec<String>>,
}

fn build(src: &Path) -> Graph {
    let files_text = read_files(src);
    let modules: BTreeSet<(Crate, ModPath)> = files_text.iter().map(|(n, _, _)| (n.krate, n.path.clone())).collect();
    let mut files = Vec::new();
    let mut inline: BTreeSet<(Crate, ModPath)> = BTreeSet::new();
    let mut rel_of = BTreeMap::new();
    for (node, text, rel) in &files_text {
        let is_module = |p: &ModPath| modules.contains(&(node.krate, p.clone()));
        let imports = imports_of(text, node, &is_module);
        for im in &imports {
            inline.insert((node.krate, im.from.clone()));
        }
        rel_of.insert(node.clone(), rel.display().to_string());
        files.push(File { node: node.clone(), imports });
    }
    // re-exports: (crate, module) -> name -> (written in, path)
    let mut reexports: BTreeMap<(Crate, ModPath), BTreeMap<String, (ModPath, Vec<String>)>> = BTreeMap::new();
    for f in &files {
        for im in &f.imports {
            if let Some(name) = &im.reexport {
                reexports.entry((f.node.krate, im.from.clone())).or_default().insert(name.clone(), (im.from.clone(), im.segs.clone()));
            }
        }
    }
    let known = |k: Crate, p: &ModPath| modules.contains(&(k, p.clone())) || inline.contains(&(k, p.clone()));
    // The file that defines what `segs`, written in module `from` of crate `k`, names.
    fn resolve(
        k: Crate,
        from: &ModPath,
        segs: &[String],
        depth: usize,
        known: &dyn Fn(Crate, &ModPath) -> bool,
        reexports: &BTreeMap<(Crate, ModPath), BTreeMap<String, (ModPath, Vec<String>)>>,
        modules: &BTreeSet<(Crate, ModPath)>,
    ) -> (Crate, ModPath) {
        let (mut k, mut cur) = (k, from.clone());
        for (n, s) in segs.iter().enumerate() {
            match s.as_str() {
                "crate" if n == 0 => cur.clear(),
                "hilewm" if n == 0 => (k, cur) = (Crate::Lib, Vec::new()),
                "self" => {}
                "super" => {
                    cur.pop();
                }
                name => {
                    let next: ModPath = cur.iter().cloned().chain([name.to_string()]).collect();
                    if known(k, &next) {
                        cur = next;
                        continue;
                    }
                    if depth < 8 {
                        if let Some((wfrom, wsegs)) = reexports.get(&(k, cur.clone())).and_then(|m| m.get(name)) {
                            return resolve(k, wfrom, wsegs, depth + 1, known, reexports, modules);
                        }
                    }
                    break;
                }
            }
        }
        while !modules.contains(&(k, cur.clone())) {
            cur.pop(); // an inline module belongs to its file
        }
        (k, cur)
    }
    let mut edges: BTreeMap<(Node, Node), Vec<String>> = BTreeMap::new();
    for f in &files {
        for im in f.imports.iter().filter(|im| !im.public) {
            let (k, p) = resolve(f.node.krate, &im.from, &im.segs, 0, &known, &reexports, &modules);
            let to = Node { krate: k, path: p };
            if to != f.node {
                let at = edges.entry((f.node.clone(), to)).or_default();
                if at.len() < 3 {
                    at.push(format!("{}:{} `{}`", rel_of[&f.node], im.line, im.segs.join("::")));
                }
            }
        }
    }
    Graph { edges }
}

/// Strongly connected components of more than one node (Tarjan).
fn cycles(nodes: &[String], edges: &BTreeSet<(String, String)>) -> Vec<Vec<String>> {
    let idx: BTreeMap<&String, usize> = nodes.iter().enumerate().map(|(i, n)| (n, i)).collect();
    let mut adj = vec![Vec::new(); nodes.len()];
    for (a, b) in edges {
        adj[idx[a]].push(idx[b]);
    }
    struct T {
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        on: Vec<bool>,
        stack: Vec<usize>,
        next: usize,
        out: Vec<Vec<usize>>,
    }
    fn visit(v: usize, adj: &[Vec<usize>], t: &mut T) {
        t.index[v] = Some(t.next);
        t.low[v] = t.next;
        t.next += 1;
        t.stack.push(v);
        t.on[v] = true;
        for &w in &adj[v] {
            match t.index[w] {
                None => {
                    visit(w, adj, t);
                    t.low[v] = t.low[v].min(t.low[w]);
                }
                Some(iw) if t.on[w] => t.low[v] = t.low[v].min(iw),
                _ => {}
            }
        }
        if Some(t.low[v]) == t.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = t.stack.pop() {
                t.on[w] = false;
                comp.push(w);
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                t.out.push(comp);
            }
        }
    }
    let n = nodes.len();
    let mut t = T { index: vec![None; n], low: vec![0; n], on: vec![false; n], stack: Vec::new(), next: 0, out: Vec::new() };
    for v in 0..n {
        if t.index[v].is_none() {
            visit(v, &adj, &mut t);
        }
    }
    t.out.into_iter().map(|c| c.into_iter().map(|i| nodes[i].clone()).rev().collect()).collect()
}

/// Circles at every level of each crate's module tree: for every module M, its own file and
/// the subtrees of its children, tied by the imports between files inside M.
fn all_cycles(g: &Graph) -> Vec<String> {
    let mut parents: BTreeSet<Node> = BTreeSet::new();
    for (a, b) in g.edges.keys() {
        for n in [a, b] {
            for l in 0..=n.path.len() {
                parents.insert(Node { krate: n.krate, path: n.path[..l].to_vec() });
            }
        }
    }
    let mut found = Vec::new();
    for m in &parents {
        let under = |n: &Node| n.krate == m.krate && n.path.starts_with(&m.path);
        let part = |n: &Node| if n.path.len() == m.path.len() { format!("{} (own file)", m.name()) } else { Node { krate: n.krate, path: n.path[..=m.path.len()].to_vec() }.name() };
        let mut edges = BTreeSet::new();
        let mut nodes = BTreeSet::new();
        let mut why: BTreeMap<(String, String), &Vec<String>> = BTreeMap::new();
        for ((a, b), at) in &g.edges {
            if under(a) && under(b) {
                let (pa, pb) = (part(a), part(b));
                if pa != pb {
                    nodes.insert(pa.clone());
                    nodes.insert(pb.clone());
                    why.entry((pa.clone(), pb.clone())).or_insert(at);
                    edges.insert((pa, pb));
                }
            }
        }
        let nodes: Vec<String> = nodes.into_iter().collect();
        for comp in cycles(&nodes, &edges) {
            let set: BTreeSet<&String> = comp.iter().collect();
            let ties: Vec<String> = edges.iter().filter(|(a, b)| set.contains(a) && set.contains(b)).map(|(a, b)| format!("    {a} -> {b}: {}", why[&(a.clone(), b.clone())].join(", "))).collect();
            found.push(format!("circle {}:\n{}", comp.join(" <-> "), ties.join("\n")));
        }
    }
    found
}

fn upward(g: &Graph) -> Vec<String> {
    let allowed = |from: &str, to: &str| from == to || LAYERS.iter().find(|l| l.0 == from).is_some_and(|l| l.2.contains(&to));
    g.edges
        .iter()
        .filter(|((a, b), _)| !allowed(a.layer(), b.layer()))
        .map(|((a, b), at)| format!("{} ({}) imports {} ({}): {}", a.name(), a.layer(), b.name(), b.layer(), at.join(", ")))
        .collect()
}

#[test]
fn src_has_no_import_circles_and_no_import_against_the_layers() {
    let g = build(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    let mut between: BTreeMap<(&str, &str), usize> = BTreeMap::new();
    for (a, b) in g.edges.keys() {
        if a.layer() != b.layer() {
            *between.entry((a.layer(), b.layer())).or_default() += 1;
        }
    }
    println!("{} imports between files; between layers (file pairs):", g.edges.len());
    for ((a, b), n) in &between {
        println!("  {a} -> {b}: {n}");
    }
    let circles = all_cycles(&g);
    let up = upward(&g);
    for c in &circles {
        println!("{c}");
    }
    for u in &up {
        println!("{u}");
    }
    assert!(circles.is_empty() && up.is_empty(), "{} import circles and {} imports against the layers:\n{}\n{}", circles.len(), up.len(), circles.join("\n"), up.join("\n"));
}

/// The checker itself on hand-written sources: paths in every form are read, strings and
/// comments are not.
#[test]
fn imports_are_read_from_every_form_of_path() {
    let src = r####"
        //! use crate::nope::A;
        use crate::a::{b::{self, C}, d as e};
        pub use super::f::*;
        use child::G;
        fn x() { let s = "crate::nope::B {"; let r = r#"super::nope"#; let c = '{'; crate::h::i(); }
        fn y<'a>(v: &'a str) -> std::io::Result<()> { child::j(); Ok(()) }
        #[cfg(test)]
        mod tests { use super::*; }
    "####;
    let node = Node { krate: Crate::Lib, path: vec!["m".into()] };
    let is_module = |p: &ModPath| p == &vec!["m".to_string(), "child".to_string()];
    let got: Vec<(String, String)> = imports_of(src, &node, &is_module).into_iter().map(|i| (i.from.join("::"), i.segs.join("::"))).collect();
    let want: Vec<(String, String)> = [
        ("m", "crate::a::b::self"),
        ("m", "crate::a::b::C"),
        ("m", "crate::a::d"),
        ("m", "super::f"),
        ("m", "child::G"),
        ("m", "crate::h::i"),
        ("m", "child::j"),
        ("m::tests", "super"),
    ]
    .into_iter()
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .collect();
    assert_eq!(got, want);
}
