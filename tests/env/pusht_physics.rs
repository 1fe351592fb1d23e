//! PushT physics: constants, geometry, pushes, set_state, determinism, no tunnelling.
use hilewm::env::pusht::geometry::*;
use hilewm::env::pusht::{step_many, PushT, State};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn st(v: [f64; 7]) -> State {
    State(v)
}

#[test]
fn constants_match_the_spec() {
    assert_eq!((DT, SUBSTEPS), (0.01, 10));
    assert_eq!((K_P, K_V, ACTION_SCALE), (100.0, 20.0, 100.0));
    assert_eq!((AGENT_RADIUS, WALL_RADIUS), (15.0, 2.0));
    assert_eq!((BLOCK_MASS, BLOCK_INERTIA, BLOCK_COM), (1.0, 3000.0, [0.0, 45.0]));
    assert_eq!(WALLS[0], [[5.0, 506.0], [5.0, 5.0]]);
    assert_eq!(WALLS[3], [[5.0, 506.0], [506.0, 506.0]]);
    assert_eq!(BLOCK_PARTS[0], [[-60.0, 30.0], [60.0, 30.0], [60.0, 0.0], [-60.0, 0.0]]);
    assert_eq!(BLOCK_PARTS[1], [[-15.0, 30.0], [-15.0, 120.0], [15.0, 120.0], [15.0, 30.0]]);
    assert_eq!((SUCCESS_POS_PX, SUCCESS_ANGLE_RAD), (20.0, std::f64::consts::PI / 9.0));
}

#[test]
fn geometry_transform_and_distance() {
    use glam::DVec2;
    // A quarter turn clockwise on screen (y down) maps local +x to world +y.
    let r = rotate(DVec2::X, std::f64::consts::FRAC_PI_2);
    assert!((r - DVec2::Y).length() < 1e-12);
    let parts = block_world_parts(DVec2::new(100.0, 200.0), 0.0);
    assert_eq!(parts[1][2], DVec2::new(115.0, 320.0));
    let com = block_com_world(DVec2::new(100.0, 200.0), std::f64::consts::PI);
    assert!((com - DVec2::new(100.0, 155.0)).length() < 1e-9);
    let pos = DVec2::new(100.0, 200.0);
    assert!((block_signed_distance(DVec2::new(100.0, 190.0), pos, 0.0) - 10.0).abs() < 1e-9);
    assert!((block_signed_distance(DVec2::new(100.0, 210.0), pos, 0.0) + 10.0).abs() < 1e-9);
    // Beside the stem, below the bar: 5 px from the stem's side.
    assert!((block_signed_distance(DVec2::new(120.0, 280.0), pos, 0.0) - 5.0).abs() < 1e-9);
    assert!((angle_distance(0.05, std::f64::consts::TAU - 0.05) - 0.1).abs() < 1e-12);
}

#[test]
fn set_state_round_trips() {
    let mut env = PushT::new();
    let s = st([100.0, 120.0, 300.0, 310.0, 1.25, 0.0, 0.0]);
    env.set_state(&s);
    assert_eq!(env.state(), s);
    // With a velocity the extra substep moves the agent by v * dt and keeps v.
    let s = st([100.0, 120.0, 300.0, 310.0, 5.0, 30.0, -20.0]);
    env.set_state(&s);
    let got = env.state();
    assert!((got.0[0] - 100.3).abs() < 1e-9 && (got.0[1] - 119.8).abs() < 1e-9);
    assert_eq!(&got.0[2..], &s.0[2..]);
    // Angles are reported mod 2pi.
    env.set_state(&st([100.0, 120.0, 300.0, 310.0, -1.0, 0.0, 0.0]));
    assert!((env.state().0[4] - (std::f64::consts::TAU - 1.0)).abs() < 1e-12);
}

