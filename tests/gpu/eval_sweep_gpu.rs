//! `hilewm sweep`, `report --video` and `diagnose` on the GPU backend (lavapipe in CI): they
//! run unchanged, and the forecast errors that involve no search match the CPU backend's.
//! Skipped loudly without an adapter (a failure under HILEWM_REQUIRE_GPU=1).
use crate::gpu_support;

use std::process::Command;

fn hilewm(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).env("RUST_BACKTRACE", "0").output().unwrap();
    (o.status.success(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

#[test]
fn sweep_report_and_diagnose_run_on_the_gpu_backend() {
    if gpu_support::gpu("sweep_report_and_diagnose_run_on_the_gpu_backend").is_none() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("hilewm-sweep-gpu-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir); // an earlier run's results under a recycled process id
    std::fs::create_dir_all(&dir).unwrap();
    let (model, ds) = (dir.join("tiny.safetensors"), dir.join("ds.safetensors"));
    let (model, ds) = (model.to_str().unwrap(), ds.to_str().unwrap());
    let (ok, out) = hilewm(&["init-random", "--preset", "tiny", "--seed", "3", "--out", model]);
    assert!(ok, "{out}");
    let (ok, out) = hilewm(&["collect", "--episodes", "8", "--seed", "2", "--out", ds]);
    assert!(ok, "{out}");
    let grid = dir.join("g.toml");
    let low = r#"["low.cem.samples=12", "low.cem.iterations=2", "low.cem.topk=3""#;
    let high = r#""high.solver.samples=12", "high.solver.iterations=2", "high.solver.topk=3"]"#;
    std::fs::write(
        &grid,
        format!(
            "name = \"gpu\"\nseeds = [42]\nepisodes = 2\n\
             [[cell]]\npreset = \"pusht-d25\"\nvariant = \"flat\"\nset = {low}]\n\
             [[cell]]\npresets = [\"pusht-d25\", \"pusht-d25-staged\"]\nvariant = \"hilewm\"\nset = {low}, {high}\n"
        ),
    )
    .unwrap();
    let results = dir.join("r.jsonl");
    let small_high = ["--set", "high.solver.samples=12", "--set", "high.solver.iterations=2", "--set", "high.solver.topk=3"];
    let (ok, text) = hilewm(&["sweep", grid.to_str().unwrap(), "--backend", "gpu", "--weights", model, "--dataset", ds, "--out", results.to_str().unwrap()]);
    assert!(ok, "{text}");
    assert!(text.contains("3 to run") && text.contains("3 cells appended"), "{text}");
    let rep = dir.join("rep");
    let (ok, text) = hilewm(&[
        "report", results.to_str().unwrap(), "--out-dir", rep.to_str().unwrap(), "--backend", "gpu", "--weights", model, "--dataset", ds, "--video",
        "pusht-d25-staged/hilewm/42:1", "--video-size", "32",
    ]);
    assert!(ok, "{text}");
    assert!(text.contains("-ep1.gif") && rep.join("report.md").exists(), "{text}");

    let forecast = |backend: &str| -> serde_json::Value {
        let out = dir.join(format!("diag-{backend}.json"));
        let args = [&["diagnose", "--backend", backend, "--weights", model, "--dataset", ds, "--pairs", "5", "--threads", "2", "--out", out.to_str().unwrap()], &small_high[..]].concat();
        let (ok, text) = hilewm(&args);
        assert!(ok, "{backend}: {text}");
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
    };
    let (g, c) = (forecast("gpu"), forecast("cpu"));
    let values = |v: &serde_json::Value, k: &str| -> Vec<f64> { v[k].as_array().unwrap_or_else(|| panic!("{k}: {v}")).iter().map(|x| x.as_f64().unwrap()).collect() };
    for k in ["teacher_forced", "open_loop_true"] {
        let (a, b) = (values(&g, k), values(&c, k));
        assert!(!b.is_empty(), "{k}: no values");
        // compare() fails on a length mismatch or a non-finite value, naming it.
        let a: Vec<f32> = a.iter().map(|&x| x as f32).collect();
        hilewm::tensor::assert_close(&format!("{k}: gpu vs cpu"), &a, &b, hilewm::tensor::Floor::Abs(1e-6), 1e-3);
    }
    assert_eq!(values(&g, "open_loop_cem").len(), values(&c, "open_loop_cem").len());
    assert!(values(&g, "open_loop_cem").iter().all(|v| v.is_finite()));
}
