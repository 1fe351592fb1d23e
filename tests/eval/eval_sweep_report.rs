//! Grids, keys, shards and results files, and the report's numbers on hand-made records.
use hilewm::eval::presets;
use hilewm::eval::report::{self, findings, independent_difference, interval, merge, paired_difference, rows, t975, wilson, Claim, Estimate, INCONCLUSIVE_WIDTH};
use hilewm::eval::CellResult;
use hilewm::eval::sweep::{self, builtin, cell_key, parse_shard, read_results, GridOptions, SweepRecord};
use hilewm::eval::{summarize, BatchTiming, CellConfig, EpisodeRecord, Variant};
use std::collections::HashSet;
use std::path::PathBuf;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

/// A cell of `preset` / `variant` with `successes` of `n` episodes.
fn record(preset: &str, variant: Variant, seed: u64, n: usize, successes: usize) -> SweepRecord {
    let mut config = presets::find(preset).unwrap().cell(variant).unwrap();
    config.seed = seed;
    config.episodes = n;
    let records: Vec<EpisodeRecord> = (0..n)
        .map(|i| EpisodeRecord {
            episode: i,
            start_row: 10 * i,
            success: i < successes,
            first_success_step: (i < successes).then_some(7 + i),
            final_pos_error: if i < successes { 1.0 } else { 40.0 },
            final_angle_error: 0.1,
            plan_seconds: 0.5,
        })
        .collect();
    let timing = BatchTiming { steps: 100, wall_seconds: 20.0, ..Default::default() };
    let summary = summarize(&records, &timing);
    SweepRecord { key: cell_key(&config), preset: preset.into(), result: CellResult { config, records, summary, setup_seconds: 0.0 } }
}

fn file(path: &str, records: Vec<SweepRecord>) -> sweep::ResultsFile {
    sweep::ResultsFile { path: PathBuf::from(path), header: None, records, valid_len: 0, partial_tail: 0 }
}

#[test]
fn wilson_and_t_intervals_match_hand_values() {
    // Wilson 95 % for 7 / 10: (0.3968, 0.8922).
    let (lo, hi) = wilson(7, 10);
    assert!(close(lo, 39.68, 0.01) && close(hi, 89.22, 0.01), "{lo} {hi}");
    let (lo, hi) = wilson(0, 50);
    assert!(lo == 0.0 && close(hi, 7.13, 0.01), "{lo} {hi}");
    assert!(close(t975(2), 4.303, 1e-9) && close(t975(1000), 1.962, 1e-3));
    // 60, 70, 80: mean 70, sample std 10, t half-width 4.303 * 10 / sqrt 3.
    let ((lo, hi), kind) = interval(&[60.0, 70.0, 80.0], 21, 30);
    assert_eq!(kind, "t");
    let half = 4.303 * 10.0 / 3f64.sqrt();
    assert!(close(lo, 70.0 - half, 1e-9) && close(hi, 70.0 + half, 1e-9));
    let (_, kind) = interval(&[70.0], 7, 10);
    assert_eq!(kind, "wilson");
    // Two seeds: t on one degree of freedom says little, so Wilson on the pooled 14 / 20.
    assert_eq!(interval(&[60.0, 80.0], 14, 20), (wilson(14, 20), "wilson"));
    // Seeds that agree: t would have zero width, so pooled Wilson too.
    let (ci, kind) = interval(&[70.0, 70.0, 70.0], 21, 30);
    assert_eq!((ci, kind), (wilson(21, 30), "wilson"));
}

#[test]
fn an_estimate_shows_a_zero_std_as_na() {
    let one = Estimate::of(&[86.0], 43, 50);
    assert_eq!((one.mean, one.std, one.std_text(), one.ci_kind), (86.0, None, "n/a".to_string(), "wilson"));
    // 86 % and 78 % of 50 each: mean 82, std 5.66, Wilson on 82 / 100 = [73.3, 88.3].
    let two = Estimate::of(&[86.0, 78.0], 82, 100);
    assert!(close(two.std.unwrap(), 32f64.sqrt(), 1e-12) && two.std_text() == "5.7");
    assert_eq!(two.ci, wilson(82, 100));
    assert_eq!(two.with_ci(), "82.0 [73.3, 88.3]");
}

