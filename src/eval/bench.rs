//! `hilewm bench`: throughput of a `WorldModel` on the figures of BENCHMARKS.md
//! (encoder images/s, predictor token-passes/s and effective GFLOP/s, flat solves) and the
//! CPU GEMM ceiling at predictor shapes. FLOPs count the work actually done (after the exact
//! savings), so GFLOP/s is comparable with a GEMM's.
use crate::backend::{CandShape, Frames, Latents, Level, WorldModel};
use crate::model::config::{ModelConfig, PredictorConfig};
use crate::model::ops::Linear;
use crate::model::predictor::Savings;
use crate::model::schedule::Schedule;
use crate::plan::cem::{gaussian, PlanShape};
use crate::plan::config::CemConfig;
use crate::plan::rng::{streams, Purpose};
use crate::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::time::Instant;

#[derive(Clone, Debug, Serialize)]
pub struct Figure {
    pub name: String,
    pub value: f64,
    pub unit: String,
    pub note: String,
}

impl Figure {
    /// The figure in a table row: name, value, unit, note.
    pub fn line(&self) -> String {
        format!("{:<28} {:>12.2} {:<16} {}", self.name, self.value, self.unit, self.note)
    }
}

fn fig(name: &str, value: f64, unit: &str, note: String) -> Figure {
    Figure { name: name.into(), value, unit: unit.into(), note }
}

/// Token passes of one low-level rollout of `h` blocks through a window of `f` frames, with
/// (`reuse`) or without the reuse of earlier tokens while the window fills.
pub fn token_passes(h: usize, f: usize, reuse: bool) -> usize {
    Schedule::new(h, f, 1, Savings { reuse_kv: reuse, ..Savings::NONE }).token_passes()
}

/// FLOPs the CPU backend executes for one low-level rollout of `h` blocks: the GEMMs of
/// every token pass (keys / values in every block, queries where `BlockStep::needs_query`;
/// attention output and MLP for every computed token, only the last in the last block with
/// the tail saving), adaLN once per action token (or per pass without that saving), the
/// embedder and the head once per step. Attention scores, norms and activations are not
/// counted (they are the overhead the ceiling comparison shows).
pub fn rollout_flops(c: &ModelConfig, h: usize, sv: Savings) -> f64 {
    let e = &c.action_encoder;
    let hid = (e.mlp_scale * e.emb_dim) as f64;
    let embed = 2.0 * h as f64 * (e.input_dim * e.smoothed_dim) as f64 + 2.0 * h as f64 * hid * (e.smoothed_dim + e.emb_dim) as f64;
    predictor_flops(&c.predictor, c.pred_proj.hidden, h, sv) + embed
}

/// FLOPs of one high-level rollout of `h` macros through p_hi (as [`rollout_flops`], the
/// macro-to-condition projection in place of the action embedder); None for a LeWM.
pub fn high_rollout_flops(c: &ModelConfig, h: usize, sv: Savings) -> Option<f64> {
    let hc = c.high.as_ref()?;
    let cond = 2.0 * h as f64 * (hc.macro_encoder.latent_dim * hc.predictor.dim) as f64;
    Some(predictor_flops(&hc.predictor, hc.pred_proj.hidden, h, sv) + cond)
}

/// The predictor's blocks, adaLN and head over a rollout of `h` steps (`head_hidden`: the
/// hidden width of its projection head).
fn predictor_flops(p: &PredictorConfig, head_hidden: usize, h: usize, sv: Savings) -> f64 {
    let (d, inner, m) = (p.dim as f64, p.inner() as f64, p.mlp_dim as f64);
    let q = 2.0 * d * inner;
    let rest = 2.0 * (inner * d + 2.0 * d * m);
    let sched = Schedule::new(h, p.num_frames, p.depth, sv);
    let mut blocks = 0.0;
    for step in sched.steps() {
        let nn = step.count;
        for j in 0..p.depth {
            let block = sched.block(&step, j);
            let queries = (step.first..step.window()).filter(|&pos| block.needs_query(pos)).count();
            blocks += nn as f64 * 2.0 * q + queries as f64 * q + block.queries as f64 * rest;
        }
    }
    let passes = sched.token_passes() as f64;
    let h = h as f64;
    let ada = 2.0 * d * 6.0 * d;
    let ada = if sv.cache_modulation { h * p.depth as f64 * ada } else { passes * p.depth as f64 * ada };
    let head = 2.0 * h * (2.0 * d * head_hidden as f64);
    blocks + ada + head
}

