//! `hilewm report --representation` on tiny cells: a continuous tiny model stamped as trained
//! on fixed-stride waypoints (stride-d8: the tiny preset's d_l is 8) with one cell at d = 50, the
//! VQ fixture (16 codes) stamped with random sorted ones (vq16) with one cell at d = 75, and a
//! simulator cell of the stride cell's protocol for the ceiling. The stride model has a second
//! cell (a larger low-level CEM) with one episode marked solved by hand, so the table must pick
//! it as the variant's best row and print its hand-computed interval (random models solve none).
use super::reliability::{hilewm, setup};
use hilewm::eval::report::Estimate;
use hilewm::weights::TensorFile;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const LOW: [&str; 4] = ["--set", "low.cem.samples=8", "--set", "low.cem.topk=2"];

struct Cells {
    dir: PathBuf,
    stride_model: String,
    stride: String,
    /// The second stride cell, episode 1 marked solved.
    stride_best: String,
    vq: String,
    sim: String,
}

/// `src` with `train_high.py`'s metadata naming `waypoints`, written to `out`.
fn stamped(src: &str, out: &Path, waypoints: &str) -> String {
    let mut f = TensorFile::read(src).unwrap();
    f.metadata.insert("hilewm_train".into(), serde_json::json!({ "high_step": 0, "waypoints": waypoints }).to_string());
    f.write(out).unwrap();
    out.to_str().unwrap().to_string()
}

/// One eval cell (2 episodes, low-level CEM 8 x `iterations`) into `out`.
fn eval(out: &str, iterations: &str, args: &[&str]) {
    let base = ["eval", "--dataset", &setup().dataset, "--episodes", "2", "--threads", "1", "--out", out, "--set", iterations];
    let (ok, text) = hilewm(&[&base[..], &LOW[..], args].concat());
    assert!(ok, "{text}");
}

const SMALL_HIGH: [&str; 8] = ["--set", "high.solver.samples=8", "--set", "high.solver.iterations=1", "--set", "high.solver.topk=2", "--set", "high.solver.bank_size=32"];

/// The stride cells' eval arguments on `model` (besides the low level's iterations).
fn stride_args(model: &str) -> Vec<&str> {
    [&["--weights", model, "--variant", "hilewm-c", "--preset", "pusht-d50-staged"][..], &SMALL_HIGH[..]].concat()
}

fn cells() -> &'static Cells {
    static C: OnceLock<Cells> = OnceLock::new();
    C.get_or_init(|| {
        let dir = setup().dir.join("repr");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = |n: &str| dir.join(n).to_str().unwrap().to_string();
        let stride_model = stamped(&setup().model, &dir.join("stride-d8.safetensors"), "fixed_stride");
        let vq_model = stamped(&format!("{}/tests/fixtures/tiny-vq/model.safetensors", env!("CARGO_MANIFEST_DIR")), &dir.join("vq16.safetensors"), "random_sorted");
        let (stride, second, vq, sim) = (path("stride-d8.jsonl"), path("stride-d8-8x2.jsonl"), path("vq16.jsonl"), path("sim.jsonl"));
        let stride_args = stride_args(&stride_model);
        eval(&stride, "low.cem.iterations=1", &stride_args);
        eval(&second, "low.cem.iterations=2", &stride_args);
        let discrete = ["--set", "high.solver.kind=discrete", "--set", "high.solver.source=bank"];
        eval(&vq, "low.cem.iterations=1", &[&["--weights", &vq_model, "--variant", "hilewm", "--preset", "pusht-d75-staged"][..], &SMALL_HIGH[..], &discrete[..]].concat());
        eval(&sim, "low.cem.iterations=1", &["--simulator", "--variant", "oracle", "--preset", "pusht-d50-staged"]);
        let stride_best = solved(&second, &path("stride-d8-8x2-solved.jsonl"), 1, 40);
        Cells { dir, stride_model, stride, stride_best, vq, sim }
    })
}

/// A copy of one-cell results file `src` as `out`, its `episode` marked solved at env step
/// `step` (its summary kept in agreement, as the reader checks).
fn solved(src: &str, out: &str, episode: usize, step: u64) -> String {
    let text = std::fs::read_to_string(src).unwrap();
    let (head, rec) = text.trim_end().split_once('\n').unwrap();
    let mut rec: serde_json::Value = serde_json::from_str(rec).unwrap();
    let r = &mut rec["result"];
    r["records"][episode]["success"] = true.into();
    r["records"][episode]["first_success_step"] = step.into();
    let k = r["records"].as_array().unwrap().iter().filter(|e| e["success"] == true).count();
    let n = r["records"].as_array().unwrap().len();
    r["summary"]["successes"] = k.into();
    r["summary"]["success_rate"] = (100.0 * k as f64 / n as f64).into();
    std::fs::write(out, format!("{head}\n{rec}\n")).unwrap();
    out.to_string()
}

