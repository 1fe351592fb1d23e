//! Evaluation-episode sampling (docs/pusht.md section 7) and episode-bounded queries.
use hilewm::data::{sample_eval_episodes, Dataset};
use hilewm::env::pusht::expert::{expert_episode, ExpertConfig};

fn dataset() -> Dataset {
    let cfg = ExpertConfig { min_steps: 20, max_steps: 60, ..ExpertConfig::default() };
    let mut ds = Dataset::default();
    for e in 0..12 {
        ds.push_episode(e, &expert_episode(100 + e as u64, &cfg).unwrap());
    }
    ds
}

#[test]
fn sampling_is_reproducible_sorted_distinct_and_within_episodes() {
    let ds = dataset();
    for d in [5, 25] {
        let a = sample_eval_episodes(&ds, d, 50, 42, false).unwrap();
        assert_eq!(a, sample_eval_episodes(&ds, d, 50, 42, false).unwrap());
        assert_ne!(a, sample_eval_episodes(&ds, d, 50, 123, false).unwrap());
        assert_eq!(a.len(), 50);
        assert!(a.windows(2).all(|w| w[0].row < w[1].row), "sorted and distinct");
        for ep in &a {
            let e = ds.episode_of(ep.row);
            assert!(ep.step + d < ds.ep_len[e], "step_idx <= ep_len - d - 1");
            assert_eq!(ds.episode_of(ep.goal_row), e, "goal in the same episode");
            assert_eq!(ep.goal_row, ep.row + d);
            assert_eq!(ep.goal, ds.state(ep.row + d));
            assert_eq!(ep.start, ds.state(ep.row));
            assert_eq!(ep.budget, 2 * d);
        }
        let legacy = sample_eval_episodes(&ds, d, 50, 42, true).unwrap();
        for (l, n) in legacy.iter().zip(&a) {
            assert_eq!((l.row, l.goal_row, l.budget), (n.row, n.row + d - 1, 2 * d));
        }
    }
}

#[test]
fn sampling_rejects_impossible_requests() {
    let ds = dataset();
    let e = sample_eval_episodes(&ds, 0, 5, 1, false).unwrap_err().to_string();
    assert!(e.contains("goal offset d must be at least 1"), "{e}");
    let e = sample_eval_episodes(&ds, 500, 5, 1, false).unwrap_err().to_string();
    assert!(e.contains("only 0 rows of the dataset can start an episode with goal offset 500; 5 requested"), "{e}");
    let e = sample_eval_episodes(&ds, 5, ds.rows(), 1, false).unwrap_err().to_string();
    assert!(e.contains("can start an episode with goal offset 5;") && e.contains(&format!("{} requested", ds.rows())), "{e}");
}

#[test]
fn action_spans_and_future_states_never_cross_an_episode_end() {
    let ds = dataset();
    for len in [1, 5, 15] {
        let starts = ds.span_starts(len);
        assert!(!starts.is_empty());
        for &r in &starts {
            let e = ds.episode_of(r);
            let span = ds.action_span(r, len).unwrap();
            assert_eq!(span.len(), 2 * len);
            assert!(span.iter().all(|a| a.is_finite()), "a span never includes the action-less last row");
            assert!(r + len < ds.ep_offset[e] + ds.ep_len[e]);
        }
        // Every row not listed cannot start a span.
        let set: std::collections::HashSet<_> = starts.iter().copied().collect();
        for r in 0..ds.rows() {
            assert_eq!(ds.action_span(r, len).is_some(), set.contains(&r));
        }
    }
    let last = ds.ep_offset[1] - 1; // the last row of episode 0
    assert!(ds.future_state(last, 0).is_some());
    assert!(ds.future_state(last, 1).is_none());
    assert_eq!(ds.future_state(ds.ep_offset[1], 3), Some(ds.state(ds.ep_offset[1] + 3)));
}
