//! `hilewm bench`: throughput figures of a backend, printed and written as JSON.
use super::engine::{BackendKind, EngineArgs};
use anyhow::{bail, Result};
use clap::Args;
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::WorldModel;
use hilewm::eval::bench::{self, BenchOptions, Figure};
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::model::predictor::Savings;
use hilewm::model::load::{model_file, LoadedWeights};
use std::path::PathBuf;

#[derive(Args)]
pub struct BenchArgs {
    #[command(flatten)]
    engine: EngineArgs,
    /// Random model of this preset (ignored with --weights).
    #[arg(long, default_value = "lewm-pusht")]
    preset: String,
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Env counts of the flat solves.
    #[arg(long, value_delimiter = ',', default_value = "1,50")]
    envs: Vec<usize>,
    #[arg(long, default_value_t = 300)]
    samples: usize,
    #[arg(long, default_value_t = 30)]
    iterations: usize,
    #[arg(long, default_value_t = 5)]
    horizon: usize,
    #[arg(long, default_value_t = 32)]
    images: usize,
    /// Switch off the exact savings of docs/models.md 1.5 (for comparison).
    #[arg(long)]
    no_savings: bool,
    /// Only the flat (and high-level) solves: no GEMM ceiling, encoder or predictor figures
    /// (timing runs, e.g. train/bench_side_by_side.sh).
    #[arg(long)]
    solves_only: bool,
    /// Candidates per CPU work block (memory vs GEMM size).
    #[arg(long, default_value_t = 384)]
    cpu_block: usize,
    /// The GPU's fp32 peak in TFLOP/s, for the fraction-of-peak figure (default: a table of
    /// known adapters).
    #[arg(long)]
    peak_tflops: Option<f64>,
    /// Env counts of high-level solves (Hi-LeWM weights or presets only; none by default).
    #[arg(long, value_delimiter = ',')]
    high_envs: Vec<usize>,
    #[arg(long, default_value_t = 1500)]
    high_samples: usize,
    #[arg(long, default_value_t = 40)]
    high_iterations: usize,
    #[arg(long, default_value_t = 2)]
    high_horizon: usize,
    /// Also write the figures here as JSON.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: BenchArgs) -> Result<()> {
    if a.samples == 0 || a.iterations == 0 || a.horizon == 0 || a.images == 0 || a.envs.contains(&0) {
        bail!("--samples, --iterations, --horizon, --images and every --envs value must be > 0");
    }
    if !a.high_envs.is_empty() && (a.high_samples < 10 || a.high_iterations == 0 || a.high_horizon == 0 || a.high_envs.contains(&0)) {
        bail!("--high-samples must be >= 10 (top-k 10), --high-iterations, --high-horizon and every --high-envs value > 0");
    }
    if let Some(out) = &a.out {
        let inputs: Vec<(&str, &std::path::Path)> = a.weights.iter().map(|w| ("weights file", w.as_path())).collect();
        hilewm::outfile::check_output(out, &inputs).map_err(|e| anyhow::anyhow!("--out: {e}"))?;
    }
    let threads = a.engine.threads();
    let w = match &a.weights {
        Some(p) => LoadedWeights::load(p)?,
        None => {
            let cfg = ModelConfig::preset(&a.preset)?;
            LoadedWeights::from_file(&model_file(&cfg, &random_params(&cfg, 0), false)?, cfg)?
        }
    };
    let mut be: Box<dyn WorldModel> = match a.engine.backend {
        BackendKind::Cpu => {
            let mut c = CpuBackend::with_precision(&w, threads, a.engine.precision)?;
            c.block = a.cpu_block;
            if a.no_savings {
                c.savings = Savings::NONE;
            }
            Box::new(c)
        }
        _ if a.no_savings => bail!("--no-savings is a CPU-backend comparison; the GPU backend always uses the exact savings"),
        _ => a.engine.open(&w)?,
    };
    let info = be.describe();
    println!("backend: {} ({}), precision {}", info.backend, info.device, be.precision());
    let opts = BenchOptions {
        images: a.images,
        samples: a.samples,
        iterations: a.iterations,
        topk: 30,
        horizon: a.horizon,
        envs: a.envs.clone(),
        savings: if a.no_savings { Savings::NONE } else { Savings::ALL },
        solves_only: a.solves_only,
        high_envs: a.high_envs.clone(),
        high_samples: a.high_samples,
        high_iterations: a.high_iterations,
        high_horizon: a.high_horizon,
    };
    let operands = hilewm::backend::cpu_precision::operands(a.engine.precision);
    let show = |f: &Figure| println!("{:<28} {:>12.2} {:<16} {}", f.name, f.value, f.unit, f.note);
    bench::check_memory(be.as_ref(), &opts)?;
    let mut figs = if a.solves_only {
        Vec::new()
    } else if info.backend == "gpu" {
        gpu_gemm_figures(a.samples * 3, &gemm_shapes(&w.config), a.peak_tflops, a.engine.precision)?
    } else {
        bench::gemm_ceiling(a.samples * 3, &gemm_shapes(&w.config), threads, operands)?
    };
    figs.iter().for_each(show);
    let mut log = show;
    figs.extend(bench::run(be.as_mut(), &opts, &mut log)?);
    if info.backend != "gpu" && !a.solves_only {
        // The ceiling once more after the model's figures, keeping the better of the two for
        // each shape: a shared machine's load comes and goes.
        for f in bench::gemm_ceiling(a.samples * 3, &gemm_shapes(&w.config), threads, operands)? {
            if let Some(old) = figs.iter_mut().find(|o| o.name == f.name) {
                if f.value > old.value {
                    *old = f;
                }
            }
        }
        figs.iter().filter(|f| f.name.starts_with("gemm-")).for_each(show);
    }
    let ceiling = figs.iter().find(|f| f.name == "gemm-ceiling").map(|f| f.value);
    let pred = figs.iter().find(|f| f.name == "predictor-gflops").map(|f| f.value);
    if let (Some(c), Some(p)) = (ceiling, pred) {
        println!("predictor at {:.0} % of the GEMM ceiling", 100.0 * p / c);
    }
    if let Some(p) = &a.out {
        let json = serde_json::json!({"backend": info.backend, "device": info.device, "precision": be.precision(), "preset": a.preset, "figures": figs});
        hilewm::outfile::write_atomic(p, serde_json::to_string_pretty(&json)?.as_bytes())?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// (in, out) of the predictor's GEMMs: adaLN, qkv, attention out, MLP in and out.
fn gemm_shapes(c: &ModelConfig) -> Vec<(usize, usize)> {
    let p = &c.predictor;
    vec![(p.dim, 6 * p.dim), (p.dim, 3 * p.inner()), (p.inner(), p.dim), (p.dim, p.mlp_dim), (p.mlp_dim, p.dim)]
}

#[cfg(feature = "gpu")]
use super::gpu::gemm_figures as gpu_gemm_figures;

/// Without the GPU backend no GPU is ever opened, so this is never reached.
#[cfg(not(feature = "gpu"))]
fn gpu_gemm_figures(_: usize, _: &[(usize, usize)], _: Option<f64>, _: hilewm::backend::Precision) -> anyhow::Result<Vec<Figure>> {
    anyhow::bail!("this hilewm was built without the GPU backend")
}
