//! Timestamp profiling (its own binary: profiling is a per-device switch) and `hilewm info`.
#![cfg(feature = "gpu")]
mod gpu_support;
use gpu_support::*;
use hilewm::backend::gpu::kernels::*;
use hilewm::backend::gpu::program::ProgramBuilder;

/// True (after a loud SKIPPED line) when the adapter has no timestamp queries; a failure instead
/// under HILEWM_REQUIRE_GPU=1, where every GPU test must run (lavapipe has them).
fn no_timestamps(ctx: &hilewm::backend::gpu::GpuContext, test: &str) -> bool {
    if ctx.dev.has_timestamps() {
        return false;
    }
    let label = ctx.dev.summary.label();
    assert!(std::env::var(hilewm::backend::gpu::REQUIRE_GPU_ENV).as_deref() != Ok("1"), "{test}: adapter {label} has no timestamp queries");
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "\n*** SKIPPED GPU TEST {test}: adapter {label} has no timestamp queries ***");
    true
}

#[test]
fn profiler_times_every_dispatch_per_stage_and_writes_a_chrome_trace() {
    let Some(ctx) = gpu("profiler_times_every_dispatch_per_stage_and_writes_a_chrome_trace") else { return };
    if no_timestamps(&ctx, "profiler_times_every_dispatch_per_stage_and_writes_a_chrome_trace") {
        let e = ctx.set_profiling(true).unwrap_err().to_string();
        assert!(e.contains("timestamp"), "{e}");
        return;
    }
    let mut r = rng(1);
    let (m, n, k) = (40, 30, 20);
    let x = ctx.upload("x", &rand_vec(&mut r, m * k, 1.0));
    let w = ctx.upload("w", &rand_vec(&mut r, n * k, 1.0));
    let o = ctx.buffer("o", (m * n * 4) as u64);
    let o2 = ctx.buffer("o2", (m * n * 4) as u64);
    let mut pb = ProgramBuilder::new(&ctx);
    pb.stage("alpha");
    pb.gemm(GemmParams::new(m, n, k), &x, &w, None, None, &o);
    pb.gemm(GemmParams::new(m, n, k), &x, &w, None, None, &o);
    pb.stage("beta");
    pb.rows(RowsParams::new(m, n).act(Act::Silu), &o, None, &o2);
    let prog = pb.finish();
    ctx.set_profiling(true).unwrap();
    let got = ctx.run(&[&prog], Some((&o2, (m * n * 4) as u64))).unwrap();
    assert_eq!(got.len(), m * n);
    let (stages, kernels) = ctx.with_profiler(|p| p.summary()).unwrap();
    // The Chrome trace, written and read back: one complete event ("X") per dispatch in its
    // stage's thread, with finite non-negative times, and one thread name per stage.
    let path = std::env::temp_dir().join(format!("hilewm-profile-{}.json", std::process::id()));
    ctx.with_profiler(|p| p.write_chrome_trace(&path)).unwrap().unwrap();
    let trace: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    std::fs::remove_file(&path).unwrap();
    let events = trace["traceEvents"].as_array().unwrap();
    let of = |ph: &str| events.iter().filter(|e| e["ph"] == ph).collect::<Vec<_>>();
    let threads: Vec<&str> = of("M").iter().map(|e| e["args"]["name"].as_str().unwrap()).collect();
    assert!(threads.contains(&"alpha") && threads.contains(&"beta") && threads.len() == 2, "{threads:?}");
    let dispatches = of("X");
    assert_eq!(dispatches.len(), 3, "{trace}");
    let in_stage = |st: &str| dispatches.iter().filter(|e| e["cat"] == st).count();
    assert_eq!((in_stage("alpha"), in_stage("beta")), (2, 1), "{trace}");
    for e in &dispatches {
        let (ts, dur) = (e["ts"].as_f64().unwrap(), e["dur"].as_f64().unwrap());
        assert!(ts.is_finite() && dur.is_finite() && ts >= 0.0 && dur >= 0.0, "{e}");
        assert!(e["name"].as_str().is_some_and(|n| !n.is_empty()), "{e}");
    }
    ctx.set_profiling(false).unwrap();
    let names: Vec<(&str, usize)> = stages.iter().map(|s| (s.0.as_str(), s.1)).collect();
    assert!(names.contains(&("alpha", 2)) && names.contains(&("beta", 1)), "{names:?}");
    assert!(kernels.iter().any(|k| k.0.starts_with("gemm") && k.1 == 2), "{kernels:?}");
    assert!(stages.iter().all(|s| s.2 >= 0.0 && s.2.is_finite()));
}

#[test]
fn profiler_trace_is_chrome_json() {
    let Some(ctx) = gpu("profiler_trace_is_chrome_json") else { return };
    if no_timestamps(&ctx, "profiler_trace_is_chrome_json") {
        return;
    }
    let p = hilewm::backend::gpu::profile::Profiler::new(&ctx.dev.queue);
    let v = p.chrome_trace();
    assert!(v["traceEvents"].as_array().unwrap().is_empty());
}

#[test]
fn info_lists_adapters_and_names_the_chosen_one() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hilewm")).arg("info").env("NODEVICE_SELECT", "1").output().unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("adapters seen:"), "{s}");
    if gpu("info_lists_adapters_and_names_the_chosen_one").is_some() {
        assert!(s.contains("chosen") && s.contains("max storage binding"), "{s}");
    }
    // A backend filter that matches nothing: no adapter, a clear line, no panic.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hilewm")).arg("info").env("WGPU_BACKEND", "metal").output().unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("no adapter chosen") && s.contains("no GPU adapter found"), "{s}");
    // A forced name that matches nothing names what was seen.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hilewm")).args(["info", "--adapter", "no-such-gpu"]).output().unwrap();
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("no-such-gpu"), "{s}");
}

#[test]
fn auto_backend_falls_back_to_cpu_without_an_adapter() {
    let dir = std::env::temp_dir().join(format!("hilewm-gpu-auto-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let w = dir.join("tiny.safetensors");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_hilewm")).args(["init-random", "--preset", "tiny", "--out"]).arg(&w).status().unwrap();
    assert!(st.success());
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hilewm"))
        .args(["bench", "--backend", "auto", "--preset", "tiny", "--envs", "1", "--samples", "4", "--iterations", "1", "--images", "1", "--threads", "1"])
        .env("WGPU_BACKEND", "metal")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("using the CPU backend"), "{err}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hilewm"))
        .args(["bench", "--backend", "gpu", "--preset", "tiny", "--envs", "1", "--samples", "4", "--iterations", "1", "--images", "1"])
        .env("WGPU_BACKEND", "metal")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no GPU adapter found"), "{err}");
}
