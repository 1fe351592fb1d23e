//! Every `hilewm ...` command quoted in README.md and docs/ names a subcommand that exists and
//! only flags that subcommand takes, so a doc example cannot rot silently when a flag is
//! renamed (`--adapter`, `--h_h`); `docs_run` runs them. Commands are read from code blocks (with `\` continuation
//! lines joined) and inline code; `[--flag X]` and `a|b` usage forms count as their flags.
use super::reliability::hilewm;
use std::collections::HashMap;
use std::path::Path;

/// One `hilewm ...` command quoted in a markdown text, at its (first) line; or, with `setup`,
/// a code block's `mkdir` line, which the commands after it rely on.
pub(super) struct Quoted {
    pub(super) line: usize,
    pub(super) text: String,
    pub(super) setup: Option<String>,
}

/// Every `hilewm ...` command of a markdown text (`cargo run --release -- ...` counts as one),
/// with the `mkdir` lines of its code blocks.
pub(super) fn quoted_commands(md: &str) -> Vec<Quoted> {
    let mut out = Vec::new();
    let mut in_block = false;
    let (mut pending, mut start) = (String::new(), 0);
    let mut prose: Vec<(usize, &str)> = Vec::new();
    for (n, line) in md.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            in_block = !in_block;
            out.extend(inline_commands(&std::mem::take(&mut prose)));
            continue;
        }
        if in_block {
            let l = line.trim();
            if pending.is_empty() && l.starts_with("mkdir ") {
                out.push(Quoted { line: n + 1, text: l.to_string(), setup: Some(l.to_string()) });
            }
            if !pending.is_empty() || l.starts_with("hilewm ") || l.starts_with("cargo run --release -- ") {
                if pending.is_empty() {
                    start = n + 1;
                }
                pending.push_str(l.trim_end_matches('\\'));
                pending.push(' ');
                if !l.ends_with('\\') {
                    out.push(Quoted { line: start, text: std::mem::take(&mut pending), setup: None });
                }
            }
            continue;
        }
        prose.push((n + 1, line));
        if line.trim().is_empty() {
            out.extend(inline_commands(&std::mem::take(&mut prose)));
        }
    }
    out.extend(inline_commands(&prose));
    out.sort_by_key(|q| q.line);
    out
}

/// The `hilewm ...` inline code spans of a paragraph's lines (a span may wrap a line).
fn inline_commands(lines: &[(usize, &str)]) -> Vec<Quoted> {
    let mut text = String::new();
    let mut starts = Vec::new();
    for (n, l) in lines {
        starts.push((text.len(), *n));
        text.push_str(l);
        text.push(' ');
    }
    let line_at = |offset: usize| starts.iter().rev().find(|(o, _)| *o <= offset).map_or(0, |(_, n)| *n);
    let mut offset = 0;
    let mut out = Vec::new();
    for (i, span) in text.split('`').enumerate() {
        if i % 2 == 1 && span.starts_with("hilewm ") {
            out.push(Quoted { line: line_at(offset), text: span.trim_end().to_string(), setup: None });
        }
        offset += span.len() + 1;
    }
    out
}

/// The `hilewm ...` commands of a markdown text.
fn commands(md: &str) -> Vec<String> {
    quoted_commands(md).into_iter().filter(|q| q.setup.is_none()).map(|q| q.text.replacen("cargo run --release -- ", "hilewm ", 1)).collect()
}

/// README.md and docs/*.md, in order.
pub(super) fn doc_files() -> Vec<std::path::PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut docs: Vec<_> = std::fs::read_dir(root.join("docs")).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "md")).collect();
    docs.sort();
    std::iter::once(root.join("README.md")).chain(docs).collect()
}

/// The subcommand and the flags of one command (none after a bare `--`, which passes the rest on).
fn parse(cmd: &str) -> Option<(String, Vec<String>)> {
    let cleaned = cmd.replace(['[', ']', '(', ')'], " ").replace("\\|", " ").replace('|', " ");
    let mut words = cleaned.split_whitespace().skip_while(|w| *w != "hilewm").skip(1);
    let sub = words.next()?.trim_end_matches(',').to_string();
    if !sub.chars().all(|c| c.is_ascii_lowercase() || c == '-') {
        return None;
    }
    let flags = words
        .take_while(|w| *w != "--")
        .filter(|w| w.starts_with("--") && w.len() > 2)
        .map(|w| w.split('=').next().unwrap().trim_end_matches([',', '.', ';', ':']).to_string())
        .collect();
    Some((sub, flags))
}

/// Subcommands of the `gpu` cargo feature (`src/cli/gpu.rs`).
const GPU_ONLY: [&str; 3] = ["info", "profile", "parity"];

#[test]
fn every_documented_command_names_real_subcommands_and_flags() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let files = doc_files();
    let mut help: HashMap<String, (bool, String)> = HashMap::new();
    let (mut checked, mut problems) = (0, Vec::new());
    for f in &files {
        let md = std::fs::read_to_string(f).unwrap();
        for cmd in commands(&md) {
            let Some((sub, flags)) = parse(&cmd) else { continue };
            // The adapter commands exist only in the build with the `gpu` feature.
            if !cfg!(feature = "gpu") && GPU_ONLY.contains(&sub.as_str()) {
                continue;
            }
            let (ok, text) = help.entry(sub.clone()).or_insert_with(|| hilewm(&[&sub, "--help"])).clone();
            checked += 1;
            let name = f.strip_prefix(root).unwrap().display();
            if !ok {
                problems.push(format!("{name}: `{cmd}`: no subcommand '{sub}'"));
                continue;
            }
            for flag in flags {
                let known = text.contains(&format!("{flag} ")) || text.contains(&format!("{flag}\n")) || text.contains(&format!("{flag},")) || text.contains(&format!("{flag}=")) || text.contains(&format!("{flag}<"));
                if !known {
                    problems.push(format!("{name}: `{}`: '{sub}' takes no {flag}", cmd.trim()));
                }
            }
        }
    }
    assert!(checked > 40, "only {checked} documented commands found");
    assert!(problems.is_empty(), "{} documented commands that would not parse:\n{}", problems.len(), problems.join("\n"));
}

#[test]
fn commands_are_read_from_blocks_and_inline_code() {
    let md = "Run `hilewm eval --variant flat` or\n```sh\nhilewm sweep g \\\n    --out r.jsonl\n```\n";
    assert_eq!(commands(md), vec!["hilewm eval --variant flat".to_string(), "hilewm sweep g  --out r.jsonl ".to_string()]);
    assert_eq!(parse("hilewm slurm G --shards N [--submit] -- --set x=1"), Some(("slurm".into(), vec!["--shards".into(), "--submit".into()])));
    assert_eq!(parse("hilewm bench [--backend cpu\\|gpu]").unwrap().1, vec!["--backend".to_string()]);
}
