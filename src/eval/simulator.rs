//! The planner's ceiling: PushT's own simulator behind the `WorldModel` seam.
//!
//! Its "latent" is the true simulation state, [`SIM_LATENT_DIM`] values: the 7-value PushT
//! state (block angle unwrapped) and the block motion carried into the next substep, so a
//! rollout continues the real env exactly (to f32 rounding of the state). Its rollout steps
//! rapier2d PushT with the de-normalized candidate actions, batched over envs x candidates.
//! Its cost is the success test's quantities, each scaled by its threshold:
//! `(||goal[0:4] - s[0:4]|| / 20)^2 + (angle_distance / (pi / 9))^2`, so a cost below 1 is
//! always inside the success region's box and most successes cost under 2.
//!
//! With a latent cost ([`SimulatorModel::with_latent_cost`]) the end states are instead scored
//! as a learned model scores its predictions: the goal and every end state rendered at the
//! model's image size, encoded, and their latents' squared distance taken (the model's
//! terminal cost). Dynamics are then perfect and only the encoder's cost landscape is left: the
//! planning ceiling of that encoder, which separates its share of a model's failures from the
//! predictor's.
//!
//! It lives in `eval`, not in `backend`: it needs the env, and the backend layer (models) must
//! not know the env, nor the plan layer rapier. Observations reach it as states, not frames:
//! the eval loop (see `cell::Observe::States`) hands it the envs' snapshots as latents and
//! `encode` refuses frames. It has no high level, so it runs the flat variant, and the oracle,
//! whose stage targets are the dataset's states (`eval::run::oracle_states`) given as latents.
use crate::backend::{check_cands, BackendInfo, Candidates, ChunkShape, Frames, Latents, Level, WorldModel};
use crate::env::pusht::geometry::{angle_distance, SUCCESS_ANGLE_RAD, SUCCESS_POS_PX};
use crate::env::pusht::{PushT, Renderer, Snapshot, State};
use crate::model::config::{ActionStats, Layout, ModelConfig};
use crate::model::terminal_cost;
use crate::{Error, Result};
use rayon::prelude::*;

/// State (7) + carried block motion (3).
pub const SIM_LATENT_DIM: usize = 10;
/// PushT's frameskip: env actions per action block.
pub const SIM_FRAMESKIP: usize = 5;

pub struct SimulatorModel {
    cfg: ModelConfig,
    stats: ActionStats,
    latent_cost: Option<LatentCost>,
}

/// The encoder that scores end states, and its renderer.
struct LatentCost {
    encoder: Box<dyn WorldModel>,
    renderer: Renderer,
}

/// Frames encoded per call when scoring end states (bounds the rendered frames held at once).
const ENCODE_CHUNK: usize = 4096;

impl LatentCost {
    /// The latents of `states` as the encoder sees their frames.
    fn encode(&mut self, states: &[State]) -> Result<Latents> {
        // Frames built here, not with `pusht::PushtBatch::render`: eval::pusht reads this module.
        let size = self.renderer.size();
        let (mut data, mut dim) = (Vec::new(), 0);
        for ch in states.chunks(ENCODE_CHUNK) {
            let frames = Frames { count: ch.len(), height: size, width: size, data: self.renderer.render_batch(ch) };
            let z = self.encoder.encode(&frames)?;
            dim = z.dim;
            data.extend(z.data);
        }
        Latents::new(states.len(), dim, data)
    }
}

/// The latent of a snapshot.
pub fn latent(s: &Snapshot) -> [f32; SIM_LATENT_DIM] {
    let mut z = [0.0f32; SIM_LATENT_DIM];
    for (o, v) in z.iter_mut().zip(s.state.0.iter().chain(&s.carried)) {
        *o = *v as f32;
    }
    z
}

/// Latents `[n, SIM_LATENT_DIM]` of many snapshots.
pub fn latents(snaps: impl IntoIterator<Item = Snapshot>) -> Result<Latents> {
    let data: Vec<f32> = snaps.into_iter().flat_map(|s| latent(&s)).collect();
    Latents::new(data.len() / SIM_LATENT_DIM, SIM_LATENT_DIM, data)
}

fn snapshot(z: &[f32]) -> Snapshot {
    let mut st = [0.0f64; 7];
    st.iter_mut().zip(z).for_each(|(o, v)| *o = *v as f64);
    Snapshot { state: State(st), carried: [z[7] as f64, z[8] as f64, z[9] as f64] }
}

/// The threshold-scaled distance of `s` to the goal latent `g` (see the module docs).
pub fn goal_cost(g: &[f32], s: &Snapshot) -> f32 {
    let d2: f64 = (0..4).map(|i| (g[i] as f64 - s.state.0[i]).powi(2)).sum();
    let ang = angle_distance(g[4] as f64, s.state.0[4]);
    (d2 / (SUCCESS_POS_PX * SUCCESS_POS_PX) + (ang / SUCCESS_ANGLE_RAD).powi(2)) as f32
}

