//! Every `hilewm ...` command quoted in README.md and docs/ runs, on tiny models and budgets,
//! so a doc example cannot break silently (issue 35, item 5).
//!
//! How a quoted command is made runnable, changing only what a test must:
//! - `cargo run --release -- ARGS` is `hilewm ARGS` (the built binary is on PATH).
//! - A usage synopsis loses its optional `[...]` groups and takes the first of `a\|b`; each
//!   CAPITAL placeholder (`W`, `GRID`, `R.jsonl`, ...) becomes a tiny file or a small value
//!   ([`Sandbox::placeholder`]); an unknown one fails the test, naming it.
//! - Sizes shrink: `--episodes`, `--seeds`, `--pairs`, `--picture-rows`, `--shards`, `--envs`
//!   ([`shrink`]); `eval` and `sweep` get a 2-step budget and solvers of a few samples and one
//!   iteration (`--set`, chosen from the resolved config, [`budget_sets`]); commands that
//!   default to the shipped or published-size models get the tiny model and dataset.
//! - A sweep of more than 6 cells (a built-in grid) runs every n-th cell, `--shard 0/n`.
//! - `bench` measures a few samples of one iteration at 1 and 2 envs; on the CPU it runs its own
//!   `--solves-only` (its other figures are fixed-time measurements, half a minute).
//! - `slurm --submit` runs without `--submit` (no Slurm here).
//! Not run (their subcommand and flags are still checked by `docs_commands`): a bare mention
//! (`hilewm eval`), a command whose arguments are elided (`...`), and the adapter commands in
//! the build without the `gpu` feature; in that build a command that finds no adapter (or no
//! shader-f16), or a `--precision bf16` run on a CPU without AVX512-BF16, is reported as skipped
//! with its reason. Each doc file runs in its own fresh folder, its commands in order (a block's
//! `mkdir` lines too), as a reader would paste them.
use super::docs_commands::{doc_files, quoted_commands, Quoted};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The tiny inputs every command may name, in one temporary folder.
struct Sandbox {
    root: PathBuf,
    bin: PathBuf,
    model: String,
    dataset: String,
    grid: String,
    results: String,
    actions: String,
    inputs: String,
    decoder: String,
}

/// A state for `--state` (agent x, y, block x, y, angle, velocities).
const STATE: &str = "\"200,300,256,256,0.5,0,0\"";