/// (successes, episodes) of a one-cell results file, from its episode records.
fn counts(path: &str) -> (usize, usize) {
    let text = std::fs::read_to_string(path).unwrap();
    let rec: serde_json::Value = serde_json::from_str(text.lines().nth(1).unwrap()).unwrap();
    let eps = rec["result"]["records"].as_array().unwrap();
    (eps.iter().filter(|e| e["success"] == true).count(), eps.len())
}

/// The table's text for a cell of k of n successes (one seed: Wilson's interval).
fn success(path: &str) -> String {
    let (k, n) = counts(path);
    let e = Estimate::of(&[100.0 * k as f64 / n as f64], k, n);
    format!("{:.1} ({k} / {n}) [{:.1}, {:.1}] (wilson)", e.mean, e.ci.0, e.ci.1)
}

/// `hilewm report --representation FILES --out-dir DIR EXTRA`: (ok, output, report.md).
fn report(files: &[&str], out: &str, extra: &[&str]) -> (bool, String, String) {
    let dir = cells().dir.join(out);
    let mut args = vec!["report", "--representation", "--out-dir", dir.to_str().unwrap()];
    args.extend_from_slice(files);
    args.extend_from_slice(extra);
    let (ok, text) = hilewm(&args);
    (ok, text, std::fs::read_to_string(dir.join("report.md")).unwrap_or_default())
}

/// A copy of results file `src` as `name`, its header changed by `edit`.
fn with_header(src: &str, name: &str, edit: impl Fn(&mut serde_json::Value)) -> String {
    let text = std::fs::read_to_string(src).unwrap();
    let (head, rest) = text.split_once('\n').unwrap();
    let mut h: serde_json::Value = serde_json::from_str(head).unwrap();
    edit(&mut h);
    let out = cells().dir.join(name);
    std::fs::write(&out, format!("{h}\n{rest}")).unwrap();
    out.to_str().unwrap().to_string()
}

