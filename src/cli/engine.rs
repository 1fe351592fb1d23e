//! `inspect`, `init-random`, `forward`: weight files and raw model outputs.
use anyhow::{bail, Context, Result};
use clap::{Subcommand, ValueEnum};
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::{CandShape, ChunkShape, Frames, Latents, WorldModel};
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::model::names::{expected_tensors, param_counts};
use hilewm::weights::{config_of, model_file, Entry, LoadedWeights, TensorFile};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BackendKind {
    Cpu,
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
        #[arg(long, value_enum, default_value = "cpu")]
        backend: BackendKind,
        /// CPU threads (0 = all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
}

pub fn run(cmd: EngineCmd) -> Result<()> {
    match cmd {
        EngineCmd::Inspect { weights } => inspect(&weights),
        EngineCmd::InitRandom { preset, seed, out, f16 } => {
            let cfg = ModelConfig::preset(&preset)?;
            let params = random_params(&cfg, seed);
            model_file(&cfg, &params, f16)?.write(&out)?;
            println!("wrote {} ({preset}, seed {seed}, {})", out.display(), if f16 { "f16" } else { "f32" });
            Ok(())
        }
        EngineCmd::Forward { weights, inputs, out, backend: BackendKind::Cpu, threads } => {
            let w = LoadedWeights::load(&weights)?;
            let mut be = CpuBackend::new(&w, threads)?;
            let written = forward(&mut be, &TensorFile::read(&inputs)?)?;
            written.write(&out)?;
            println!("wrote {}: {}", out.display(), written.tensors.keys().cloned().collect::<Vec<_>>().join(", "));
            Ok(())
        }
    }
}

fn inspect(path: &PathBuf) -> Result<()> {
    let file = TensorFile::read(path)?;
    let cfg = config_of(&file, path)?;
    println!("file: {}", path.display());
    println!("layout: {:?}", cfg.layout);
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
    for e in file.tensors.values() {
        *dtypes.entry(format!("{:?}", e.dtype)).or_default() += 1;
    }
    println!("tensors: {} ({})", file.tensors.len(), dtypes.iter().map(|(d, n)| format!("{n} {d}")).collect::<Vec<_>>().join(", "));
    match LoadedWeights::from_file(&file, cfg) {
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
        if i > 0 && (s.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    out
}

fn latents(f: &TensorFile, name: &str, d: usize) -> Result<Latents> {
    let t = f.f32(name)?;
    if t.shape.len() != 2 || t.shape[1] != d {
        bail!("input '{name}' has shape {:?}, expected [E, {d}]", t.shape);
    }
    Ok(Latents::new(t.shape[0], d, t.data)?)
}

/// The `forward` contract: input tensor names -> output tensor names (see README).
pub fn forward(be: &mut dyn WorldModel, inp: &TensorFile) -> Result<TensorFile> {
    let cfg = be.config().clone();
    let d = cfg.latent_dim();
    let mut out = TensorFile::new();
    let known = ["pixels", "context", "goal", "actions", "macros", "chunks", "chunk_lens"];
    if let Some(k) = inp.tensors.keys().find(|k| !known.contains(&k.as_str())) {
        bail!("unknown input tensor '{k}' (known: {})", known.join(", "));
    }
    if let Some(p) = inp.get("pixels") {
        if p.shape.len() != 4 || p.shape[3] != 3 {
            bail!("input 'pixels' has shape {:?}, expected [B, H, W, 3]", p.shape);
        }
        let frames = Frames { count: p.shape[0], height: p.shape[1], width: p.shape[2], data: p.to_u8("pixels")? };
        let z = be.encode(&frames)?;
        out.insert("emb", Entry::from_f32(vec![z.rows, d], &z.data));
    }
    let goal = inp.get("goal").map(|_| latents(inp, "goal", d)).transpose()?;
    for (name, high) in [("actions", false), ("macros", true)] {
        let Some(a) = inp.get(name) else { continue };
        let ctx = latents(inp, "context", d).context(format!("'{name}' needs 'context' [E, D]"))?;
        if a.shape.len() != 4 {
            bail!("input '{name}' has shape {:?}, expected [E, N, h, width]", a.shape);
        }
        let shape = CandShape { envs: a.shape[0], cands: a.shape[1], horizon: a.shape[2], dim: a.shape[3] };
        let c = a.to_f32(name)?.data;
        if high {
            let z = be.high_rollout(&ctx, &c, shape)?;
            out.insert("high_subgoals", Entry::from_f32(vec![shape.envs, shape.cands, shape.horizon, d], &z.data));
            if let Some(g) = &goal {
                let costs = be.high_costs(&ctx, g, &c, shape)?;
                out.insert("high_cost", Entry::from_f32(vec![shape.envs, shape.cands], &costs));
            }
        } else {
            let z = be.low_rollout(&ctx, &c, shape)?;
            out.insert("low_final", Entry::from_f32(vec![shape.envs, shape.cands, d], &z.data));
            if let Some(g) = &goal {
                let costs = be.low_costs(&ctx, g, &c, shape)?;
                out.insert("low_cost", Entry::from_f32(vec![shape.envs, shape.cands], &costs));
            }
        }
    }
    if let Some(c) = inp.get("chunks") {
        if c.shape.len() != 3 {
            bail!("input 'chunks' has shape {:?}, expected [B, L, A]", c.shape);
        }
        let lens: Vec<u32> = inp
            .require("chunk_lens")
            .context("'chunks' needs 'chunk_lens' [B]")?
            .to_i64("chunk_lens")?
            .iter()
            .map(|&l| u32::try_from(l).map_err(|_| anyhow::anyhow!("chunk length {l} is negative or too large")))
            .collect::<Result<_>>()?;
        let shape = ChunkShape { batch: c.shape[0], max_len: c.shape[1], dim: c.shape[2] };
        let l = be.encode_macros(&c.to_f32("chunks")?.data, &lens, shape)?;
        out.insert("macro_latents", Entry::from_f32(vec![shape.batch, l.len() / shape.batch], &l));
    }
    if out.tensors.is_empty() {
        bail!("inputs give nothing to compute: provide pixels, context+actions, context+macros or chunks+chunk_lens");
    }
    Ok(out)
}
