//! The adapter commands' work (`hilewm info`, `profile`, `parity`): what the machine offers,
//! per-kernel times of one batched call, and every `WorldModel` call on the GPU against the CPU
//! backend. Each takes a request and returns values; the fronts print them.
use super::device::{choose, forced_adapter, gl_asked};
use super::{list_adapters, AdapterSummary, GpuBackend, GpuContext, GpuOptions};
use crate::backend::cpu::{usable_threads, CpuBackend};
use crate::backend::{CandShape, Candidates, ChunkShape, Frames, Latents, Level, Precision, WorldModel};
use crate::model::config::ModelConfig;
use crate::model::cpu_path;
use crate::model::init::random_params;
use crate::model::load::LoadedWeights;
use crate::tensor::{compare, Floor};
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write;
use std::path::PathBuf;

/// The CPU's kernel path, the adapters wgpu sees and the one hilewm would use.
pub struct AdapterReport {
    pub adapters: Vec<AdapterSummary>,
    /// The position in `adapters` of the one chosen, or why none is.
    pub chosen: Result<usize>,
    /// Whether the choice was forced (a flag or HILEWM_ADAPTER).
    pub forced: bool,
}

impl AdapterReport {
    /// `adapter` forces one by name substring (else HILEWM_ADAPTER).
    pub fn gather(adapter: Option<&str>) -> Result<Self> {
        cpu_path::check()?;
        let adapters = list_adapters();
        let forced = forced_adapter(adapter);
        let chosen = choose(&adapters, forced.as_deref(), gl_asked());
        Ok(AdapterReport { adapters, chosen, forced: forced.is_some() })
    }

    /// The report as `hilewm info` prints it.
    pub fn text(&self) -> String {
        let how = if std::env::var(cpu_path::PATH_ENV).is_ok() { "forced by HILEWM_CPU_PATH" } else { "the best this CPU runs" };
        let mut t = format!("CPU: {}; f32 kernel path {} ({how}: {})\n", cpu_path::cpu_summary(), cpu_path::path().name(), cpu_path::path().describe());
        let backend = std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "(unset: all backends)".into());
        let _ = writeln!(t, "{}\nWGPU_BACKEND={backend}\nadapters seen: {}", cpu_path::paths_summary(), self.adapters.len());
        for (i, a) in self.adapters.iter().enumerate() {
            let mark = if self.chosen.as_ref().ok() == Some(&i) { "*" } else { " " };
            let _ = writeln!(t, " {mark} [{i}] {} ({}, driver {} {})", a.label(), a.device_type, a.driver, a.driver_info);
        }
        match &self.chosen {
            Ok(i) => {
                let _ = writeln!(t, "chosen{}:", if self.forced { " (forced)" } else { "" });
                for (k, v) in self.adapters[*i].details() {
                    let _ = writeln!(t, "  {k:<28} {v}");
                }
            }
            Err(e) => {
                let _ = writeln!(t, "no adapter chosen: {e}");
            }
        }
        t
    }
}

/// What `profile` times: one level's cost call, or the encoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Profiled {
    Cost(Level),
    Encode,
}

/// One batched call to profile, on a random model of `preset` or on `weights`.
pub struct ProfileRequest {
    pub preset: String,
    pub weights: Option<PathBuf>,
    pub what: Profiled,
    pub envs: usize,
    /// Candidates per env (images for `Profiled::Encode`).
    pub samples: usize,
    pub horizon: usize,
    pub adapter: Option<String>,
    pub precision: Precision,
    /// Where the Chrome trace goes.
    pub trace: PathBuf,
}

