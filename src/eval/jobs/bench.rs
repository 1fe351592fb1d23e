//! `hilewm bench` as a library call: throughput figures of a backend on a model file or a
//! random model of a preset, optionally written as JSON.
use super::event::Event;
use crate::backend::cpu::CpuBackend;
use crate::backend::select::{Choice, Engine};
use crate::backend::WorldModel;
use crate::eval::bench::{self, BenchOptions, Figure};
use crate::model::config::ModelConfig;
use crate::model::init::random_params;
use crate::model::load::{model_file, LoadedWeights};
use crate::model::predictor::Savings;
use crate::{Error, Result, Within};
use std::path::{Path, PathBuf};

/// One benchmark run.
pub struct BenchRequest {
    pub engine: Engine,
    /// Random model of this preset (ignored with `weights`).
    pub preset: String,
    pub weights: Option<PathBuf>,
    /// What to measure; `options.savings` NONE switches off the exact savings (CPU only).
    pub options: BenchOptions,
    /// Candidates per CPU work block (memory vs GEMM size).
    pub cpu_block: usize,
    /// The GPU's fp32 peak in TFLOP/s, for the fraction-of-peak figure (None: known adapters).
    pub peak_tflops: Option<f64>,
    /// Also write the figures here as JSON.
    pub out: Option<PathBuf>,
}

/// The figures, and what ran them.
pub struct BenchOutcome {
    pub backend: String,
    pub device: String,
    pub figures: Vec<Figure>,
    /// The predictor's GFLOP/s as a percentage of the GEMM ceiling, when both were measured.
    pub predictor_of_ceiling: Option<f64>,
}

impl BenchOutcome {
    /// The closing lines: the predictor's share of the GEMM ceiling, and the JSON file `out`.
    pub fn closing_text(&self, out: Option<&Path>) -> String {
        let ceiling = self.predictor_of_ceiling.map(|p| format!("predictor at {p:.0} % of the GEMM ceiling\n"));
        ceiling.into_iter().chain(out.map(|p| format!("wrote {}\n", p.display()))).collect()
    }
}

impl BenchRequest {
    fn check(&self) -> Result<()> {
        let o = &self.options;
        if o.samples == 0 || o.iterations == 0 || o.horizon == 0 || o.images == 0 || o.envs.contains(&0) {
            return Err(Error::input("--samples, --iterations, --horizon, --images and every --envs value must be > 0"));
        }
        if !o.high_envs.is_empty() && (o.high_samples < 10 || o.high_iterations == 0 || o.high_horizon == 0 || o.high_envs.contains(&0)) {
            return Err(Error::input("--high-samples must be >= 10 (top-k 10), --high-iterations, --high-horizon and every --high-envs value > 0"));
        }
        if let Some(out) = &self.out {
            let inputs: Vec<(&str, &std::path::Path)> = self.weights.iter().map(|w| ("weights file", w.as_path())).collect();
            crate::outfile::check_output(out, &inputs).within("--out")?;
        }
        Ok(())
    }

    fn open(&self, w: &LoadedWeights, on: &mut dyn FnMut(Event)) -> Result<Box<dyn WorldModel>> {
        let no_savings = self.options.savings == Savings::NONE;
        match self.engine.choice {
            Choice::Cpu => {
                let (threads, note) = self.engine.threads();
                note.into_iter().for_each(|n| on(Event::Note(n)));
                let mut c = CpuBackend::with_precision(w, threads, self.engine.precision)?;
                c.block = self.cpu_block;
                c.savings = self.options.savings;
                Ok(Box::new(c))
            }
            _ if no_savings => Err(Error::input("--no-savings is a CPU-backend comparison; the GPU backend always uses the exact savings")),
            _ => self.engine.open(w, &mut |n| on(Event::Note(n))),
        }
    }
}

