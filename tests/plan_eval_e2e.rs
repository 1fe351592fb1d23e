//! End to end: a tiny random model through `hilewm eval` for every variant on the CPU backend,
//! on a small scripted-expert dataset; the records are checked, and bad input fails before work.
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::weights::model_file;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp() -> PathBuf {
    let d = std::env::temp_dir().join(format!("hilewm-plan-e2e-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn hilewm(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).output().unwrap();
    (o.status.success(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

fn setup(dir: &Path) -> (String, String, String) {
    let model = dir.join("tiny.safetensors");
    let lewm = dir.join("tiny-lewm.safetensors");
    let ds = dir.join("ds.safetensors");
    let (ok, out) = hilewm(&["init-random", "--preset", "tiny", "--seed", "3", "--out", model.to_str().unwrap()]);
    assert!(ok, "{out}");
    let mut cfg = ModelConfig::tiny();
    cfg.high = None;
    cfg.layout = hilewm::model::config::Layout::Lewm;
    model_file(&cfg, &random_params(&cfg, 3), false).unwrap().write(&lewm).unwrap();
    let (ok, out) = hilewm(&["collect", "--episodes", "12", "--seed", "1", "--out", ds.to_str().unwrap()]);
    assert!(ok, "{out}");
    (model.to_str().unwrap().into(), lewm.to_str().unwrap().into(), ds.to_str().unwrap().into())
}

/// Small budgets so the whole test takes seconds.
const SMALL: &[&str] = &[
    "--set", "low.cem.samples=16", "--set", "low.cem.iterations=2", "--set", "low.cem.topk=4",
    "--set", "high.solver.samples=16", "--set", "high.solver.iterations=2", "--set", "high.solver.topk=4",
];

#[test]
fn every_variant_runs_through_hilewm_eval_and_writes_records() {
    let dir = tmp();
    let (model, lewm, ds) = setup(&dir);
    let cases: &[(&str, &str, &[&str])] = &[
        ("flat", "pusht-d25", &["--set", "low.cem.samples=16", "--set", "low.cem.iterations=2", "--set", "low.cem.topk=4"]),
        ("hilewm", "pusht-d25", SMALL),
        ("hilewm-c", "pusht-d25", &[SMALL, &["--set", "high.solver.bank_size=64"]].concat()),
        ("hilewm-c", "pusht-d25-staged", &[SMALL, &["--set", "high.solver.bank_size=64"]].concat()),
        ("hilewm", "pusht-d25-staged", &[SMALL, &["--backend", "auto"]].concat()),
        ("oracle", "pusht-d25-staged", SMALL),
    ];
    for (i, (variant, preset, extra)) in cases.iter().enumerate() {
        let out = dir.join(format!("r{i}.jsonl"));
        let weights = if *variant == "flat" { &lewm } else { &model };
        let mut args = vec!["eval", "--weights", weights, "--dataset", &ds, "--variant", variant, "--preset", preset, "--episodes", "3", "--threads", "2", "--seeds", "42,123", "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let (ok, text) = hilewm(&args);
        assert!(ok, "{variant} {preset}: {text}");
        assert!(text.contains("over 2 seed(s)"), "{text}");
        let lines: Vec<serde_json::Value> = std::fs::read_to_string(&out).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(lines.len(), 2, "one line per seed");
        for (l, seed) in lines.iter().zip([42, 123]) {
            assert_eq!(l["config"]["seed"], seed);
            assert_eq!(l["config"]["variant"], *variant);
            let recs = l["records"].as_array().unwrap();
            assert_eq!(recs.len(), 3);
            for r in recs {
                assert!(r["final_pos_error"].as_f64().unwrap().is_finite());
                assert_eq!(r["success"].as_bool().unwrap(), !r["first_success_step"].is_null());
                if let Some(s) = r["first_success_step"].as_u64() {
                    assert!((1..=50).contains(&s));
                }
            }
            assert_eq!(l["summary"]["episodes"], 3);
        }
        // The same seed gives the same episodes to every variant (paired comparisons).
        let rows: Vec<u64> = lines[0]["records"].as_array().unwrap().iter().map(|r| r["start_row"].as_u64().unwrap()).collect();
        if i == 0 {
            std::fs::write(dir.join("rows"), format!("{rows:?}")).unwrap();
        } else {
            assert_eq!(std::fs::read_to_string(dir.join("rows")).unwrap(), format!("{rows:?}"));
        }
    }
}

#[test]
fn bad_input_fails_before_any_work() {
    let dir = tmp().join("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let (model, lewm, ds) = setup(&dir);
    let base = ["eval", "--weights", &model, "--dataset", &ds, "--episodes", "2"];
    let run = |extra: &[&str]| hilewm(&[&base[..], extra].concat());
    let (ok, t) = run(&["--variant", "flat", "--preset", "pusht-d40"]);
    assert!(!ok && t.contains("unknown preset 'pusht-d40'"), "{t}");
    let (ok, t) = run(&["--variant", "hierarchy", "--preset", "pusht-d25"]);
    assert!(!ok && t.contains("unknown variant 'hierarchy'"), "{t}");
    let (ok, t) = run(&["--variant", "flat", "--preset", "pusht-d25", "--set", "low.cem.topk=400"]);
    assert!(!ok && t.contains("top-k 400 exceeds samples 300"), "{t}");
    let (ok, t) = run(&["--variant", "hilewm-c", "--preset", "pusht-d25", "--set", "high.horizon=12"]);
    assert!(!ok && t.contains("longer than every episode of the bank's dataset"), "{t}");
    let (ok, t) = run(&["--variant", "flat", "--preset", "pusht-d25", "--split", "train"]);
    assert!(!ok && t.contains("--split picks one of the shipped trajectory files"), "{t}");
    let (ok, t) = run(&["--variant", "hilewm-c", "--preset", "pusht-d25", "--bank", "no-such-bank.safetensors"]);
    assert!(!ok && t.contains("no-such-bank.safetensors"), "{t}");
    let (ok, t) = hilewm(&["eval", "--weights", &lewm, "--dataset", &ds, "--variant", "hilewm", "--preset", "pusht-d25"]);
    assert!(!ok && t.contains("needs high-level weights"), "{t}");
    let (ok, t) = hilewm(&["eval", "--weights", &model, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "100000"]);
    assert!(!ok && t.contains("requested"), "{t}");
    let (ok, t) = hilewm(&["eval", "--list-presets"]);
    assert!(ok && t.lines().any(|l| l == "pusht-d25"), "{t}");
    let (ok, t) = hilewm(&["eval", "--weights", &model, "--dataset", &ds]);
    assert!(!ok && t.contains("--variant"), "{t}");
}
