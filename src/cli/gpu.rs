//! `info` (GPU adapters seen and the one chosen) and `profile` (per-kernel GPU times of one
//! batched call, from timestamp queries).
use anyhow::{bail, Result};
use clap::{Subcommand, ValueEnum};
use hilewm::backend::gpu::device::{choose, forced_adapter, gl_asked};
use hilewm::backend::gpu::{list_adapters, GpuBackend, GpuContext};
use hilewm::backend::GpuOptions;
use hilewm::backend::{CandShape, Candidates, Frames, Latents, Level, Precision, WorldModel};
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::model::load::LoadedWeights;
use hilewm::tensor::{compare, Floor};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;

/// What `gpu profile` times: one level's cost call, or the encoder.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Profiled {
    Low,
    High,
    Encode,
}

#[derive(Subcommand)]
pub enum GpuCmd {
    /// Print the CPU backend's kernel path, every GPU adapter wgpu sees (WGPU_BACKEND filters)
    /// and the one hilewm would use.
    Info {
        /// Force an adapter by name substring of "name (backend)" (else HILEWM_ADAPTER).
        #[arg(long)]
        adapter: Option<String>,
    },
    /// Per-kernel GPU times of one batched call, summed per stage; writes a Chrome trace.
    Profile(ProfileArgs),
    /// Every WorldModel call on the GPU vs the CPU backend, on a random model and inputs;
    /// fails when a relative error exceeds --tol.
    Parity(ParityArgs),
}

#[derive(clap::Args)]
pub struct ProfileArgs {
    /// Random model of this preset (ignored with --weights).
    #[arg(long, default_value = "tiny")]
    preset: String,
    #[arg(long)]
    weights: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "low")]
    level: Profiled,
    #[arg(long, default_value_t = 1)]
    envs: usize,
    /// Candidates per env (images for --level encode).
    #[arg(long, default_value_t = 64)]
    samples: usize,
    #[arg(long, default_value_t = 5)]
    horizon: usize,
    #[arg(long)]
    adapter: Option<String>,
    /// f32 or f16 GEMM and attention operands (f16 needs shader-f16).
    #[arg(long, default_value = "f32", value_parser = super::engine::parse_precision)]
    precision: Precision,
    /// Chrome trace JSON (open in Perfetto or chrome://tracing).
    #[arg(long, default_value = "gpu-profile.json")]
    trace: PathBuf,
}

