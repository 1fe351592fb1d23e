//! `inspect`, `init-random`, `forward`: weight files and raw model outputs.
use anyhow::{bail, Context, Result};
use hilewm::outfile::check_output;
use clap::{Args, Subcommand, ValueEnum};
use hilewm::backend::forward::forward;
use hilewm::backend::select::{Choice, Engine};
use hilewm::backend::Precision;
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::model::names::{expected_tensors, param_counts};
use hilewm::weights::TensorFile;
use hilewm::model::load::{model_file, LoadedWeights, ModelSource};
use std::collections::BTreeMap;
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

/// A `--threads` value made usable, printing the note when it was capped (`gpu parity`'s CPU
/// side; the jobs take an `Engine`).
#[cfg(feature = "gpu")]
pub fn cpu_threads(requested: usize) -> usize {
    let (t, note) = hilewm::backend::cpu::usable_threads(requested);
    if let Some(n) = note {
        eprintln!("{n}");
    }
    t
}

#[derive(Subcommand)]
pub enum EngineCmd {
    /// Print a weight file's config, parameter counts per module, dtypes and validation result.
    Inspect { weights: PathBuf },
    /// Write a random model of a preset (lewm-pusht, hilewm-pusht, tiny).
    InitRandom {
        #[arg(long)]
        preset: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
        /// Store tensors as f16.
        #[arg(long)]
        f16: bool,
    },
    /// Compute every output the inputs allow and write them (for number-for-number checks).
    Forward {
        #[arg(long)]
        weights: PathBuf,
        #[arg(long)]
        inputs: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        engine: EngineArgs,
    },
}

pub fn run(cmd: EngineCmd) -> Result<()> {
    match cmd {
        EngineCmd::Inspect { weights } => inspect(&weights),
        EngineCmd::InitRandom { preset, seed, out, f16 } => {
            check_output(&out, &[]).context("--out")?;
            let cfg = ModelConfig::preset(&preset)?;
            let params = random_params(&cfg, seed);
            let mut file = model_file(&cfg, &params, f16)?;
            file.metadata.insert(hilewm::model::load::RANDOM_INIT.into(), format!("preset {preset}, seed {seed}"));
            file.write(&out)?;
            println!("wrote {} ({preset}, seed {seed}, {})", out.display(), if f16 { "f16" } else { "f32" });
            Ok(())
        }
        EngineCmd::Forward { weights, inputs, out, engine } => {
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

fn inspect(path: &PathBuf) -> Result<()> {
    let src = ModelSource::read(path)?;
    let cfg = src.config.clone();
    println!("file: {}", path.display());
    for shard in &src.shards {
        println!("shard: {} (sha256 as recorded)", shard.display());
    }
    if let Some(low) = &src.low_level {
        println!("low level: {} (sha256 {}, as recorded)", low.path.display(), low.sha256);
    }
    println!("layout: {:?}", cfg.layout);
    if let Some(q) = cfg.high.as_ref().and_then(|h| h.macro_encoder.vq.as_ref()) {
        println!("macro codebook (VQ): {} codes x {}", q.codebook_size, q.code_dim);
    }
    println!("config: {}", serde_json::to_string_pretty(&cfg.to_json())?);
    let specs = expected_tensors(&cfg);
    let counts = param_counts(&specs);
    let total: usize = counts.iter().map(|(_, c)| c).sum();
    println!("parameters (trainable) per module:");
    for (m, c) in &counts {
        println!("  {m:<24} {:>12}", group(*c));
    }
    if cfg.high.is_some() {
        let high: usize = counts
            .iter()
            .filter(|(m, _)| matches!(m.as_str(), "high_predictor" | "high_pred_proj" | "latent_action_encoder" | "macro_to_condition"))
            .map(|(_, c)| c)
            .sum();
        println!("  {:<24} {:>12}", "high level (trainable)", group(high));
        println!("  {:<24} {:>12}", "low level (LeWM)", group(total - high));
    }
    println!("  {:<24} {:>12}", "total", group(total));
    let mut dtypes: BTreeMap<String, usize> = BTreeMap::new();
    let files = std::iter::once(&src.file).chain(src.low_level.as_ref().map(|l| &l.file));
    let entries: Vec<_> = files.flat_map(|f| f.tensors.values()).collect();
    for e in &entries {
        *dtypes.entry(format!("{:?}", e.dtype)).or_default() += 1;
    }
    println!("tensors: {} ({})", entries.len(), dtypes.iter().map(|(d, n)| format!("{n} {d}")).collect::<Vec<_>>().join(", "));
    match src.validate() {
        Ok(_) => println!("validation: ok"),
        Err(e) => {
            println!("validation: FAILED\n{e}");
            bail!("{} does not validate", path.display());
        }
    }
    Ok(())
}

/// 18034478 -> "18,034,478".
fn group(n: usize) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

