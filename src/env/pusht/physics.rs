//! The PushT simulation: rapier2d solves the contacts, this module owns the integration so that
//! the step order is chipmunk's (see the module docs of `pusht` and docs/pusht.md).
use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier2d::prelude::*;

use super::geometry::*;
use super::state::State;

/// A full simulation state (see `PushT::snapshot`).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Snapshot {
    /// The state, with the block angle unwrapped (as simulated, not reduced mod 2pi).
    pub state: State,
    /// Block centre-of-mass displacement (x, y) and rotation carried into the next substep.
    pub carried: [f64; 3],
}

/// One PushT environment. Deterministic: the same calls give bit-identical states.
pub struct PushT {
    world: PhysicsWorld,
    agent: RigidBodyHandle,
    block: RigidBodyHandle,
    // The truth is kept here in f64; rapier (f32) is re-posed from it before every substep.
    agent_pos: DVec2,
    agent_vel: DVec2,
    block_pos: DVec2,
    /// Unwrapped block angle (reported mod 2pi).
    block_angle: f64,
    /// Block motion solved in the previous substep, applied at the start of the next one
    /// (chipmunk moves bodies before it solves, so motion lags impulses by one substep).
    carried_com: DVec2,
    carried_angle: f64,
}

impl Default for PushT {
    fn default() -> Self {
        Self::new()
    }
}

impl Clone for PushT {
    /// A fresh simulation set to the same state, carried block motion included.
    fn clone(&self) -> Self {
        let mut env = PushT::new();
        env.agent_pos = self.agent_pos;
        env.agent_vel = self.agent_vel;
        env.block_pos = self.block_pos;
        env.block_angle = self.block_angle;
        env.carried_com = self.carried_com;
        env.carried_angle = self.carried_angle;
        env
    }
}

fn v32(v: DVec2) -> Vector {
    Vector::new(v.x as f32, v.y as f32)
}

impl PushT {
    /// The world of spec section 1-2; agent at (256, 400), block at (256, 300), angle 0, at rest.
    pub fn new() -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        let ip = &mut world.integration_parameters;
        ip.dt = DT as f32;
        ip.length_unit = 100.0;
        // No hidden solver state: every substep starts from the poses alone, so set_state
        // fully determines what follows.
        ip.warmstart_coefficient = 0.0;

