//! The goal-conditioned success test of docs/pusht.md section 4, on hand-made cases.
use hilewm::env::pusht::{is_success, State};
use std::f64::consts::{PI, TAU};

fn s(ax: f64, ay: f64, bx: f64, by: f64, th: f64) -> State {
    State([ax, ay, bx, by, th, 0.0, 0.0])
}

#[test]
fn position_threshold_is_20_px_over_agent_and_block_together() {
    let g = s(100.0, 100.0, 200.0, 200.0, 1.0);
    assert!(is_success(&g, &s(119.9, 100.0, 200.0, 200.0, 1.0)));
    assert!(!is_success(&g, &s(120.1, 100.0, 200.0, 200.0, 1.0)));
    assert!(is_success(&g, &s(100.0, 100.0, 200.0, 219.9, 1.0)));
    assert!(!is_success(&g, &s(100.0, 100.0, 200.0, 220.1, 1.0)));
    // 12 px on the agent and 16 px on the block: 20 px together, so not a success (strict <).
    assert!(!is_success(&g, &s(112.0, 100.0, 216.0, 200.0, 1.0)));
    // Velocities are not part of the test.
    let mut c = g;
    c.0[5] = 500.0;
    assert!(is_success(&g, &c));
}

#[test]
fn angle_threshold_wraps_at_zero_and_two_pi() {
    let g = s(100.0, 100.0, 200.0, 200.0, 0.05);
    assert!(is_success(&g, &s(100.0, 100.0, 200.0, 200.0, TAU - 0.05)));
    assert!(is_success(&g, &s(100.0, 100.0, 200.0, 200.0, TAU + 0.05)));
    assert!(is_success(&g, &s(100.0, 100.0, 200.0, 200.0, -0.2)));
    let lim = PI / 9.0;
    let g0 = s(100.0, 100.0, 200.0, 200.0, 0.0);
    assert!(is_success(&g0, &s(100.0, 100.0, 200.0, 200.0, TAU - lim + 1e-3)));
    assert!(!is_success(&g0, &s(100.0, 100.0, 200.0, 200.0, TAU - lim - 1e-3)));
    assert!(is_success(&g0, &s(100.0, 100.0, 200.0, 200.0, lim - 1e-3)));
    assert!(!is_success(&g0, &s(100.0, 100.0, 200.0, 200.0, lim + 1e-3)));
    assert!(!is_success(&g0, &s(100.0, 100.0, 200.0, 200.0, PI)));
}
