//! `hilewm sweep`, `report` and `diagnose` end to end on a tiny random model and a small
//! scripted-expert dataset: resume after a cut last line, shards merging back to the same
//! report, the other-grid error, episode GIFs, and the forecast diagnostic.
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use hilewm::eval::inflight::{InFlight, TEST_HOLD_ENV};
use crate::reliability::without_timings;

fn hilewm(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).env("RUST_BACKTRACE", "0").output().unwrap();
    (o.status.success(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

struct Setup {
    dir: PathBuf,
    model: String,
    dataset: String,
    grid: String,
}

/// One model, dataset and grid file for every test of this file.
fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("hilewm-sweep-e2e-{}", std::process::id()));
        // A recycled process id may find an earlier run's results here, which a sweep resumes.
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let model = dir.join("tiny.safetensors");
        let ds = dir.join("ds.safetensors");
        let (ok, out) = hilewm(&["init-random", "--preset", "tiny", "--seed", "3", "--out", model.to_str().unwrap()]);
        assert!(ok, "{out}");
        let (ok, out) = hilewm(&["collect", "--episodes", "12", "--seed", "1", "--out", ds.to_str().unwrap()]);
        assert!(ok, "{out}");
        let small = r#"["low.cem.samples=16", "low.cem.iterations=2", "low.cem.topk=4", "high.solver.samples=16", "high.solver.iterations=2", "high.solver.topk=4"]"#;
        let grid = dir.join("tiny-grid.toml");
        std::fs::write(
            &grid,
            format!(
                r#"name = "tiny"
seeds = [42, 123]
episodes = 3

[[cell]]
preset = "pusht-d25-flat-h5-r5"
variant = "flat"
set = ["low.cem.samples=16", "low.cem.iterations=2", "low.cem.topk=4"]

[[cell]]
presets = ["pusht-d25", "pusht-d25-staged"]
variants = "hilewm"
set = {small}

[[cell]]
presets = ["pusht-d25", "pusht-d50-staged"]
variant = "hilewm-c"
set = {small}
overrides = {{ high = {{ solver = {{ bank_size = 64 }} }} }}

[[cell]]
preset = "pusht-d50-staged"
variant = "oracle"
set = {small}
"#
            ),
        )
        .unwrap();
        Setup { model: model.to_str().unwrap().into(), dataset: ds.to_str().unwrap().into(), grid: grid.to_str().unwrap().into(), dir }
    })
}

fn sweep(out: &Path, extra: &[&str]) -> (bool, String) {
    let s = setup();
    let mut args = vec!["sweep", &s.grid, "--weights", &s.model, "--dataset", &s.dataset, "--threads", "2", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    hilewm(&args)
}

fn lines(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p).unwrap().lines().map(String::from).collect()
}

fn key(line: &str) -> String {
    serde_json::from_str::<serde_json::Value>(line).unwrap()["key"].as_str().unwrap().to_string()
}

