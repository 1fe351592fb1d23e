//! `inspect`, `init-random`, `forward`: weight files and raw model outputs.
use anyhow::{bail, Result};
use clap::{Args, Subcommand, ValueEnum};
use hilewm::backend::forward::forward_files;
use hilewm::backend::select::{Choice, Engine};
use hilewm::backend::Precision;
use hilewm::model::init::write_random_model;
use hilewm::model::inspect::inspect;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BackendKind {
    Cpu,
    /// wgpu (adapter: HILEWM_ADAPTER, WGPU_BACKEND).
    Gpu,
    /// The GPU when an adapter opens, else the CPU (saying so).
    Auto,
}

/// `--backend`, `--threads` and `--precision`, shared by every command that runs a model.
#[derive(Args, Clone, Copy, Debug)]
pub struct EngineArgs {
    #[arg(long, value_enum, default_value = "cpu")]
    pub backend: BackendKind,
    /// CPU threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// f32, bf16 or f16 GEMM (and, on the GPU, attention) operands, f32 accumulation either way.
    /// bf16 runs on the CPU backend where the CPU has AVX512-BF16; f16 on the GPU backend where
    /// the adapter has shader-f16.
    #[arg(long, default_value = "f32", value_parser = Precision::parse)]
    pub precision: Precision,
}

impl EngineArgs {
    /// The library's description of these flags.
    pub fn engine(self) -> Engine {
        let choice = match self.backend {
            BackendKind::Cpu => Choice::Cpu,
            BackendKind::Gpu => Choice::Gpu,
            BackendKind::Auto => Choice::Auto,
        };
        Engine { choice, threads: self.threads, precision: self.precision }
    }
}

#[derive(Subcommand)]
pub enum EngineCmd {
    /// Print a weight file's config, parameter counts per module, dtypes and validation result.
    Inspect(InspectArgs),
    /// Write a random model of a preset (lewm-pusht, hilewm-pusht, tiny).
    InitRandom(InitRandomArgs),
    /// Compute every output the inputs allow and write them (for number-for-number checks).
    Forward(ForwardArgs),
}

#[derive(Args)]
pub struct InspectArgs {
    weights: PathBuf,
}

#[derive(Args)]
pub struct InitRandomArgs {
    #[arg(long)]
    preset: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    out: PathBuf,
    /// Store tensors as f16.
    #[arg(long)]
    f16: bool,
}

#[derive(Args)]
pub struct ForwardArgs {
    #[arg(long)]
    weights: PathBuf,
    #[arg(long)]
    inputs: PathBuf,
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    engine: EngineArgs,
}

pub fn run(cmd: EngineCmd) -> Result<()> {
    match cmd {
        EngineCmd::Inspect(a) => {
            let seen = inspect(&a.weights)?;
            print!("{}", seen.text);
            if !seen.valid {
                bail!("{} does not validate", a.weights.display());
            }
            Ok(())
        }
        EngineCmd::InitRandom(InitRandomArgs { preset, seed, out, f16 }) => {
            write_random_model(&preset, seed, f16, &out)?;
            println!("wrote {} ({preset}, seed {seed}, {})", out.display(), if f16 { "f16" } else { "f32" });
            Ok(())
        }
        EngineCmd::Forward(ForwardArgs { weights, inputs, out, engine }) => {
            let written = forward_files(&engine.engine(), &weights, &inputs, &out, &mut |n| eprintln!("{n}"))?;
            println!("wrote {}: {}", out.display(), written.join(", "));
            Ok(())
        }
    }
}
