//! The PushT side of a cell: a batch of envs set to the sampled starts, observations rendered
//! at the model's image size, the success test against each goal, and the dataset's actions
//! as the empirical bank's source.
use super::batch::{EnvBatch, GoalStatus};
use crate::backend::{Frames, Latents};
use crate::data::{Dataset, EvalEpisode};
use crate::env::pusht::geometry::angle_distance;
use crate::env::pusht::expert::Episode;
use crate::env::pusht::{is_success, step_many, PushT, Renderer, State};
use crate::plan::empirical::ActionEpisodes;
use crate::plan::policy::Probes;
use crate::{Error, Result};

pub struct PushtBatch {
    envs: Vec<PushT>,
    states: Vec<State>,
    goals: Vec<State>,
    renderer: Renderer,
    /// The executed trajectories (every state from the start, every action), when recording.
    recorded: Option<Vec<Episode>>,
    /// The simulated probe plans (see `EnvBatch::probe`), when keeping them.
    probed: Option<Vec<Episode>>,
}

impl PushtBatch {
    pub fn new(episodes: &[EvalEpisode], image_size: usize) -> Result<Self> {
        let renderer = Renderer::new(image_size)?;
        let mut envs = Vec::with_capacity(episodes.len());
        for ep in episodes {
            let mut env = PushT::new();
            env.set_state(&ep.start);
            envs.push(env);
        }
        let states = envs.iter().map(|e| e.state()).collect();
        Ok(PushtBatch { envs, states, goals: episodes.iter().map(|e| e.goal).collect(), renderer, recorded: None, probed: None })
    }

    /// Records every env's executed trajectory from now on (its current state first).
    pub fn record(&mut self) {
        self.recorded = Some(self.states.iter().map(|s| Episode { states: vec![*s], actions: Vec::new() }).collect());
    }

    /// The recorded trajectories (empty when not recording).
    pub fn take_recorded(&mut self) -> Vec<Episode> {
        self.recorded.take().unwrap_or_default()
    }

    /// Keeps the trajectories of probe plans from now on.
    pub fn keep_probes(&mut self) {
        self.probed = Some(Vec::new());
    }

    /// The probe trajectories in the order simulated (empty when not keeping them).
    pub fn take_probed(&mut self) -> Vec<Episode> {
        self.probed.take().unwrap_or_default()
    }

    /// Renders states as model input frames.
    pub fn render(renderer: &Renderer, states: &[State]) -> Frames {
        let s = renderer.size();
        Frames { count: states.len(), height: s, width: s, data: renderer.render_batch(states) }
    }

    pub fn states(&self) -> &[State] {
        &self.states
    }
}

impl EnvBatch for PushtBatch {
    fn envs(&self) -> usize {
        self.envs.len()
    }
    fn observe(&mut self) -> Result<Frames> {
        Ok(Self::render(&self.renderer, &self.states))
    }
    fn observe_states(&mut self) -> Result<Latents> {
        super::simulator::latents(self.envs.iter().map(|e| e.snapshot()))
    }
    fn step(&mut self, actions: &[f32]) -> Result<()> {
        if actions.len() != self.envs.len() * 2 {
            return Err(Error::Shape { what: "PushT actions".into(), expected: vec![self.envs.len(), 2], got: vec![actions.len()] });
        }
        let a: Vec<[f32; 2]> = actions.chunks(2).map(|c| [c[0], c[1]]).collect();
        self.states = step_many(&mut self.envs, &a)?;
        if let Some(rec) = self.recorded.as_mut() {
            for ((ep, act), st) in rec.iter_mut().zip(&a).zip(&self.states) {
                ep.actions.push(*act);
                ep.states.push(*st);
            }
        }
        Ok(())
    }
    fn status(&self) -> Vec<GoalStatus> {
        self.states
            .iter()
            .zip(&self.goals)
            .map(|(s, g)| GoalStatus {
                success: is_success(g, s),
                pos_error: (0..4).map(|i| (g.0[i] - s.0[i]).powi(2)).sum::<f64>().sqrt(),
                angle_error: angle_distance(g.0[4], s.0[4]),
            })
            .collect()
    }
    fn probe(&mut self, probes: &Probes, skip: &[bool]) -> Result<()> {
        let Some(out) = self.probed.as_mut() else {
            return Err(Error::input("probe plans given to an env batch that does not keep them (keep_probes)"));
        };
        if probes.envs() != self.envs.len() || skip.len() != self.envs.len() || probes.action_dim != 2 {
            return Err(Error::Shape { what: "probe plans".into(), expected: vec![self.envs.len(), probes.per_env, probes.steps, 2], got: vec![probes.envs(), probes.per_env, probes.steps, probes.action_dim] });
        }
        for (e, env) in self.envs.iter().enumerate().filter(|(e, _)| !skip[*e]) {
            for p in 0..probes.per_env {
                // A branch: a fresh simulation at the env's state, carried block motion included
                // (the physics engine's contact caches start cold, so a branch may part from the
                // env's own continuation by a fraction of a pixel once the agent touches the block).
                let mut sim = env.clone();
                let mut ep = Episode { states: vec![sim.state()], actions: Vec::with_capacity(probes.steps) };
                for a in probes.plan(e, p).chunks(2) {
                    let a = [a[0], a[1]];
                    ep.states.push(sim.step(a));
                    ep.actions.push(a);
                }
                out.push(ep);
            }
        }
        Ok(())
    }
}

/// A dataset's actions per episode, without each episode's last row (it has no action).
pub struct DatasetActions<'a>(pub &'a Dataset);

impl ActionEpisodes for DatasetActions<'_> {
    fn action_dim(&self) -> usize {
        2
    }
    fn episode_count(&self) -> usize {
        self.0.episodes()
    }
    fn episode_actions(&self, i: usize) -> &[f32] {
        let (off, len) = (self.0.ep_offset[i], self.0.ep_len[i]);
        &self.0.actions[off * 2..(off + len.saturating_sub(1)) * 2]
    }
}
