//! The scripted expert: a pusher that keeps the block moving, as the human demonstrations do.
//!
//! It repeats one plan: pick a goal point for the block's centre of mass and a lateral offset
//! (off-centre pushes turn the block), find the contact point on the block's far side along the
//! push line, walk there (straight when the way is clear, otherwise around the block on a
//! circle, never through it), push along the line for a while, then plan again. Actions get
//! Gaussian noise. Everything is drawn from one seeded ChaCha8 stream.
//!
//! Optionally (`explore > 0`) a push is replaced, with that probability, by an exploration
//! segment at the contact point: a random drift plus per-step jitter, the kind of action
//! sequence a sampling planner proposes, so a world model trained on the data has seen how the
//! block answers actions the expert never takes. With `explore = 0` no random number is drawn
//! for it and the episodes are exactly those of the plain expert.
use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};

use super::geometry::*;
use super::physics::PushT;
use super::state::State;

/// Knobs of the scripted expert; `Default` is what `hilewm collect` uses. Missing fields of a
/// stored config (older datasets) read as their defaults.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExpertConfig {
    /// Env steps per episode, drawn uniformly in [min_steps, max_steps].
    pub min_steps: usize,
    pub max_steps: usize,
    /// Std of the Gaussian noise added to each action component.
    pub noise_std: f64,
    /// Largest action norm while walking to the contact point (0.2 is ~10 px per step).
    pub approach_speed: f64,
    /// How far ahead of the agent the PD target sits while pushing (px; speed ~ lead / 2 per step).
    pub push_lead_px: [f64; 2],
    /// Steps of one push, drawn uniformly.
    pub push_steps: [usize; 2],
    /// Largest lateral offset of the push line from the centre of mass (px).
    pub max_lateral_px: f64,
    /// Probability that a push is replaced by an exploration segment (see the module docs).
    pub explore: f64,
    /// Steps of one exploration segment, drawn uniformly.
    pub explore_steps: [usize; 2],
}

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig {
            min_steps: 50,
            max_steps: 250,
            noise_std: 0.05,
            approach_speed: 0.2,
            push_lead_px: [8.0, 18.0],
            push_steps: [8, 30],
            max_lateral_px: 30.0,
            explore: 0.0,
            explore_steps: [5, 25],
        }
    }
}

/// A range of steps `[first, last]` (`name` in errors): at least one step, not reversed.
fn check_steps(name: &str, [first, last]: [usize; 2]) -> crate::Result<()> {
    if first == 0 || first > last {
        return Err(crate::Error::config(format!("expert {name} range [{first}, {last}] is {}: give [first, last] with 1 <= first <= last", if first > last { "reversed" } else { "zero" })));
    }
    Ok(())
}

impl ExpertConfig {
    /// Checks every knob: each range is non-empty and in order (one rule for all of them),
    /// each number finite and in its domain.
    pub fn validate(&self) -> crate::Result<()> {
        check_steps("episode length (min_steps, max_steps)", [self.min_steps, self.max_steps])?;
        check_steps("push_steps", self.push_steps)?;
        check_steps("explore_steps", self.explore_steps)?;
        let [a, b] = self.push_lead_px;
        if !(a.is_finite() && b.is_finite() && 0.0 <= a && a <= b) {
            return Err(crate::Error::config(format!("expert push_lead_px range [{a}, {b}] is reversed, negative or not finite: give [first, last] with 0 <= first <= last")));
        }
        if !(self.noise_std.is_finite() && self.noise_std >= 0.0 && self.approach_speed.is_finite() && self.approach_speed > 0.0) {
            return Err(crate::Error::config(format!("expert noise_std must be finite and >= 0 and approach_speed finite and > 0 (got {} and {})", self.noise_std, self.approach_speed)));
        }
        if !(self.max_lateral_px.is_finite() && self.max_lateral_px >= 0.0) {
            return Err(crate::Error::config(format!("expert max_lateral_px must be finite and >= 0, got {}", self.max_lateral_px)));
        }
        if !(0.0..=1.0).contains(&self.explore) {
            return Err(crate::Error::config(format!("expert explore must be a probability in [0, 1], got {}", self.explore)));
        }
        Ok(())
    }
}