        let frictionless = |b: ColliderBuilder| {
            b.friction(0.0)
                .restitution(0.0)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .restitution_combine_rule(CoefficientCombineRule::Min)
        };
        // Each wall is a thick box whose inner face is the segment's inner face (radius 2 off
        // the wall line): identical contacts inside the arena, but a block squeezed by the
        // kinematic agent cannot tunnel through a 4-px segment (the normal never flips).
        let lo = (WALLS[0][0][0] + WALL_RADIUS) as f32; // 7
        let hi = (WALLS[2][0][0] - WALL_RADIUS) as f32; // 504
        let (t, span) = (200.0f32, 400.0f32);
        let mid = (lo + hi) / 2.0;
        for (cx, cy, hx, hy) in [
            (lo - t, mid, t, span),
            (hi + t, mid, t, span),
            (mid, lo - t, span, t),
            (mid, hi + t, span, t),
        ] {
            world.colliders.insert(frictionless(ColliderBuilder::cuboid(hx, hy)).translation(Vector::new(cx, cy)));
        }
        let (agent, _) = world.insert(
            RigidBodyBuilder::kinematic_velocity_based().can_sleep(false),
            frictionless(ColliderBuilder::ball(AGENT_RADIUS as f32)),
        );
        let block = world.insert_body(
            RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .additional_mass_properties(MassProperties::new(
                    Vector::new(BLOCK_COM[0] as f32, BLOCK_COM[1] as f32),
                    BLOCK_MASS as f32,
                    BLOCK_INERTIA as f32,
                )),
        );
        for part in BLOCK_PARTS {
            // (The spec lists the parts clockwise; parry wants counter-clockwise, so take the hull.)
            let pts: Vec<Vector> = part.iter().map(|v| Vector::new(v[0] as f32, v[1] as f32)).collect();
            let collider = ColliderBuilder::convex_hull(&pts).expect("the T's parts are convex");
            world.insert_collider(frictionless(collider).density(0.0), Some(block));
        }
        let mut env = PushT {
            world,
            agent,
            block,
            agent_pos: DVec2::new(256.0, 400.0),
            agent_vel: DVec2::ZERO,
            block_pos: DVec2::new(256.0, 300.0),
            block_angle: 0.0,
            carried_com: DVec2::ZERO,
            carried_angle: 0.0,
        };
        env.sync_rapier();
        env
    }

    /// The reference's random reset (agent in [50,450]^2, block in [100,400]^2, angle in
    /// [-2pi, 2pi], agent at rest), applied with `set_state`. Returns the state after it.
    pub fn reset(&mut self, seed: u64) -> State {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let tau = std::f64::consts::TAU;
        let s = State([
            rng.random_range(50.0..450.0),
            rng.random_range(50.0..450.0),
            rng.random_range(100.0..400.0),
            rng.random_range(100.0..400.0),
            rng.random_range(-tau..tau),
            0.0,
            0.0,
        ]);
        self.set_state(&s);
        self.state()
    }

    /// The reference's `_set_state`: agent velocity and position, block angle, block position,
    /// block at rest, then one extra physics substep (so the agent moves by `v * dt` and an
    /// overlapping block gets its push, which shows at the next substep).
    pub fn set_state(&mut self, s: &State) {
        let v = s.0;
        self.agent_vel = DVec2::new(v[5], v[6]);
        self.agent_pos = DVec2::new(v[0], v[1]);
        self.block_angle = v[4];
        self.block_pos = DVec2::new(v[2], v[3]);
        self.carried_com = DVec2::ZERO;
        self.carried_angle = 0.0;
        self.substep();
    }

    /// Everything the next step depends on: the state plus the block motion carried into the
    /// next substep. `restore` of it continues bit-identically (unlike `set_state`, which takes
    /// the reference's extra substep and drops the carried motion).
    pub fn snapshot(&self) -> Snapshot {
        let mut state = self.state();
        state.0[4] = self.block_angle;
        Snapshot { state, carried: [self.carried_com.x, self.carried_com.y, self.carried_angle] }
    }

    /// Puts the simulation exactly at `s` (see `snapshot`).
    pub fn restore(&mut self, s: &Snapshot) {
        let v = s.state.0;
        self.agent_pos = DVec2::new(v[0], v[1]);
        self.block_pos = DVec2::new(v[2], v[3]);
        self.block_angle = v[4];
        self.agent_vel = DVec2::new(v[5], v[6]);
        self.carried_com = DVec2::new(s.carried[0], s.carried[1]);
        self.carried_angle = s.carried[2];
    }

    /// `[agent_x, agent_y, block_x, block_y, block_angle mod 2pi, agent_vx, agent_vy]`.
    pub fn state(&self) -> State {
        State([
            self.agent_pos.x,
            self.agent_pos.y,
            self.block_pos.x,
            self.block_pos.y,
            self.block_angle.rem_euclid(std::f64::consts::TAU),
            self.agent_vel.x,
            self.agent_vel.y,
        ])
    }

    /// One env step (0.1 s): the PD target `agent_pos + 100 * action` is fixed for the step,
    /// then 10 substeps of `v += (k_p (target - pos) - k_v v) dt` followed by physics.
    /// Non-finite actions are treated as zero (the agent brakes toward where it is).
    pub fn step(&mut self, action: [f32; 2]) -> State {
        let a = DVec2::new(action[0] as f64, action[1] as f64);
        let a = if a.is_finite() { a } else { DVec2::ZERO };
        let target = self.agent_pos + ACTION_SCALE * a;
        for _ in 0..SUBSTEPS {
            let acc = K_P * (target - self.agent_pos) - K_V * self.agent_vel;
            self.agent_vel += acc * DT;
            self.substep();
        }
        self.state()
    }

    /// Chipmunk's order: move every body with the velocity it has (the agent with its new PD
    /// velocity, the block with the motion solved last substep), then detect contacts, zero the
    /// block's velocity (damping 0) and solve; the solved motion moves the block next substep.
    fn substep(&mut self) {
        self.agent_pos += self.agent_vel * DT;
        if self.carried_com != DVec2::ZERO || self.carried_angle != 0.0 {
            let com = block_com_world(self.block_pos, self.block_angle) + self.carried_com;
            self.block_angle += self.carried_angle;
            self.block_pos = com - rotate(DVec2::from(BLOCK_COM), self.block_angle);
        }
        self.sync_rapier();
        let local_com = Vector::new(BLOCK_COM[0] as f32, BLOCK_COM[1] as f32);
        let block = &self.world.bodies[self.block];
        // (rapier's cached world centre of mass is refreshed only inside `step`.)
        let com_before = block.position().transform_point(local_com);
        let rot_before = *block.rotation();
        self.world.step();
        // rapier integrated the solved (and position-corrected) velocity within the substep;
        // keep that displacement for the next substep instead. The poses are re-set anyway.
        let block = &self.world.bodies[self.block];
        let dcom = block.position().transform_point(local_com) - com_before;
        let dangle = (rot_before.inverse() * *block.rotation()).angle();
        // Without contact rapier still re-integrates the pose; drop its f32 round-off so an
        // untouched block stays exactly where it is.
        if dcom.length() < 1e-4 && dangle.abs() < 1e-6 {
            self.carried_com = DVec2::ZERO;
            self.carried_angle = 0.0;
        } else {
            self.carried_com = DVec2::new(dcom.x as f64, dcom.y as f64);
            self.carried_angle = dangle as f64;
        }
    }

    fn sync_rapier(&mut self) {
        let agent = &mut self.world.bodies[self.agent];
        agent.set_position(Pose::from_translation(v32(self.agent_pos)), true);
        agent.set_linvel(v32(self.agent_vel), true);
        let block = &mut self.world.bodies[self.block];
        block.set_position(Pose::new(v32(self.block_pos), self.block_angle as f32), true);
        block.set_linvel(Vector::ZERO, true);
        block.set_angvel(0.0, true);
    }
}

/// Steps many envs in parallel (rayon), one action each; returns the new states in order.
pub fn step_many(envs: &mut [PushT], actions: &[[f32; 2]]) -> crate::Result<Vec<State>> {
    use rayon::prelude::*;
    if envs.len() != actions.len() {
        return Err(crate::Error::Shape {
            what: "actions for step_many".into(),
            expected: vec![envs.len(), 2],
            got: vec![actions.len(), 2],
        });
    }
    Ok(envs.par_iter_mut().zip(actions.par_iter()).map(|(e, a)| e.step(*a)).collect())
}