/// Runs the figures: the GEMM ceiling (unless `solves_only`), the model's figures, and on the
/// CPU the ceiling once more, keeping the better of the two for each shape (a shared
/// machine's load comes and goes). Each figure is reported as it is measured.
pub fn run(req: &BenchRequest, on: &mut dyn FnMut(Event)) -> Result<BenchOutcome> {
    req.check()?;
    let w = match &req.weights {
        Some(p) => LoadedWeights::load(p)?,
        None => {
            let cfg = ModelConfig::preset(&req.preset)?;
            LoadedWeights::from_file(&model_file(&cfg, &random_params(&cfg, 0), false)?, cfg)?
        }
    };
    let mut be = req.open(&w, on)?;
    let info = be.describe();
    on(Event::Opened { backend: &info.backend, device: &info.device, precision: be.precision() });
    let o = &req.options;
    let (threads, _) = req.engine.threads();
    let operands = crate::backend::cpu_precision::operands(req.engine.precision);
    let shapes = gemm_shapes(&w.config);
    bench::check_memory(be.as_ref(), o)?;
    let mut figs = if o.solves_only {
        Vec::new()
    } else if info.backend == "gpu" {
        gpu_gemm_figures(o.samples * 3, &shapes, req.peak_tflops, req.engine.precision, on)?
    } else {
        bench::gemm_ceiling(o.samples * 3, &shapes, threads, operands)?
    };
    figs.iter().for_each(|f| on(Event::Figure(f)));
    figs.extend(bench::run(be.as_mut(), o, &mut |f| on(Event::Figure(f)))?);
    if info.backend != "gpu" && !o.solves_only {
        for f in bench::gemm_ceiling(o.samples * 3, &shapes, threads, operands)? {
            if let Some(old) = figs.iter_mut().find(|old| old.name == f.name) {
                if f.value > old.value {
                    *old = f;
                }
            }
        }
        figs.iter().filter(|f| f.name.starts_with("gemm-")).for_each(|f| on(Event::Figure(f)));
    }
    let value = |name: &str| figs.iter().find(|f| f.name == name).map(|f| f.value);
    let predictor_of_ceiling = value("gemm-ceiling").zip(value("predictor-gflops")).map(|(c, p)| 100.0 * p / c);
    if let Some(p) = &req.out {
        let json = serde_json::json!({"backend": info.backend, "device": info.device, "precision": be.precision(), "preset": req.preset, "figures": figs});
        let text = serde_json::to_string_pretty(&json).map_err(|e| Error::input(format!("--out: {e}")))?;
        crate::outfile::write_atomic(p, text.as_bytes())?;
    }
    Ok(BenchOutcome { backend: info.backend, device: info.device, figures: figs, predictor_of_ceiling })
}

/// (in, out) of the predictor's GEMMs: adaLN, qkv, attention out, MLP in and out.
fn gemm_shapes(c: &ModelConfig) -> Vec<(usize, usize)> {
    let p = &c.predictor;
    vec![(p.dim, 6 * p.dim), (p.dim, 3 * p.inner()), (p.inner(), p.dim), (p.dim, p.mlp_dim), (p.mlp_dim, p.dim)]
}

/// The GEMM kernel alone at predictor shapes on the chosen adapter: one figure per shape,
/// `gemm-ceiling` (their FLOP-weighted mean) and, where the adapter's fp32 peak is known or
/// given, the fraction of it.
#[cfg(feature = "gpu")]
pub fn gpu_gemm_figures(rows: usize, shapes: &[(usize, usize)], peak_tflops: Option<f64>, precision: crate::backend::Precision, on: &mut dyn FnMut(Event)) -> Result<Vec<Figure>> {
    use crate::backend::gpu::bench::{gemm_gflops, known_fp32_peak_tflops};
    let ctx = crate::backend::gpu::GpuContext::open(None)?;
    let name = ctx.dev.summary.label();
    let elem = ctx.dev.operands(precision)?;
    let figure = |name: String, value: f64, unit: &str, note: String| Figure { name, value, unit: unit.into(), note };
    let mut figs = Vec::new();
    let mut mean = f64::NAN;
    for (shape, g) in gemm_gflops(&ctx, rows, shapes, elem)? {
        match shape {
            Some((r, i, o)) => figs.push(figure(format!("gpu-gemm-{r}x{i}x{o}"), g, "GFLOP/s", format!("WGSL register-tiled GEMM, {precision} operands"))),
            None => {
                mean = g;
                figs.push(figure("gemm-ceiling".into(), g, "GFLOP/s", format!("GPU GEMM kernel ({precision} operands, f32 accumulation), FLOP-weighted over the predictor's shapes")));
            }
        }
    }
    match peak_tflops.or_else(|| known_fp32_peak_tflops(&name)) {
        Some(p) => figs.push(figure("gemm-fp32-peak-fraction".into(), 100.0 * mean / (p * 1e3), "%", format!("of {p} TFLOP/s fp32 ({name})"))),
        None => on(Event::Note(format!("fp32 peak of {name} unknown: pass --peak-tflops for the fraction of peak"))),
    }
    Ok(figs)
}

/// Without the GPU backend no GPU is ever opened, so this is never reached.
#[cfg(not(feature = "gpu"))]
pub fn gpu_gemm_figures(_: usize, _: &[(usize, usize)], _: Option<f64>, _: crate::backend::Precision, _: &mut dyn FnMut(Event)) -> Result<Vec<Figure>> {
    Err(Error::input("this hilewm was built without the GPU backend"))
}
