//! The 7-value PushT state and the goal-conditioned success test.
use super::geometry::{angle_distance, SUCCESS_ANGLE_RAD, SUCCESS_POS_PX};

/// `[agent_x, agent_y, block_x, block_y, block_angle, agent_vx, agent_vy]` in world pixels,
/// radians and pixels per second, as f64 (the simulation's own precision; datasets store f32).
/// `block_*` is the body origin (not the centre of mass); the angle is reported in [0, 2pi).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct State(pub [f64; 7]);

impl State {
    pub fn from_f32(v: &[f32]) -> crate::Result<State> {
        if v.len() != 7 {
            return Err(crate::Error::Shape { what: "PushT state".into(), expected: vec![7], got: vec![v.len()] });
        }
        let mut s = [0.0; 7];
        for (d, x) in s.iter_mut().zip(v) {
            *d = *x as f64;
        }
        Ok(State(s))
    }
    pub fn to_f32(&self) -> [f32; 7] {
        self.0.map(|x| x as f32)
    }
    pub fn agent(&self) -> [f64; 2] {
        [self.0[0], self.0[1]]
    }
    pub fn block(&self) -> [f64; 2] {
        [self.0[2], self.0[3]]
    }
    pub fn block_angle(&self) -> f64 {
        self.0[4]
    }
    pub fn agent_vel(&self) -> [f64; 2] {
        [self.0[5], self.0[6]]
    }
    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|x| x.is_finite())
    }
}

/// Spec section 4: `||goal[0:4] - cur[0:4]|| < 20` and wrapped angle difference `< pi/9`.
pub fn is_success(goal: &State, cur: &State) -> bool {
    let d2: f64 = (0..4).map(|i| (goal.0[i] - cur.0[i]).powi(2)).sum();
    d2.sqrt() < SUCCESS_POS_PX && angle_distance(goal.0[4], cur.0[4]) < SUCCESS_ANGLE_RAD
}
