//! The same f32 numbers on every CPU kernel path (`HILEWM_CPU_PATH`): `hilewm forward` on every
//! committed fixture (encoder, rollouts, costs, high-level subgoals, macro latents, decoder)
//! and a whole eval's results write the same bits under each path this CPU runs. The portable
//! path is the reference and runs everywhere; a path the CPU lacks is skipped with a line on
//! stderr, or fails under `HILEWM_REQUIRE_CPU_FEATURES`.
use hilewm::model::cpu_path::{self, CpuPath};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn run(path: CpuPath, args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).env(cpu_path::PATH_ENV, path.name()).output().unwrap();
    assert!(o.status.success(), "{} {args:?}: {}", path.name(), String::from_utf8_lossy(&o.stderr));
    o
}

fn tmp(name: &str) -> PathBuf {
    // Cleared once per process: a recycled process id may find an earlier run's files here.
    static FRESH: std::sync::Once = std::sync::Once::new();
    let dir = std::env::temp_dir().join(format!("hilewm-cpu-paths-{}", std::process::id()));
    FRESH.call_once(|| {
        let _ = std::fs::remove_dir_all(&dir);
    });
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn paths() -> Vec<CpuPath> {
    cpu_path::testable_paths("comparing the kernel paths")
}

fn fixture(name: &str, file: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name).join(file).to_str().unwrap().to_string()
}

#[test]
fn forward_writes_the_same_bytes_on_every_path() {
    let paths = paths();
    for name in ["tiny", "tiny-lewm", "tiny-v5-f16", "tiny-cnn", "tiny-bf16"] {
        let mut outs: Vec<(CpuPath, Vec<u8>)> = Vec::new();
        for &path in &paths {
            let out = tmp(&format!("{name}-{}.safetensors", path.name()));
            let out_s = out.to_str().unwrap();
            // Two threads: the column split of the GEMMs is part of what must not matter.
            run(path, &["forward", "--weights", &fixture(name, "model.safetensors"), "--inputs", &fixture(name, "inputs.safetensors"), "--out", out_s, "--threads", "2"]);
            outs.push((path, std::fs::read(&out).unwrap()));
        }
        let (p0, reference) = &outs[0];
        assert!(reference.len() > 100, "{name}: no output");
        for (p, bytes) in &outs[1..] {
            assert!(bytes == reference, "{name}: forward under {} differs from {}", p.name(), p0.name());
        }
    }
}

/// The results file of an eval with every field that a clock or the kernel's name fills
/// removed: what must be the same on every path.
fn results_without_clocks(path: &Path) -> Vec<serde_json::Value> {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.retain(|k, _| !is_clock_or_machine(k));
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            strip(&mut v);
            v
        })
        .collect()
}

/// Wall-clock measurements and the description of the kernel that ran.
fn is_clock_or_machine(key: &str) -> bool {
    key.ends_with("_s") || key.ends_with("_ms") || key.contains("seconds") || key.contains("time") || key == "gemm" || key == "created"
}

/// MPPI weights every candidate by its cost, so a last-bit difference in a cost moves the
/// executed actions and the final errors: the eval is as sensitive as the forward pass.
fn eval_under(path: CpuPath, model: &str, data: &str, out: &Path) -> Vec<serde_json::Value> {
    let _ = std::fs::remove_file(out);
    run(path, &["eval", "--weights", model, "--dataset", data, "--variant", "flat", "--preset", "pusht-d25-mppi", "--episodes", "3",
        "--set", "low.mppi.samples=16", "--set", "low.mppi.iterations=2", "--set", "low.mppi.topk=4", "--threads", "2", "--out", out.to_str().unwrap()]);
    results_without_clocks(out)
}

#[test]
fn an_eval_records_the_same_episodes_on_every_path() {
    let dir = tmp("eval");
    std::fs::create_dir_all(&dir).unwrap();
    let (model, data) = (dir.join("tiny.safetensors"), dir.join("ds.safetensors"));
    let (model, data) = (model.to_str().unwrap(), data.to_str().unwrap());
    run(CpuPath::Portable, &["init-random", "--preset", "tiny", "--seed", "5", "--out", model]);
    run(CpuPath::Portable, &["collect", "--episodes", "12", "--seed", "2", "--out", data]);
    let results: Vec<_> = paths().into_iter().map(|p| (p, eval_under(p, model, data, &dir.join(format!("r-{}.jsonl", p.name()))))).collect();
    let (p0, reference) = &results[0];
    let text = serde_json::to_string(reference).unwrap();
    assert!(text.matches("\"final_pos_error\"").count() == 3, "not three episode records: {text}");
    for (p, r) in &results[1..] {
        assert!(r == reference, "eval under {} differs from {}:\n{}\n{text}", p.name(), p0.name(), serde_json::to_string(r).unwrap());
    }
    // The comparison has the power to fail: matrixmultiply's other summation order shows.
    let other = eval_under(CpuPath::Matrixmultiply, model, data, &dir.join("r-matrixmultiply.jsonl"));
    assert!(&other != reference, "matrixmultiply's eval equals the reference: this test could not tell arithmetics apart");
}