/// The fastest of `reps` runs, in seconds: on a shared machine the minimum is the figure
/// least disturbed by other load.
fn best_of(reps: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        f()?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(best)
}

/// The shortest time per call of `f`, over `reps` samples that each repeat `f` for at least
/// `min_s` seconds: short calls measured one by one would see only the quietest instants of
/// a shared machine, longer ones (the predictor's) its average, and their ratio would lie.
fn best_per_call(reps: usize, min_s: f64, mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let (t, mut n) = (Instant::now(), 0u32);
        while n == 0 || t.elapsed().as_secs_f64() < min_s {
            f();
            n += 1;
        }
        best = best.min(t.elapsed().as_secs_f64() / n as f64);
    }
    best
}

pub struct BenchOptions {
    pub images: usize,
    pub samples: usize,
    pub iterations: usize,
    pub topk: usize,
    pub horizon: usize,
    pub envs: Vec<usize>,
    pub savings: Savings,
    /// Only the solves (no encoder or predictor figures): for timing runs such as the
    /// side-by-side with the reference.
    pub solves_only: bool,
    /// High-level solves (Hi-LeWM files only): env counts, samples, iterations, h_h.
    pub high_envs: Vec<usize>,
    pub high_samples: usize,
    pub high_iterations: usize,
    pub high_horizon: usize,
}

/// Encoder images/s, and one predictor call of `samples` candidates (token-passes/s, GFLOP/s).
fn encoder_and_predictor(wm: &mut dyn WorldModel, o: &BenchOptions, cfg: &ModelConfig, rng: &mut ChaCha8Rng, push: &mut dyn FnMut(Figure)) -> Result<()> {
    let (d, a) = (cfg.latent_dim(), cfg.block_dim());
    let s = cfg.encoder.image_size();
    let frames = Frames { count: o.images, height: s, width: s, data: (0..o.images * s * s * 3).map(|_| rng.random::<u8>()).collect() };
    wm.encode(&Frames { count: 1, data: frames.data[..s * s * 3].to_vec(), ..frames.clone() })?;
    let t = Instant::now();
    wm.encode(&frames)?;
    let dt = t.elapsed().as_secs_f64();
    let gflops = o.images as f64 * 2.0 * cfg.encoder.macs_per_image() / dt / 1e9;
    push(fig("encoder", o.images as f64 / dt, "images/s", format!("{} images {s}x{s}, {} encoder, {gflops:.1} GFLOP/s", o.images, cfg.encoder.kind())));
    // Predictor: one call of `samples` candidates.
    let h = o.horizon;
    let ctx = Latents::new(1, d, (0..d).map(|_| rng.random_range(-1.0f32..1.0)).collect())?;
    let shape = CandShape { envs: 1, cands: o.samples, horizon: h, dim: a };
    let cands: Vec<f32> = (0..shape.len()).map(|_| rng.random_range(-2.0f32..2.0)).collect();
    wm.low_rollout(&ctx, &cands, shape)?;
    let dt = best_of(7, || wm.low_rollout(&ctx, &cands, shape).map(|_| ()))?;
    let passes = o.samples * token_passes(h, cfg.predictor.num_frames, o.savings.reuse_kv);
    push(fig("predictor", passes as f64 / dt, "token-passes/s", format!("{} candidates x h {h}, {:.1} ms per call", o.samples, dt * 1e3)));
    let gflops = o.samples as f64 * rollout_flops(cfg, h, o.savings) / dt / 1e9;
    push(fig("predictor-gflops", gflops, "GFLOP/s", "GEMM work actually executed (exact savings applied)".into()));
    Ok(())
}