/// One episode: `states[t]` is the state before `actions[t]`; `states.len() = actions.len() + 1`.
#[derive(Clone, Debug)]
pub struct Episode {
    pub states: Vec<State>,
    pub actions: Vec<[f32; 2]>,
}

/// How close (px, beyond touching) the agent parks before a push.
const STANDOFF_GAP: f64 = 4.0;
/// Radius of the circle the agent walks around the block on: the T's farthest point from its
/// centre of mass is ~76 px away, plus the agent and a margin.
const ORBIT_RADIUS: f64 = 76.0 + AGENT_RADIUS + 14.0;
const ARENA: [f64; 2] = [22.0, 490.0];

#[derive(Clone, Copy, Debug)]
struct Plan {
    dir: DVec2,
    lateral: f64,
    goal_com: DVec2,
    lead: f64,
    steps: usize,
}

enum Phase {
    Approach { plan: Plan, steps: usize },
    Push { plan: Plan, steps: usize, lost: usize },
    /// `left` more steps of `drift` plus Gaussian jitter of std `jitter` (action units).
    Explore { left: usize, drift: DVec2, jitter: f64 },
}

/// Largest drift norm of an exploration segment, in units of the approach speed.
const EXPLORE_MAX_DRIFT: f64 = 2.0;
/// Range of the per-step jitter std of an exploration segment, in units of the approach speed.
const EXPLORE_JITTER: [f64; 2] = [0.25, 1.0];

/// An exploration segment starting where a push along `dir` would: the drift turns up to 90
/// degrees off the push line, so the agent meets the block off-centre, glances off it, or pulls
/// away.
fn explore_phase(rng: &mut ChaCha8Rng, cfg: &ExpertConfig, dir: DVec2) -> Phase {
    let turn = rng.random_range(-std::f64::consts::FRAC_PI_2..=std::f64::consts::FRAC_PI_2);
    let drift = DVec2::from_angle(turn).rotate(dir) * rng.random_range(0.0..=EXPLORE_MAX_DRIFT) * cfg.approach_speed;
    let jitter = rng.random_range(EXPLORE_JITTER[0]..=EXPLORE_JITTER[1]) * cfg.approach_speed;
    Phase::Explore { left: rng.random_range(cfg.explore_steps[0]..=cfg.explore_steps[1]), drift, jitter }
}

fn block_pose(s: &State) -> (DVec2, f64) {
    (DVec2::new(s.0[2], s.0[3]), s.0[4])
}

/// Where the agent's centre must be to start pushing along `plan` from the block's far side:
/// march along the push line toward the block until the agent would almost touch it.
fn standoff(plan: &Plan, s: &State) -> Option<DVec2> {
    let (pos, th) = block_pose(s);
    let com = block_com_world(pos, th);
    let mut p = com + plan.dir.perp() * plan.lateral - plan.dir * 220.0;
    for _ in 0..64 {
        let gap = block_signed_distance(p, pos, th) - AGENT_RADIUS - STANDOFF_GAP;
        if gap < 0.5 {
            return Some(p);
        }
        p += plan.dir * gap;
        if (p - com).dot(plan.dir) > 0.0 {
            return None; // the line passes beside the block
        }
    }
    None
}

fn in_arena(p: DVec2) -> bool {
    p.x >= ARENA[0] && p.x <= ARENA[1] && p.y >= ARENA[0] && p.y <= ARENA[1]
}

