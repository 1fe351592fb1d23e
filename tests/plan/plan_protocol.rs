//! The evaluation protocol through `run_cell` with a stub WorldModel and the real PushT env:
//! starts, goals, budgets, paired episodes across variants, oracle waypoints.
use crate::stub;

use hilewm::data::{sample_eval_episodes, Dataset};
use hilewm::env::pusht::expert::{expert_episode, ExpertConfig};
use hilewm::eval::presets::find;
use hilewm::eval::run::{run_cell, EvalData, Planner, RunSpec};
use hilewm::eval::{CellConfig, Variant};
use hilewm::env::pusht::{PushT, Renderer};
use hilewm::model::config::ModelConfig;
use stub::{Call, Stub};

fn dataset() -> Dataset {
    let mut ds = Dataset::default();
    for e in 0..8 {
        ds.push_episode(e, &expert_episode(100 + e as u64, &ExpertConfig::default()).unwrap());
    }
    ds
}

fn small(variant: Variant, preset: &str) -> CellConfig {
    let c = find(preset).unwrap().cell(variant).unwrap();
    let mut sets = vec!["episodes=4".to_string(), "low.cem.samples=8".into(), "low.cem.iterations=2".into(), "low.cem.topk=2".into()];
    if variant.hierarchical() {
        sets.extend(["high.solver.samples=8".into(), "high.solver.iterations=2".into(), "high.solver.topk=2".into()]);
    }
    if variant == Variant::HilewmC {
        sets.push("high.solver.bank_size=32".into());
    }
    c.with_overrides(&CellConfig::parse_sets(&sets).unwrap()).unwrap()
}

#[test]
fn cells_run_the_protocol_budget_on_the_sampled_episodes() {
    let ds = EvalData::new(dataset());
    let eps = sample_eval_episodes(&ds.episodes, 25, 4, 42, false).unwrap();
    let want: Vec<usize> = eps.iter().map(|e| e.row).collect();
    let renderer = Renderer::new(ModelConfig::tiny().encoder.image_size()).unwrap();
    for (v, preset) in [(Variant::Flat, "pusht-d25"), (Variant::Hilewm, "pusht-d25"), (Variant::HilewmC, "pusht-d25-staged"), (Variant::Oracle, "pusht-d25-staged")] {
        let mut wm = Stub::new();
        let cfg = small(v, preset);
        let mut steps = vec![];
        let r = run_cell(&cfg, Planner::Model(&mut wm), &ds, &RunSpec::default(), &mut |s, b, _| steps.push((s, b))).unwrap().0;
        assert_eq!(steps.len(), 50, "budget 2d");
        assert_eq!(steps.last(), Some(&(50, 50)));
        let rows: Vec<usize> = r.records.iter().map(|x| x.start_row).collect();
        assert_eq!(rows, want, "{v:?}: every variant sees the same episodes for a seed");
        assert_eq!(r.summary.episodes, 4);
        // Before the first solve: goal frames, the oracle's h_h waypoints, then the start
        // observation, each one encode call of 4 frames; hilewm-c encodes its bank first.
        let before: Vec<&Call> = wm.log.iter().take_while(|c| !matches!(c, Call::Low { .. } | Call::High { .. })).collect();
        let encodes: Vec<(usize, &[u8])> = before.iter().filter_map(|c| if let Call::Encode { count, pixels } = c { Some((*count, &pixels[..])) } else { None }).collect();
        let counts: Vec<usize> = encodes.iter().map(|e| e.0).collect();
        let want_encodes = if v == Variant::Oracle { vec![4; 4] } else { vec![4; 2] };
        assert_eq!(counts, want_encodes, "{v:?}");
        assert_eq!(matches!(before[0], Call::Macros { .. }), v == Variant::HilewmC);
        // Which states are encoded: the goal rows first, then (oracle) stage k's waypoint, the
        // dataset state k stage durations after each start, capped at its goal, and last the
        // start observations (the env set to each start row, with set_state's extra substep).
        let (dur, stages) = (cfg.stage_duration(), cfg.stages());
        let frames = |rows: &[usize]| -> Vec<u8> { rows.iter().flat_map(|&r| renderer.render(&ds.episodes.state(r))).collect() };
        let mut want = vec![("goals".to_string(), frames(&eps.iter().map(|e| e.goal_row).collect::<Vec<_>>()))];
        if v == Variant::Oracle {
            assert!(stages == 2 && dur > 0 && (1..=stages).any(|k| eps.iter().any(|e| e.row + k * dur < e.goal_row)), "some waypoint is not the goal");
            for k in 1..=stages {
                let rows: Vec<usize> = eps.iter().map(|e| (e.row + k * dur).min(e.goal_row)).collect();
                want.push((format!("waypoint {k}: dataset rows {rows:?}"), frames(&rows)));
            }
        }
        let starts = eps.iter().flat_map(|e| {
            let mut env = PushT::new();
            env.set_state(&ds.episodes.state(e.row));
            renderer.render(&env.state())
        });
        want.push(("start observations".into(), starts.collect()));
        for (i, (what, px)) in want.iter().enumerate() {
            assert!(encodes[i].1 == &px[..], "{v:?}: encode call {i} is not the {what}");
        }
    }
    let mut wm = Stub::new();
    let mut legacy = small(Variant::Flat, "pusht-d25");
    legacy.legacy_offset = true;
    legacy.budget = Some(7);
    let mut n = 0;
    let r = run_cell(&legacy, Planner::Model(&mut wm), &ds, &RunSpec::default(), &mut |_, _, _| n += 1).map(|r| r.0).unwrap();
    assert_eq!(n, 7, "an explicit budget overrides 2d");
    assert_eq!(r.records.len(), 4);
}