/// The verdicts of each claim on hand-made intervals of A - B, and the width that separates
/// "not better" from "inconclusive".
#[test]
fn verdicts_say_holds_reverse_or_inconclusive_with_a_stated_width() {
    use report::Verdict::*;
    let cases = [
        ((2.0, 30.0), Holds, ReverseHolds),
        ((-30.0, -2.0), ReverseHolds, Holds),
        // Across 0 but narrow: no gain above 15 points, so "not better" is shown.
        ((-5.0, 10.0), ReverseHolds, Holds),
        ((-49.0, 49.0), Inconclusive, Inconclusive),
        ((-10.0, INCONCLUSIVE_WIDTH - 10.0), ReverseHolds, Holds),
        ((-10.0, INCONCLUSIVE_WIDTH - 9.9), Inconclusive, Inconclusive),
    ];
    for (ci, beats, not_better) in cases {
        assert_eq!((report::Verdict::of(Claim::Beats, ci), report::Verdict::of(Claim::NotBetter, ci)), (beats, not_better), "{ci:?}");
    }
    // 0 / 4 against 0 / 4 (the case): [-49, +49] is no evidence either way.
    let d = independent_difference(0, 4, 0, 4);
    assert!(d.ci.0 < -40.0 && d.ci.1 > 40.0, "{d:?}");
    assert_eq!(report::Verdict::of(Claim::NotBetter, d.ci), Inconclusive);
}

/// Newcombe (1998), Table II, example (a): 36 pairs both succeeded, 12 only the first, 2 only
/// the second, 0 neither: +20 points, his method 10 gives [5.69, 34.04].
#[test]
fn paired_difference_matches_newcombes_worked_example() {
    let d = paired_difference(36, 12, 2, 0);
    assert!(close(d.diff, 20.0, 1e-12), "{d:?}");
    assert!(close(d.ci.0, 5.69, 0.005) && close(d.ci.1, 34.04, 0.005), "{d:?}");
    // Swapping the methods mirrors the interval.
    let m = paired_difference(36, 2, 12, 0);
    assert!(close(m.ci.0, -d.ci.1, 1e-9) && close(m.ci.1, -d.ci.0, 1e-9), "{m:?}");
    // Independent samples: the two Wilson intervals' distances combined in quadrature.
    let i = independent_difference(10, 20, 5, 20);
    let (wa, wb) = (wilson(10, 20), wilson(5, 20));
    let below = ((50.0 - wa.0).powi(2) + (wb.1 - 25.0).powi(2)).sqrt();
    let above = ((wa.1 - 50.0).powi(2) + (25.0 - wb.0).powi(2)).sqrt();
    assert!(close(i.diff, 25.0, 1e-12) && close(i.ci.0, 25.0 - below, 1e-9) && close(i.ci.1, 25.0 + above, 1e-9), "{i:?}");
    // No discordant pair: zero difference inside its interval, and no panic at 100 %.
    for d in [paired_difference(30, 0, 0, 20), paired_difference(50, 0, 0, 0)] {
        assert!(d.diff == 0.0 && d.ci.0 <= 0.0 && d.ci.1 >= 0.0, "{d:?}");
    }
}