/// Waits (bounded) until the sweep writing `out`, started with `TEST_HOLD_ENV`, is held mid-cell;
/// returns the held cell's marker.
fn wait_for_hold(out: &Path) -> InFlight {
    let held = PathBuf::from(format!("{}.held", out.display()));
    let t = std::time::Instant::now();
    loop {
        if let Some(m) = std::fs::read_to_string(&held).ok().and_then(|m| serde_json::from_str(&m).ok()) {
            return m;
        }
        assert!(t.elapsed().as_secs() < 300, "the sweep writing {} never reached its test hold", out.display());
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Every cell's key from the dry run.
fn grid_keys(extra: &[&str]) -> Vec<String> {
    let s = setup();
    let (ok, out) = hilewm(&[&["sweep", &s.grid, "--dry-run"], extra].concat());
    assert!(ok, "{out}");
    out.lines().filter_map(|l| l.strip_prefix("todo ")).map(|l| l.split(' ').next().unwrap().to_string()).collect()
}

/// Outcomes of a record line, without timings.
fn outcomes(line: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(line).unwrap();
    let r: Vec<String> = v["result"]["records"].as_array().unwrap().iter().map(|r| format!("{}:{}:{}", r["start_row"], r["first_success_step"], r["final_pos_error"])).collect();
    r.join(" ")
}

#[test]
fn resume_skips_finished_cells_and_recovers_from_a_cut_last_line() {
    let s = setup();
    let out = s.dir.join("resume.jsonl");
    let keys = grid_keys(&[]);
    assert_eq!(keys.len(), 12, "6 configs x 2 seeds");
    let (ok, text) = sweep(&out, &[]);
    assert!(ok, "{text}");
    assert!(text.contains("12 to run") && text.contains("[12/12]"), "{text}");
    let first = lines(&out);
    assert_eq!(first.len(), 13, "header + one line per cell");
    assert!(first[0].contains("\"grid\":\"tiny\""));
    let got: Vec<String> = first[1..].iter().map(|l| key(l)).collect();
    assert_eq!(got, keys, "cells run in grid order");
    // A run killed while writing its last record: cut that line in half.
    let bytes = std::fs::read(&out).unwrap();
    let cut = bytes.len() - first[12].len() / 2;
    std::fs::write(&out, &bytes[..cut]).unwrap();
    let (ok, text) = sweep(&out, &[]);
    assert!(ok, "{text}");
    assert!(text.contains("11 done, 1 to run") && text.contains("partial line"), "{text}");
    let second = lines(&out);
    assert_eq!(second.len(), 13);
    assert_eq!(second[..12], first[..12], "finished lines are untouched");
    assert_eq!(key(&second[12]), keys[11]);
    assert_eq!(outcomes(&second[12]), outcomes(&first[12]), "the rerun cell gives the same episodes");
    // Everything done: nothing runs, nothing is written.
    let (ok, text) = sweep(&out, &[]);
    assert!(ok && text.contains("12 done, 0 to run") && text.contains("nothing to run"), "{text}");
    assert_eq!(lines(&out), second);

    // Episode GIFs re-run the chosen episodes and match the record; report.md shows them and
    // the pictures it is given (inside its folder only).
    let rep = s.dir.join("resume-report");
    std::fs::create_dir_all(&rep).unwrap();
    let pic = rep.join("subgoals.png");
    std::fs::write(&pic, b"png").unwrap();
    let (ok, text) = hilewm(&["report", out.to_str().unwrap(), "--out-dir", rep.to_str().unwrap(), "--picture", out.to_str().unwrap()]);
    assert!(!ok && text.contains("must lie inside --out-dir"), "{text}");
    let (ok, text) = hilewm(&[
        "report", out.to_str().unwrap(), "--out-dir", rep.to_str().unwrap(), "--video", "pusht-d50-staged/hilewm-c/123:0,2", "--video-size", "48",
        "--weights", &s.model, "--dataset", &s.dataset, "--threads", "2", "--picture", pic.to_str().unwrap(),
    ]);
    assert!(ok, "{text}");
    assert_eq!(text.matches("(as recorded)").count(), 2, "{text}");
    let md = std::fs::read_to_string(rep.join("report.md")).unwrap();
    assert!(md.contains("## Episodes") && md.contains("**Hi-LeWM-C staged d = 50**") && md.contains("seed 123, episode 2: "), "{md}");
    assert!(md.contains("-ep0.gif)") && md.contains("## Pictures\n\n") && md.contains("\n\n![subgoals.png](subgoals.png)"), "{md}");
    let mut gifs: Vec<PathBuf> = std::fs::read_dir(&rep).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "gif")).collect();
    gifs.sort();
    assert_eq!(gifs.len(), 2);
    assert_eq!(gif_frames(&gifs[0]), 101, "start + budget 2 d = 100 steps");
    let (w, h) = image::image_dimensions(&gifs[0]).unwrap();
    assert_eq!((w, h), hilewm::eval::video::gif_size(48).map_tuple());
    // --keep-videos re-runs only the GIFs not there at the asked size.
    let before = std::fs::read(&gifs[0]).unwrap();
    let keep = |size: &str| {
        hilewm(&[
            "report", out.to_str().unwrap(), "--out-dir", rep.to_str().unwrap(), "--video", "pusht-d50-staged/hilewm-c/123:0,2,1", "--video-size", size,
            "--weights", &s.model, "--dataset", &s.dataset, "--threads", "2", "--keep-videos",
        ])
    };
    let (ok, text) = keep("48");
    assert!(ok, "{text}");
    assert_eq!((text.matches("kept (already in --out-dir").count(), text.matches("(as recorded)").count()), (2, 1), "{text}");
    assert!(text.contains("-ep1.gif: first success"), "{text}");
    // People's words, not Rust's debug formatting of an Option.
    assert!(!text.contains("Some(") && !text.contains("None"), "{text}");
    assert_eq!(std::fs::read(&gifs[0]).unwrap(), before);
    let (ok, text) = keep("40");
    assert!(ok && !text.contains("kept (") && text.matches("(as recorded)").count() == 3, "{text}");
    assert_eq!(image::image_dimensions(&gifs[0]).unwrap(), hilewm::eval::video::gif_size(40).map_tuple());
    let (ok, text) = hilewm(&["report", out.to_str().unwrap(), "--out-dir", rep.to_str().unwrap(), "--video", "hilewm:0"]);
    assert!(!ok && text.contains("matches"), "{text}");
}

/// A grid file of one flat cell at d = 2 (where some starts succeed after one step) on a tiny CEM.
fn flat_d2_grid(name: &str, episodes: usize, extra: &str) -> PathBuf {
    let grid = setup().dir.join(format!("{name}-grid.toml"));
    std::fs::write(
        &grid,
        format!(
            r#"name = "{name}"
seeds = [42]
episodes = {episodes}

[[cell]]
preset = "pusht-d25-flat-h5-r5"
variant = "flat"
set = ["offset=2", {extra}"low.cem.samples=16", "low.cem.iterations=2", "low.cem.topk=4"]
"#
        ),
    )
    .unwrap();
    grid
}

/// The number of frames of a GIF.
fn gif_frames(path: &Path) -> usize {
    use image::AnimationDecoder;
    let dec = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap())).unwrap();
    dec.into_frames().collect_frames().unwrap().len()
}

