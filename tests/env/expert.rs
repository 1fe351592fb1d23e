//! The scripted expert's exploration segments (docs/pusht.md section 6).
use hilewm::data::{episode_seed, read_dataset};
use hilewm::env::pusht::expert::{expert_episode, Episode, ExpertConfig};
use std::path::Path;

fn episodes(cfg: &ExpertConfig, n: u64) -> Vec<Episode> {
    (0..n).map(|e| expert_episode(episode_seed(3, e as usize), cfg).unwrap()).collect()
}

/// Mean step-to-step change of the action (action units): jitter shows up here.
fn mean_action_change(eps: &[Episode]) -> f64 {
    let d: Vec<f64> = eps
        .iter()
        .flat_map(|e| e.actions.windows(2).map(|w| ((w[1][0] - w[0][0]) as f64).hypot((w[1][1] - w[0][1]) as f64)))
        .collect();
    d.iter().sum::<f64>() / d.len() as f64
}

#[test]
fn exploring_off_is_the_plain_expert_of_the_shipped_trajectories() {
    // The shipped held-out file holds episodes 2000.. of `collect --seed 1` with the default
    // expert: exploring off must draw exactly that stream (any change would silently move every
    // evaluation's starts and goals away from the shipped ones).
    let ds = read_dataset(Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/pusht/trajectories-heldout.safetensors").as_path()).unwrap();
    let (off, len) = (ds.ep_offset[0], ds.ep_len[0]);
    let ep = expert_episode(episode_seed(1, ds.episode_idx[off]), &ExpertConfig::default()).unwrap();
    assert_eq!(ep.states.len(), len);
    for (k, s) in ep.states.iter().enumerate() {
        let want = ds.state(off + k);
        for i in 0..7 {
            assert!((s.0[i] - want.0[i]).abs() < 1e-3, "row {k} value {i}: {} vs {}", s.0[i], want.0[i]);
        }
    }
}

#[test]
fn exploring_is_deterministic_changes_the_actions_and_keeps_lengths() {
    let plain = ExpertConfig::default();
    let explore = ExpertConfig { explore: 1.0, ..ExpertConfig::default() };
    let (a, b) = (episodes(&explore, 12), episodes(&explore, 12));
    let p = episodes(&plain, 12);
    for ((x, y), q) in a.iter().zip(&b).zip(&p) {
        assert_eq!(x.actions, y.actions, "same seed, same episode");
        assert_eq!(x.actions.len(), q.actions.len(), "the length is drawn before anything else");
    }
    assert!(a.iter().zip(&p).any(|(x, q)| x.actions != q.actions));
    // Jittered random segments in place of every push: the action changes far more per step.
    let (ce, cp) = (mean_action_change(&a), mean_action_change(&p));
    assert!(ce > 1.5 * cp, "mean action change {ce} (explore) vs {cp} (plain)");
}

#[test]
fn bad_explore_settings_are_errors() {
    for (explore, steps) in [(1.5, [5, 25]), (-0.1, [5, 25]), (f64::NAN, [5, 25]), (0.5, [0, 5]), (0.5, [9, 3])] {
        let cfg = ExpertConfig { explore, explore_steps: steps, ..ExpertConfig::default() };
        let e = expert_episode(1, &cfg).err().unwrap_or_else(|| panic!("{explore} {steps:?} accepted")).to_string();
        assert!(e.contains("explore"), "{e}");
    }
}
