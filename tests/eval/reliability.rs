//! Reliability, as a hostile but realistic user meets it: budgets the machine cannot hold,
//! outputs that would clobber inputs or unrelated files, bad paths found before any work,
//! non-finite numbers, results files that could mix (identity, concurrent writers, garbage
//! tails), and a few error messages that must name their cause.
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::{CandShape, Latents, WorldModel};
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::weights::{Entry, TensorFile};
use hilewm::model::load::LoadedWeights;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

pub(super) fn hilewm(args: &[&str]) -> (bool, String) {
    hilewm_env(args, &[])
}

/// `hilewm` with extra environment variables.
pub(super) fn hilewm_env(args: &[&str], env: &[(&str, &str)]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).env("RUST_BACKTRACE", "0").envs(env.iter().copied()).output().unwrap();
    (o.status.success(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

pub(super) struct Setup {
    pub(super) dir: PathBuf,
    pub(super) model: String,
    pub(super) other_model: String,
    pub(super) dataset: String,
    pub(super) grid: String,
}

/// Two tiny random models, a small dataset and a one-cell grid, shared by every test here.
pub(super) fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("hilewm-reliability-{}", std::process::id()));
        // A recycled process id may find an earlier run's results here, which a sweep resumes.
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = |n: &str| dir.join(n).to_str().unwrap().to_string();
        let (model, other_model, dataset, grid) = (path("tiny.safetensors"), path("tiny-other.safetensors"), path("ds.safetensors"), path("grid.toml"));
        for (seed, out) in [("3", &model), ("4", &other_model)] {
            let (ok, text) = hilewm(&["init-random", "--preset", "tiny", "--seed", seed, "--out", out]);
            assert!(ok, "{text}");
        }
        let (ok, text) = hilewm(&["collect", "--episodes", "12", "--seed", "1", "--out", &dataset]);
        assert!(ok, "{text}");
        std::fs::write(
            &grid,
            "name = \"one\"\nseeds = [42]\nepisodes = 2\n\n[[cell]]\npreset = \"pusht-d25-flat-h5-r5\"\nvariant = \"flat\"\nset = [\"low.cem.samples=8\", \"low.cem.iterations=1\", \"low.cem.topk=2\"]\n",
        )
        .unwrap();
        Setup { dir, model, other_model, dataset, grid }
    })
}