#[test]
fn a_retired_episode_replays_to_its_first_success_as_recorded() {
    // At d = 2 some starts pass the success test after one step: with retire_solved the record
    // stops there, and the GIF's re-run must retire the same way (it ran on to the budget once,
    // and every success was reported as a differing re-run).
    let s = setup();
    let grid = flat_d2_grid("retire", 6, r#""retire_solved=true", "#);
    let out = s.dir.join("retire.jsonl");
    let (ok, text) = hilewm(&["sweep", grid.to_str().unwrap(), "--weights", &s.model, "--dataset", &s.dataset, "--threads", "2", "--out", out.to_str().unwrap()]);
    assert!(ok, "{text}");
    let rec: serde_json::Value = serde_json::from_str(&lines(&out)[1]).unwrap();
    let records = rec["result"]["records"].as_array().unwrap();
    let (solved, first) = records.iter().enumerate().find_map(|(i, r)| r["first_success_step"].as_u64().map(|f| (i, f))).expect("a start of this grid succeeds at d = 2");
    let budget = 4;
    assert!(first < budget, "retired before the budget of 2 d steps: {first}");
    let rep = s.dir.join("retire-report");
    let video = format!("flat-d2-s42:{solved}");
    let (ok, text) = hilewm(&[
        "report", out.to_str().unwrap(), "--out-dir", rep.to_str().unwrap(), "--video", &video, "--video-size", "32",
        "--weights", &s.model, "--dataset", &s.dataset, "--threads", "2",
    ]);
    assert!(ok, "{text}");
    assert_eq!(text.matches("(as recorded)").count(), 1, "{text}");
    let gif = std::fs::read_dir(&rep).unwrap().map(|e| e.unwrap().path()).find(|p| p.extension().is_some_and(|e| e == "gif")).expect("a GIF");
    assert_eq!(gif_frames(&gif) as u64, first + 1, "the start, then each step up to the first success");
}

#[test]
fn bf16_results_merge_with_f32_ones_as_rows_of_their_own() {
    if !hilewm::model::gemm_bf16::test_can_run("bf16_results_merge_with_f32_ones_as_rows_of_their_own") {
        return;
    }
    let s = setup();
    let grid = flat_d2_grid("precision", 4, "");
    let mut files = Vec::new();
    for p in ["f32", "bf16"] {
        let out = s.dir.join(format!("precision-{p}.jsonl"));
        let (ok, text) = hilewm(&["sweep", grid.to_str().unwrap(), "--weights", &s.model, "--dataset", &s.dataset, "--threads", "2", "--precision", p, "--out", out.to_str().unwrap()]);
        assert!(ok, "{text}");
        files.push(out.to_str().unwrap().to_string());
    }
    let bf16_key = key(&lines(Path::new(&files[1]))[1]);
    let rep = s.dir.join("precision-report");
    let video = format!("{bf16_key}:0");
    let (ok, text) = hilewm(&[
        "report", &files[0], &files[1], "--out-dir", rep.to_str().unwrap(), "--video", &video, "--video-size", "32",
        "--weights", &s.model, "--dataset", &s.dataset, "--threads", "2",
    ]);
    assert!(ok, "{text}");
    assert!(text.contains("(as recorded)"), "the bf16 cell re-runs in bf16: {text}");
    let csv = std::fs::read_to_string(rep.join("report.csv")).unwrap();
    assert_eq!(csv.lines().filter(|l| l.contains(",h=5 r=5,")).count(), 1, "{csv}");
    assert_eq!(csv.lines().filter(|l| l.contains(",h=5 r=5 bf16,")).count(), 1, "{csv}");
}

#[test]
fn shards_partition_the_grid_and_merge_back_to_the_same_report() {
    let s = setup();
    let full = s.dir.join("full.jsonl");
    let (ok, text) = sweep(&full, &["--seeds", "42,7"]);
    assert!(ok, "{text}");
    let mut shard_files = Vec::new();
    let mut shard_keys = Vec::new();
    for i in 0..3 {
        let p = s.dir.join(format!("shard{i}.jsonl"));
        let (ok, text) = sweep(&p, &["--seeds", "42,7", "--shard", &format!("{i}/3")]);
        assert!(ok, "{text}");
        shard_keys.extend(lines(&p)[1..].iter().map(|l| key(l)));
        shard_files.push(p.to_str().unwrap().to_string());
    }
    let all = grid_keys(&["--seeds", "42,7"]);
    let mut sorted = shard_keys.clone();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), shard_keys.len(), "shards are disjoint");
    let mut want = all.clone();
    want.sort();
    assert_eq!(sorted, want, "shards cover the grid");
    let report = |files: &[&str], dir: &str| {
        let d = s.dir.join(dir);
        let (ok, text) = hilewm(&[&["report"], files, &["--out-dir", d.to_str().unwrap()]].concat());
        assert!(ok, "{text}");
        let md = std::fs::read_to_string(d.join("report.md")).unwrap();
        // The CSV's last column is wall time, which differs run to run.
        let csv: Vec<String> = std::fs::read_to_string(d.join("report.csv")).unwrap().lines().map(|l| l.rsplit_once(',').unwrap().0.to_string()).collect();
        assert!(std::fs::read_to_string(d.join("success_vs_offset.svg")).unwrap().contains("</svg>"));
        (md, csv)
    };
    let (md_full, csv_full) = report(&[full.to_str().unwrap()], "rep-full");
    let refs: Vec<&str> = shard_files.iter().map(String::as_str).collect();
    let (md_shards, csv_shards) = report(&refs, "rep-shards");
    assert_eq!(md_full, md_shards);
    assert_eq!(csv_full, csv_shards);
    assert!(md_full.contains("| 50 | Oracle subgoals (staged) |") && md_full.contains("12 cells, 6 configurations"), "{md_full}");
    // Only some shards: the report says so.
    let (md_part, _) = report(&refs[..2], "rep-part");
    assert!(md_part.contains("cells are present"), "{md_part}");
}