#[derive(clap::Args)]
pub struct ParityArgs {
    #[arg(long, default_value = "hilewm-pusht")]
    preset: String,
    #[arg(long, default_value_t = 2)]
    envs: usize,
    #[arg(long, default_value_t = 64)]
    samples: usize,
    #[arg(long, default_value_t = 5)]
    horizon: usize,
    #[arg(long, default_value_t = 3)]
    high_horizon: usize,
    #[arg(long, default_value_t = 2)]
    images: usize,
    /// Largest relative error allowed (default 1e-4 in f32, 2e-2 in f16).
    #[arg(long)]
    tol: Option<f64>,
    #[arg(long)]
    adapter: Option<String>,
    /// The GPU's precision. Below f32 it is also compared with the GPU in f32, and both
    /// comparisons use max |a - b| / max |b| per tensor (the f16 accuracy contract).
    #[arg(long, default_value = "f32", value_parser = super::engine::parse_precision)]
    precision: Precision,
    /// CPU threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

pub fn run(cmd: GpuCmd) -> Result<()> {
    match cmd {
        GpuCmd::Info { adapter } => info(adapter),
        GpuCmd::Profile(a) => profile(a),
        GpuCmd::Parity(a) => parity(a),
    }
}

/// The error of `g` against `c` (`hilewm::tensor::compare`): a non-finite value in either is an
/// error naming its position, never a small number.
fn rel_err(what: &str, g: &[f32], c: &[f32], floor: Floor) -> Result<f64> {
    compare(g, c, floor).map(|w| w.err).map_err(|e| anyhow::anyhow!("{what}: {e}"))
}

/// One `WorldModel` call of the parity run, on any backend.
type Call<'a> = Box<dyn Fn(&mut dyn WorldModel) -> hilewm::Result<Vec<f32>> + 'a>;

fn parity(a: ParityArgs) -> Result<()> {
    let ParityArgs { preset, envs, samples, horizon, high_horizon: hh, images, tol, adapter, precision, threads } = a;
    use hilewm::backend::cpu::CpuBackend;
    use hilewm::backend::ChunkShape;
    if envs == 0 || samples == 0 || horizon == 0 || hh == 0 || images == 0 {
        bail!("--envs, --samples, --horizon, --high-horizon and --images must be > 0");
    }
    let reduced = precision != Precision::F32;
    let tol = tol.unwrap_or(if reduced { 2e-2 } else { 1e-4 });
    let cfg = ModelConfig::preset(&preset)?;
    let w = LoadedWeights { params: random_params(&cfg, 0), config: cfg.clone(), dtypes: Default::default() };
    let ctx = GpuContext::open(adapter.as_deref())?;
    let mut gpu = GpuBackend::with_context(ctx.clone(), &w, GpuOptions { adapter: adapter.clone(), precision, ..Default::default() })?;
    let mut gpu32 = if reduced { Some(GpuBackend::with_context(ctx, &w, GpuOptions { adapter, ..Default::default() })?) } else { None };
    let mut cpu = CpuBackend::new(&w, super::engine::cpu_threads(threads))?;
    println!("gpu: {} ({precision})\ncpu: {}", gpu.describe().device, cpu.describe().device);
    let d = cfg.latent_dim();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut r = |n: usize, s: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(-s..s)).collect() };
    let ctx_l = Latents::new(envs, d, r(envs * d, 1.0))?;
    let goal = Latents::new(envs, d, r(envs * d, 1.0))?;
    let shape = CandShape { envs, cands: samples, horizon, dim: cfg.block_dim() };
    let acts = r(shape.len(), 1.5);
    let (ctx_l, goal, acts) = (&ctx_l, &goal, &acts);
    let mut calls: Vec<(&str, Call)> = vec![
        ("low_costs", Box::new(move |b| b.low_costs(ctx_l, goal, acts, shape))),
        ("low_rollout", Box::new(move |b| b.low_rollout(ctx_l, acts, shape).map(|l| l.data))),
    ];
    if let Some(h) = cfg.high.as_ref() {
        let hs = CandShape { envs, cands: samples, horizon: hh, dim: h.macro_encoder.latent_dim };
        let m = r(hs.len(), 1.5);
        let cs = ChunkShape { batch: samples, max_len: h.macro_encoder.max_seq_len, dim: cfg.block_dim() };
        let chunks = r(cs.batch * cs.max_len * cs.dim, 1.5);
        let lens: Vec<u32> = (0..cs.batch).map(|i| 1 + (i % cs.max_len) as u32).collect();
        let m2 = m.clone();
        calls.push(("high_costs", Box::new(move |b| b.high_costs(ctx_l, goal, &m, hs))));
        calls.push(("high_rollout", Box::new(move |b| b.high_rollout(ctx_l, &m2, hs).map(|l| l.data))));
        calls.push(("encode_macros", Box::new(move |b| b.encode_macros(&chunks, &lens, cs))));
    }
    let s = cfg.encoder.image_size();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let frames = Frames { count: images, height: s, width: s, data: (0..images * s * s * 3).map(|_| rng.random::<u8>()).collect() };
    calls.push(("encode", Box::new(move |b| b.encode(&frames).map(|l| l.data))));
    let time = |call: &Call, b: &mut dyn WorldModel| -> hilewm::Result<(Vec<f32>, f64)> {
        let t = std::time::Instant::now();
        let v = call(b)?;
        Ok((v, t.elapsed().as_secs_f64()))
    };
    let mut worst = 0.0f64;
    for (what, call) in &calls {
        let (g, tg) = time(call, &mut gpu)?;
        let (c, tc) = time(call, &mut cpu)?;
        match gpu32.as_mut() {
            None => {
                // max |g - c| / max(|c|, 1% of max |c|).
                let e = rel_err(what, &g, &c, Floor::OfScale(0.01))?;
                worst = worst.max(e);
                println!("{what:<16} rel err {e:.2e}   gpu {:>8.1} ms   cpu {:>8.1} ms", tg * 1e3, tc * 1e3);
            }
            Some(g32) => {
                let (f, tf) = time(call, g32)?;
                // max |g - c| / max |c|: one number per tensor, the reduced-precision contract's measure.
                let (ef, ec) = (rel_err(what, &g, &f, Floor::OfScale(1.0))?, rel_err(what, &g, &c, Floor::OfScale(1.0))?);
                worst = worst.max(ef).max(ec);
                println!(
                    "{what:<16} {precision} vs gpu f32 {ef:.2e}   vs cpu f32 {ec:.2e}   gpu {precision} {:>8.1} ms   gpu f32 {:>8.1} ms   cpu {:>8.1} ms",
                    tg * 1e3,
                    tf * 1e3,
                    tc * 1e3
                );
            }
        }
    }
    let measure = if reduced { "max |a-b| / max |b| per tensor" } else { "elementwise, floor 1% of the tensor's max" };
    println!("worst relative error {worst:.2e} ({measure}; tolerance {tol:.0e}); first GPU calls include pipeline compilation");
    if worst > tol {
        bail!("GPU ({precision}) and the f32 references disagree: relative error {worst:.2e} > {tol:.0e}");
    }
    Ok(())
}