fn new_plan(rng: &mut ChaCha8Rng, cfg: &ExpertConfig, s: &State) -> (Plan, DVec2) {
    let (pos, th) = block_pose(s);
    let com = block_com_world(pos, th);
    let mut fallback = None;
    for _ in 0..20 {
        let goal = DVec2::new(rng.random_range(130.0..382.0), rng.random_range(130.0..382.0));
        let dir = (goal - com).try_normalize().unwrap_or(DVec2::X);
        let lateral = rng.random_range(-cfg.max_lateral_px..=cfg.max_lateral_px.max(0.0));
        let plan = Plan {
            dir,
            lateral,
            goal_com: goal,
            lead: rng.random_range(cfg.push_lead_px[0]..=cfg.push_lead_px[1]),
            steps: rng.random_range(cfg.push_steps[0]..=cfg.push_steps[1]),
        };
        let at = standoff(&plan, s).or_else(|| standoff(&Plan { lateral: 0.0, ..plan }, s));
        if let Some(p) = at {
            let plan = if standoff(&plan, s).is_some() { plan } else { Plan { lateral: 0.0, ..plan } };
            if in_arena(p) && (goal - com).length() > 40.0 {
                return (plan, p);
            }
            fallback.get_or_insert((plan, p));
        }
    }
    // Every drawn line was unusable (block in a corner): push from wherever works.
    fallback.unwrap_or_else(|| {
        let plan = Plan { dir: (DVec2::splat(256.0) - com).normalize_or(DVec2::X), lateral: 0.0, goal_com: DVec2::splat(256.0), lead: 30.0, steps: 15 };
        let p = standoff(&plan, s).unwrap_or(com - plan.dir * ORBIT_RADIUS);
        (plan, p)
    })
}

/// Whether the straight walk from `a` to `b` keeps the agent off the block.
fn path_clear(a: DVec2, b: DVec2, s: &State) -> bool {
    let (pos, th) = block_pose(s);
    let n = ((b - a).length() / 4.0).ceil().max(1.0) as usize;
    (0..=n).all(|i| {
        let p = a.lerp(b, i as f64 / n as f64);
        block_signed_distance(p, pos, th) > AGENT_RADIUS + 1.0
    })
}

/// The next point to walk to on the way to `goal`: straight if clear, else around the block.
fn waypoint(agent: DVec2, goal: DVec2, s: &State) -> DVec2 {
    if path_clear(agent, goal, s) {
        return goal;
    }
    let (pos, th) = block_pose(s);
    let com = block_com_world(pos, th);
    let a = (agent - com).to_angle();
    let g = (goal - com).to_angle();
    let d = (g - a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    let step = d.signum() * d.abs().min(0.7);
    let w = com + DVec2::from_angle(a + step) * ORBIT_RADIUS;
    w.clamp(DVec2::splat(ARENA[0] - 10.0), DVec2::splat(ARENA[1] + 10.0))
}

/// Action that puts the PD target at `w`, limited to norm `max`.
fn toward(agent: DVec2, w: DVec2, max: f64) -> DVec2 {
    let a = (w - agent) / ACTION_SCALE;
    if a.length() > max { a * (max / a.length()) } else { a }
}

/// One scripted episode from a seed: a random reset, then `min_steps..=max_steps` steps.
pub fn expert_episode(seed: u64, cfg: &ExpertConfig) -> crate::Result<Episode> {
    cfg.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, cfg.noise_std).map_err(|e| crate::Error::config(format!("expert noise: {e}")))?;
    let steps = rng.random_range(cfg.min_steps..=cfg.max_steps);
    let mut env = PushT::new();
    let mut s = env.reset(rng.random());
    let mut states = Vec::with_capacity(steps + 1);
    let mut actions = Vec::with_capacity(steps);
    states.push(s);
    let (plan, _) = new_plan(&mut rng, cfg, &s);
    let mut phase = Phase::Approach { plan, steps: 0 };
    for _ in 0..steps {
        let agent = DVec2::new(s.0[0], s.0[1]);
        let (pos, th) = block_pose(&s);
        let a = match &mut phase {
            Phase::Approach { plan, steps } => {
                *steps += 1;
                match standoff(plan, &s) {
                    Some(target) if *steps <= 40 => {
                        if (target - agent).length() < 6.0 {
                            let p = *plan;
                            // No draw at all when exploring is off: the plain expert's stream.
                            if cfg.explore > 0.0 && rng.random_bool(cfg.explore) {
                                phase = explore_phase(&mut rng, cfg, p.dir);
                                DVec2::ZERO
                            } else {
                                phase = Phase::Push { plan: p, steps: 0, lost: 0 };
                                toward(agent, agent + p.dir * p.lead, 1.0)
                            }
                        } else {
                            toward(agent, waypoint(agent, target, &s), cfg.approach_speed)
                        }
                    }
                    _ => {
                        let (p, _) = new_plan(&mut rng, cfg, &s);
                        phase = Phase::Approach { plan: p, steps: 0 };
                        DVec2::ZERO
                    }
                }
            }
            Phase::Push { plan, steps, lost } => {
                *steps += 1;
                let com = block_com_world(pos, th);
                let touching = block_signed_distance(agent, pos, th) < AGENT_RADIUS + 12.0;
                *lost = if touching { 0 } else { *lost + 1 };
                let arrived = (com - plan.goal_com).dot(plan.dir) > 0.0;
                let pl = *plan;
                if *steps > pl.steps || *lost > 2 || arrived {
                    let (p, _) = new_plan(&mut rng, cfg, &s);
                    phase = Phase::Approach { plan: p, steps: 0 };
                    // Back off along the push line so the next walk starts clear of the block.
                    toward(agent, agent - pl.dir * 20.0, cfg.approach_speed)
                } else {
                    toward(agent, agent + pl.dir * pl.lead, 1.0)
                }
            }
            Phase::Explore { left, drift, jitter } => {
                let a = *drift + DVec2::new(rng.sample::<f64, _>(StandardNormal), rng.sample::<f64, _>(StandardNormal)) * *jitter;
                *left -= 1;
                if *left == 0 {
                    let (p, _) = new_plan(&mut rng, cfg, &s);
                    phase = Phase::Approach { plan: p, steps: 0 };
                }
                a
            }
        };
        let noisy = [(a.x + noise.sample(&mut rng)) as f32, (a.y + noise.sample(&mut rng)) as f32];
        // A noise too large for f32 (noise_std 1e308) would be recorded as +-inf while the env
        // runs it as no action: the episode would not be the data it claims to be.
        if !noisy.iter().all(|v| v.is_finite()) {
            return Err(crate::Error::config(format!("expert noise_std {:e} gives an action of {noisy:?}, beyond f32: use a noise of the actions' scale (the default is 0.05)", cfg.noise_std)));
        }
        s = env.step(noisy);
        actions.push(noisy);
        states.push(s);
    }
    Ok(Episode { states, actions })
}