#[test]
fn a_results_file_of_another_grid_is_refused_before_any_work() {
    let s = setup();
    let out = s.dir.join("other.jsonl");
    let (ok, text) = sweep(&out, &["--seeds", "5", "--shard", "0/6"]);
    assert!(ok, "{text}");
    let before = std::fs::read(&out).unwrap();
    let (ok, text) = sweep(&out, &["--seeds", "5", "--shard", "0/6", "--episodes", "2"]);
    assert!(!ok && text.contains("results of another grid"), "{text}");
    let (ok, text) = hilewm(&["sweep", "pusht-paper-best", "--weights", &s.model, "--dataset", &s.dataset, "--out", out.to_str().unwrap()]);
    assert!(!ok && text.contains("results of another grid") && text.contains("pusht-paper-best"), "{text}");
    assert_eq!(std::fs::read(&out).unwrap(), before, "the file is untouched");
    // Not a results file at all.
    let junk = s.dir.join("junk.jsonl");
    std::fs::write(&junk, "{\"a\": 1}\n{\"b\": 2}\n").unwrap();
    let (ok, text) = sweep(&junk, &[]);
    assert!(!ok && text.contains("not a hilewm results file"), "{text}");
    let (ok, text) = sweep(&out, &["--shard", "6/6"]);
    assert!(!ok && text.contains("shard 6/6"), "{text}");
    // A bad grid file names the problem.
    let bad = s.dir.join("bad.toml");
    std::fs::write(&bad, "[[cell]]\npreset = \"pusht-d40\"\nvariant = \"flat\"\n").unwrap();
    let (ok, text) = hilewm(&["sweep", bad.to_str().unwrap(), "--dry-run"]);
    assert!(!ok && text.contains("unknown preset 'pusht-d40'"), "{text}");
}