impl SimulatorModel {
    /// `stats` z-score the planner's actions (the dataset's action statistics).
    pub fn new(stats: ActionStats) -> Result<Self> {
        if stats.mean.len() != 2 || stats.std.len() != 2 || stats.std.iter().chain(&stats.mean).any(|v| !v.is_finite()) || stats.std.iter().any(|s| *s <= 0.0) {
            return Err(Error::input(format!("the simulator model needs finite 2-D action stats with std > 0, got {stats:?}")));
        }
        // A config that answers what the planners ask (widths, frameskip, statistics); the
        // network fields describe no network and are never used.
        let mut cfg = ModelConfig::tiny();
        cfg.layout = Layout::Lewm;
        cfg.high = None;
        cfg.frameskip = SIM_FRAMESKIP;
        cfg.action_dim = 2;
        cfg.action_encoder.input_dim = SIM_FRAMESKIP * 2;
        cfg.action_encoder.smoothed_dim = SIM_FRAMESKIP * 2;
        cfg.projector.output = SIM_LATENT_DIM;
        cfg.pred_proj.output = SIM_LATENT_DIM;
        cfg.action_stats = Some(stats.clone());
        Ok(SimulatorModel { cfg, stats, latent_cost: None })
    }

    /// Scores end states by `encoder`'s latent distance to the goal (see the module docs).
    pub fn with_latent_cost(self, encoder: Box<dyn WorldModel>) -> Result<Self> {
        let renderer = Renderer::new(encoder.config().encoder.image_size())?;
        Ok(SimulatorModel { latent_cost: Some(LatentCost { encoder, renderer }), ..self })
    }

    /// The final snapshot of every candidate, `(e, n)` row-major.
    fn rollouts(&self, level: Level, ctx: &Latents, candidates: Candidates) -> Result<Vec<Snapshot>> {
        if level == Level::High {
            return Err(Error::input("the simulator model has no high level (no macro actions): run the flat variant"));
        }
        check_cands(&self.cfg, ctx, candidates, level)?;
        let Candidates { data: cands, shape } = candidates;
        let (per, block) = (shape.horizon * shape.dim, shape.dim);
        let (mean, std) = (&self.stats.mean, &self.stats.std);
        Ok((0..shape.envs * shape.cands)
            .into_par_iter()
            .map_init(PushT::new, |env, i| {
                env.restore(&snapshot(ctx.row(i / shape.cands)));
                for b in cands[i * per..(i + 1) * per].chunks(block) {
                    for a in b.chunks(2) {
                        env.step([a[0] * std[0] + mean[0], a[1] * std[1] + mean[1]]);
                    }
                }
                env.snapshot()
            })
            .collect())
    }
}

impl WorldModel for SimulatorModel {
    fn describe(&self) -> BackendInfo {
        BackendInfo {
            backend: "simulator".into(),
            device: format!("rapier2d PushT on {} threads", rayon::current_num_threads()),
            details: vec![
                ("latent".into(), "true state + carried block motion (10)".into()),
                ("cost".into(), match &self.latent_cost {
                    None => "success test's distances over their thresholds".into(),
                    Some(l) => format!("latent distance of {} ({} px frames)", l.encoder.describe().backend, l.renderer.size()),
                }),
            ],
        }
    }

    fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    fn encode(&mut self, _frames: &Frames) -> Result<Latents> {
        Err(Error::input("the simulator model observes states, not frames: run it with state observations (hilewm eval --simulator)"))
    }

    fn costs(&mut self, level: Level, ctx: &Latents, goal: &Latents, cands: Candidates) -> Result<Vec<f32>> {
        let shape = cands.shape;
        if goal.rows != shape.envs || goal.dim != SIM_LATENT_DIM {
            return Err(Error::Shape { what: "goal latents".into(), expected: vec![shape.envs, SIM_LATENT_DIM], got: vec![goal.rows, goal.dim] });
        }
        let ends = self.rollouts(level, ctx, cands)?;
        let Some(lc) = self.latent_cost.as_mut() else {
            return Ok(ends.iter().enumerate().map(|(i, s)| goal_cost(goal.row(i / shape.cands), s)).collect());
        };
        let goals: Vec<State> = (0..goal.rows).map(|e| snapshot(goal.row(e)).state).collect();
        let zg = lc.encode(&goals)?;
        let ze = lc.encode(&ends.iter().map(|s| s.state).collect::<Vec<_>>())?;
        Ok((0..ze.rows).map(|i| terminal_cost(ze.row(i), zg.row(i / shape.cands))).collect())
    }

    fn rollout(&mut self, level: Level, ctx: &Latents, cands: Candidates) -> Result<Latents> {
        latents(self.rollouts(level, ctx, cands)?)
    }

    fn encode_macros(&mut self, _chunks: &[f32], _lens: &[u32], _shape: ChunkShape) -> Result<Vec<f32>> {
        Err(Error::input("the simulator model has no macro encoder"))
    }
}