/// Times the call's replay (the first call compiles pipelines and builds the program), writes
/// the Chrome trace and returns the per-stage table. `opened` hears the device first.
pub fn profile(req: &ProfileRequest, opened: &mut dyn FnMut(&str)) -> Result<String> {
    if req.envs == 0 || req.samples == 0 || req.horizon == 0 {
        return Err(Error::Input("--envs, --samples and --horizon must be > 0".into()));
    }
    let w = match &req.weights {
        Some(p) => LoadedWeights::load(p)?,
        None => random_weights(&req.preset)?,
    };
    let mut be = GpuBackend::new(&w, GpuOptions { adapter: req.adapter.clone(), precision: req.precision, ..Default::default() })?;
    opened(&format!("{} ({})", be.describe().device, req.precision));
    let mut call = profiled_call(req, be.config().clone())?;
    call(&mut be)?;
    be.set_profiling(true)?;
    call(&mut be)?;
    let table = be.context().with_profiler(|p| {
        p.write_chrome_trace(&req.trace)?;
        Ok::<_, Error>(p.table())
    });
    table.unwrap_or_else(|| Err(Error::Gpu("profiling was not active".into())))
}

/// The call `profile` runs, on inputs drawn once (seeded) and replayed.
fn profiled_call(req: &ProfileRequest, cfg: ModelConfig) -> Result<impl FnMut(&mut GpuBackend) -> Result<()>> {
    let (envs, samples, horizon) = (req.envs, req.samples, req.horizon);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let d = cfg.latent_dim();
    let mut lat = |rows: usize| Latents::new(rows, d, (0..rows * d).map(|_| rng.random_range(-1.0f32..1.0)).collect());
    let (ctx, goal) = (lat(envs)?, lat(envs)?);
    let dim = match req.what {
        Profiled::Cost(Level::High) => Some(cfg.high.as_ref().map(|h| h.macro_encoder.latent_dim).ok_or_else(|| Error::Input("--level high needs a Hi-LeWM model".into()))?),
        Profiled::Cost(Level::Low) => Some(cfg.block_dim()),
        Profiled::Encode => None,
    };
    let (what, size) = (req.what, cfg.encoder.image_size());
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    Ok(move |be: &mut GpuBackend| -> Result<()> {
        let (Profiled::Cost(level), Some(dim)) = (what, dim) else {
            let data = (0..samples * size * size * 3).map(|_| rng.random::<u8>()).collect();
            be.encode(&Frames { count: samples, height: size, width: size, data })?;
            return Ok(());
        };
        let shape = CandShape { envs, cands: samples, horizon, dim };
        let c: Vec<f32> = (0..shape.len()).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        be.costs(level, &ctx, &goal, Candidates { data: &c, shape })?;
        Ok(())
    })
}

fn random_weights(preset: &str) -> Result<LoadedWeights> {
    let config = ModelConfig::preset(preset)?;
    Ok(LoadedWeights { params: random_params(&config, 0), config, dtypes: Default::default() })
}

/// Every `WorldModel` call on the GPU against the CPU backend, on a random model and inputs.
pub struct ParityRequest {
    pub preset: String,
    pub envs: usize,
    pub samples: usize,
    pub horizon: usize,
    pub high_horizon: usize,
    pub images: usize,
    /// Largest relative error allowed (default 1e-4 in f32, 2e-2 below it).
    pub tol: Option<f64>,
    pub adapter: Option<String>,
    /// The GPU's precision; below f32 the GPU in f32 is a second reference.
    pub precision: Precision,
    /// CPU threads (0 = all cores).
    pub threads: usize,
}

/// One call's errors and times (milliseconds; the first GPU calls include pipeline compilation).
pub struct ParityRow {
    pub call: &'static str,
    pub vs_cpu: f64,
    /// Below f32: the error against the GPU in f32.
    pub vs_gpu_f32: Option<f64>,
    pub gpu_ms: f64,
    pub gpu_f32_ms: Option<f64>,
    pub cpu_ms: f64,
}

impl ParityRow {
    /// The row as `hilewm parity` prints it; `precision` is the GPU's.
    pub fn text(&self, precision: Precision) -> String {
        let p = precision;
        match (self.vs_gpu_f32, self.gpu_f32_ms) {
            (Some(ef), Some(tf)) => format!(
                "{:<16} {p} vs gpu f32 {ef:.2e}   vs cpu f32 {:.2e}   gpu {p} {:>8.1} ms   gpu f32 {tf:>8.1} ms   cpu {:>8.1} ms",
                self.call, self.vs_cpu, self.gpu_ms, self.cpu_ms
            ),
            _ => format!("{:<16} rel err {:.2e}   gpu {:>8.1} ms   cpu {:>8.1} ms", self.call, self.vs_cpu, self.gpu_ms, self.cpu_ms),
        }
    }
}