#[test]
fn findings_pair_episodes_on_the_same_starts_and_say_what_did_not_run() {
    let mut recs = vec![
        record("pusht-d25-flat-h5-r5", Variant::Flat, 42, 50, 45),
        record("pusht-d50-flat-h5-r5", Variant::Flat, 42, 50, 20),
        record("pusht-d50-hh1-hr5-hl2-rl1", Variant::Hilewm, 42, 50, 22),
        record("pusht-d50-hh1-hr5-hl2-rl1", Variant::HilewmC, 42, 50, 35),
        record("pusht-d50-staged", Variant::Oracle, 42, 50, 30),
    ];
    // The d = 25 cell started elsewhere: compared as independent samples.
    for e in &mut recs[0].result.records {
        e.start_row += 1;
    }
    let m = merge(&[file("a.jsonl", recs)]);
    let f = findings(&rows(&m.records), &m.records);
    assert_eq!(f.len(), 6);
    // 1: flat 25 vs 50, independent (90 % vs 40 %); d = 75 did not run.
    let c = &f[0].comparisons[0];
    assert_eq!((c.pairs, c.a_count, c.b_count), (0, (45, 50), (20, 50)));
    assert_eq!(c.difference, independent_difference(45, 50, 20, 50));
    assert!(c.holds());
    assert_eq!(f[0].verdict(), "holds where it ran; untested: LeWM at d = 50 vs d = 75");
    // 2: Hi-LeWM 22 vs flat 20 on the same 50 starts (the first k of each succeed): paired,
    // 20 both, 2 only Hi-LeWM: +4 within a narrow interval, so not better holds; the staged
    // row did not run.
    let c = &f[1].comparisons[0];
    assert_eq!((c.pairs, c.claim), (50, Claim::NotBetter));
    assert_eq!(c.difference, paired_difference(20, 2, 0, 28));
    assert!(c.difference.ci.0 < 0.0 && c.difference.ci.1 - c.difference.ci.0 < INCONCLUSIVE_WIDTH, "{:?}", c.difference);
    assert!(c.holds() && f[1].verdict().starts_with("holds where it ran"), "{}", f[1].verdict());
    // 3: Hi-LeWM-C 35 vs Hi-LeWM 22 at d = 50 online: 13 only Hi-LeWM-C.
    assert_eq!(f[2].comparisons.len(), 1);
    assert_eq!(f[2].comparisons[0].difference, paired_difference(22, 13, 0, 15));
    assert!(f[2].comparisons[0].holds());
    // 4: the best hierarchical row at d = 50 is Hi-LeWM-C (70 %) against flat's 40 %.
    assert!(f[3].comparisons[0].a.starts_with("Hi-LeWM-C online d = 50"), "{:?}", f[3].comparisons[0]);
    // A claimed gain whose interval lies below 0 is named as reversed.
    let mut rev = f[2].clone();
    rev.comparisons[0] = report::compare(&rows(&m.records)[2], &rows(&m.records)[3], Claim::Beats, &m.records.iter().map(|r| (r.key.as_str(), r)).collect());
    assert!(rev.comparisons[0].a.starts_with("Hi-LeWM online d = 50") && rev.comparisons[0].difference.ci.1 < 0.0, "{:?}", rev.comparisons[0]);
    assert_eq!(rev.comparisons[0].verdict(), report::Verdict::ReverseHolds);
    assert!(rev.verdict().starts_with("reverse holds where it ran"), "{}", rev.verdict());
    // One comparison of each kind: inconclusive, with the count of each.
    rev.comparisons.push(f[2].comparisons[0].clone());
    assert!(rev.verdict().starts_with("inconclusive (1 of 2 comparisons hold, 1 reverse, 0 inconclusive)"), "{}", rev.verdict());
    // 5: oracle against staged rows that did not run: untested.
    assert!(f[4].comparisons.is_empty());
    assert_eq!(f[4].verdict(), "untested");
    // 6: the oracle's 30 against flat's 20 on the same 50 starts: 10 only the oracle; d = 75
    // did not run.
    assert_eq!(f[5].comparisons[0].difference, paired_difference(20, 10, 0, 20));
    assert!(f[5].comparisons[0].holds());
    assert_eq!(f[5].verdict(), "holds where it ran; untested: Oracle subgoals (staged) vs LeWM at d = 75");
    let md = report::findings_markdown(&f);
    assert!(md.contains("| 1 | LeWM d = 25 (h=5 r=5; cem 300x30 k30; f32) | LeWM d = 50 (h=5 r=5; cem 300x30 k30; f32) | A beats B | 45 / 50 | 20 / 50 | 0 |"), "{md}");
}

