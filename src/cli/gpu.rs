//! `info` (GPU adapters seen and the one chosen), `profile` (per-kernel GPU times of one
//! batched call, from timestamp queries) and `parity` (the GPU against the CPU backend).
use anyhow::{bail, Result};
use clap::{Args, Subcommand, ValueEnum};
use hilewm::backend::gpu::checks::{self, AdapterReport, ParityEvent, ParityRequest, ProfileRequest};
use hilewm::backend::{Level, Precision};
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
    Info(InfoArgs),
    /// Per-kernel GPU times of one batched call, summed per stage; writes a Chrome trace.
    Profile(ProfileArgs),
    /// Every WorldModel call on the GPU vs the CPU backend, on a random model and inputs;
    /// fails when a relative error exceeds --tol.
    Parity(ParityArgs),
}

#[derive(Args)]
pub struct InfoArgs {
    /// Force an adapter by name substring of "name (backend)" (else HILEWM_ADAPTER).
    #[arg(long)]
    adapter: Option<String>,
}

#[derive(Args)]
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
    #[arg(long, default_value = "f32", value_parser = Precision::parse)]
    precision: Precision,
    /// Chrome trace JSON (open in Perfetto or chrome://tracing).
    #[arg(long, default_value = "gpu-profile.json")]
    trace: PathBuf,
}

#[derive(Args)]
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
    #[arg(long, default_value = "f32", value_parser = Precision::parse)]
    precision: Precision,
    /// CPU threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

pub fn run(cmd: GpuCmd) -> Result<()> {
    match cmd {
        GpuCmd::Info(a) => {
            print!("{}", AdapterReport::gather(a.adapter.as_deref())?.text());
            Ok(())
        }
        GpuCmd::Profile(a) => profile(a),
        GpuCmd::Parity(a) => parity(a),
    }
}

fn parity(a: ParityArgs) -> Result<()> {
    let req = ParityRequest { preset: a.preset, envs: a.envs, samples: a.samples, horizon: a.horizon, high_horizon: a.high_horizon, images: a.images, tol: a.tol, adapter: a.adapter, precision: a.precision, threads: a.threads };
    let p = req.precision;
    let outcome = checks::parity(&req, &mut |ev| match ev {
        ParityEvent::Opened { gpu, cpu } => println!("gpu: {gpu}\ncpu: {cpu}"),
        ParityEvent::Note(n) => eprintln!("{n}"),
        ParityEvent::Row(r) => println!("{}", r.text(p)),
    })?;
    println!("{}", outcome.text());
    if !outcome.passed() {
        bail!("GPU ({p}) and the f32 references disagree: relative error {:.2e} > {:.0e}", outcome.worst, outcome.tol);
    }
    Ok(())
}

fn profile(a: ProfileArgs) -> Result<()> {
    let what = match a.level {
        Profiled::Low => checks::Profiled::Cost(Level::Low),
        Profiled::High => checks::Profiled::Cost(Level::High),
        Profiled::Encode => checks::Profiled::Encode,
    };
    let req = ProfileRequest { preset: a.preset, weights: a.weights, what, envs: a.envs, samples: a.samples, horizon: a.horizon, adapter: a.adapter, precision: a.precision, trace: a.trace };
    let table = checks::profile(&req, &mut |device| println!("device: {device}"))?;
    print!("{table}");
    println!("wrote {}", req.trace.display());
    Ok(())
}