/// What `parity` reports as it goes.
pub enum ParityEvent<'a> {
    Opened { gpu: &'a str, cpu: &'a str },
    Row(&'a ParityRow),
    Note(&'a str),
}

/// The worst error over every call and the tolerance it is held to.
pub struct ParityOutcome {
    pub worst: f64,
    pub tol: f64,
    /// The GPU's precision (below f32 the errors are per tensor).
    pub precision: Precision,
}

impl ParityOutcome {
    pub fn passed(&self) -> bool {
        self.worst <= self.tol
    }

    /// The closing line: the worst error, how it is measured, the tolerance.
    pub fn text(&self) -> String {
        let measure = if self.precision != Precision::F32 { "max |a-b| / max |b| per tensor" } else { "elementwise, floor 1% of the tensor's max" };
        format!("worst relative error {:.2e} ({measure}; tolerance {:.0e}); first GPU calls include pipeline compilation", self.worst, self.tol)
    }
}

/// One `WorldModel` call of the parity run, on any backend.
type Call<'a> = Box<dyn Fn(&mut dyn WorldModel) -> Result<Vec<f32>> + 'a>;

/// The parity inputs: random latents, candidates, macro chunks and frames (seeded).
struct ParityInputs {
    ctx: Latents,
    goal: Latents,
    low: (CandShape, Vec<f32>),
    high: Option<HighInputs>,
    frames: Frames,
}

/// A Hi-LeWM model's inputs: macro candidates, and action chunks for the macro encoder.
struct HighInputs {
    shape: CandShape,
    macros: Vec<f32>,
    chunk_shape: ChunkShape,
    chunks: Vec<f32>,
    lens: Vec<u32>,
}

impl ParityInputs {
    fn draw(cfg: &ModelConfig, req: &ParityRequest) -> Result<Self> {
        let (envs, d) = (req.envs, cfg.latent_dim());
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut r = |n: usize, s: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(-s..s)).collect() };
        let ctx = Latents::new(envs, d, r(envs * d, 1.0))?;
        let goal = Latents::new(envs, d, r(envs * d, 1.0))?;
        let shape = CandShape { envs, cands: req.samples, horizon: req.horizon, dim: cfg.block_dim() };
        let low = (shape, r(shape.len(), 1.5));
        let high = cfg.high.as_ref().map(|h| {
            let hs = CandShape { envs, cands: req.samples, horizon: req.high_horizon, dim: h.macro_encoder.latent_dim };
            let m = r(hs.len(), 1.5);
            let cs = ChunkShape { batch: req.samples, max_len: h.macro_encoder.max_seq_len, dim: cfg.block_dim() };
            let chunks = r(cs.batch * cs.max_len * cs.dim, 1.5);
            let lens: Vec<u32> = (0..cs.batch).map(|i| 1 + (i % cs.max_len) as u32).collect();
            HighInputs { shape: hs, macros: m, chunk_shape: cs, chunks, lens }
        });
        let s = cfg.encoder.image_size();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let frames = Frames { count: req.images, height: s, width: s, data: (0..req.images * s * s * 3).map(|_| rng.random::<u8>()).collect() };
        Ok(ParityInputs { ctx, goal, low, high, frames })
    }

    /// Every call the model has, by name.
    fn calls(&self) -> Vec<(&'static str, Call<'_>)> {
        let (ctx, goal, (shape, acts)) = (&self.ctx, &self.goal, (self.low.0, &self.low.1));
        let mut calls: Vec<(&str, Call)> = vec![
            ("low_costs", Box::new(move |b| b.low_costs(ctx, goal, acts, shape))),
            ("low_rollout", Box::new(move |b| b.low_rollout(ctx, acts, shape).map(|l| l.data))),
        ];
        if let Some(HighInputs { shape: hs, macros: m, chunk_shape: cs, chunks, lens }) = &self.high {
            let (hs, cs) = (*hs, *cs);
            calls.push(("high_costs", Box::new(move |b| b.high_costs(ctx, goal, m, hs))));
            calls.push(("high_rollout", Box::new(move |b| b.high_rollout(ctx, m, hs).map(|l| l.data))));
            calls.push(("encode_macros", Box::new(move |b| b.encode_macros(chunks, lens, cs))));
        }
        calls.push(("encode", Box::new(move |b| b.encode(&self.frames).map(|l| l.data))));
        calls
    }
}