#[test]
fn findings_compare_the_runs_that_pair_when_the_fullest_ones_do_not() {
    // Hi-LeWM-C staged ran 50 episodes on starts of its own and 20 on Hi-LeWM staged's: the
    // table shows its 50-episode run, and the finding pairs the two 20-episode runs.
    let mut recs = vec![
        record("pusht-d50-staged", Variant::HilewmC, 42, 50, 20),
        record("pusht-d50-staged", Variant::HilewmC, 42, 20, 9),
        record("pusht-d50-staged", Variant::Hilewm, 42, 20, 4),
    ];
    for e in &mut recs[0].result.records {
        e.start_row += 1;
    }
    let m = merge(&[file("a.jsonl", recs)]);
    let f = findings(&rows(&m.records), &m.records);
    let c = &f[2].comparisons[0];
    assert_eq!((c.pairs, c.a_count, c.b_count), (20, (9, 20), (4, 20)), "{c:?}");
    assert_eq!(c.difference, paired_difference(4, 5, 0, 11));
    // Without a run on the same starts, the fullest runs are compared as independent samples.
    let m = merge(&[file("b.jsonl", vec![m.records[0].clone(), m.records[2].clone()])]);
    let f = findings(&rows(&m.records), &m.records);
    let c = &f[2].comparisons[0];
    assert_eq!((c.pairs, c.a_count, c.b_count), (0, (20, 50), (4, 20)), "{c:?}");
}

#[test]
fn report_rows_give_mean_sample_std_ci_and_the_papers_number() {
    let recs = vec![
        record("pusht-d50-staged", Variant::HilewmC, 42, 10, 6),
        record("pusht-d50-staged", Variant::HilewmC, 123, 10, 7),
        record("pusht-d50-staged", Variant::HilewmC, 321, 10, 8),
        record("pusht-d50-flat-h5-r5", Variant::Flat, 42, 10, 7),
    ];
    let m = merge(&[file("a.jsonl", recs)]);
    let rs = rows(&m.records);
    assert_eq!(rs.len(), 2);
    // Sorted by method at the same d: LeWM first.
    let (flat, staged) = (&rs[0], &rs[1]);
    assert_eq!((flat.method.as_str(), staged.method.as_str()), ("LeWM", "Hi-LeWM-C staged"));
    assert_eq!(staged.seeds, vec![42, 123, 321]);
    assert_eq!(staged.rates, vec![60.0, 70.0, 80.0]);
    assert!(close(staged.est.mean, 70.0, 1e-12) && close(staged.est.std.unwrap(), 10.0, 1e-12));
    assert_eq!((staged.est.successes, staged.est.episodes, staged.episodes_per_seed), (21, 30, 10));
    let half = 4.303 * 10.0 / 3f64.sqrt();
    assert!(close(staged.est.ci.0, 70.0 - half, 1e-9) && close(staged.est.ci.1, 70.0 + half, 1e-9));
    assert_eq!(staged.paper, Some(64.0));
    assert_eq!(staged.changes, "");
    assert_eq!(staged.config, "h_h=2 h_replan=5 h_l=2 r_l=1; high empirical 1500x40 k10 / low cem 900x30 k150; f32");
    assert_eq!((flat.est.mean, flat.est.std, flat.est.ci_kind, flat.paper), (70.0, None, "wilson", Some(52.7)));
    assert!(close(flat.est.ci.0, 39.68, 0.01));
    let md = report::markdown(&m, &rs);
    assert!(md.contains("| 50 | Hi-LeWM-C staged | h_h=2 h_replan=5 h_l=2 r_l=1; high empirical 1500x40 k10 / low cem 900x30 k150; f32 | pusht-d50-staged | - | 3 | 10 | 70.0 (21 / 30) | 10.0 | [45.2, 94.8] (t) | 64.0 |"), "{md}");
    // One seed: no std to show.
    assert!(md.contains("| 1 | 10 | 70.0 (7 / 10) | n/a | [39.7, 89.2] (wilson) | 52.7 |"), "{md}");
    let csv = report::csv(&rs);
    assert_eq!(csv.lines().count(), 3);
    assert!(csv.lines().nth(2).unwrap().starts_with("50,Hi-LeWM-C staged,hilewm-c,true,pusht-d50-staged,h_h=2 h_replan=5 h_l=2 r_l=1; high empirical 1500x40 k10 / low cem 900x30 k150; f32,,42 123 321,3,10,70.0000,10.0000,45.1566,94.8434,t,21,30,64.0,"), "{csv}");
    let svg = report::svg(&rs, "t");
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>") && svg.contains("Hi-LeWM-C staged") && svg.contains("LeWM"));
}

