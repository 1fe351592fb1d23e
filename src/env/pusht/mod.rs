//! PushT on rapier2d, faithful to stable-worldmodel's `swm/PushT-v1` (docs/pusht.md).
//!
//! - [`PushT`]: one environment. `new()`, `reset(seed) -> State`, `set_state(&State)`
//!   (the reference's order plus its extra substep), `state()`, `step([f32; 2]) -> State`.
//!   [`step_many`] steps a slice of envs in parallel; `snapshot` / `restore` ([`Snapshot`])
//!   save and continue a simulation exactly.
//! - [`State`]: `[agent_x, agent_y, block_x, block_y, block_angle, agent_vx, agent_vy]` as f64
//!   (world pixels, y down; block position = body origin; angle in [0, 2pi)).
//! - [`is_success`]`(goal, cur)`: the goal-conditioned test of spec section 4.
//! - [`Renderer`]: batched RGB frames `[B, size, size, 3]` at any size (512 scene, bilinear).
//! - [`expert`]: the scripted pusher that makes the datasets.
//!
//! Physics: rapier2d solves the contacts (frictionless, restitution 0, zero-density colliders
//! with the reference's explicit mass properties), but the integration is done here in f64 in
//! chipmunk's order: each substep moves the agent with its new PD velocity and the block with
//! the displacement solved in the previous substep, and only then are contacts found and
//! solved with the block's velocity zeroed (the reference's damping 0). docs/pusht.md explains
//! the choices.
pub mod expert;
pub mod geometry;
mod physics;
pub mod render;
mod state;

pub use physics::{step_many, PushT, Snapshot};
pub use render::{render_scene, Renderer};
pub use state::{is_success, State};
