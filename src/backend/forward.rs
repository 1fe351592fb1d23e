//! The `forward` contract: compute whatever the input tensors allow, by name, so any
//! checkpoint can be compared with PyTorch number for number.
//! `pixels` u8 [B,H,W,3] -> `emb` [B,D]; `context` [E,D] + `actions` [E,N,h,A] -> `low_final`
//! [E,N,D] (+ `goal` [E,D] -> `low_cost` [E,N]); `context` + `macros` [E,N,h,d_l] ->
//! `high_subgoals` [E,N,h,D] (+ `goal` -> `high_cost` [E,N]); `chunks` [B,L,A] + `chunk_lens`
//! i64 [B] -> `macro_latents` [B,d_l] (+ for a VQ encoder `macro_codes` i64 [B], the chosen
//! code of each chunk; `macro_latents` are then those codes' rows).
use super::{CandShape, ChunkShape, Frames, Latents, WorldModel};
use crate::weights::{Entry, TensorFile};
use crate::{Error, Result};

fn latents(f: &TensorFile, name: &str, d: usize) -> Result<Latents> {
    let t = f.f32(name)?;
    if t.shape.len() != 2 || t.shape[1] != d {
        return Err(Error::input(format!("input '{name}' has shape {:?}, expected [E, {d}]", t.shape)));
    }
    Latents::new(t.shape[0], d, t.data)
}

/// `hilewm forward`: the model file `weights` opened on `engine` (its notes to `note`), the
/// outputs of the `inputs` file computed and written to `out`; returns their names.
pub fn forward_files(engine: &super::select::Engine, weights: &std::path::Path, inputs: &std::path::Path, out: &std::path::Path, note: &mut dyn FnMut(String)) -> Result<Vec<String>> {
    use crate::error::Within;
    crate::outfile::check_output(out, &[("weights file", weights), ("inputs file", inputs)]).within("--out")?;
    let w = crate::model::load::LoadedWeights::load(weights)?;
    let mut be = engine.open(&w, note)?;
    let written = forward(be.as_mut(), &TensorFile::read(inputs)?)?;
    written.write(out)?;
    Ok(written.tensors.keys().cloned().collect())
}

/// The `forward` contract: input tensor names -> output tensor names (see README).
pub fn forward(be: &mut dyn WorldModel, inp: &TensorFile) -> Result<TensorFile> {
    let cfg = be.config().clone();
    let d = cfg.latent_dim();
    let mut out = TensorFile::new();
    let known = ["pixels", "context", "goal", "actions", "macros", "chunks", "chunk_lens"];
    if let Some(k) = inp.tensors.keys().find(|k| !known.contains(&k.as_str())) {
        return Err(Error::input(format!("unknown input tensor '{k}' (known: {})", known.join(", "))));
    }
    if let Some(p) = inp.get("pixels") {
        if p.shape.len() != 4 || p.shape[3] != 3 {
            return Err(Error::input(format!("input 'pixels' has shape {:?}, expected [B, H, W, 3]", p.shape)));
        }
        let frames = Frames { count: p.shape[0], height: p.shape[1], width: p.shape[2], data: p.to_u8("pixels")? };
        let z = be.encode(&frames)?;
        out.insert("emb", Entry::from_f32(vec![z.rows, d], &z.data));
    }
    let goal = inp.get("goal").map(|_| latents(inp, "goal", d)).transpose()?;
    for (name, high) in [("actions", false), ("macros", true)] {
        let Some(a) = inp.get(name) else { continue };
        let ctx = latents(inp, "context", d).map_err(|e| Error::input(format!("'{name}' needs 'context' [E, D]: {e}")))?;
        if a.shape.len() != 4 {
            return Err(Error::input(format!("input '{name}' has shape {:?}, expected [E, N, h, width]", a.shape)));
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
            return Err(Error::input(format!("input 'chunks' has shape {:?}, expected [B, L, A]", c.shape)));
        }
        let lens: Vec<u32> = inp
            .get("chunk_lens")
            .ok_or_else(|| Error::input("'chunks' needs 'chunk_lens' [B]"))?
            .to_i64("chunk_lens")?
            .iter()
            .map(|&l| u32::try_from(l).map_err(|_| Error::input(format!("chunk length {l} is negative or too large"))))
            .collect::<Result<_>>()?;
        let shape = ChunkShape { batch: c.shape[0], max_len: c.shape[1], dim: c.shape[2] };
        let chunks = c.to_f32("chunks")?.data;
        if be.macro_codebook().is_some() {
            let q = be.encode_macro_codes(&chunks, &lens, shape)?;
            out.insert("macro_latents", Entry::from_f32(vec![shape.batch, q.latents.len() / shape.batch], &q.latents));
            let codes: Vec<i64> = q.codes.iter().map(|&c| c as i64).collect();
            out.insert("macro_codes", Entry::from_i64(vec![shape.batch], &codes));
        } else {
            let l = be.encode_macros(&chunks, &lens, shape)?;
            out.insert("macro_latents", Entry::from_f32(vec![shape.batch, l.len() / shape.batch], &l));
        }
    }
    if out.tensors.is_empty() {
        return Err(Error::input("inputs give nothing to compute: provide pixels, context+actions, context+macros or chunks+chunk_lens"));
    }
    Ok(out)
}