impl Sandbox {
    fn new() -> Sandbox {
        let root = std::env::temp_dir().join(format!("hilewm-docs-run-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let bin = root.join("bin");
        std::fs::create_dir_all(&bin).unwrap();
        std::os::unix::fs::symlink(env!("CARGO_BIN_EXE_hilewm"), bin.join("hilewm")).unwrap();
        let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny");
        let path = |n: &str| root.join(n).to_str().unwrap().to_string();
        let s = Sandbox {
            model: fixtures.join("model.safetensors").to_str().unwrap().to_string(),
            inputs: fixtures.join("inputs.safetensors").to_str().unwrap().to_string(),
            decoder: fixtures.with_file_name("tiny-decoder").join("model.safetensors").to_str().unwrap().to_string(),
            dataset: path("ds.safetensors"),
            grid: path("grid.toml"),
            results: path("R.jsonl"),
            actions: path("A.safetensors"),
            root,
            bin,
        };
        s.sh(&s.root, &format!("hilewm collect --episodes 6 --seed 1 --out {}", s.dataset)).unwrap();
        let grid = "name = \"docs\"\nseeds = [42, 43]\nepisodes = 1\n\n[[cell]]\npreset = \"pusht-d25-flat-h5-r5\"\nvariant = \"flat\"\n\
                    set = [\"budget=2\", \"low.cem.samples=4\", \"low.cem.iterations=1\", \"low.cem.topk=2\"]\n";
        std::fs::write(&s.grid, grid).unwrap();
        s.sh(&s.root, &format!("hilewm sweep {} --weights {} --dataset {} --threads 1 --out {}", s.grid, s.model, s.dataset, s.results)).unwrap();
        write_actions(&s.actions);
        s
    }

    /// Runs `cmd` with `sh` in `dir`, the built hilewm first on PATH: Err(its output) on failure.
    fn sh(&self, dir: &Path, cmd: &str) -> Result<String, String> {
        let path = format!("{}:{}", self.bin.display(), std::env::var("PATH").unwrap_or_default());
        let o = Command::new("sh").arg("-c").arg(cmd).current_dir(dir).env("PATH", path).env("RUST_BACKTRACE", "0").output().unwrap();
        let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        if o.status.success() {
            Ok(text)
        } else {
            Err(text)
        }
    }

    /// The value of a synopsis placeholder after `flag` (None: unknown placeholder).
    fn placeholder(&self, flag: &str, word: &str) -> Option<String> {
        let v = match word {
            "W" | "HILEWM" | "LEWM" | "hilewm.safetensors" | "lewm.safetensors" => self.model.clone(),
            "D" | "DATASET" | "eval.safetensors" => self.dataset.clone(),
            "VQ_MODEL" => format!("{}/tests/fixtures/tiny-vq/model.safetensors", env!("CARGO_MANIFEST_DIR")),
            "IN" => self.inputs.clone(),
            "DEC" | "DECODER" => self.decoder.clone(),
            "V" if flag == "--variant" => "flat".into(),
            "P" if flag == "--preset" => "pusht-d25".into(),
            "K=V" => "retire_solved=true".into(),
            "GRID" => self.grid.clone(),
            "R.jsonl" if flag == "--out" => "r.jsonl".into(),
            "R.jsonl" | "R.jsonl..." | "FILES..." => self.results.clone(),
            "NAME" if flag == "--preset" => "pusht-d25".into(),
            "A.safetensors" => self.actions.clone(),
            "SWEEP_ARGS" => format!("--weights {} --dataset {}", self.model, self.dataset),
            "\"x,y,bx,by,angle,vx,vy\"" | "\"...\"" => STATE.to_string(),
            // Outputs: a name in the doc file's own folder.
            "OUT" | "F" | "F.safetensors" | "S.safetensors" | "OUT.png" | "P.png" | "DIR" => word.to_lowercase(),
            "N" => "2".into(),
            "S" => "0".into(),
            "K" => "1".into(),
            "P" if flag == "--image-size" => "32".into(),
            _ => return None,
        };
        Some(v)
    }
}

/// A 6-step `actions` [6,2] file for `hilewm sim`.
fn write_actions(path: &str) {
    let data: Vec<u8> = [0.1f32, 0.2, -0.1, 0.3, 0.0, 0.1, 0.2, -0.2, 0.1, 0.1, 0.0, 0.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![6, 2], &data).unwrap();
    safetensors::serialize_to_file([("actions", view)], None, Path::new(path)).unwrap();
}

/// Why a quoted command is not run, or None.
fn not_run(words: &[String]) -> Option<&'static str> {
    // `hilewm info` alone is a command; `hilewm eval` alone names the subcommand.
    if words.len() < 3 && words.get(1).is_none_or(|w| w != "info") {
        return Some("a bare mention of the subcommand");
    }
    if words.iter().any(|w| w == "..." || w == "ARGS") {
        return Some("its arguments are elided");
    }
    None
}

/// Drops optional `[...]` groups and takes the first alternative of `a\|b`.
fn synopsis_to_command(cmd: &str) -> String {
    let (mut out, mut depth) = (String::new(), 0usize);
    for c in cmd.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth = depth.saturating_sub(1),
            _ if depth == 0 => out.push(c),
            _ => {}
        }
    }
    out.split_whitespace().map(|w| w.split("\\|").next().unwrap()).collect::<Vec<_>>().join(" ")
}

/// Whether a word is a synopsis placeholder: capitals (with digits, `_`, a file extension or a
/// trailing `...`), or a quoted field list.
fn is_placeholder(w: &str) -> bool {
    let stem = w.trim_end_matches("...").split('.').next().unwrap_or("");
    let capitals = !stem.is_empty() && stem.chars().all(|c| c.is_ascii_uppercase() || c == '_' || c.is_ascii_digit()) && stem.chars().next().unwrap().is_ascii_uppercase();
    capitals || w == "\"x,y,bx,by,angle,vx,vy\"" || w == "\"...\""
}

/// Sizes made small: (flag, value) rewrites of the quoted command's own values (`sub`'s).
fn shrink(sub: &str, flag: &str, value: &str) -> Option<String> {
    let v = match flag {
        // A random model of the published size is minutes on lavapipe: the tiny preset's.
        "--preset" if matches!(sub, "parity" | "bench") => "tiny".to_string(),
        "--episodes" | "--pairs" | "--picture-rows" | "--high-envs" => "2".to_string(),
        "--shards" => value.parse::<usize>().map_or(value.to_string(), |n| n.min(2).to_string()),
        "--envs" => "1,2".to_string(),
        "--seeds" => value.split(',').next().unwrap().to_string(),
        "--size" => "64".to_string(),
        "--samples" | "--high-samples" if sub == "bench" => "8".to_string(),
        "--iterations" if sub == "bench" => "1".to_string(),
        _ => return None,
    };
    Some(v)
}

