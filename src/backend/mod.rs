//! The `WorldModel` seam: the only thing planners see. Both backends implement it and are
//! tested against each other. All calls are batched over envs (E) and candidates (N);
//! buffers are row-major f32. See [`WorldModel`] for the design.
pub mod cpu;
pub mod cpu_precision;
pub mod forward;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod gpu_options;
pub use gpu_options::GpuOptions;
pub mod precision;
pub mod select;

pub use precision::Precision;

use crate::model::config::ModelConfig;
pub use crate::model::vq::Codebook;
use crate::{Error, Result};

/// Uint8 RGB frames `[count, height, width, 3]`.
#[derive(Clone, Debug)]
pub struct Frames {
    pub count: usize,
    pub height: usize,
    pub width: usize,
    pub data: Vec<u8>,
}

/// Latent vectors `[rows, dim]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Latents {
    pub rows: usize,
    pub dim: usize,
    pub data: Vec<f32>,
}

impl Latents {
    pub fn new(rows: usize, dim: usize, data: Vec<f32>) -> Result<Self> {
        if data.len() != rows * dim {
            return Err(Error::Shape { what: "latents".into(), expected: vec![rows, dim], got: vec![data.len()] });
        }
        Ok(Latents { rows, dim, data })
    }
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }
}

/// Which of a Hi-LeWM's two predictors a call runs: the low level (action blocks, the LeWM)
/// or the high level (macro latents, p_hi). A LeWM file has only the low level.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Level {
    Low,
    High,
}

impl Level {
    /// "low-level" or "high-level", as messages name a level.
    pub fn name(self) -> &'static str {
        match self {
            Level::Low => "low-level",
            Level::High => "high-level",
        }
    }
}

/// A batch of candidates: `data` row-major `[envs, cands, horizon, dim]` as `shape` says
/// (action blocks for the low level, macro latents for the high level). Borrowed: planners
/// keep their sample buffers and hand them to the model without a copy.
#[derive(Clone, Copy, Debug)]
pub struct Candidates<'a> {
    pub data: &'a [f32],
    pub shape: CandShape,
}

/// Candidate batch shape: `[envs, cands, horizon, dim]` (dim = action block width for the low
/// level, macro width d_l for the high level).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CandShape {
    pub envs: usize,
    pub cands: usize,
    pub horizon: usize,
    pub dim: usize,
}

