//! Constants and shapes of PushT, in world pixels (docs/pusht.md sections 1-2).
//! Screen coordinates: y points down, a positive angle turns clockwise on screen, and a local
//! vertex maps to the world as `pos + R(theta) * local`.
use glam::DVec2;

pub const WORLD_SIZE: f64 = 512.0;
/// Physics step (s) and substeps per env step (10 Hz control).
pub const DT: f64 = 0.01;
pub const SUBSTEPS: usize = 10;
/// PD gains of the agent controller and the action scale (target = pos + ACTION_SCALE * a).
pub const K_P: f64 = 100.0;
pub const K_V: f64 = 20.0;
pub const ACTION_SCALE: f64 = 100.0;

pub const AGENT_RADIUS: f64 = 15.0;
pub const WALL_RADIUS: f64 = 2.0;
pub const WALLS: [[[f64; 2]; 2]; 4] = [
    [[5.0, 506.0], [5.0, 5.0]],
    [[5.0, 5.0], [506.0, 5.0]],
    [[506.0, 5.0], [506.0, 506.0]],
    [[5.0, 506.0], [506.0, 506.0]],
];

pub const BLOCK_MASS: f64 = 1.0;
/// The reference's moment of inertia (not the one the shape implies; kept on purpose).
pub const BLOCK_INERTIA: f64 = 3000.0;
/// Centre of mass in block-local coordinates; the reported block position is the body origin.
pub const BLOCK_COM: [f64; 2] = [0.0, 45.0];
/// The T's two convex parts in block-local coordinates: the bar (120x30) and the stem (30x90).
pub const BLOCK_PARTS: [[[f64; 2]; 4]; 2] = [
    [[-60.0, 30.0], [60.0, 30.0], [60.0, 0.0], [-60.0, 0.0]],
    [[-15.0, 30.0], [-15.0, 120.0], [15.0, 120.0], [15.0, 30.0]],
];

/// Pose of the fixed goal T drawn in every frame.
pub const GOAL_POSE: [f64; 3] = [256.0, 256.0, std::f64::consts::FRAC_PI_4];

/// Success thresholds (docs/pusht.md, success).
pub const SUCCESS_POS_PX: f64 = 20.0;
pub const SUCCESS_ANGLE_RAD: f64 = std::f64::consts::PI / 9.0;

/// `R(theta) * v`.
#[inline]
pub fn rotate(v: DVec2, theta: f64) -> DVec2 {
    let (s, c) = theta.sin_cos();
    DVec2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// World vertices of the T's parts at pose (pos, theta).
pub fn block_world_parts(pos: DVec2, theta: f64) -> [[DVec2; 4]; 2] {
    BLOCK_PARTS.map(|part| part.map(|v| pos + rotate(DVec2::from(v), theta)))
}

/// World centre of mass of a block whose origin is at `pos` with angle `theta`.
pub fn block_com_world(pos: DVec2, theta: f64) -> DVec2 {
    pos + rotate(DVec2::from(BLOCK_COM), theta)
}

/// Signed distance from a world point to the T at pose (pos, theta): negative inside.
pub fn block_signed_distance(p: DVec2, pos: DVec2, theta: f64) -> f64 {
    let local = rotate(p - pos, -theta);
    BLOCK_PARTS
        .iter()
        .map(|part| {
            let (lo, hi) = part_bounds(part);
            let c = (lo + hi) * 0.5;
            let h = (hi - lo) * 0.5;
            let d = (local - c).abs() - h;
            d.max(DVec2::ZERO).length() + d.x.max(d.y).min(0.0)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Local axis-aligned bounds of one (rectangular) part.
fn part_bounds(part: &[[f64; 2]; 4]) -> (DVec2, DVec2) {
    let mut lo = DVec2::splat(f64::INFINITY);
    let mut hi = DVec2::splat(f64::NEG_INFINITY);
    for v in part {
        lo = lo.min(DVec2::from(*v));
        hi = hi.max(DVec2::from(*v));
    }
    (lo, hi)
}

/// Angle difference wrapped into [0, pi].
pub fn angle_distance(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}