#[test]
fn the_table_has_a_row_per_variant_with_its_cells_the_papers_numbers_and_the_ceiling() {
    let c = cells();
    let (ok, text, md) = report(&[&c.stride, &c.stride_best, &c.vq, &c.sim], "report", &[]);
    assert!(ok, "{text}");
    assert_eq!(counts(&c.stride_best), (1, 2), "the hand-solved episode is the only success (random models solve none)");
    let rows = [
        "| reference | random sorted waypoints, continuous d_l = 32 | not run | 46.0 | not run | 20.0 |".to_string(),
        "| stride | fixed stride (every 5 steps, N = 4), continuous d_l = 32 | not run | 42.0 | not run | 20.0 |".to_string(),
        // Its best row: 1 of 2; Wilson's 95 % interval by hand: 0.5 +- 1.96 sqrt(0.125 + 0.2401) / 2.9208.
        "| stride-d8 | fixed stride (every 5 steps, N = 4), continuous d_l = 8 | 50.0 (1 / 2) [9.5, 90.5] (wilson) | 42.0 | not run | 20.0 |".to_string(),
        format!("| vq16 | random sorted waypoints, VQ with 16 codes | not run | 38.0 | {} | 20.0 |", success(&c.vq)),
        "| vq128 | random sorted waypoints, VQ with 128 codes | not run | 44.0 | not run | 34.0 |".to_string(),
    ];
    // The five rows, in the paper's order, right under the table's head.
    let head = "|---|---|---|---|---|---|\n";
    assert!(md.contains(&format!("{head}{}\n", rows.join("\n"))), "{md}");
    // Each row that ran, with its config and the simulator's row of its protocol (the oracle
    // of its stage schedule on the same starts); the d = 75 row has none.
    let (k, n) = counts(&c.sim);
    let stride = md.lines().find(|l| l.starts_with("| stride-d8 | 50 | Hi-LeWM-C staged | ")).unwrap_or_else(|| panic!("{md}"));
    assert!(stride.contains("high empirical 8x1 k2 / low cem 8x2 k2; f32"), "{stride}");
    assert!(stride.ends_with(&format!("| 50.0 (1 / 2) | {:.1} ({k} / {n}; cem 8x1 k2) | - | - |", 100.0 * k as f64 / n as f64)), "{stride}");
    let vq = md.lines().find(|l| l.starts_with("| vq16 | 75 | Hi-LeWM staged | ")).unwrap_or_else(|| panic!("{md}"));
    assert!(vq.contains("high discrete 8x1 k2") && vq.ends_with("| - | - | - |"), "{vq}");
    assert!(!md.contains("different start states"), "both cells ran seed 42's first 2 starts: {md}");
    // What each row ran on, told from the results header.
    assert!(md.contains("| stride-d8 | model ") && md.contains("random weights (init-random), fixed_stride waypoints, d_l = 8, continuous | results header |"), "{md}");
    assert!(md.contains("random_sorted waypoints, d_l = 8, VQ with 16 codes | results header |"), "{md}");
    let csv = std::fs::read_to_string(c.dir.join("report/representation.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 5 * 2, "{csv}");
    assert!(csv.lines().any(|l| l.starts_with("stride-d8,\"fixed stride (every 5 steps, N = 4), continuous d_l = 8\",50,1,2,50.0000,9.4531,90.5469,wilson,42.0,")), "{csv}");
    assert!(csv.ends_with("\nvq128,\"random sorted waypoints, VQ with 128 codes\",75,,,,,,,34.0,,,\n"), "{csv}");
}

#[test]
fn an_older_header_is_told_by_the_model_file_given_and_refused_without_one() {
    let c = cells();
    let older = with_header(&c.stride, "older.jsonl", |h| {
        h["identity"].as_object_mut().unwrap().remove("high_level");
    });
    let (ok, text, _) = report(&[&older, &c.sim], "older-refused", &[]);
    assert!(!ok && text.contains("does not record what its high level is") && text.contains("give --weights"), "{text}");
    let (ok, text, md) = report(&[&older, &c.sim], "older", &["--weights", &c.stride_model]);
    assert!(ok, "{text}");
    assert!(md.contains(&format!("| stride-d8 | fixed stride (every 5 steps, N = 4), continuous d_l = 8 | {} |", success(&c.stride))), "{md}");
    assert!(md.contains("| stride-d8 | 50 | Hi-LeWM-C staged | h_h=2 h_replan=5 h_l=2 r_l=1; high empirical 8x1 k2 / low cem 8x1 k2; f32 |"), "{md}");
    assert!(md.contains("fixed_stride waypoints, d_l = 8, continuous | model file |"), "{md}");
}

#[test]
fn two_model_files_of_one_variant_or_other_episodes_are_refused() {
    let c = cells();
    let other = with_header(&c.stride, "other-model.jsonl", |h| h["identity"]["weights"] = "0123456789abcdef-1".into());
    let (ok, text, _) = report(&[&c.stride, &other], "twice", &[]);
    assert!(!ok && text.contains("both hold stride-d8 cells, of two model files"), "{text}");
    let episodes = with_header(&c.vq, "other-episodes.jsonl", |h| h["identity"]["dataset"] = "0123456789abcdef-2".into());
    let (ok, text, _) = report(&[&c.stride, &episodes], "episodes", &[]);
    assert!(!ok && text.contains("different episodes or macro banks"), "{text}");
    let (ok, text, _) = report(&[&c.sim], "simulator-only", &[]);
    assert!(!ok && text.contains("no hierarchical cell of a learned model"), "{text}");
}

#[test]
fn a_results_file_from_before_high_level_was_recorded_resumes_with_its_header_as_it_is() {
    let c = cells();
    let older = with_header(&c.stride, "resumed.jsonl", |h| {
        h["identity"].as_object_mut().unwrap().remove("high_level");
    });
    let before = std::fs::read_to_string(&older).unwrap();
    // The same command again: its cell is done, and the run's identity (which now describes the
    // high level) is checked against the file's before anything would be appended.
    eval(&older, "low.cem.iterations=1", &stride_args(&c.stride_model));
    assert_eq!(std::fs::read_to_string(&older).unwrap(), before);
    // A file whose header records another high level is another model's: refused.
    let other = with_header(&c.stride, "other-high-level.jsonl", |h| h["identity"]["high_level"]["macro_dim"] = 32.into());
    let base = ["eval", "--dataset", &setup().dataset, "--episodes", "2", "--threads", "1", "--out", &other, "--set", "low.cem.iterations=1"];
    let (ok, text) = hilewm(&[&base[..], &LOW[..], &stride_args(&c.stride_model)].concat());
    assert!(!ok && text.contains("cannot resume") && text.contains("high_level"), "{text}");
}