#[test]
fn diagnose_gives_finite_forecast_errors_per_stage() {
    let s = setup();
    let small = ["--set", "high.solver.samples=32", "--set", "high.solver.iterations=3", "--set", "high.solver.topk=4", "--threads", "2"];
    for (variant, d, h_h, extra) in [("hilewm", "50", "2", &[][..]), ("hilewm-c", "45", "3", &["--set", "high.solver.bank_size=64", "--set", "high.solver.chunk_len=3"][..])] {
        let out = s.dir.join(format!("diag-{variant}.json"));
        let args = [&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--variant", variant, "--d", d, "--h-h", h_h, "--pairs", "6", "--out", out.to_str().unwrap()], &small[..], extra].concat();
        let (ok, text) = hilewm(&args);
        assert!(ok, "{text}");
        assert!(text.contains("| stage 1 MSE |"), "{text}");
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        let stages: usize = h_h.parse().unwrap();
        assert_eq!(v["stages"], stages);
        assert_eq!(v["pairs"], 6);
        let get = |k: &str| -> Vec<f64> { v[k].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect() };
        let (tf, ol, cem) = (get("teacher_forced"), get("open_loop_true"), get("open_loop_cem"));
        for m in [&tf, &ol, &cem] {
            assert_eq!(m.len(), stages);
            assert!(m.iter().all(|x| x.is_finite() && *x >= 0.0), "{m:?}");
        }
        // Stage 1 of the open-loop rollout is the teacher-forced stage 1.
        assert!((tf[0] - ol[0]).abs() <= 1e-5 * tf[0].max(1e-6), "{tf:?} {ol:?}");
    }
    let (ok, text) = hilewm(&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--d", "52", "--h_h", "2"]);
    assert!(!ok && text.contains("must split into h_h = 2 stages"), "{text}");
}

/// A GIF's (width, height) as `image` gives them.
trait MapTuple {
    fn map_tuple(self) -> (u32, u32);
}

impl MapTuple for (usize, usize) {
    fn map_tuple(self) -> (u32, u32) {
        (self.0 as u32, self.1 as u32)
    }
}

#[test]
fn diagnose_pictures_draw_the_subgoals_through_the_decoder() {
    use hilewm::backend::{cpu::CpuBackend, Frames, WorldModel};
    use hilewm::model::decoder::{to_pixels, Decoder};
    let s = setup();
    // The committed decoder fixture decodes the tiny preset's 32-dim latents at its 28 px.
    let dec_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny-decoder/model.safetensors");
    let dec_file = dec_path.to_str().unwrap();
    let png = s.dir.join("subgoals.png");
    let small = ["--set", "high.solver.samples=16", "--set", "high.solver.iterations=2", "--set", "high.solver.topk=4", "--threads", "2", "--pairs", "4"];
    // Both high-level solvers on the same pairs: a CEM-subgoal column each.
    let args = [&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--variant", "hilewm,hilewm-c", "--decoder", dec_file, "--pictures", png.to_str().unwrap(), "--picture-rows", "3"], &small[..]].concat();
    let (ok, text) = hilewm(&args);
    assert!(ok, "{text}");
    assert!(text.contains("3 rows of start frame | goal frame | goal latent decoded"), "{text}");
    assert!(text.contains("| hilewm CEM subgoal decoded | hilewm-c CEM subgoal decoded"), "{text}");
    assert_eq!(text.matches("| stage 1 MSE |").count(), 2, "{text}");
    let img = image::open(&png).unwrap().to_rgb8();
    // 7 panels of 28 px drawn at 56 px across, 3 down, 2 px of white between and around them,
    // under each column's header (7 characters a line) and over the caption.
    use hilewm::eval::pictures::{columns, wrap, LINE};
    let header = columns(&["hilewm", "hilewm-c"]).iter().map(|t| wrap(t, 7).len()).max().unwrap() as u32 * LINE as u32 + 4;
    assert_eq!(img.width(), 7 * 58 + 2);
    assert!(img.height() > header + 3 * 58 + 2 + LINE as u32, "{} rows: no caption below the grid", img.height());
    assert!((0..img.width()).all(|x| img.get_pixel(x, header).0 == [255, 255, 255] && img.get_pixel(x, header + 58).0 == [255, 255, 255]));
    // The header holds text.
    assert!((0..header).any(|y| (0..img.width()).any(|x| img.get_pixel(x, y).0 == [0, 0, 0])));
    let img = &img;
    let panel = |col: u32, row: u32| -> Vec<u8> {
        (0..28).flat_map(|y| (0..28).flat_map(move |x| img.get_pixel(2 + col * 58 + 2 * x, header + 2 + row * 58 + 2 * y).0)).collect()
    };
    // column 3 is the goal frame (column 2) encoded by the model and decoded
    let mut be = CpuBackend::new(&hilewm::model::load::LoadedWeights::load(&s.model).unwrap(), 1).unwrap();
    let dec = Decoder::load(&dec_path).unwrap();
    for row in 0..3 {
        let goal = panel(1, row);
        assert!(goal.iter().any(|&v| v != 255), "row {row}: the goal frame is blank");
        let z = be.encode(&Frames { count: 1, height: 28, width: 28, data: goal }).unwrap();
        let want = to_pixels(&dec.forward(&z.data, 1).unwrap());
        let got = panel(2, row);
        assert!(want.iter().zip(&got).all(|(a, b)| a.abs_diff(*b) <= 1), "row {row}: the decoded goal differs");
    }
    // a decoder for other latents is refused before anything runs
    let mut f = hilewm::weights::TensorFile::read(&dec_path).unwrap();
    let mut cfg: serde_json::Value = serde_json::from_str(&f.metadata["config"]).unwrap();
    cfg["latent_dim"] = 16.into();
    f.metadata.insert("config".into(), cfg.to_string());
    f.insert("latent_proj.weight", hilewm::weights::Entry::from_f32(vec![24, 16], &[0.1; 24 * 16]));
    let other = s.dir.join("decoder-16.safetensors");
    f.write(&other).unwrap();
    let bad = s.dir.join("bad.png");
    let args = [&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--decoder", other.to_str().unwrap(), "--pictures", bad.to_str().unwrap()], &small[..]].concat();
    let (ok, text) = hilewm(&args);
    assert!(!ok && text.contains("the decoder decodes 16-dim latents, but") && text.contains("has 32-dim latents"), "{text}");
    assert!(!bad.exists());
    // the world model file is not a decoder; --pictures needs --decoder and a .png name
    let (ok, text) = hilewm(&[&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--decoder", &s.model, "--pictures", bad.to_str().unwrap()], &small[..]].concat());
    assert!(!ok && text.contains("is not a usable latent decoder file"), "{text}");
    let (ok, text) = hilewm(&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--pictures", bad.to_str().unwrap()]);
    assert!(!ok && text.contains("--decoder"), "{text}");
    let (ok, text) = hilewm(&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--decoder", dec_file, "--pictures", "x.gif"]);
    assert!(!ok && text.contains("give a .png file name"), "{text}");
    let (ok, text) = hilewm(&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--variant", "hilewm,hilewm"]);
    assert!(!ok && text.contains("--variant lists hilewm twice"), "{text}");
}

/// The model / data arguments every task of a `hilewm slurm` run gets.
fn task_args(s: &Setup) -> Vec<String> {
    ["--weights", &s.model, "--flat-weights", &s.model, "--dataset", &s.dataset].iter().map(|a| a.to_string()).collect()
}

#[test]
fn slurm_plans_shards_by_flops_and_sweep_status_reads_the_run_from_its_files() {
    let s = setup();
    let dir = s.dir.join("slurm-run");
    let d = dir.to_str().unwrap();
    let task = task_args(s);
    let slurm = |extra: &[&str]| {
        let args = [&["slurm", &s.grid, "--out", d][..], extra, &["--"], &task.iter().map(String::as_str).collect::<Vec<_>>()].concat();
        hilewm(&args)
    };
    let (ok, text) = slurm(&["--shards", "3", "--cpus", "2", "--time", "1:00:00", "--requeue", "--partition", "cpu"]);
    assert!(ok, "{text}");
    assert!(text.contains("12 cells") && text.contains("in 3 shards") && text.contains("submit with: sbatch"), "{text}");
    let script = std::fs::read_to_string(dir.join("sweep.sbatch")).unwrap();
    for want in ["#SBATCH --array=0-2", "#SBATCH --partition=cpu", "#SBATCH --cpus-per-task=2", "#SBATCH --signal=B:USR1@300", "--threads 2 --plan", "--shard \"$shard/3\""] {
        assert!(script.contains(want), "missing {want:?} in\n{script}");
    }
    // The plan: every grid cell once; the longest shard within one cell of the mean (what
    // longest-first guarantees).
    let plan: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("plan.json")).unwrap()).unwrap();
    let shards = plan["shards"].as_array().unwrap();
    assert_eq!(shards.len(), 3);
    let mut keys: Vec<String> = shards.iter().flat_map(|sh| sh["cells"].as_array().unwrap().iter().map(|c| c["key"].as_str().unwrap().to_string())).collect();
    keys.sort();
    let mut all = grid_keys(&[]);
    all.sort();
    assert_eq!(keys, all);
    let loads: Vec<f64> = shards.iter().map(|sh| sh["flops"].as_f64().unwrap()).collect();
    let biggest = shards.iter().flat_map(|sh| sh["cells"].as_array().unwrap().iter().map(|c| c["flops"].as_f64().unwrap())).fold(0.0, f64::max);
    let mean = loads.iter().sum::<f64>() / 3.0;
    assert!(loads.iter().all(|&l| l > 0.0 && l <= mean + biggest), "{loads:?}");
    // Same run again: allowed (the plan is the same); other shards: refused.
    let (ok, text) = slurm(&["--shards", "3"]);
    assert!(ok, "{text}");
    let (ok, text) = slurm(&["--shards", "2"]);
    assert!(!ok && text.contains("holds the plan of another run"), "{text}");
    let (ok, text) = hilewm(&["slurm", &s.grid, "--out", d, "--shards", "3", "--", "--out", "x.jsonl"]);
    assert!(!ok && text.contains("give no --out"), "{text}");

    // Shards 0 and 1 run as their array tasks would.
    let plan_path = dir.join("plan.json");
    let run = |i: usize, extra: &[&str]| {
        let out = dir.join(format!("shard-{i}.jsonl"));
        let shard = format!("{i}/3");
        let args = [&["sweep", &s.grid][..], &task.iter().map(String::as_str).collect::<Vec<_>>(), &["--threads", "2", "--plan", plan_path.to_str().unwrap(), "--shard", &shard, "--out", out.to_str().unwrap()], extra].concat();
        hilewm(&args)
    };
    for i in 0..2 {
        let (ok, text) = run(i, &[]);
        assert!(ok, "{text}");
        let got: Vec<String> = lines(&dir.join(format!("shard-{i}.jsonl")))[1..].iter().map(|l| key(l)).collect();
        let want: Vec<String> = shards[i]["cells"].as_array().unwrap().iter().map(|c| c["key"].as_str().unwrap().to_string()).collect();
        assert_eq!(got, want, "shard {i} runs its planned cells in order");
        // The recorded solve counts are the schedule the FLOP estimate counts.
        for l in &lines(&dir.join(format!("shard-{i}.jsonl")))[1..] {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            let cfg: hilewm::eval::CellConfig = serde_json::from_value(v["result"]["config"].clone()).unwrap();
            let sched = hilewm::eval::cost::schedule(&cfg, 5);
            assert_eq!((sched.low_solves, sched.high_solves), (v["result"]["summary"]["low_solves"].as_u64().unwrap() as usize, v["result"]["summary"]["high_solves"].as_u64().unwrap() as usize), "{}", key(l));
        }
    }
    let n = |i: usize| shards[i]["cells"].as_array().unwrap().len();
    let (ok, text) = hilewm(&["sweep-status", d]);
    assert!(ok, "{text}");
    let row = |i: usize| text.lines().find(|l| l.split_whitespace().next() == Some(&i.to_string())).unwrap().split_whitespace().take(5).collect::<Vec<_>>().join(" ");
    assert_eq!(row(0), format!("0 {} {} 0 0", n(0), n(0)), "{text}");
    assert_eq!(row(2), format!("2 {} 0 0 {}", n(2), n(2)), "{text}");
    let total = text.lines().find(|l| l.starts_with("total")).unwrap().split_whitespace().take(5).collect::<Vec<_>>().join(" ");
    assert_eq!(total, format!("total 12 {} 0 {}", n(0) + n(1), n(2)), "{text}");
    // A cell of shard 2 with episodes in parts (its task was stopped inside it with --chunk).
    let first2 = shards[2]["cells"][0]["key"].as_str().unwrap();
    let shard0 = lines(&dir.join("shard-0.jsonl"));
    let mut header: serde_json::Value = serde_json::from_str(&shard0[0]).unwrap();
    header["format"] = "hilewm-sweep-parts".into();
    let rec: serde_json::Value = serde_json::from_str(&shard0[1]).unwrap();
    let part = serde_json::json!({ "key": first2, "first": 0, "result": rec["result"] });
    let parts = dir.join("shard-2.jsonl.parts");
    std::fs::write(&parts, format!("{header}\n{part}\n")).unwrap();
    let (ok, text) = hilewm(&["sweep-status", d]);
    let eps = rec["result"]["records"].as_array().unwrap().len();
    assert!(ok && text.contains(&format!("{first2} has {eps} episodes in parts")), "{text}");
    std::fs::remove_file(&parts).unwrap();
    // A plan belongs to its grid and shard count.
    let (ok, text) = run(2, &["--seeds", "5"]);
    assert!(!ok && text.contains("the plan is for grid"), "{text}");
    let (ok, text) = hilewm(&[&["sweep", &s.grid], &task.iter().map(String::as_str).collect::<Vec<_>>()[..], &["--plan", plan_path.to_str().unwrap(), "--shard", "0/4", "--out", dir.join("x.jsonl").to_str().unwrap()]].concat());
    assert!(!ok && text.contains("the plan has 3 shards"), "{text}");
    // A reduced --precision after `--` is part of the grid the tasks load (it is recorded in
    // every cell): the plan is written for that grid, so a task accepts it.
    let bf = s.dir.join("slurm-bf16");
    let (ok, text) = hilewm(&[&["slurm", &s.grid, "--out", bf.to_str().unwrap(), "--shards", "2", "--"][..], &task.iter().map(String::as_str).collect::<Vec<_>>(), &["--precision", "bf16"]].concat());
    assert!(ok, "{text}");
    let bf_plan = bf.join("plan.json");
    let (ok, text) = hilewm(&[&["sweep", &s.grid][..], &task.iter().map(String::as_str).collect::<Vec<_>>(), &["--precision", "bf16", "--plan", bf_plan.to_str().unwrap(), "--shard", "1/2", "--dry-run"]].concat());
    assert!(ok && text.contains("shard 1/2"), "{text}");

    // The report merges shards of one grid, and another grid's results of the same model.
    let other = s.dir.join("slurm-other-grid.jsonl");
    let (ok, text) = sweep(&other, &["--seeds", "9", "--shard", "0/6"]);
    assert!(ok, "{text}");
    let (s0, s1) = (dir.join("shard-0.jsonl"), dir.join("shard-1.jsonl"));
    let rep = s.dir.join("slurm-report");
    let (ok, text) = hilewm(&["report", s0.to_str().unwrap(), s1.to_str().unwrap(), "--out-dir", rep.to_str().unwrap()]);
    assert!(ok && text.contains("cells are present"), "{text}");
    let (ok, text) = hilewm(&["report", s0.to_str().unwrap(), other.to_str().unwrap(), "--out-dir", rep.to_str().unwrap()]);
    assert!(ok && text.contains("merged results of 2 different grids"), "{text}");
    let cells = std::fs::read_to_string(rep.join("cells.csv")).unwrap();
    assert_eq!(cells.lines().count() - 1, n(0) + lines(&other).len() - 1, "every cell of both files: {cells}");
    // The same cells' results from another model file (the identity says so) are refused.
    let text0 = std::fs::read_to_string(&other).unwrap();
    let mut header: serde_json::Value = serde_json::from_str(text0.lines().next().unwrap()).unwrap();
    header["identity"]["weights"] = "0000000000000000-1".into();
    assert!(header["identity"]["flat_weights"].is_null(), "--weights alone serves the flat cells too: {header}");
    let foreign = s.dir.join("slurm-other-model.jsonl");
    std::fs::write(&foreign, format!("{header}\n{}", text0.split_once('\n').unwrap().1)).unwrap();
    let (ok, text) = hilewm(&["report", other.to_str().unwrap(), foreign.to_str().unwrap(), "--out-dir", rep.to_str().unwrap()]);
    assert!(!ok && text.contains("cells' model file: ") && text.contains("0000000000000000-1"), "{text}");
}

#[test]
fn sigterm_abandons_the_cell_in_flight_and_the_rerun_resumes_without_loss_or_repeat() {
    let s = setup();
    let out = s.dir.join("sigterm.jsonl");
    let marker = s.dir.join("sigterm.jsonl.inflight");
    // Shard 1/4: three cells.
    let extra = ["--shard", "1/4", "--threads", "1"];
    let args = [&["sweep", &s.grid, "--weights", &s.model, "--dataset", &s.dataset, "--out", out.to_str().unwrap()][..], &extra].concat();
    // The test hold (debug builds) stops the sweep at the first step of its second cell, after
    // one record: the signal lands mid-cell every time, with no window in which the cell could
    // finish first.
    let child = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(&args).env(TEST_HOLD_ENV, "1").stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let held = wait_for_hold(&out);
    let st = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(st.success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(143), "{err}");
    assert!(err.contains(&format!("SIGTERM: abandoned cell {} at step 1/", held.key)) && err.contains("1 of 3 cells of shard 1/4"), "{err}");
    assert!(!marker.exists(), "the marker goes with the abandoned cell");
    let before = std::fs::read(&out).unwrap();
    assert_eq!(before.last(), Some(&b'\n'), "no partial line");
    let done = lines(&out).len() - 1;
    assert_eq!(done, 1, "the cell before the hold is recorded, the held one is not");
    assert!(!String::from_utf8_lossy(&before).contains(&held.key));
    // The rerun resumes: the finished records stay as they were, the rest run once.
    let (ok, text) = hilewm(&args);
    assert!(ok, "{text}");
    assert!(text.contains(&format!("{done} done, {} to run", 3 - done)), "{text}");
    let after = std::fs::read(&out).unwrap();
    assert_eq!(&after[..before.len()], &before[..]);
    let mut keys: Vec<String> = lines(&out)[1..].iter().map(|l| key(l)).collect();
    keys.sort();
    keys.dedup();
    assert_eq!(keys.len(), 3, "every cell once");
}

#[test]
fn a_cell_run_in_parts_resumes_from_its_last_part_and_records_what_a_whole_run_records() {
    let s = setup();
    let grid = s.dir.join("parts-grid.toml");
    let low = r#""low.cem.samples=64", "low.cem.iterations=4", "low.cem.topk=4""#;
    let high = r#""high.solver.samples=16", "high.solver.iterations=2", "high.solver.topk=4""#;
    std::fs::write(
        &grid,
        format!(
            "name = \"parts\"\nseeds = [42]\nepisodes = 5\n\n[[cell]]\npreset = \"pusht-d25-flat-h5-r5\"\nvariant = \"flat\"\nset = [{low}]\n\n\
             [[cell]]\npreset = \"pusht-d25\"\nvariant = \"hilewm-c\"\nset = [{low}, {high}]\noverrides = {{ high = {{ solver = {{ bank_size = 64 }} }} }}\n"
        ),
    )
    .unwrap();
    let args = |out: &Path, extra: &[&str]| -> Vec<String> {
        let base = ["sweep", grid.to_str().unwrap(), "--weights", &s.model, "--dataset", &s.dataset, "--threads", "1", "--out", out.to_str().unwrap()];
        base.iter().chain(extra).map(|a| a.to_string()).collect()
    };
    let run = |a: &[String]| hilewm(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let whole = s.dir.join("parts-whole.jsonl");
    let (ok, text) = run(&args(&whole, &[]));
    assert!(ok, "{text}");

    // What a run stopped after the flat cell's first part leaves: the results file's header
    // (format aside) and that part, here the whole run's first two episodes.
    let out = s.dir.join("parts.jsonl");
    let parts = s.dir.join("parts.jsonl.parts");
    let w = lines(&whole);
    let mut header: serde_json::Value = serde_json::from_str(&w[0]).unwrap();
    header["format"] = "hilewm-sweep-parts".into();
    let flat: serde_json::Value = serde_json::from_str(&w[1]).unwrap();
    assert!(key(&w[1]).starts_with("flat-"));
    let mut result = flat["result"].clone();
    result["records"] = serde_json::Value::Array(result["records"].as_array().unwrap()[..2].to_vec());
    // A part's summary counts its own records (a reader refuses one that does not).
    let successes = result["records"].as_array().unwrap().iter().filter(|e| e["success"] == true).count();
    result["summary"]["episodes"] = 2.into();
    result["summary"]["successes"] = successes.into();
    let part = serde_json::json!({ "key": flat["key"], "first": 0, "result": result });
    std::fs::write(&parts, format!("{header}\n{part}\n")).unwrap();
    let (ok, text) = run(&args(&out, &["--dry-run"]));
    assert!(ok && text.contains("(2 of 5 episodes in parts)"), "{text}");

    // Refused: a run without --chunk (it would redo the parts), and parts of another grid.
    let (ok, text) = run(&args(&out, &[]));
    assert!(!ok && text.contains("holds finished parts") && text.contains("parts.jsonl.parts"), "{text}");
    let other = s.dir.join("parts-other.jsonl");
    std::fs::copy(&parts, s.dir.join("parts-other.jsonl.parts")).unwrap();
    let (ok, text) = run(&args(&other, &["--chunk", "2", "--episodes", "4"]));
    assert!(!ok && text.contains("parts of another run"), "{text}");

    // The run resumes the flat cell at episode 2 and runs hilewm-c in two parts.
    let (ok, text) = run(&args(&out, &["--chunk", "3"]));
    assert!(ok, "{text}");
    assert!(!parts.exists(), "the parts go once their cells are recorded");
    let records = |p: &Path| -> Vec<serde_json::Value> { lines(p)[1..].iter().map(|l| serde_json::from_str(l).unwrap()).collect() };
    let (a, b) = (records(&whole), records(&out));
    assert_eq!(b.len(), 2);
    for (w, c) in a.iter().zip(&b) {
        assert_eq!(w["key"], c["key"]);
        let (wr, cr) = (&w["result"], &c["result"]);
        assert!(wr["summary"]["parts"].is_null() && cr["summary"]["parts"] == 2, "{}", cr["summary"]);
        let eps = |r: &serde_json::Value| -> Vec<(u64, bool, serde_json::Value, u64)> {
            r["records"].as_array().unwrap().iter().map(|e| (e["episode"].as_u64().unwrap(), e["success"].as_bool().unwrap(), e["first_success_step"].clone(), e["start_row"].as_u64().unwrap())).collect()
        };
        assert_eq!(eps(wr), eps(cr), "{}", c["key"]);
        assert_eq!(eps(cr).iter().map(|e| e.0).collect::<Vec<_>>(), vec![0, 1, 2, 3, 4]);
        // Batching changes no number (docs/sweeps.md): every episode record is the whole run's,
        // field for field, but for its wall-clock time.
        let (wx, cx) = (wr["records"].as_array().unwrap(), cr["records"].as_array().unwrap());
        assert_eq!(wx.len(), cx.len());
        for (x, y) in wx.iter().zip(cx) {
            assert_eq!(without_timings(&x.to_string()).0, without_timings(&y.to_string()).0, "{}", c["key"]);
        }
        assert_eq!(wr["summary"]["successes"], cr["summary"]["successes"]);
    }

    // SIGTERM inside a part: the run exits at once and keeps the parts before it; the rerun
    // resumes after them.
    let cut = s.dir.join("parts-sigterm.jsonl");
    let cut_parts = s.dir.join("parts-sigterm.jsonl.parts");
    let slow = args(&cut, &["--chunk", "1", "--shard", "0/2"]);
    let child = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(&slow).env(TEST_HOLD_ENV, "1").stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    // Held at the first step of the second part (the hold is after one record): SIGTERM lands
    // inside a part with exactly one part kept.
    wait_for_hold(&cut);
    assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(143) && err.contains("its finished parts are kept"), "{err}");
    let kept = lines(&cut_parts).len() - 1;
    assert!(kept == 1 && lines(&cut).len() == 1, "{kept} parts kept");
    let (ok, text) = run(&slow);
    assert!(ok && text.contains(&format!("episodes {kept}..{} of 5", kept + 1)), "{text}");
    assert!(!cut_parts.exists());
    let rec: serde_json::Value = serde_json::from_str(&lines(&cut)[1]).unwrap();
    assert_eq!(rec["result"]["summary"]["parts"], 5);
    let eps: Vec<u64> = rec["result"]["records"].as_array().unwrap().iter().map(|e| e["episode"].as_u64().unwrap()).collect();
    assert_eq!(eps, vec![0, 1, 2, 3, 4]);
}