#[test]
fn a_nan_from_the_encoder_a_rollout_or_the_macro_encoder_stops_the_cell_naming_it() {
    // Backends check only their costs for NaN; every other output is an input of a later call
    // (context, goal or waypoint latents) or is checked where it is made (the macro bank),
    // and refused there (the stub makes the backends' shared argument checks).
    let ds = EvalData::new(dataset());
    for (v, preset, call, want) in [
        (Variant::Flat, "pusht-d25", "encode", "latent value 0 is not finite (NaN)"),
        (Variant::Hilewm, "pusht-d25-staged", "high_rollout", "goal latent value 0 is not finite (NaN)"),
        (Variant::HilewmC, "pusht-d25-staged", "encode_macros", "macro bank value 0 is not finite"),
    ] {
        let mut wm = Stub::new();
        wm.nan_in = Some(call);
        let e = run_cell(&small(v, preset), Planner::Model(&mut wm), &ds, &RunSpec::default(), &mut |_, _, _| {}).unwrap_err().to_string();
        assert!(e.contains(want) && e.contains("not finite"), "{v:?}, NaN in {call}: {e}");
    }
}

#[test]
fn cell_errors_come_before_any_planning() {
    let ds = EvalData::new(dataset());
    let mut wm = Stub::lewm_only();
    let e = run_cell(&small(Variant::Hilewm, "pusht-d25"), Planner::Model(&mut wm), &ds, &RunSpec::default(), &mut |_, _, _| {}).unwrap_err();
    assert!(e.to_string().contains("needs high-level weights"), "{e}");
    assert!(wm.log.is_empty());
    let mut wm = Stub::new();
    let mut c = small(Variant::Flat, "pusht-d75");
    c.episodes = 10_000;
    let e = run_cell(&c, Planner::Model(&mut wm), &ds, &RunSpec::default(), &mut |_, _, _| {}).map(|r| r.0).unwrap_err();
    assert!(e.to_string().contains("requested"), "{e}");
    assert!(wm.log.is_empty());
}