pub fn run(wm: &mut dyn WorldModel, o: &BenchOptions, log: &mut dyn FnMut(&Figure)) -> Result<Vec<Figure>> {
    check_memory(wm, o)?;
    let mut figs = Vec::new();
    let mut push = |f: Figure, figs: &mut Vec<Figure>| {
        log(&f);
        figs.push(f);
    };
    let cfg = wm.config().clone();
    let d = cfg.latent_dim();
    let a = cfg.block_dim();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let h = o.horizon;
    if !o.solves_only {
        encoder_and_predictor(wm, o, &cfg, &mut rng, &mut |f| push(f, &mut figs))?;
    }
    // Flat solves: the real Gaussian CEM (top-k 30), all envs through one cost call per
    // iteration.
    for &e in &o.envs {
        let ctx = Latents::new(e, d, (0..e * d).map(|_| rng.random_range(-1.0f32..1.0)).collect())?;
        let goal = Latents::new(e, d, (0..e * d).map(|_| rng.random_range(-1.0f32..1.0)).collect())?;
        let cem = CemConfig::new(o.samples, o.iterations, o.topk.min(o.samples));
        let ids: Vec<u64> = (0..e as u64).collect();
        let mut rngs = streams(0, Purpose::Low, &ids);
        let t = Instant::now();
        gaussian(&cem, PlanShape { envs: e, horizon: h, dim: a }, None, &mut rngs, |c, s| wm.low_costs(&ctx, &goal, c, s))?;
        let dt = t.elapsed().as_secs_f64();
        let tf = e as f64 * o.samples as f64 * o.iterations as f64 * rollout_flops(&cfg, h, o.savings) / 1e12;
        push(
            fig(&format!("flat-solve-E{e}"), dt, "s", format!("{} x {} x h {h}, {tf:.1} TFLOP, {:.1} GFLOP/s", o.samples, o.iterations, tf * 1e3 / dt)),
            &mut figs,
        );
    }
    // High-level solves: Gaussian CEM over h_h macro latents through p_hi (top-k 10, as the
    // paper's high level).
    if let Some(hc) = cfg.high.as_ref() {
        let dl = hc.macro_encoder.latent_dim;
        for &e in &o.high_envs {
            let ctx = Latents::new(e, d, (0..e * d).map(|_| rng.random_range(-1.0f32..1.0)).collect())?;
            let goal = Latents::new(e, d, (0..e * d).map(|_| rng.random_range(-1.0f32..1.0)).collect())?;
            let cem = CemConfig::new(o.high_samples, o.high_iterations, 10.min(o.high_samples));
            let ids: Vec<u64> = (0..e as u64).collect();
            let mut rngs = streams(0, Purpose::High, &ids);
            let t = Instant::now();
            gaussian(&cem, PlanShape { envs: e, horizon: o.high_horizon, dim: dl }, None, &mut rngs, |c, s| wm.high_costs(&ctx, &goal, c, s))?;
            let dt = t.elapsed().as_secs_f64();
            push(
                fig(&format!("high-solve-E{e}"), dt, "s", format!("{} x {} x h_h {}", o.high_samples, o.high_iterations, o.high_horizon)),
                &mut figs,
            );
        }
    }
    Ok(figs)
}

/// Refuses options whose buffers the machine cannot hold, naming the flag, before any work
/// (`run` checks too; fronts call it before the GEMM ceiling).
pub fn check_memory(wm: &dyn WorldModel, o: &BenchOptions) -> Result<()> {
    super::memory::check_needs("this benchmark", &needs(wm, o), super::memory::available_bytes())
}

/// What `run` allocates at its largest: per solve the CEM's candidates and costs plus one
/// backend cost call of that shape, and the encoder's frames.
fn needs(wm: &dyn WorldModel, o: &BenchOptions) -> Vec<super::memory::Need> {
    use super::memory::Need;
    let cfg = wm.config();
    let bytes = |xs: &[usize]| xs.iter().fold(4u128, |a, &x| a.saturating_mul(x as u128));
    let solve = |e: usize, n: usize, h: usize, dim: usize, level: Level| {
        let call = wm.call_bytes(CandShape { envs: e, cands: n, horizon: h, dim }, level).host;
        bytes(&[e, n, h, dim]).saturating_add(bytes(&[e, n])).saturating_add(call)
    };
    let side = cfg.encoder.image_size();
    let mut v = vec![
        Need { what: format!("encoder frames (--images {})", o.images), bytes: bytes(&[o.images, side, side, 3]) },
        Need { what: format!("predictor call (--samples {}, --horizon {})", o.samples, o.horizon), bytes: solve(1, o.samples, o.horizon, cfg.block_dim(), Level::Low) },
    ];
    for &e in &o.envs {
        v.push(Need { what: format!("flat solve (--envs {e}, --samples {})", o.samples), bytes: solve(e, o.samples, o.horizon, cfg.block_dim(), Level::Low) });
    }
    if let Some(h) = &cfg.high {
        for &e in &o.high_envs {
            let what = format!("high-level solve (--high-envs {e}, --high-samples {})", o.high_samples);
            v.push(Need { what, bytes: solve(e, o.high_samples, o.high_horizon, h.macro_encoder.latent_dim, Level::High) });
        }
    }
    // Solves run one after another: the largest part is what is held at once.
    v.into_iter().max_by_key(|n| n.bytes).into_iter().collect()
}

