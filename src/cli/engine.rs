//! `inspect`, `init-random`, `forward`: weight files and raw model outputs.
use anyhow::{bail, Context, Result};
use hilewm::outfile::check_output;
use clap::{Args, Subcommand, ValueEnum};
use hilewm::backend::forward::forward;
use hilewm::backend::select::{Choice, Engine};
use hilewm::backend::Precision;
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::model::inspect::inspect;
use hilewm::weights::TensorFile;
use hilewm::model::load::{model_file, LoadedWeights};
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
    #[arg(long, default_value = "f32", value_parser = parse_precision)]
    pub precision: Precision,
}

/// `--precision` values.
pub fn parse_precision(s: &str) -> std::result::Result<Precision, String> {
    Precision::parse(s).map_err(|e| e.to_string())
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

    /// Opens `w`, printing the engine's notes (a capped thread count, `auto`'s fallback).
    pub fn open(self, w: &LoadedWeights) -> Result<Box<dyn hilewm::backend::WorldModel>> {
        Ok(self.engine().open(w, &mut |n| eprintln!("{n}"))?)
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
            check_output(&out, &[]).context("--out")?;
            let cfg = ModelConfig::preset(&preset)?;
            let params = random_params(&cfg, seed);
            let mut file = model_file(&cfg, &params, f16)?;
            file.metadata.insert(hilewm::model::load::RANDOM_INIT.into(), format!("preset {preset}, seed {seed}"));
            file.write(&out)?;
            println!("wrote {} ({preset}, seed {seed}, {})", out.display(), if f16 { "f16" } else { "f32" });
            Ok(())
        }
        EngineCmd::Forward(ForwardArgs { weights, inputs, out, engine }) => {
            check_output(&out, &[("weights file", &weights), ("inputs file", &inputs)]).context("--out")?;
            let w = LoadedWeights::load(&weights)?;
            let mut be = engine.open(&w)?;
            let written = forward(be.as_mut(), &TensorFile::read(&inputs)?)?;
            written.write(&out)?;
            println!("wrote {}: {}", out.display(), written.tensors.keys().cloned().collect::<Vec<_>>().join(", "));
            Ok(())
        }
    }
}