#[test]
fn a_push_moves_the_block_and_a_miss_does_not() {
    let mut env = PushT::new();
    // Block origin (256, 200), angle 0: the bar spans y in [200, 230]; agent above it, pushing down.
    env.set_state(&st([256.0, 150.0, 256.0, 200.0, 0.0, 0.0, 0.0]));
    for _ in 0..10 {
        env.step([0.0, 0.3]);
    }
    let s = env.state();
    assert!(s.0[3] > 230.0, "block pushed down: {s:?}");
    assert!((s.0[2] - 256.0).abs() < 2.0, "central push keeps x: {s:?}");
    assert!(s.0[1] < s.0[3], "agent stays above the block");
    // A miss: the agent moves down well beside the block.
    env.set_state(&st([100.0, 150.0, 300.0, 200.0, 0.0, 0.0, 0.0]));
    for _ in 0..10 {
        env.step([0.0, 0.3]);
    }
    let s = env.state();
    assert!(s.0[1] > 250.0, "agent moved");
    assert_eq!(&s.0[2..5], &[300.0, 200.0, 0.0], "untouched block stays exactly put");
}

#[test]
fn off_centre_push_turns_the_block() {
    let mut env = PushT::new();
    env.set_state(&st([300.0, 150.0, 256.0, 200.0, 0.0, 0.0, 0.0]));
    for _ in 0..8 {
        env.step([0.0, 0.3]);
    }
    let a = env.state().0[4];
    let turned = a.min(std::f64::consts::TAU - a);
    assert!(turned > 0.1, "pushing the bar's right end down turns the T: angle {a}");
}

#[test]
fn deterministic_for_a_seed() {
    let run = || {
        let mut env = PushT::new();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut out = vec![env.reset(3)];
        for _ in 0..200 {
            out.push(env.step([rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]));
        }
        out
    };
    assert_eq!(run(), run());
    let mut a = PushT::new();
    let mut b = PushT::new();
    assert_eq!(a.reset(11), b.reset(11));
    assert_ne!(a.reset(11), b.reset(12));
}

#[test]
fn reset_draws_the_reference_ranges() {
    let mut env = PushT::new();
    for seed in 0..200 {
        let s = env.reset(seed);
        // The extra substep moves the agent by 0 (at rest), but an overlapping block may get a push.
        assert!((50.0..=450.0).contains(&s.0[0]) && (50.0..=450.0).contains(&s.0[1]));
        assert!((0.0..std::f64::consts::TAU).contains(&s.0[4]));
        assert_eq!((s.0[5], s.0[6]), (0.0, 0.0));
    }
}

#[test]
fn step_many_matches_single_steps() {
    let mut envs: Vec<PushT> = (0..5).map(|_| PushT::new()).collect();
    let mut singles: Vec<PushT> = (0..5).map(|_| PushT::new()).collect();
    for (i, (e, s)) in envs.iter_mut().zip(&mut singles).enumerate() {
        e.reset(i as u64);
        s.reset(i as u64);
    }
    let acts: Vec<[f32; 2]> = (0..5).map(|i| [0.1 * i as f32, -0.2]).collect();
    let got = step_many(&mut envs, &acts).unwrap();
    for (i, s) in singles.iter_mut().enumerate() {
        assert_eq!(got[i], s.step(acts[i]));
    }
    let e = step_many(&mut envs, &acts[..3]).err().unwrap().to_string();
    assert!(e.contains("actions for step_many: expected shape [5, 2], got [3, 2]"), "{e}");
}

/// How far the block's deepest vertex is beyond a wall's inner face (7 or 504), and how deep
/// the agent's disc is inside the block.
fn penetrations(s: &State) -> (f64, f64) {
    use glam::DVec2;
    let pos = DVec2::new(s.0[2], s.0[3]);
    let agent = DVec2::new(s.0[0], s.0[1]);
    let agent_depth = AGENT_RADIUS - block_signed_distance(agent, pos, s.0[4]);
    let mut wall: f64 = f64::NEG_INFINITY;
    for part in block_world_parts(pos, s.0[4]) {
        for v in part {
            wall = wall.max(7.0 - v.x).max(v.x - 504.0).max(7.0 - v.y).max(v.y - 504.0);
        }
    }
    (wall, agent_depth)
}

