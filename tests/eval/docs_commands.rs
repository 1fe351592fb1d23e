//! Every `hilewm ...` command quoted in README.md and docs/ names a subcommand that exists and
//! only flags that subcommand takes, so a doc example cannot rot silently when a flag is
//! renamed (`--adapter`, `--h_h`). Commands are read from code blocks (with `\` continuation
//! lines joined) and inline code; `[--flag X]` and `a|b` usage forms count as their flags.
use super::reliability::hilewm;
use std::collections::HashMap;
use std::path::Path;

/// Every `hilewm ...` command of a markdown text.
fn commands(md: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_block = false;
    let mut pending = String::new();
    for line in md.lines() {
        if line.trim_start().starts_with("```") {
            in_block = !in_block;
            continue;
        }
        if in_block {
            let l = line.trim();
            if !pending.is_empty() || l.starts_with("hilewm ") {
                pending.push_str(l.trim_end_matches('\\'));
                pending.push(' ');
                if !l.ends_with('\\') {
                    out.push(std::mem::take(&mut pending));
                }
            }
            continue;
        }
        // Inline code spans.
        for (i, span) in line.split('`').enumerate() {
            if i % 2 == 1 && span.starts_with("hilewm ") {
                out.push(span.to_string());
            }
        }
    }
    out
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
    let mut files = vec![root.join("README.md")];
    let mut docs: Vec<_> = std::fs::read_dir(root.join("docs")).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "md")).collect();
    docs.sort();
    files.extend(docs);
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