#[test]
fn changed_fields_are_listed_and_rows_split_by_config() {
    let mut a = record("pusht-d25", Variant::Hilewm, 42, 4, 1);
    a.result.config.low.cem.samples = 16;
    a.key = cell_key(&a.result.config);
    let b = record("pusht-d25", Variant::Hilewm, 42, 4, 2);
    let rs = rows(&merge(&[file("a", vec![a, b])]).records);
    assert_eq!(rs.len(), 2, "a changed config is its own row");
    let changed: Vec<&str> = rs.iter().map(|r| r.changes.as_str()).collect();
    assert!(changed.contains(&"low.cem.samples=16") && changed.contains(&""), "{changed:?}");
    // The paper's number stands beside the preset's own row only; the other names why not.
    let (own, small) = if rs[0].changes.is_empty() { (&rs[0], &rs[1]) } else { (&rs[1], &rs[0]) };
    assert_eq!((own.paper, own.paper_differs.len()), (Some(89.3), 0));
    assert_eq!((small.paper, small.paper_differs.clone()), (None, vec!["low.cem.samples=16".to_string()]));
    let md = report::markdown(&merge(&[file("a", vec![])]), &rs);
    assert!(md.contains("| differs from the paper's preset: low.cem.samples=16 |"), "{md}");
}

#[test]
fn a_configuration_run_at_two_episode_counts_is_best_by_its_larger_run() {
    // Flat d = 50 at 20 episodes (45 %) and at 50 (36 %), and another flat config (40 %): the
    // 50-episode row stands for its configuration, and the other config beats it.
    let mut other = record("pusht-d50-flat-h5-r5", Variant::Flat, 42, 50, 20);
    other.result.config.low.cem.samples = 64;
    other.key = cell_key(&other.result.config);
    let recs = vec![record("pusht-d50-flat-h5-r5", Variant::Flat, 42, 20, 9), record("pusht-d50-flat-h5-r5", Variant::Flat, 42, 50, 18), other];
    let m = merge(&[file("a.jsonl", recs.clone())]);
    let rs = rows(&m.records);
    assert_eq!(rs.len(), 3);
    let b = report::best(&rs);
    assert_eq!(b.len(), 1);
    let top = b.values().next().unwrap().0;
    assert_eq!((top.est.episodes, top.changes.as_str()), (50, "low.cem.samples=64"));
    // Without it, the 50-episode row, not the luckier 20-episode one.
    let m = merge(&[file("a.jsonl", recs[..2].to_vec())]);
    let rs = rows(&m.records);
    let top = report::best(&rs).values().next().unwrap().0;
    assert_eq!((top.est.episodes, top.est.successes), (50, 18));
}

#[test]
fn merge_drops_duplicate_cells_and_notes_them() {
    let r = record("pusht-d25", Variant::Hilewm, 42, 4, 1);
    let mut other = r.clone();
    other.result.records[3].first_success_step = Some(9);
    let m = merge(&[file("a", vec![r.clone()]), file("b", vec![r.clone()]), file("c", vec![other])]);
    assert_eq!(m.records.len(), 1);
    let dup: Vec<&String> = m.notes.iter().filter(|n| n.contains("appears in")).collect();
    assert_eq!(dup.len(), 2, "{:?}", m.notes);
    assert!(dup[0].contains("same outcomes") && dup[1].contains("DIFFERENT"), "{:?}", m.notes);
}

