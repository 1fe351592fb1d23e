//! A stub `WorldModel` for planner tests: analytic costs, identifiable rollouts, and a log of
//! every call so tests can pin which step planned what toward which target.
#![allow(dead_code)]
use hilewm::backend::{check_cands, check_goal, BackendInfo, CandShape, Candidates, ChunkShape, Frames, Latents, Level, WorldModel};
use hilewm::model::config::ModelConfig;
use hilewm::{Error, Result};

#[derive(Clone, Debug)]
pub enum Call {
    /// A low-level cost call: the targets, and candidate 0 of every env.
    Low { goal: Latents, first: Vec<Vec<f32>>, shape: CandShape },
    High { goal: Latents, first: Vec<Vec<f32>>, shape: CandShape },
    Rollout { shape: CandShape, index: usize },
    Macros { shape: ChunkShape },
    /// An encode call: its frame count and pixels (`[count, S, S, 3]`).
    Encode { count: usize, pixels: Vec<u8> },
}

pub struct Stub {
    pub cfg: ModelConfig,
    pub log: Vec<Call>,
    /// The normalized action value the low-level cost is minimized at.
    pub low_optimum: f32,
    /// The output ("encode", "high_rollout" or "encode_macros") whose first value is NaN, as
    /// a diverged model's would be.
    pub nan_in: Option<&'static str>,
    rollouts: usize,
}

impl Stub {
    /// The high level's waypoints: every value of waypoint k of env e is `waypoint_value`.
    fn waypoints(&mut self, ctx: &Latents, c: Candidates) -> Result<Latents> {
        check_cands(&self.cfg, ctx, c, Level::High)?;
        let shape = c.shape;
        let index = self.rollouts;
        self.rollouts += 1;
        self.log.push(Call::Rollout { shape, index });
        let d = self.dim();
        let mut data = Vec::new();
        for e in 0..shape.envs {
            for _n in 0..shape.cands {
                for k in 0..shape.horizon {
                    data.extend(std::iter::repeat_n(Self::waypoint_value(index, k, e), d));
                }
            }
        }
        self.poison("high_rollout", &mut data);
        Latents::new(shape.envs * shape.cands * shape.horizon, d, data)
    }

    pub fn new() -> Self {
        Stub { cfg: ModelConfig::tiny(), log: vec![], low_optimum: 1.5, nan_in: None, rollouts: 0 }
    }
    pub fn lewm_only() -> Self {
        let mut s = Self::new();
        s.cfg.high = None;
        s
    }
    pub fn dim(&self) -> usize {
        self.cfg.latent_dim()
    }
    pub fn take(&mut self) -> Vec<Call> {
        std::mem::take(&mut self.log)
    }
    /// The value high_rollout fills waypoint k of env e with, in its `index`-th call.
    pub fn waypoint_value(index: usize, k: usize, e: usize) -> f32 {
        (1000 * (index + 1) + 100 * (k + 1) + e) as f32
    }
    fn poison(&self, call: &str, v: &mut [f32]) {
        if self.nan_in == Some(call) {
            v[0] = f32::NAN;
        }
    }
    pub fn latents(&self, rows: usize, value: f32) -> Latents {
        Latents::new(rows, self.dim(), vec![value; rows * self.dim()]).unwrap()
    }
}

/// Candidate 0 of every env.
fn firsts(cands: &[f32], shape: CandShape) -> Vec<Vec<f32>> {
    let per = shape.cands * shape.horizon * shape.dim;
    (0..shape.envs).map(|e| cands[e * per..e * per + shape.horizon * shape.dim].to_vec()).collect()
}

fn sq_costs(c: &[f32], s: CandShape, at: f32) -> Vec<f32> {
    c.chunks(s.horizon * s.dim).map(|x| x.iter().map(|v| (v - at) * (v - at)).sum()).collect()
}

impl WorldModel for Stub {
    fn describe(&self) -> BackendInfo {
        BackendInfo { backend: "stub".into(), device: "test".into(), details: vec![] }
    }
    fn config(&self) -> &ModelConfig {
        &self.cfg
    }
    /// Every latent of frame b is the frame's first byte.
    fn encode(&mut self, frames: &Frames) -> Result<Latents> {
        self.log.push(Call::Encode { count: frames.count, pixels: frames.data.clone() });
        let per = frames.height * frames.width * 3;
        let d = self.dim();
        let mut data: Vec<f32> = (0..frames.count).flat_map(|b| std::iter::repeat_n(frames.data[b * per] as f32, d)).collect();
        self.poison("encode", &mut data);
        Latents::new(frames.count, d, data)
    }
    fn costs(&mut self, level: Level, ctx: &Latents, goal: &Latents, c: Candidates) -> Result<Vec<f32>> {
        let (cands, shape) = (c.data, c.shape);
        // The argument checks both backends make.
        check_cands(&self.cfg, ctx, c, level)?;
        check_goal(&self.cfg, goal, shape)?;
        let (goal, first) = (goal.clone(), firsts(cands, shape));
        Ok(match level {
            Level::Low => {
                self.log.push(Call::Low { goal, first, shape });
                sq_costs(cands, shape, self.low_optimum)
            }
            Level::High => {
                self.log.push(Call::High { goal, first, shape });
                sq_costs(cands, shape, 0.5)
            }
        })
    }
    fn rollout(&mut self, level: Level, ctx: &Latents, c: Candidates) -> Result<Latents> {
        match level {
            Level::Low => Err(Error::input("not used")),
            Level::High => self.waypoints(ctx, c),
        }
    }
    /// Macro "latent": [first value, last value, true length, 0, ...] of each chunk.
    fn encode_macros(&mut self, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<Vec<f32>> {
        self.log.push(Call::Macros { shape });
        let dl = self.cfg.high.as_ref().unwrap().macro_encoder.latent_dim;
        let per = shape.max_len * shape.dim;
        assert_eq!(chunks.len(), shape.batch * per);
        let mut out = vec![0.0; shape.batch * dl];
        for b in 0..shape.batch {
            let len = lens[b] as usize;
            out[b * dl] = chunks[b * per];
            out[b * dl + 1] = chunks[b * per + len * shape.dim - 1];
            out[b * dl + 2] = len as f32;
        }
        self.poison("encode_macros", &mut out);
        Ok(out)
    }
}