pub(super) fn sweep(out: &Path, weights: &str, extra: &[&str]) -> (bool, String) {
    let s = setup();
    let mut args = vec!["sweep", &s.grid, "--weights", weights, "--dataset", &s.dataset, "--threads", "1", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    hilewm(&args)
}

pub(super) fn eval(extra: &[&str]) -> (bool, String) {
    let s = setup();
    let base = ["eval", "--weights", &s.model, "--dataset", &s.dataset, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "2", "--threads", "1"];
    hilewm(&[&base[..], extra].concat())
}

/// A fresh results file `name` with the one-cell grid swept into it on the tiny model.
pub(super) fn swept(name: &str) -> PathBuf {
    let out = fresh(name);
    let (ok, t) = sweep(&out, &setup().model, &[]);
    assert!(ok, "{t}");
    out
}

pub(super) fn fresh(name: &str) -> PathBuf {
    let p = setup().dir.join(name);
    let _ = std::fs::remove_file(&p);
    let _ = std::fs::remove_dir_all(&p);
    p
}

// 1. Resources are bounded before they are taken.

#[test]
fn a_budget_the_machine_cannot_hold_is_refused_naming_its_fields() {
    let (ok, t) = eval(&["--set", "low.cem.samples=1000000000"]);
    assert!(!ok && t.contains("low.cem.samples = 1000000000") && t.contains("would need about") && t.contains("available"), "{t}");
    let (ok, t) = eval(&["--set", "low.horizon=1000000000", "--set", "low.receding=1"]);
    assert!(!ok && t.contains("low.horizon = 1000000000") && t.contains("would need about"), "{t}");
    // A sweep refuses it before creating its results file.
    let out = fresh("huge.jsonl");
    let (ok, t) = sweep(&out, &setup().model, &["--set", "low.cem.samples=1000000000"]);
    assert!(!ok && t.contains("low.cem.samples = 1000000000"), "{t}");
    assert!(!out.exists());
    let s = setup();
    let (ok, t) = hilewm(&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--d", "50", "--h_h", "2", "--pairs", "4", "--set", "high.solver.samples=1000000000"]);
    assert!(!ok && t.contains("high.solver.samples = 1000000000") && t.contains("would need about"), "{t}");
}

#[test]
fn more_threads_than_cores_are_capped_with_a_note() {
    let s = setup();
    let inputs = fresh("ctx.safetensors");
    let d = ModelConfig::tiny().latent_dim();
    let mut f = TensorFile::new();
    f.insert("context", Entry::from_f32(vec![1, d], &vec![0.1; d]));
    f.insert("actions", Entry::from_f32(vec![1, 2, 1, ModelConfig::tiny().block_dim()], &vec![0.2; 2 * ModelConfig::tiny().block_dim()]));
    f.write(&inputs).unwrap();
    let out = fresh("fwd.safetensors");
    let (ok, t) = hilewm(&["forward", "--weights", &s.model, "--inputs", inputs.to_str().unwrap(), "--out", out.to_str().unwrap(), "--threads", "100000"]);
    assert!(ok && t.contains("--threads 100000") && t.contains("cores; using"), "{t}");
    // The capped run computes what one thread in this process computes, bit for bit.
    let got = TensorFile::read(&out).unwrap().f32("low_final").unwrap();
    let w = LoadedWeights::load(&s.model).unwrap();
    let ctx = Latents::new(1, d, vec![0.1; d]).unwrap();
    let want = CpuBackend::new(&w, 1).unwrap().low_rollout(&ctx, &vec![0.2; 2 * ModelConfig::tiny().block_dim()], CandShape { envs: 1, cands: 2, horizon: 1, dim: ModelConfig::tiny().block_dim() }).unwrap();
    assert_eq!(got.shape, vec![1, 2, d]);
    assert_eq!(got.data, want.data);
}

/// `text` with the value of every field named `*_seconds` or `*_seconds_per_step` replaced by
/// 0, and how many there were: wall-clock times, the only fields of a results file that may
/// differ between two runs of the same cell (they measure the machine, not the plan).
pub(crate) fn without_timings(text: &str) -> (String, usize) {
    let (mut out, mut rest, mut n) = (String::new(), text, 0);
    while let Some(i) = rest.find("_seconds") {
        let after = &rest[i + "_seconds".len()..];
        let field_end = if after.starts_with("_per_step\":") { "_per_step\":".len() } else if after.starts_with("\":") { 2 } else { 0 };
        if field_end == 0 {
            out.push_str(&rest[..i + 1]);
            rest = &rest[i + 1..];
            continue;
        }
        let value = &after[field_end..];
        let len = value.find([',', '}']).unwrap_or(value.len());
        out.push_str(&rest[..i + "_seconds".len() + field_end]);
        out.push('0');
        rest = &value[len..];
        n += 1;
    }
    out.push_str(rest);
    (out, n)
}

#[test]
fn without_timings_blanks_only_wall_clock_fields() {
    let (t, n) = without_timings(r#"{"plan_seconds":1.25,"wall_seconds_per_step":3e-5,"seconds":7,"setup_seconds":0.5}"#);
    assert_eq!((t.as_str(), n), (r#"{"plan_seconds":0,"wall_seconds_per_step":0,"seconds":7,"setup_seconds":0}"#, 3));
}

#[test]
fn an_eval_at_one_thread_and_at_three_writes_the_same_results_file() {
    // A hierarchical cell (encoder, macro latents, both levels' rollouts and costs) and a flat
    // one. On a 2-core machine `--threads 3` runs 2 threads (capped, with a note): the backend's
    // own test (tests/model/threads.rs) covers 5 threads.
    let s = setup();
    let low = ["--set", "low.cem.samples=24", "--set", "low.cem.iterations=2", "--set", "low.cem.topk=4"];
    let high = ["--set", "high.solver.samples=24", "--set", "high.solver.iterations=2", "--set", "high.solver.topk=4", "--set", "high.solver.bank_size=64"];
    for (variant, sets) in [("hilewm-c", [&low[..], &high].concat()), ("flat", low.to_vec())] {
        let run = |threads: &str| -> String {
            let out = fresh(&format!("threads-{variant}-{threads}.jsonl"));
            let base = ["eval", "--weights", &s.model, "--dataset", &s.dataset, "--variant", variant, "--preset", "pusht-d25", "--episodes", "3"];
            let (ok, t) = hilewm(&[&base[..], &sets, &["--threads", threads, "--out", out.to_str().unwrap()]].concat());
            assert!(ok, "{t}");
            std::fs::read_to_string(&out).unwrap()
        };
        let (one, three) = (run("1"), run("3"));
        let ((a, n), (b, m)) = (without_timings(&one), without_timings(&three));
        assert!(n > 0 && n == m, "{variant}: {n} and {m} timing fields");
        assert_eq!(a, b, "{variant}: the results files differ beyond their wall-clock fields");
        assert!(one.contains("\"final_pos_error\":"), "{one}");
    }
}

// 2. Outputs never clobber inputs or unrelated files; 3. checked before work.

#[test]
fn an_output_that_is_an_input_or_another_file_is_refused_untouched() {
    let s = setup();
    let weights_before = std::fs::read(&s.model).unwrap();
    let (ok, t) = eval(&["--out", &s.model]);
    assert!(!ok && t.contains("is the weights file") && t.contains("refusing"), "{t}");
    let (ok, t) = sweep(Path::new(&s.dataset), &s.model, &[]);
    assert!(!ok && t.contains("is the dataset"), "{t}");
    let (ok, t) = sweep(Path::new(&s.grid), &s.model, &[]);
    assert!(!ok && t.contains("is the grid file"), "{t}");
    assert_eq!(std::fs::read(&s.model).unwrap(), weights_before);
    // A file that is not a results file is never appended to.
    let notes = fresh("notes.jsonl");
    std::fs::write(&notes, "{\"mine\": 1}\n").unwrap();
    for (ok, t) in [sweep(&notes, &s.model, &[]), eval(&["--out", notes.to_str().unwrap()])] {
        assert!(!ok && t.contains("not a hilewm results file"), "{t}");
    }
    // Not even a one-line file without a newline (which a killed run's partial header could be).
    std::fs::write(&notes, "todo").unwrap();
    let (ok, t) = sweep(&notes, &s.model, &[]);
    assert!(!ok && t.contains("not a hilewm results file"), "{t}");
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "todo");
    // collect replaces only datasets, and fills only collection folders.
    let (ok, t) = hilewm(&["collect", "--episodes", "1", "--out", &s.model]);
    assert!(!ok && t.contains("not a readable hilewm dataset"), "{t}");
    assert_eq!(std::fs::read(&s.model).unwrap(), weights_before);
    let folder = fresh("unrelated");
    std::fs::create_dir_all(&folder).unwrap();
    std::fs::write(folder.join("keep.txt"), "mine").unwrap();
    let (ok, t) = hilewm(&["collect", "--episodes", "1", "--out", folder.to_str().unwrap()]);
    assert!(!ok && t.contains("no collect.json"), "{t}");
    // report never writes over a results file it reads.
    let dir = fresh("rep");
    std::fs::create_dir_all(&dir).unwrap();
    let results = dir.join("report.csv");
    let (ok, t) = sweep(&results, &s.model, &[]);
    assert!(ok, "{t}");
    let before = std::fs::read(&results).unwrap();
    let (ok, t) = hilewm(&["report", results.to_str().unwrap(), "--out-dir", dir.to_str().unwrap()]);
    assert!(!ok && t.contains("is the results file"), "{t}");
    assert_eq!(std::fs::read(&results).unwrap(), before);
}

#[test]
fn bad_output_paths_fail_before_any_work_and_leave_nothing() {
    let s = setup();
    let missing = s.dir.join("no-such-folder").join("r.jsonl");
    let m = missing.to_str().unwrap();
    let (ok, t) = eval(&["--out", m, "--set", "low.cem.samples=1000000000"]);
    // The path is checked first: the error is the folder, not the budget.
    assert!(!ok && t.contains("no-such-folder") && !t.contains("would need"), "{t}");
    let (ok, t) = sweep(&missing, &s.model, &[]);
    assert!(!ok && t.contains("no-such-folder"), "{t}");
    let (ok, t) = hilewm(&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--out", m]);
    assert!(!ok && t.contains("no-such-folder"), "{t}");
    let (ok, t) = hilewm(&["bench", "--preset", "tiny", "--out", m]);
    assert!(!ok && t.contains("no-such-folder") && !t.contains("backend:"), "{t}");
    let (ok, t) = hilewm(&["init-random", "--preset", "tiny", "--out", m]);
    assert!(!ok && t.contains("no-such-folder"), "{t}");
    assert!(!s.dir.join("no-such-folder").exists());
    // A format the writer cannot produce is refused before anything is written.
    let jpg = fresh("state.jpg");
    let (ok, t) = hilewm(&["render", "--state", "256,400,256,300,0,0,0", "--size", "16", "--out", jpg.to_str().unwrap()]);
    assert!(!ok && t.contains("PNG only"), "{t}");
    assert!(!jpg.exists());
    let png = fresh("state.png");
    let (ok, t) = hilewm(&["replay", &s.dataset, "--episode", "0", "--out", png.to_str().unwrap()]);
    assert!(!ok && t.contains("GIF only"), "{t}");
    assert!(!png.exists());
}

#[test]
fn single_file_writers_replace_a_killed_runs_temporary() {
    let png = fresh("scene.png");
    let stale = setup().dir.join(".scene.png.partial");
    std::fs::write(&stale, b"half a PNG from a killed run").unwrap();
    let (ok, t) = hilewm(&["render", "--state", "256,400,256,300,0,0,0", "--size", "16", "--out", png.to_str().unwrap()]);
    assert!(ok, "{t}");
    assert!(!stale.exists());
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
}

// 4. Non-finite numbers are an error wherever they enter.

fn tiny_backend() -> CpuBackend {
    let cfg = ModelConfig::tiny();
    let w = LoadedWeights { params: random_params(&cfg, 0), config: cfg, dtypes: Default::default() };
    CpuBackend::new(&w, 1).unwrap()
}

#[test]
fn non_finite_latents_and_costs_are_errors() {
    let mut be = tiny_backend();
    let cfg = be.config().clone();
    let (d, a) = (cfg.latent_dim(), cfg.block_dim());
    let shape = CandShape { envs: 1, cands: 2, horizon: 1, dim: a };
    let ok = Latents::new(1, d, vec![0.1; d]).unwrap();
    let mut nan = ok.clone();
    nan.data[3] = f32::NAN;
    let cands = vec![0.5; shape.len()];
    let e = be.low_costs(&nan, &ok, &cands, shape).unwrap_err().to_string();
    assert!(e.contains("context latent value 3 is not finite"), "{e}");
    let e = be.low_costs(&ok, &nan, &cands, shape).unwrap_err().to_string();
    assert!(e.contains("goal latent value 3 is not finite"), "{e}");
    let e = be.low_rollout(&nan, &cands, shape).unwrap_err().to_string();
    assert!(e.contains("context latent"), "{e}");
    let h = cfg.high.as_ref().unwrap().macro_encoder.latent_dim;
    let hs = CandShape { envs: 1, cands: 2, horizon: 1, dim: h };
    let e = be.high_costs(&ok, &nan, &vec![0.1; hs.len()], hs).unwrap_err().to_string();
    assert!(e.contains("goal latent"), "{e}");
    be.low_costs(&ok, &ok, &cands, shape).unwrap();
    // A model whose outputs overflow f32: its costs are refused, not ranked.
    let cfg = ModelConfig::tiny();
    let mut params = random_params(&cfg, 0);
    for t in params.values_mut() {
        t.data.iter_mut().for_each(|v| *v *= 1e25);
    }
    let mut huge = CpuBackend::new(&LoadedWeights { params, config: cfg, dtypes: Default::default() }, 1).unwrap();
    let e = huge.low_costs(&ok, &ok, &cands, shape).unwrap_err().to_string();
    assert!(e.contains("low-level cost of env 0 candidate 0") && e.contains("diverged"), "{e}");
}

// 5. Results files cannot mix.

#[test]
fn a_results_file_records_its_producer_and_refuses_another() {
    let s = setup();
    let out = swept("ident.jsonl");
    let header: serde_json::Value = serde_json::from_str(std::fs::read_to_string(&out).unwrap().lines().next().unwrap()).unwrap();
    let id = &header["identity"];
    assert_eq!(id["precision"], "f32");
    assert_eq!(id["backend"], "cpu");
    assert_eq!(id["binary"], format!("hilewm {}", env!("CARGO_PKG_VERSION")));
    assert!(id["weights"].as_str().unwrap().len() > 16 && id["dataset"].is_string(), "{header}");
    // Remove the record so there is work to resume, then resume with another model.
    let header_line = std::fs::read_to_string(&out).unwrap().lines().next().unwrap().to_string() + "\n";
    std::fs::write(&out, &header_line).unwrap();
    let (ok, t) = sweep(&out, &s.other_model, &[]);
    assert!(!ok && t.contains("cannot resume") && t.contains("weights: "), "{t}");
    assert!(t.contains(id["weights"].as_str().unwrap()), "both identities are named: {t}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), header_line);
    // eval --out is a results file too: resuming it with another model is refused the same way.
    let ev = fresh("eval.jsonl");
    let (ok, t) = eval(&["--set", "low.cem.samples=8", "--set", "low.cem.iterations=1", "--set", "low.cem.topk=2", "--out", ev.to_str().unwrap()]);
    assert!(ok, "{t}");
    let (ok, t) = eval(&["--set", "low.cem.samples=8", "--set", "low.cem.iterations=1", "--set", "low.cem.topk=2", "--out", ev.to_str().unwrap()]);
    assert!(ok && t.contains("already in"), "{t}");
    let (ok, t) = hilewm(&[
        "eval", "--weights", &s.other_model, "--dataset", &s.dataset, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "2", "--threads", "1",
        "--set", "low.cem.samples=8", "--set", "low.cem.iterations=1", "--set", "low.cem.topk=2", "--out", ev.to_str().unwrap(),
    ]);
    assert!(!ok && t.contains("cannot resume") && t.contains("weights: "), "{t}");
}

#[test]
fn a_second_writer_is_told_who_holds_the_file() {
    let s = setup();
    let out = fresh("locked.jsonl");
    let lock = hilewm::outfile::WriterLock::acquire(&out).unwrap();
    let (ok, t) = sweep(&out, &s.model, &[]);
    assert!(!ok && t.contains(&format!("process {}", std::process::id())) && t.contains("holds its lock"), "{t}");
    assert!(!out.exists());
    drop(lock);
    let (ok, t) = sweep(&out, &s.model, &[]);
    assert!(ok, "{t}");
}

#[test]
fn a_garbage_tail_is_cut_even_when_nothing_is_left_to_run() {
    let s = setup();
    let out = swept("tail.jsonl");
    let clean = std::fs::read(&out).unwrap();
    let mut dirty = clean.clone();
    dirty.extend_from_slice(b"{\"key\": \"garb");
    std::fs::write(&out, &dirty).unwrap();
    let (ok, t) = sweep(&out, &s.model, &[]);
    assert!(ok && t.contains("cut off a partial line") && t.contains("nothing to run"), "{t}");
    assert_eq!(std::fs::read(&out).unwrap(), clean);
}

// 6. Messages that name their cause.

#[test]
fn small_errors_name_their_cause() {
    let s = setup();
    let (ok, t) = eval(&["--set", "high.solver.samples=64"]);
    assert!(!ok && t.contains("flat variant has no [high] config") && t.contains("high.solver.samples") && !t.contains("missing field"), "{t}");
    let (ok, t) = eval(&["--seeds", "1,1"]);
    assert!(!ok && t.contains("seed 1 is listed twice"), "{t}");
    let (ok, t) = sweep(&fresh("dup.jsonl"), &s.model, &["--seeds", "5,5"]);
    assert!(!ok && t.contains("seed 5 is listed twice"), "{t}");
    let (ok, t) = hilewm(&["diagnose", "--weights", &s.model, "--dataset", &s.dataset, "--pairs", "0"]);
    assert!(!ok && t.contains("--pairs"), "{t}");
    // A pixels tensor of the wrong size shows its own shape, channels included.
    let inputs = fresh("px.safetensors");
    let mut f = TensorFile::new();
    f.insert("pixels", Entry::from_u8(vec![2, 8, 8, 3], vec![0; 2 * 8 * 8 * 3]));
    f.write(&inputs).unwrap();
    let (ok, t) = hilewm(&["forward", "--weights", &s.model, "--inputs", inputs.to_str().unwrap(), "--out", fresh("o.safetensors").to_str().unwrap()]);
    let s_img = ModelConfig::tiny().encoder.image_size();
    assert!(!ok && t.contains(&format!("expected shape [2, {s_img}, {s_img}, 3], got [2, 8, 8, 3]")), "{t}");
}

/// `eval --dry-run` shows the cells that would run: one per --seeds value, each with its own
/// seed and key (it showed the preset's seed 42 whatever --seeds said).
#[test]
fn a_dry_run_shows_each_seed_it_would_run() {
    let (ok, t) = eval(&["--seeds", "7,9", "--dry-run"]);
    assert!(ok, "{t}");
    assert!(t.contains("seed = 7") && t.contains("seed = 9") && !t.contains("seed = 42"), "{t}");
    assert_eq!(t.matches("# cell flat-d25-s7-e2-").count() + t.matches("# cell flat-d25-s9-e2-").count(), 2, "{t}");
}