/// Block motion over `offset` steps, over every start row that has a row `offset` later.
#[derive(Clone, Debug, serde::Serialize)]
pub struct OffsetStats {
    pub offset: usize,
    pub pairs: usize,
    pub disp_mean: f64,
    pub disp_median: f64,
    pub disp_p90: f64,
    pub rot_mean_deg: f64,
    pub rot_median_deg: f64,
    pub rot_p90_deg: f64,
    /// Fraction of (start, goal) pairs that already pass the success test (trivial tasks).
    pub already_success: f64,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Statistics of block displacement (body origin, px) and rotation (wrapped, degrees).
pub fn offset_stats(episodes: &[&[State]], offset: usize) -> crate::Result<OffsetStats> {
    let (mut disp, mut rot, mut ok) = (Vec::new(), Vec::new(), 0usize);
    for ep in episodes {
        for t in 0..ep.len().saturating_sub(offset) {
            let (a, b) = (&ep[t], &ep[t + offset]);
            disp.push(((a.0[2] - b.0[2]).powi(2) + (a.0[3] - b.0[3]).powi(2)).sqrt());
            rot.push(angle_distance(a.0[4], b.0[4]).to_degrees());
            ok += super::state::is_success(b, a) as usize;
        }
    }
    if disp.is_empty() {
        return Err(crate::Error::input(format!(
            "offset {offset}: no start has a state {offset} steps after it in the {} episodes given (none, or all shorter): no statistics",
            episodes.len()
        )));
    }
    disp.sort_by(f64::total_cmp);
    rot.sort_by(f64::total_cmp);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    Ok(OffsetStats {
        offset,
        pairs: disp.len(),
        disp_mean: mean(&disp),
        disp_median: quantile(&disp, 0.5),
        disp_p90: quantile(&disp, 0.9),
        rot_mean_deg: mean(&rot),
        rot_median_deg: quantile(&rot, 0.5),
        rot_p90_deg: quantile(&rot, 0.9),
        already_success: ok as f64 / disp.len().max(1) as f64,
    })
}