#[test]
fn the_paper_grid_holds_every_pusht_row_and_shards_partition_it() {
    let g = builtin("pusht-paper", &GridOptions::default()).unwrap();
    // (7 flat + 2 x 23 hierarchical + 1 oracle) x 3 seeds.
    assert_eq!(g.cells.len(), (7 + 46 + 1) * 3);
    let keys: HashSet<&str> = g.cells.iter().map(|c| c.key.as_str()).collect();
    assert_eq!(keys.len(), g.cells.len(), "keys are unique");
    let oracle: Vec<_> = g.cells.iter().filter(|c| c.config.variant == Variant::Oracle).collect();
    assert_eq!(oracle.len(), 3);
    assert!(oracle.iter().all(|c| c.config.offset == 50 && c.config.staged));
    let seeds: HashSet<u64> = g.cells.iter().map(|c| c.config.seed).collect();
    assert_eq!(seeds, HashSet::from([42, 123, 321]));
    let mut all = Vec::new();
    for i in 0..4 {
        all.extend(g.shard(i, 4).unwrap().into_iter().map(|c| c.key));
    }
    all.sort();
    let mut want: Vec<String> = g.cells.iter().map(|c| c.key.clone()).collect();
    want.sort();
    assert_eq!(all, want);
    let e = g.shard(4, 4).err().unwrap().to_string();
    assert!(e.contains("shard 4/4: need 0 <= i < n"), "{e}");
    let e = parse_shard("4/4").err().unwrap().to_string();
    assert!(e.contains("shard 4/4: need 0 <= i < n"), "{e}");
    let e = parse_shard("x").err().unwrap().to_string();
    assert!(e.contains("--shard 'x' is not i/n"), "{e}");
    assert_eq!(parse_shard("1/4").unwrap(), (1, 4));
    // Options make a different grid; the same options the same one.
    let o = GridOptions { episodes: Some(10), ..Default::default() };
    assert_ne!(builtin("pusht-paper", &o).unwrap().hash(), g.hash());
    assert_eq!(builtin("pusht-paper", &GridOptions::default()).unwrap().hash(), g.hash());
    let best = builtin("pusht-paper-best", &GridOptions::default()).unwrap();
    assert_eq!(best.cells.len(), 16 * 3);
    assert!(builtin("pusht-nope", &GridOptions::default()).unwrap_err().to_string().contains("unknown grid"));
}

#[test]
fn cell_keys_are_stable_and_tell_configs_apart() {
    let c = presets::find("pusht-d50-staged").unwrap().cell(Variant::Hilewm).unwrap();
    assert_eq!(cell_key(&c), cell_key(&c.clone()));
    assert!(cell_key(&c).starts_with("hilewm-staged-d50-s42-e50-"));
    let other = CellConfig { seed: 123, ..c.clone() };
    assert_ne!(cell_key(&c), cell_key(&other));
    let mut changed = c.clone();
    changed.low.cem.samples += 1;
    assert_ne!(cell_key(&c), cell_key(&changed));
}

#[test]
fn a_reduced_precision_is_recorded_in_the_cell_and_its_key() {
    use hilewm::backend::Precision;
    let c = presets::find("pusht-d25").unwrap().cell(Variant::Flat).unwrap();
    // f32 is not written, so every f32 cell keeps the key it had before precisions existed.
    assert!(!serde_json::to_string(&c).unwrap().contains("precision"));
    let f16 = CellConfig { precision: Precision::F16, ..c.clone() };
    assert_ne!(cell_key(&c), cell_key(&f16), "an f16 result never resumes an f32 cell");
    let back: CellConfig = serde_json::from_str(&serde_json::to_string(&f16).unwrap()).unwrap();
    assert_eq!(back.precision, Precision::F16);
    // As an override (what `--precision f16` adds to a sweep's grid).
    let set = c.with_overrides(&CellConfig::parse_sets(&["precision=f16".into()]).unwrap()).unwrap();
    assert_eq!(cell_key(&set), cell_key(&f16));
    let e = c.with_overrides(&CellConfig::parse_sets(&["precision=f8".into()]).unwrap()).err().unwrap().to_string();
    assert!(e.contains("unknown variant `f8`, expected one of `f32`, `bf16`, `f16`"), "{e}");
}