/// The error of `g` against `c` (`crate::tensor::compare`): a non-finite value in either is an
/// error naming its position, never a small number.
fn rel_err(what: &str, g: &[f32], c: &[f32], floor: Floor) -> Result<f64> {
    compare(g, c, floor).map(|w| w.err).map_err(|e| Error::Gpu(format!("{what}: {e}")))
}

fn timed(call: &Call, b: &mut dyn WorldModel) -> Result<(Vec<f32>, f64)> {
    let t = std::time::Instant::now();
    let v = call(b)?;
    Ok((v, t.elapsed().as_secs_f64() * 1e3))
}

/// Runs every call on the GPU and the CPU backend (and the GPU in f32 below f32). In f32 the
/// error is elementwise, max |g - c| / max(|c|, 1% of max |c|); below it, max |g - c| / max |c|
/// per tensor, the reduced-precision contract's measure.
pub fn parity(req: &ParityRequest, on: &mut dyn FnMut(ParityEvent)) -> Result<ParityOutcome> {
    if req.envs == 0 || req.samples == 0 || req.horizon == 0 || req.high_horizon == 0 || req.images == 0 {
        return Err(Error::Input("--envs, --samples, --horizon, --high-horizon and --images must be > 0".into()));
    }
    let reduced = req.precision != Precision::F32;
    let tol = req.tol.unwrap_or(if reduced { 2e-2 } else { 1e-4 });
    let cfg = ModelConfig::preset(&req.preset)?;
    let w = LoadedWeights { params: random_params(&cfg, 0), config: cfg.clone(), dtypes: Default::default() };
    let ctx = GpuContext::open(req.adapter.as_deref())?;
    let mut gpu = GpuBackend::with_context(ctx.clone(), &w, GpuOptions { adapter: req.adapter.clone(), precision: req.precision, ..Default::default() })?;
    let mut gpu32 = if reduced { Some(GpuBackend::with_context(ctx, &w, GpuOptions { adapter: req.adapter.clone(), ..Default::default() })?) } else { None };
    let (threads, note) = usable_threads(req.threads);
    if let Some(n) = note {
        on(ParityEvent::Note(&n));
    }
    let mut cpu = CpuBackend::new(&w, threads)?;
    let gpu_device = format!("{} ({})", gpu.describe().device, req.precision);
    on(ParityEvent::Opened { gpu: &gpu_device, cpu: &cpu.describe().device });
    let inputs = ParityInputs::draw(&cfg, req)?;
    let mut worst = 0.0f64;
    for (call, f) in &inputs.calls() {
        let (g, gpu_ms) = timed(f, &mut gpu)?;
        let (c, cpu_ms) = timed(f, &mut cpu)?;
        let row = match gpu32.as_mut() {
            None => ParityRow { call, vs_cpu: rel_err(call, &g, &c, Floor::OfScale(0.01))?, vs_gpu_f32: None, gpu_ms, gpu_f32_ms: None, cpu_ms },
            Some(g32) => {
                let (f32_out, f32_ms) = timed(f, g32)?;
                let vs_gpu_f32 = Some(rel_err(call, &g, &f32_out, Floor::OfScale(1.0))?);
                ParityRow { call, vs_cpu: rel_err(call, &g, &c, Floor::OfScale(1.0))?, vs_gpu_f32, gpu_ms, gpu_f32_ms: Some(f32_ms), cpu_ms }
            }
        };
        worst = worst.max(row.vs_cpu).max(row.vs_gpu_f32.unwrap_or(0.0));
        on(ParityEvent::Row(&row));
    }
    Ok(ParityOutcome { worst, tol, precision: req.precision })
}
