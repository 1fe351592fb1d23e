//! End to end on the GPU backend (lavapipe in CI): a tiny random model through `hilewm eval`
//! for every variant (and the iCEM and MPPI low levels) with `--backend gpu`; the records must
//! be complete and valid. Skipped
//! loudly without an adapter (a failure under HILEWM_REQUIRE_GPU=1).
use crate::gpu_support;

use hilewm::model::config::{Layout, ModelConfig};
use hilewm::model::init::random_params;
use hilewm::model::load::model_file;
use std::process::Command;

fn hilewm(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).output().unwrap();
    (o.status.success(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

#[test]
fn every_variant_runs_on_the_gpu_backend() {
    if gpu_support::gpu("every_variant_runs_on_the_gpu_backend").is_none() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("hilewm-gpu-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir); // an earlier run's results under a recycled process id
    std::fs::create_dir_all(&dir).unwrap();
    let (model, lewm, ds) = (dir.join("tiny.safetensors"), dir.join("tiny-lewm.safetensors"), dir.join("ds.safetensors"));
    let cfg = ModelConfig::tiny();
    model_file(&cfg, &random_params(&cfg, 3), false).unwrap().write(&model).unwrap();
    let lcfg = ModelConfig { high: None, layout: Layout::Lewm, ..ModelConfig::tiny() };
    model_file(&lcfg, &random_params(&lcfg, 3), false).unwrap().write(&lewm).unwrap();
    let (ok, out) = hilewm(&["collect", "--episodes", "8", "--seed", "2", "--out", ds.to_str().unwrap()]);
    assert!(ok, "{out}");
    let small = [
        "--set", "low.cem.samples=12", "--set", "low.cem.iterations=2", "--set", "low.cem.topk=3",
        "--set", "high.solver.samples=12", "--set", "high.solver.iterations=2", "--set", "high.solver.topk=3",
    ];
    // Only the settings of the solver a cell runs: the others would be refused as without effect.
    let icem = ["--set", "low.icem.samples=12", "--set", "low.icem.iterations=2", "--set", "low.icem.topk=3"];
    let mppi = ["--set", "low.mppi.samples=12", "--set", "low.mppi.iterations=2", "--set", "low.mppi.topk=3"];
    let cases = [("flat", "pusht-d25"), ("hilewm", "pusht-d25"), ("hilewm-c", "pusht-d25-staged"), ("oracle", "pusht-d25-staged"), ("flat", "pusht-d25-icem"), ("flat", "pusht-d25-mppi")];
    for (variant, preset) in cases {
        let out = dir.join(format!("{variant}-{preset}.jsonl"));
        let weights = if variant == "flat" { &lewm } else { &model };
        let mut args = vec![
            "eval", "--backend", "gpu", "--weights", weights.to_str().unwrap(), "--dataset", ds.to_str().unwrap(),
            "--variant", variant, "--preset", preset, "--episodes", "2", "--out", out.to_str().unwrap(),
        ];
        let extra: &[&str] = match (variant, preset) {
            (_, p) if p.ends_with("icem") => &icem,
            (_, p) if p.ends_with("mppi") => &mppi,
            ("flat", _) => &small[..6],
            _ => &small,
        };
        args.extend_from_slice(extra);
        if variant == "hilewm-c" {
            args.extend_from_slice(&["--set", "high.solver.bank_size=32"]);
        }
        let (ok, text) = hilewm(&args);
        assert!(ok, "{variant} {preset}: {text}");
        // Line 1 is the results header; line 2 the seed's record.
        let line: serde_json::Value = serde_json::from_str(std::fs::read_to_string(&out).unwrap().lines().nth(1).unwrap()).unwrap();
        let recs = line["result"]["records"].as_array().unwrap();
        assert_eq!(recs.len(), 2, "{variant}");
        for r in recs {
            assert!(r["final_pos_error"].as_f64().unwrap().is_finite(), "{variant}");
            assert_eq!(r["success"].as_bool().unwrap(), !r["first_success_step"].is_null());
        }
    }
}