/// The CPU GEMM ceiling at predictor shapes: the same `Linear` (library and packing) as the
/// CPU backend, into preallocated outputs, on `threads` threads split the faster of two ways
/// for each shape: by output columns (what the backend does) or by rows (each thread the
/// whole W). Returns GFLOP/s per shape (rows, in, out) and their FLOP-weighted mean. With bf16
/// `operands` the time includes rounding x to bf16, as in the backend.
pub fn gemm_ceiling(rows: usize, shapes: &[(usize, usize)], threads: usize, operands: crate::model::gemm_bf16::Operands) -> Result<Vec<Figure>> {
    use rayon::prelude::*;
    let widest = shapes.iter().map(|&(i, o)| (i as u128 + o as u128) * rows as u128 * 4 + i as u128 * o as u128 * 8).max().unwrap_or(0);
    let need = super::memory::Need { what: format!("GEMM ceiling ({rows} rows, from --samples)"), bytes: widest };
    super::memory::check_needs("the GEMM ceiling", &[need], super::memory::available_bytes())?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| crate::Error::input(e.to_string()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut figs = Vec::new();
    let (mut tot_f, mut tot_t) = (0.0, 0.0);
    for &(din, dout) in shapes {
        let lin = Linear::from_parts_with((0..din * dout).map(|_| rng.random_range(-0.1f32..0.1)).collect(), Some(vec![0.1; dout]), din, dout, operands);
        let x: Vec<f32> = (0..rows * din).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let mut out = vec![0.0f32; rows * dout];
        let per = rows.div_ceil(threads);
        let by_cols = || pool.install(|| lin.forward(&x, rows, &mut out));
        let t_cols = best_per_call(5, 0.3, by_cols);
        let by_rows = || {
            pool.install(|| {
                // Each thread its rows against the whole W (the column halves a `Linear` spawns
                // stay on the thread that spawned them: every thread is busy).
                x.par_chunks(per * din).zip(out.par_chunks_mut(per * dout)).for_each(|(xc, oc)| lin.forward(xc, xc.len() / din, oc))
            })
        };
        let t_rows = best_per_call(5, 0.3, by_rows);
        let (dt, how) = if t_cols <= t_rows { (t_cols, "column split") } else { (t_rows, "row split") };
        let f = 2.0 * (rows * din * dout) as f64;
        tot_f += f;
        tot_t += dt;
        let library = if operands == crate::model::gemm_bf16::Operands::Bf16 { "bf16 AVX512-BF16 (hilewm)" } else { crate::model::gemm::library() };
        figs.push(fig(&format!("gemm-{rows}x{din}x{dout}"), f / dt / 1e9, "GFLOP/s", format!("{library}, {threads} threads, {how}")));
    }
    figs.push(fig("gemm-ceiling", tot_f / tot_t / 1e9, "GFLOP/s", "FLOP-weighted over the predictor's GEMM shapes".into()));
    Ok(figs)
}

#[cfg(test)]
mod tests {
    #[test]
    fn token_pass_counts_match_the_spec() {
        // BENCHMARKS.md: H = 5, window 3 -> 12 passes, 9 with reuse.
        assert_eq!(super::token_passes(5, 3, false), 12);
        assert_eq!(super::token_passes(5, 3, true), 9);
    }

    #[test]
    fn rollout_flops_by_hand() {
        // Published LeWM, h 5, window 3. Per token and block: query 2*192*1024 = 393,216,
        // keys + values 786,432, attention output + MLP 2*(1024*192 + 2*192*2048) = 1,966,080.
        // All savings: 9 passes; queries in blocks 1-5: 6 (no query at window position 0, steps
        // 0, 3, 4), in the last block 4 (only the last token, none at step 0), outputs 9 / 5:
        // 5 * 27,131,904 + 18,481,152 = 154,140,672; adaLN 5*6*2*192*1152 = 13,271,040;
        // embedder 2*5*10*10 + 2*5*768*(10+192) = 1,552,360; head 2*5*2*192*2048 = 7,864,320.
        use crate::model::{config::ModelConfig, predictor::Savings};
        let c = ModelConfig::preset("lewm-pusht").unwrap();
        assert_eq!(super::rollout_flops(&c, 5, Savings::ALL), 176_828_392.0);
        // None: 12 passes of everything in every block, adaLN per pass.
        assert_eq!(super::rollout_flops(&c, 5, Savings::NONE), 226_492_416.0 + 12.0 * 6.0 * 442_368.0 + 1_552_360.0 + 7_864_320.0);
    }
}