/// The runnable form of one quoted command, or why it is not run.
fn instantiate(s: &Sandbox, dir: &Path, text: &str) -> Result<String, String> {
    let text = text.trim().replacen("cargo run --release -- ", "hilewm ", 1);
    let cmd = synopsis_to_command(&text);
    let raw: Vec<String> = text.split_whitespace().map(String::from).collect();
    if let Some(why) = not_run(&raw) {
        return Err(format!("not run: {why}"));
    }
    let sub = raw[1].clone();
    let mut words: Vec<String> = Vec::new();
    for w in cmd.split_whitespace() {
        let flag = words.last().cloned().unwrap_or_default();
        if w == "--submit" {
            continue;
        }
        if let Some(v) = s.placeholder(&flag, w) {
            words.push(v);
        } else if is_placeholder(w) {
            return Err(format!("unknown placeholder {w}: give it a value in docs_run.rs's Sandbox::placeholder"));
        } else {
            words.push(shrink(&sub, &flag, w).unwrap_or_else(|| w.to_string()));
        }
    }
    let has = |f: &str| words.iter().any(|w| w == f);
    let mut extra: Vec<String> = Vec::new();
    // The shipped (or published-size random) models make a command minutes long: the tiny one.
    let learned = !has("--simulator") || has("--latent-cost");
    if sub == "parity" && !has("--preset") {
        extra.extend(["--preset".into(), "tiny".into()]);
    }
    if sub == "bench" {
        for (flag, v) in [("--envs", "1,2"), ("--samples", "8"), ("--iterations", "1"), ("--images", "2")] {
            if !has(flag) {
                extra.extend([flag.to_string(), v.to_string()]);
            }
        }
        // The CPU's GEMM ceiling, encoder and predictor figures are fixed-time measurements
        // (half a minute here): its own --solves-only leaves them out.
        if !has("--backend") || words.iter().any(|w| w == "cpu") {
            extra.push("--solves-only".into());
        }
    }
    if sub == "diagnose" {
        if !has("--pairs") {
            extra.extend(["--pairs".into(), "2".into()]);
        }
        extra.extend(["high.solver.samples=4", "high.solver.iterations=1", "high.solver.topk=2"].iter().flat_map(|v| ["--set".to_string(), v.to_string()]));
    }
    if matches!(sub.as_str(), "eval" | "sweep" | "bench" | "diagnose" | "report") && learned && !has("--weights") && !has("--dry-run") && !has("--list-presets") && !has("--list") {
        extra.extend(["--weights".into(), s.model.clone()]);
    }
    if matches!(sub.as_str(), "eval" | "sweep" | "diagnose") && !has("--dataset") && !has("--list-presets") && !has("--list") {
        extra.extend(["--dataset".into(), s.dataset.clone()]);
    }
    if matches!(sub.as_str(), "eval" | "sweep") && !has("--dry-run") && !has("--list-presets") && !has("--list") {
        if !has("--episodes") {
            extra.extend(["--episodes".into(), "1".into()]);
        }
        if sub == "sweep" && !has("--seeds") {
            extra.extend(["--seeds".into(), "42".into()]);
        }
        let probe = format!("{} {} --dry-run", join_before_pipe(&words), extra.join(" "));
        let resolved = s.sh(dir, &probe).map_err(|e| format!("its --dry-run failed: {e}"))?;
        extra.extend(budget_sets(&resolved, sub == "sweep"));
        if sub == "sweep" && !has("--shard") {
            extra.extend(few_cells(&resolved));
        }
    }
    Ok(insert_before_pipe(&words, &extra))
}

/// The words up to a shell pipe (the hilewm command itself).
fn join_before_pipe(words: &[String]) -> String {
    words.iter().take_while(|w| *w != "|" && !w.starts_with('#')).cloned().collect::<Vec<_>>().join(" ")
}

/// `words` with `extra` after the hilewm command's own words (before a pipe or a comment).
fn insert_before_pipe(words: &[String], extra: &[String]) -> String {
    let at = words.iter().position(|w| w == "|" || w.starts_with('#')).unwrap_or(words.len());
    let mut all = words[..at].to_vec();
    all.extend_from_slice(extra);
    all.extend_from_slice(&words[at..]);
    all.join(" ")
}

/// `--set`s for a 2-step budget and solvers of a few samples and one iteration, for the solvers
/// the resolved config (eval's TOML, or sweep's cell list) shows: a `--set` of a solver a cell
/// does not run is refused, so only those every cell runs are set.
fn budget_sets(resolved: &str, sweep: bool) -> Vec<String> {
    let mut sets = vec!["budget=2"];
    let low_cem = if sweep { resolved.lines().filter(|l| l.starts_with("todo ") || l.starts_with("done ")).all(|l| l.contains("; cem ") || l.contains("low cem ")) } else { resolved.contains("[low.cem]") };
    if low_cem {
        sets.extend(["low.cem.samples=4", "low.cem.iterations=1", "low.cem.topk=2"]);
    }
    if !sweep && resolved.contains("[high.solver]") {
        sets.extend(["high.solver.samples=4", "high.solver.iterations=1", "high.solver.topk=2"]);
    }
    sets.iter().flat_map(|s| ["--set".to_string(), s.to_string()]).collect()
}