impl CandShape {
    pub fn len(&self) -> usize {
        self.envs * self.cands * self.horizon * self.dim
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Action chunks for g: `[batch, max_len, dim]`, with a true length per row (1..=max_len).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkShape {
    pub batch: usize,
    pub max_len: usize,
    pub dim: usize,
}

/// What `encode_macro_codes` returns: quantized latents `[B, d_l]` and code indices `[B]`.
#[derive(Clone, Debug, PartialEq)]
pub struct MacroCodes {
    pub latents: Vec<f32>,
    pub codes: Vec<u32>,
}

/// Memory one batched rollout call takes beyond the resident weights, bytes (estimates,
/// for checking a budget before it is run; u128 so absurd budgets do not wrap).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CallBytes {
    /// Host memory: outputs, copies, per-thread buffers.
    pub host: u128,
    /// Device memory (0 for the CPU backend).
    pub device: u128,
}

/// Floats of a rollout's output: the costs, the final latents or every waypoint, whichever
/// the call returns is at most `rows * h * D`, which backends hold on the host.
pub fn rollout_output_floats(cfg: &ModelConfig, shape: CandShape) -> u128 {
    (shape.envs as u128) * (shape.cands as u128) * (shape.horizon as u128) * (cfg.latent_dim() as u128)
}

#[derive(Clone, Debug, Default)]
pub struct BackendInfo {
    /// "cpu" or "gpu".
    pub backend: String,
    /// Adapter or CPU description, e.g. "llvmpipe (Vulkan)" or "cpu x 2 threads".
    pub device: String,
    pub details: Vec<(String, String)>,
}

/// A latent world model as planners use it.
///
/// The grain is one call per solver iteration: a call scores or rolls out every candidate of
/// every env at once (`[E, N, h, dim]` in, `[E, N]` costs or latents out), so a backend sees
/// the whole batch and can spread it over threads or one GPU submission, and per iteration
/// only candidates go in and costs come back. A planner never sees how (threads, kernels,
/// chunking); it sees shapes. Both levels share the two calls [`costs`](Self::costs) and
/// [`rollout`](Self::rollout), told apart by a [`Level`]; the `low_*` / `high_*` methods are
/// the planners' spelling of the same calls.
///
/// Shapes: frames `[B, H, W, 3]` u8; latents `[rows, D]`; candidates `[E, N, h, dim]` with
/// `dim` the action-block width A (low) or the macro width d_l (high); contexts and goals one
/// latent row per env. Every implementation rejects a call of the wrong shape with the same
/// words ([`check_cands`], [`check_goal`], [`check_frames`], [`check_chunks`]), and a
/// non-finite cost is an error ([`check_costs`]), never a number a planner would sort.
pub trait WorldModel {
    fn describe(&self) -> BackendInfo;
    fn config(&self) -> &ModelConfig;
    /// The precision its GEMMs and attention run in (f32 unless the backend says otherwise).
    fn precision(&self) -> Precision {
        Precision::F32
    }
    /// `[B,H,W,3]` u8 -> `[B,D]` latents (encoder + projector).
    fn encode(&mut self, frames: &Frames) -> Result<Latents>;
    /// Terminal costs `[E,N]` of `level`'s candidates from context latents `[E,D]` toward goals
    /// `[E,D]`: the squared distance of each rollout's last predicted latent to its env's goal.
    fn costs(&mut self, level: Level, ctx: &Latents, goal: &Latents, cands: Candidates) -> Result<Vec<f32>>;
    /// The predicted latents of the same rollouts: for the low level the final one of each,
    /// `[E*N, D]`; for the high level every waypoint, `[E*N*h, D]` (row (e*N + n)*h + k is
    /// z_{k+1}^), as the hierarchy picks its subgoal among them.
    fn rollout(&mut self, level: Level, ctx: &Latents, cands: Candidates) -> Result<Latents>;
    /// Macro latents `[B, d_l]` of normalized action chunks (for a VQ encoder the chosen codes).
    fn encode_macros(&mut self, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<Vec<f32>>;
    /// The codebook `[K, d_l]` of a VQ macro encoder (`None` for a continuous one).
    fn macro_codebook(&self) -> Option<Codebook> {
        None
    }
    /// A VQ encoder's quantized latents with the index of each chunk's code. By default the
    /// codes are looked up from `encode_macros`' output, which holds codebook rows exactly.
    fn encode_macro_codes(&mut self, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<MacroCodes> {
        let cb = self.macro_codebook().ok_or_else(|| Error::input("this model's macro encoder has no VQ codebook"))?;
        let q = cb.quantize(&self.encode_macros(chunks, lens, shape)?);
        Ok(MacroCodes { latents: q.latents, codes: q.codes })
    }
    /// What a rollout call of `shape` at `level` would take (see [`CallBytes`]); by default
    /// its output, held on the host.
    fn call_bytes(&self, shape: CandShape, level: Level) -> CallBytes {
        let _ = level;
        CallBytes { host: 4 * rollout_output_floats(self.config(), shape), device: 0 }
    }
    /// Low-level [`costs`](Self::costs) of normalized action-block candidates `[E,N,h,A]`.
    fn low_costs(&mut self, ctx: &Latents, goal: &Latents, cands: &[f32], shape: CandShape) -> Result<Vec<f32>> {
        self.costs(Level::Low, ctx, goal, Candidates { data: cands, shape })
    }
    /// Low-level [`rollout`](Self::rollout): final predicted latents `[E*N, D]`.
    fn low_rollout(&mut self, ctx: &Latents, actions: &[f32], shape: CandShape) -> Result<Latents> {
        self.rollout(Level::Low, ctx, Candidates { data: actions, shape })
    }
    /// High-level [`costs`](Self::costs) of macro candidates `[E,N,h,d_l]`.
    fn high_costs(&mut self, ctx: &Latents, goal: &Latents, cands: &[f32], shape: CandShape) -> Result<Vec<f32>> {
        self.costs(Level::High, ctx, goal, Candidates { data: cands, shape })
    }
    /// High-level [`rollout`](Self::rollout): every predicted waypoint `[E*N*h, D]`.
    fn high_rollout(&mut self, ctx: &Latents, macros: &[f32], shape: CandShape) -> Result<Latents> {
        self.rollout(Level::High, ctx, Candidates { data: macros, shape })
    }
}

/// Shared argument checks, so both backends reject the same bad calls with the same words.
pub fn check_cands(cfg: &ModelConfig, ctx: &Latents, cands: Candidates, level: Level) -> Result<()> {
    let Candidates { data: cands, shape } = cands;
    let d = cfg.latent_dim();
    let (dim, what) = match level {
        Level::High => {
            let h = cfg.high.as_ref().ok_or_else(|| Error::input("this model has no high level (load a Hi-LeWM file)"))?;
            (h.macro_encoder.latent_dim, "macro")
        }
        Level::Low => (cfg.block_dim(), "action-block"),
    };
    if shape.envs == 0 || shape.cands == 0 || shape.horizon == 0 {
        return Err(Error::input(format!("empty {what} candidate batch {shape:?}")));
    }
    if shape.dim != dim {
        return Err(Error::input(format!("{what} candidates have width {}, the model expects {dim}", shape.dim)));
    }
    if cands.len() != shape.len() {
        return Err(Error::Shape {
            what: format!("{what} candidates"),
            expected: vec![shape.envs, shape.cands, shape.horizon, shape.dim],
            got: vec![cands.len()],
        });
    }
    if ctx.dim != d || ctx.rows != shape.envs {
        return Err(Error::Shape { what: "context latents".into(), expected: vec![shape.envs, d], got: vec![ctx.rows, ctx.dim] });
    }
    check_finite("context latent", &ctx.data)?;
    check_finite(&format!("{what} candidate"), cands)
}

/// Shared checks of the goal latents of a cost call: one finite row per env.
pub fn check_goal(cfg: &ModelConfig, goal: &Latents, shape: CandShape) -> Result<()> {
    let d = cfg.latent_dim();
    if goal.rows != shape.envs || goal.dim != d {
        return Err(Error::Shape { what: "goal latents".into(), expected: vec![shape.envs, d], got: vec![goal.rows, goal.dim] });
    }
    check_finite("goal latent", &goal.data)
}

/// Costs as a backend returns them: a non-finite cost (a rollout that diverged) is an error
/// here, before it can reach a planner's elite selection, where NaN would order arbitrarily.
pub fn check_costs(costs: Vec<f32>, shape: CandShape, what: &str) -> Result<Vec<f32>> {
    if let Some(i) = costs.iter().position(|v| !v.is_finite()) {
        return Err(Error::input(format!(
            "{what} cost of env {} candidate {} is {} (the model's rollout diverged)",
            i / shape.cands.max(1),
            i % shape.cands.max(1),
            costs[i]
        )));
    }
    Ok(costs)
}

/// Every value of `v` finite, else an error naming the first bad one.
fn check_finite(what: &str, v: &[f32]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(Error::input(format!("{what} value {i} is not finite ({})", v[i]))),
        None => Ok(()),
    }
}

/// Shared checks of `encode` arguments: a non-empty batch at the encoder's image size.
pub fn check_frames(cfg: &ModelConfig, frames: &Frames) -> Result<()> {
    let s = cfg.encoder.image_size();
    if frames.count == 0 {
        return Err(Error::input("encode: empty batch of frames"));
    }
    let pixels = frames.count * frames.height * frames.width;
    if frames.data.len() != pixels * 3 {
        return Err(Error::input(format!(
            "frames: {} bytes of data, [{}, {}, {}, 3] needs {}",
            frames.data.len(),
            frames.count,
            frames.height,
            frames.width,
            pixels * 3
        )));
    }
    if frames.height != s || frames.width != s {
        return Err(Error::Shape { what: "frames".into(), expected: vec![frames.count, s, s, 3], got: vec![frames.count, frames.height, frames.width, 3] });
    }
    Ok(())
}

/// Shared checks of `encode_macros` arguments.
pub fn check_chunks(cfg: &ModelConfig, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<()> {
    let h = cfg.high.as_ref().ok_or_else(|| Error::input("this model has no macro encoder (load a Hi-LeWM file)"))?;
    let g = &h.macro_encoder;
    if shape.batch == 0 || shape.max_len == 0 {
        return Err(Error::input(format!("empty batch of action chunks {shape:?}")));
    }
    if shape.dim != g.input_dim {
        return Err(Error::input(format!("action chunks have width {}, the macro encoder expects {}", shape.dim, g.input_dim)));
    }
    if shape.max_len > g.max_seq_len {
        return Err(Error::input(format!("action chunks of {} tokens exceed the macro encoder's max_seq_len {}", shape.max_len, g.max_seq_len)));
    }
    if chunks.len() != shape.batch * shape.max_len * shape.dim {
        return Err(Error::Shape { what: "action chunks".into(), expected: vec![shape.batch, shape.max_len, shape.dim], got: vec![chunks.len()] });
    }
    if lens.len() != shape.batch {
        return Err(Error::Shape { what: "chunk lengths".into(), expected: vec![shape.batch], got: vec![lens.len()] });
    }
    if let Some(i) = lens.iter().position(|&l| l == 0 || l as usize > shape.max_len) {
        return Err(Error::input(format!("chunk {i} has length {}, must be in 1..={}", lens[i], shape.max_len)));
    }
    check_finite("action chunk", chunks)
}