#[test]
fn random_actions_never_tunnel_for_10k_steps() {
    let mut env = PushT::new();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // Keep the agent inside the arena (it is kinematic and passes walls) and aim it at the
    // block often, so there are many hard contacts, against walls too.
    // (A random reset may leave the T's stem across a wall, as the reference's can; start clear.)
    env.set_state(&st([256.0, 100.0, 256.0, 200.0, 0.3, 0.0, 0.0]));
    let mut s = env.state();
    for step in 0..10_000 {
        let agent = glam::DVec2::new(s.0[0], s.0[1]);
        let block = block_com_world(glam::DVec2::new(s.0[2], s.0[3]), s.0[4]);
        let a = if rng.random_bool(0.6) {
            (block - agent) / 100.0 + glam::DVec2::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5))
        } else {
            glam::DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
        };
        let a = a.clamp(glam::DVec2::splat(-1.0), glam::DVec2::splat(1.0));
        let a = if agent.x < 30.0 || agent.x > 480.0 || agent.y < 30.0 || agent.y > 480.0 {
            (glam::DVec2::splat(256.0) - agent) / 200.0
        } else {
            a
        };
        let before = penetrations(&s);
        s = env.step([a.x as f32, a.y as f32]);
        let (wall, agent) = penetrations(&s);
        let com = block_com_world(glam::DVec2::new(s.0[2], s.0[3]), s.0[4]);
        assert!(com.min_element() > 7.0 && com.max_element() < 504.0, "step {step}: block left the arena: {s:?}");
        // Soft contacts let a block squeezed by the (unstoppable, kinematic) agent sink a few px.
        assert!(wall < 12.0, "step {step}: block {wall:.1} px into a wall: {s:?}");
        // Away from walls the agent can never pass into the block (its centre stays outside).
        // Pinned against a wall something must give, and the wall wins (docs/pusht.md).
        if before.0 < -5.0 && wall < -5.0 && before.1 < 10.0 {
            assert!(agent < AGENT_RADIUS, "step {step}: agent {agent:.1} px into a free block: {s:?}");
        }
    }
}

#[test]
fn wild_actions_do_not_panic() {
    let mut env = PushT::new();
    env.set_state(&st([256.0, 150.0, 256.0, 200.0, 0.0, 0.0, 0.0]));
    let s = env.step([f32::NAN, f32::INFINITY]);
    assert!(s.is_finite(), "non-finite actions count as zero: {s:?}");
    for a in [[1e6, -1e6], [-1e6, 1e6], [0.0, 0.0]] {
        let s = env.step(a);
        assert!(s.is_finite(), "{s:?}");
    }
}

/// The reference does not clip actions and its agent is kinematic, so a planner's outward action
/// takes the agent through a wall and out of the arena, while the T stays inside: the success
/// test's position error (agent and block together) can then exceed the arena's size.
#[test]
fn the_agent_passes_walls_and_the_block_does_not() {
    let mut env = PushT::new();
    env.set_state(&st([400.0, 300.0, 440.0, 260.0, 0.0, 0.0, 0.0]));
    let goal = st([256.0, 256.0, 256.0, 256.0, 0.0, 0.0, 0.0]);
    let mut s = env.state();
    for _ in 0..20 {
        s = env.step([3.0, 0.0]);
    }
    assert!(s.0[0] > 1000.0, "the agent went through the right wall: {s:?}");
    let com = block_com_world(glam::DVec2::new(s.0[2], s.0[3]), s.0[4]);
    assert!(com.max_element() < 504.0, "the block stayed inside: {s:?}");
    let pos_error = (0..4).map(|i| (s.0[i] - goal.0[i]).powi(2)).sum::<f64>().sqrt();
    assert!(pos_error > 512.0, "{pos_error}");
}