/// A sweep of more than [`MAX_CELLS`] cells runs every n-th of them (`--shard 0/n`): the
/// built-in grids' 54 cells a seed are a minute and a half even on the tiny model.
fn few_cells(resolved: &str) -> Vec<String> {
    let cells = resolved.lines().filter(|l| l.starts_with("todo ") || l.starts_with("done ")).count();
    if cells <= MAX_CELLS {
        return Vec::new();
    }
    vec!["--shard".into(), format!("0/{}", cells.div_ceil(MAX_CELLS))]
}

const MAX_CELLS: usize = 6;

/// Why a failed run is a skip on this machine (no adapter, no bf16 CPU), or None.
fn skip_reason(cmd: &str, output: &str) -> Option<String> {
    if output.contains('*') && output.contains("No such file or directory") {
        return Some(format!("its input pattern matches no file (made by Slurm tasks, which do not run here): {}", output.lines().last().unwrap_or("")));
    }
    let needs_gpu = cmd.contains("--backend gpu") || ["info", "profile", "parity"].iter().any(|s| cmd.starts_with(&format!("hilewm {s}")));
    if needs_gpu && (output.contains("adapter") || output.contains("shader-f16")) {
        return Some(format!("needs a GPU adapter this machine lacks: {}", output.lines().last().unwrap_or("")));
    }
    if cmd.contains("--precision bf16") && output.contains("AVX512-BF16") {
        return Some("needs a CPU with AVX512-BF16".into());
    }
    None
}

#[test]
fn every_documented_command_runs_on_tiny_models() {
    let s = Sandbox::new();
    let (mut ran, mut problems) = (0, Vec::new());
    for file in doc_files() {
        let name = file.strip_prefix(env!("CARGO_MANIFEST_DIR")).unwrap().display().to_string();
        let dir = s.root.join(name.replace('/', "_"));
        std::fs::create_dir_all(&dir).unwrap();
        for Quoted { line, text, setup } in quoted_commands(&std::fs::read_to_string(&file).unwrap()) {
            if let Some(mkdir) = setup {
                s.sh(&dir, &mkdir).unwrap();
                continue;
            }
            let gpu_only = ["info", "profile", "parity"].iter().any(|g| text.trim().starts_with(&format!("hilewm {g}"))) || text.contains("--backend gpu");
            if gpu_only && !cfg!(feature = "gpu") {
                continue;
            }
            let cmd = match instantiate(&s, &dir, &text) {
                Ok(c) => c,
                Err(why) if why.starts_with("not run") => continue,
                Err(why) => {
                    problems.push(format!("{name}:{line}: `{}`: {why}", text.trim()));
                    continue;
                }
            };
            ran += 1;
            if let Err(out) = s.sh(&dir, &cmd) {
                match skip_reason(&cmd, &out) {
                    Some(why) => eprintln!("{name}:{line}: skipped `{}`: {why}", text.trim()),
                    None => problems.push(format!("{name}:{line}: `{}`\n  ran: {cmd}\n  {}", text.trim(), out.trim_end().replace('\n', "\n  "))),
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&s.root);
    eprintln!("{ran} documented commands ran");
    assert!(ran > 30, "only {ran} documented commands ran");
    assert!(problems.is_empty(), "{} documented commands failed:\n{}", problems.len(), problems.join("\n"));
}

#[test]
fn synopses_become_commands() {
    assert_eq!(synopsis_to_command("hilewm report R.jsonl... [--video CELL:EPS [--keep-videos]] [--picture P.png]"), "hilewm report R.jsonl...");
    assert_eq!(synopsis_to_command("hilewm init-random --preset lewm-pusht\\|hilewm-pusht\\|tiny --seed S"), "hilewm init-random --preset lewm-pusht --seed S");
    assert!(is_placeholder("R.jsonl...") && is_placeholder("SWEEP_ARGS") && is_placeholder("OUT.png") && !is_placeholder("pusht-d25") && !is_placeholder("2/8"));
    assert_eq!(shrink("sweep", "--seeds", "42,0"), Some("42".into()));
    assert_eq!(shrink("slurm", "--shards", "64"), Some("2".into()));
    assert_eq!(shrink("parity", "--preset", "hilewm-pusht"), Some("tiny".into()));
    let cells = "todo a pusht-d25 h=5 r=5; cem 300x30 k30; f32\ntodo b x h_h=1; high cem 900x20 k10 / low mppi 100x5; f32\n";
    assert_eq!(budget_sets(cells, true), ["--set", "budget=2"]);
    assert_eq!(insert_before_pipe(&["hilewm".into(), "sweep".into(), "|".into(), "head".into()], &["--x".into()]), "hilewm sweep --x | head");
}