fn info(adapter: Option<String>) -> Result<()> {
    use hilewm::model::cpu_path;
    cpu_path::check()?;
    let how = if std::env::var(cpu_path::PATH_ENV).is_ok() { "forced by HILEWM_CPU_PATH" } else { "the best this CPU runs" };
    println!("CPU: {}; f32 kernel path {} ({how}: {})", cpu_path::cpu_summary(), cpu_path::path().name(), cpu_path::path().describe());
    println!("{}", cpu_path::paths_summary());
    let all = list_adapters();
    println!("WGPU_BACKEND={}", std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "(unset: all backends)".into()));
    println!("adapters seen: {}", all.len());
    let forced = forced_adapter(adapter.as_deref());
    let chosen = choose(&all, forced.as_deref(), gl_asked());
    for (i, a) in all.iter().enumerate() {
        let mark = if chosen.as_ref().ok() == Some(&i) { "*" } else { " " };
        println!(" {mark} [{i}] {} ({}, driver {} {})", a.label(), a.device_type, a.driver, a.driver_info);
    }
    match chosen {
        Ok(i) => {
            println!("chosen{}:", if forced.is_some() { " (forced)" } else { "" });
            for (k, v) in all[i].details() {
                println!("  {k:<28} {v}");
            }
        }
        Err(e) => println!("no adapter chosen: {e}"),
    }
    Ok(())
}

fn profile(a: ProfileArgs) -> Result<()> {
    let ProfileArgs { preset, weights, level, envs, samples, horizon, adapter, precision, trace } = a;
    if envs == 0 || samples == 0 || horizon == 0 {
        bail!("--envs, --samples and --horizon must be > 0");
    }
    let w = match weights {
        Some(p) => LoadedWeights::load(p)?,
        None => {
            let cfg = ModelConfig::preset(&preset)?;
            let params = random_params(&cfg, 0);
            LoadedWeights { config: cfg, params, dtypes: Default::default() }
        }
    };
    let mut be = GpuBackend::new(&w, GpuOptions { adapter, precision, ..Default::default() })?;
    println!("device: {} ({precision})", be.describe().device);
    let cfg = be.config().clone();
    let d = cfg.latent_dim();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut lat = |rows: usize| Latents::new(rows, d, (0..rows * d).map(|_| rng.random_range(-1.0f32..1.0)).collect());
    let (ctx, goal) = (lat(envs)?, lat(envs)?);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut call = |be: &mut GpuBackend| -> Result<()> {
        let level = match level {
            Profiled::Low => Level::Low,
            Profiled::High => Level::High,
            Profiled::Encode => {
                let s = cfg.encoder.image_size();
                let data = (0..samples * s * s * 3).map(|_| rng.random::<u8>()).collect();
                be.encode(&Frames { count: samples, height: s, width: s, data })?;
                return Ok(());
            }
        };
        let dim = match level {
            Level::High => cfg.high.as_ref().map(|h| h.macro_encoder.latent_dim).ok_or_else(|| anyhow::anyhow!("--level high needs a Hi-LeWM model"))?,
            Level::Low => cfg.block_dim(),
        };
        let shape = CandShape { envs, cands: samples, horizon, dim };
        let c: Vec<f32> = (0..shape.len()).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        be.costs(level, &ctx, &goal, Candidates { data: &c, shape })?;
        Ok(())
    };
    // The first call compiles pipelines and builds the program; profile the replay.
    call(&mut be)?;
    be.set_profiling(true)?;
    call(&mut be)?;
    let ctx_ = be.context().clone();
    let table = ctx_.with_profiler(|p| {
        p.write_chrome_trace(&trace)?;
        Ok::<_, hilewm::Error>(p.table())
    });
    match table {
        Some(t) => {
            print!("{}", t?);
            println!("wrote {}", trace.display());
        }
        None => bail!("profiling was not active"),
    }
    Ok(())
}