#[test]
fn a_cut_last_line_is_reported_and_left_out() {
    let dir = std::env::temp_dir().join(format!("hilewm-sweep-unit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir); // an earlier run's files under a recycled process id
    std::fs::create_dir_all(&dir).unwrap();
    let g = builtin("pusht-paper", &GridOptions::default()).unwrap();
    let header = serde_json::to_string(&sweep::Header::of(&g)).unwrap();
    let r = record("pusht-d25-flat-h5-r5", Variant::Flat, 42, 50, 3);
    let line = serde_json::to_string(&r).unwrap();
    let p = dir.join("cut.jsonl");
    let text = format!("{header}\n{line}\n{}", &line[..line.len() / 2]);
    std::fs::write(&p, &text).unwrap();
    let f = read_results(&p).unwrap();
    assert_eq!(f.records.len(), 1);
    assert_eq!(f.valid_len as usize, header.len() + line.len() + 2);
    assert_eq!(f.partial_tail as usize, line.len() / 2);
    // A bad line in the middle is an error, not a silent skip.
    std::fs::write(&p, format!("{header}\n{{oops\n{line}\n")).unwrap();
    assert!(read_results(&p).unwrap_err().to_string().contains("line 2"));
}

/// A record of `preset` / `variant` planned with the simulator (`latent_cost` as given), its
/// low level a CEM of `samples` x 10 (top 10).
fn simulator_record(preset: &str, variant: Variant, n: usize, successes: usize, samples: usize, latent_cost: bool) -> SweepRecord {
    let mut r = record(preset, variant, 42, n, successes);
    let c = &mut r.result.config;
    (c.simulator, c.latent_cost) = (true, latent_cost);
    c.low.cem = hilewm::plan::CemConfig::new(samples, 10, 10);
    r.key = cell_key(c);
    r
}

#[test]
fn every_learned_row_stands_beside_its_ceiling_on_the_simulator() {
    let mut low_alone = simulator_record("pusht-d50", Variant::Flat, 20, 9, 100, false);
    (low_alone.result.config.low.horizon, low_alone.result.config.low.receding) = (2, 1);
    low_alone.key = cell_key(&low_alone.result.config);
    let recs = vec![
        record("pusht-d50", Variant::Flat, 42, 20, 8),
        record("pusht-d50-staged", Variant::HilewmC, 42, 20, 2),
        record("pusht-d50", Variant::Hilewm, 42, 20, 3),
        record("pusht-d50-staged", Variant::Oracle, 42, 20, 6),
        // Flat on the simulator twice: the 20 episodes of the learned rows' starts are chosen
        // over 50 other ones, whatever the larger run's rate.
        simulator_record("pusht-d50", Variant::Flat, 20, 10, 100, false),
        simulator_record("pusht-d50", Variant::Flat, 50, 40, 100, false),
        simulator_record("pusht-d50-staged", Variant::Oracle, 20, 13, 100, false),
        simulator_record("pusht-d50-staged", Variant::Oracle, 20, 11, 100, true),
        low_alone,
    ];
    let m = merge(&[file("a.jsonl", recs)]);
    let rs = rows(&m.records);
    let names: Vec<&str> = rs.iter().map(|r| r.method.as_str()).collect();
    assert!(names.contains(&"Simulator, oracle subgoals (ceiling)") && names.contains(&"Simulator, oracle subgoals, model's latent cost"), "{names:?}");
    let md = report::markdown(&m, &rs);
    let section = &md[md.find("## Beside the planner's ceiling").unwrap_or_else(|| panic!("{md}"))..];
    let line = |start: &str| section.lines().find(|l| l.starts_with(start)).unwrap_or_else(|| panic!("no line {start}: {md}")).to_string();
    // Flat: itself on the simulator, same starts; no low level apart from itself.
    assert_eq!(line("| 50 | LeWM | h=5 r=5; cem 300x30 k30; f32 | 40.0 (8 / 20) |"), "| 50 | LeWM | h=5 r=5; cem 300x30 k30; f32 | 40.0 (8 / 20) | 50.0 (10 / 20; cem 100x10 k10) | - | - |");
    // A staged generating row: the oracle of its schedule (state and latent cost), and its low level alone.
    assert_eq!(
        line("| 50 | Hi-LeWM-C staged |"),
        "| 50 | Hi-LeWM-C staged | h_h=2 h_replan=5 h_l=2 r_l=1; high empirical 1500x40 k10 / low cem 900x30 k150; f32 | 10.0 (2 / 20) | 65.0 (13 / 20; cem 100x10 k10) | 55.0 (11 / 20; cem 100x10 k10) | 45.0 (9 / 20; cem 100x10 k10) |"
    );
    // An online row has no oracle of its schedule, only its low level alone.
    assert_eq!(line("| 50 | Hi-LeWM online | "), "| 50 | Hi-LeWM online | h_h=1 h_replan=5 h_l=2 r_l=1; high cem 1500x40 k10 / low cem 900x30 k150; f32 | 15.0 (3 / 20) | - | - | 45.0 (9 / 20; cem 100x10 k10) |");
    assert!(line("| 50 | Oracle subgoals (staged) | ").contains("| 30.0 (6 / 20) | 65.0 (13 / 20; cem 100x10 k10) |"), "{section}");
    // Without simulator rows there is no such section; nor with simulator rows alone.
    let learned = merge(&[file("a.jsonl", m.records[..4].to_vec())]);
    assert!(!report::markdown(&learned, &rows(&learned.records)).contains("planner's ceiling"));
    let sim = merge(&[file("a.jsonl", m.records[4..].to_vec())]);
    assert!(!report::markdown(&sim, &rows(&sim.records)).contains("planner's ceiling"));
}

/// The flat d = 25: 43 / 50 on seed 42 and 39 / 50 on seed 0. Every file of the report
/// shows the one estimate, 82.0 [73.3, 88.3] (pooled Wilson on two seeds), not three.
#[test]
fn every_table_csv_and_plot_draws_the_same_estimate() {
    let mut recs = vec![record("pusht-d25-flat-h5-r5", Variant::Flat, 42, 50, 43), record("pusht-d25-flat-h5-r5", Variant::Flat, 0, 50, 39)];
    for r in &mut recs {
        r.result.summary.low_rollout_steps = 1000;
    }
    let m = merge(&[file("a.jsonl", recs)]);
    let rs = rows(&m.records);
    assert_eq!(rs.len(), 1);
    assert_eq!(rs[0].est.with_ci(), "82.0 [73.3, 88.3]");
    let files = report::report_files(&m, &Default::default(), &Default::default());
    let text = |name: &str| files.iter().find(|f| f.name == name).unwrap_or_else(|| panic!("no {name}")).text.clone();
    assert!(text("report.md").contains("| 82.0 (82 / 100) | 5.7 | [73.3, 88.3] (wilson) |"), "{}", text("report.md"));
    assert!(text("report.md").contains("82.0 [73.3, 88.3] / 94.0"), "{}", text("report.md"));
    assert!(text("report.csv").contains(",82.0000,5.6569,73.3326,88.2998,wilson,82,100,"), "{}", text("report.csv"));
    assert!(text("success_vs_offset.svg").contains("82.0 [73.3, 88.3] %"), "{}", text("success_vs_offset.svg"));
    assert!(text("success_vs_compute.md").contains("| 82.0 (82/100) | [73.3, 88.3] |"), "{}", text("success_vs_compute.md"));
    assert!(text("success_vs_compute.csv").contains(",100,82,82.0000,73.3326,88.2998,"), "{}", text("success_vs_compute.csv"));
}
