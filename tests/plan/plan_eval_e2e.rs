//! End to end: a tiny random model through `hilewm eval` for every variant on the CPU backend,
//! on a small scripted-expert dataset; the records are checked, and bad input fails before work.
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::model::load::model_file;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp() -> PathBuf {
    // Cleared once per process: a recycled process id may find an earlier run's files here.
    static FRESH: std::sync::Once = std::sync::Once::new();
    let d = std::env::temp_dir().join(format!("hilewm-plan-e2e-{}", std::process::id()));
    FRESH.call_once(|| {
        let _ = std::fs::remove_dir_all(&d);
    });
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn hilewm(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).output().unwrap();
    (o.status.success(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

fn setup(dir: &Path) -> (String, String, String) {
    let model = dir.join("tiny.safetensors");
    let lewm = dir.join("tiny-lewm.safetensors");
    let ds = dir.join("ds.safetensors");
    let (ok, out) = hilewm(&["init-random", "--preset", "tiny", "--seed", "3", "--out", model.to_str().unwrap()]);
    assert!(ok, "{out}");
    let mut cfg = ModelConfig::tiny();
    cfg.high = None;
    cfg.layout = hilewm::model::config::Layout::Lewm;
    model_file(&cfg, &random_params(&cfg, 3), false).unwrap().write(&lewm).unwrap();
    let (ok, out) = hilewm(&["collect", "--episodes", "12", "--seed", "1", "--out", ds.to_str().unwrap()]);
    assert!(ok, "{out}");
    (model.to_str().unwrap().into(), lewm.to_str().unwrap().into(), ds.to_str().unwrap().into())
}

/// Small budgets so the whole test takes seconds.
const SMALL: &[&str] = &[
    "--set", "low.cem.samples=16", "--set", "low.cem.iterations=2", "--set", "low.cem.topk=4",
    "--set", "high.solver.samples=16", "--set", "high.solver.iterations=2", "--set", "high.solver.topk=4",
];

#[test]
fn every_variant_runs_through_hilewm_eval_and_writes_records() {
    let dir = tmp();
    let (model, lewm, ds) = setup(&dir);
    let cases: &[(&str, &str, &[&str])] = &[
        ("flat", "pusht-d25", &["--set", "low.cem.samples=16", "--set", "low.cem.iterations=2", "--set", "low.cem.topk=4"]),
        ("hilewm", "pusht-d25", SMALL),
        ("hilewm-c", "pusht-d25", &[SMALL, &["--set", "high.solver.bank_size=64"]].concat()),
        ("hilewm-c", "pusht-d25-staged", &[SMALL, &["--set", "high.solver.bank_size=64"]].concat()),
        ("hilewm", "pusht-d25-staged", &[SMALL, &["--backend", "auto"]].concat()),
        ("oracle", "pusht-d25-staged", SMALL),
    ];
    for (i, (variant, preset, extra)) in cases.iter().enumerate() {
        let out = dir.join(format!("r{i}.jsonl"));
        let weights = if *variant == "flat" { &lewm } else { &model };
        let mut args = vec!["eval", "--weights", weights, "--dataset", &ds, "--variant", variant, "--preset", preset, "--episodes", "3", "--threads", "2", "--seeds", "42,123", "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let (ok, text) = hilewm(&args);
        assert!(ok, "{variant} {preset}: {text}");
        // Every line names the variant and its execution; the smaller budgets keep the paper's
        // number away and say why (the paper has no oracle row at d = 25: nothing to compare).
        let execution = if preset.ends_with("-staged") || *variant == "oracle" { "staged" } else { "online" };
        assert!(text.contains(&format!("{variant} {execution}, ")) && text.contains("over 2 seeds"), "{text}");
        assert_eq!(text.contains("over 2 seeds (differs from the paper's preset: ") && text.contains("low.cem.samples=16"), *variant != "oracle", "{text}");
        assert!(!text.contains("(paper "), "{text}");
        let all: Vec<serde_json::Value> = std::fs::read_to_string(&out).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(all.len(), 3, "a header, then one record per seed");
        assert_eq!(all[0]["format"], "hilewm-sweep-results");
        let lines: Vec<&serde_json::Value> = all[1..].iter().map(|r| &r["result"]).collect();
        for (l, seed) in lines.iter().zip([42, 123]) {
            assert_eq!(l["config"]["seed"], seed);
            assert_eq!(l["config"]["variant"], *variant);
            let recs = l["records"].as_array().unwrap();
            assert_eq!(recs.len(), 3);
            for r in recs {
                assert!(r["final_pos_error"].as_f64().unwrap().is_finite());
                assert_eq!(r["success"].as_bool().unwrap(), !r["first_success_step"].is_null());
                if let Some(s) = r["first_success_step"].as_u64() {
                    assert!((1..=50).contains(&s));
                }
            }
            assert_eq!(l["summary"]["episodes"], 3);
        }
        // The same seed gives the same episodes to every variant (paired comparisons).
        let rows: Vec<u64> = lines[0]["records"].as_array().unwrap().iter().map(|r| r["start_row"].as_u64().unwrap()).collect();
        if i == 0 {
            std::fs::write(dir.join("rows"), format!("{rows:?}")).unwrap();
        } else {
            assert_eq!(std::fs::read_to_string(dir.join("rows")).unwrap(), format!("{rows:?}"));
        }
    }
}

#[test]
fn bad_input_fails_before_any_work() {
    let dir = tmp().join("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let (model, lewm, ds) = setup(&dir);
    let base = ["eval", "--weights", &model, "--dataset", &ds, "--episodes", "2"];
    let run = |extra: &[&str]| hilewm(&[&base[..], extra].concat());
    let (ok, t) = run(&["--variant", "flat", "--preset", "pusht-d40"]);
    assert!(!ok && t.contains("unknown preset 'pusht-d40'"), "{t}");
    let (ok, t) = run(&["--variant", "hierarchy", "--preset", "pusht-d25"]);
    assert!(!ok && t.contains("unknown variant 'hierarchy'"), "{t}");
    let (ok, t) = run(&["--variant", "flat", "--preset", "pusht-d25", "--set", "low.cem.topk=400"]);
    assert!(!ok && t.contains("top-k 400 exceeds samples 300"), "{t}");
    let (ok, t) = run(&["--variant", "hilewm-c", "--preset", "pusht-d25", "--set", "high.horizon=12"]);
    assert!(!ok && t.contains("longer than every episode of the bank's dataset"), "{t}");
    let (ok, t) = run(&["--variant", "flat", "--preset", "pusht-d25", "--split", "train"]);
    assert!(!ok && t.contains("--split picks one of the shipped trajectory files"), "{t}");
    let (ok, t) = run(&["--variant", "hilewm-c", "--preset", "pusht-d25", "--bank", "no-such-bank.safetensors"]);
    assert!(!ok && t.contains("no-such-bank.safetensors"), "{t}");
    let (ok, t) = hilewm(&["eval", "--weights", &lewm, "--dataset", &ds, "--variant", "hilewm", "--preset", "pusht-d25"]);
    assert!(!ok && t.contains("needs high-level weights"), "{t}");
    let (ok, t) = hilewm(&["eval", "--weights", &model, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "100000"]);
    assert!(!ok && t.contains("requested"), "{t}");
    let (ok, t) = hilewm(&["eval", "--list-presets"]);
    assert!(ok && t.lines().any(|l| l == "pusht-d25"), "{t}");
    let (ok, t) = hilewm(&["eval", "--weights", &model, "--dataset", &ds]);
    assert!(!ok && t.contains("--variant"), "{t}");
}

#[test]
fn icem_mppi_and_the_simulator_model_run_through_hilewm_eval() {
    let dir = tmp().join("solvers");
    std::fs::create_dir_all(&dir).unwrap();
    let (model, lewm, ds) = setup(&dir);
    let icem: &[&str] = &["--set", "low.icem.samples=16", "--set", "low.icem.iterations=3", "--set", "low.icem.topk=4"];
    let mppi: &[&str] = &["--set", "low.mppi.samples=16", "--set", "low.mppi.iterations=3", "--set", "low.mppi.topk=4"];
    let cem: &[&str] = &["--set", "low.cem.samples=16", "--set", "low.cem.iterations=2", "--set", "low.cem.topk=4"];
    let high_icem: &[&str] = &["--set", "high.solver.kind=icem", "--set", "high.solver.samples=16", "--set", "high.solver.iterations=2", "--set", "high.solver.topk=4"];
    let sim = "--simulator";
    // (weights or --simulator, variant, preset, extra flags, low-level candidate block steps per
    // episode when it is fixed by hand: d = 25, budget 50, r = 5 blocks = 25 steps, so 2 solves.)
    let cases: &[(&str, &str, &str, Vec<&str>, Option<u64>)] = &[
        (lewm.as_str(), "flat", "pusht-d25-icem", icem.to_vec(), None),
        (lewm.as_str(), "flat", "pusht-d25-mppi", mppi.to_vec(), Some(2 * 3 * 16 * 5)),
        (model.as_str(), "hilewm", "pusht-d25-mppi", [mppi, high_icem].concat(), None),
        (sim, "flat", "pusht-d25", cem.to_vec(), Some(2 * 2 * 16 * 5)),
        (sim, "flat", "pusht-d25-icem", icem.to_vec(), None),
        (sim, "flat", "pusht-d25-mppi", mppi.to_vec(), Some(2 * 3 * 16 * 5)),
        // The oracle on the simulator: d = 25 in 2 stages of 13 steps, h_l 2 / r_l 1, so a solve
        // every 5 steps and one at the stage change: steps 0, 5, 10, 13, 18, ..., 48.
        (sim, "oracle", "pusht-d25-staged", cem.to_vec(), Some(11 * 2 * 16 * 2)),
    ];
    for (i, (w, variant, preset, extra, steps)) in cases.iter().enumerate() {
        let out = dir.join(format!("s{i}.jsonl"));
        let mut args = vec!["eval", "--dataset", &ds, "--variant", variant, "--preset", preset, "--episodes", "2", "--threads", "2", "--out", out.to_str().unwrap()];
        if *w == sim {
            args.push(sim);
        } else {
            args.extend_from_slice(&["--weights", w]);
        }
        args.extend_from_slice(extra);
        let (ok, text) = hilewm(&args);
        assert!(ok, "{variant} {preset} {w}: {text}");
        // Line 1 is the results header; line 2 the seed's record.
        let rec: serde_json::Value = serde_json::from_str(std::fs::read_to_string(&out).unwrap().lines().nth(1).unwrap()).unwrap();
        let line = &rec["result"];
        let recs = line["records"].as_array().unwrap();
        assert_eq!(recs.len(), 2);
        for r in recs {
            assert!(r["final_pos_error"].as_f64().unwrap().is_finite());
            assert_eq!(r["success"].as_bool().unwrap(), !r["first_success_step"].is_null());
        }
        let low = line["summary"]["low_rollout_steps"].as_u64().unwrap();
        assert!(low > 0, "{preset}: the rollout steps are counted");
        if let Some(s) = steps {
            assert_eq!(low, *s, "{variant} {preset} {w}");
        }
        // Stored in the one spelling: `[low.solver] kind = ...`, Gaussian CEM as "gaussian".
        let solver = match line["config"]["low"]["solver"]["kind"].as_str().unwrap() {
            "gaussian" => "cem",
            k => k,
        };
        assert_eq!(solver, preset.rsplit_once('-').map(|(_, s)| if s == "icem" || s == "mppi" { s } else { "cem" }).unwrap());
    }
    // The same CEM cell on the learned model is another cell (the simulator is in its key),
    // and one report holds both: the learned point priced in model GFLOP, the simulator's not.
    let learned = dir.join("cem-learned.jsonl");
    let mut args = vec!["eval", "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "2", "--threads", "2", "--weights", &lewm, "--out", learned.to_str().unwrap()];
    args.extend_from_slice(cem);
    let (ok, text) = hilewm(&args);
    assert!(ok, "{text}");
    let key = |p: &Path| -> String {
        let v: serde_json::Value = serde_json::from_str(std::fs::read_to_string(p).unwrap().lines().nth(1).unwrap()).unwrap();
        v["key"].as_str().unwrap().to_string()
    };
    assert_ne!(key(&learned), key(&dir.join("s3.jsonl")), "simulator and learned cells have their own keys");
    let rep = dir.join("report");
    let (s3, l) = (dir.join("s3.jsonl"), learned.to_str().unwrap().to_string());
    let (ok, text) = hilewm(&["report", s3.to_str().unwrap(), &l, "--flat-weights", &lewm, "--weights", &model, "--out-dir", rep.to_str().unwrap()]);
    assert!(ok && !text.contains("appears in"), "{text}");
    let csv = std::fs::read_to_string(rep.join("success_vs_compute.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|r| r.split(',').collect()).collect();
    assert_eq!(rows.len(), 2, "{csv}");
    let col = csv.lines().next().unwrap().split(',').position(|c| c == "model_gflop_per_episode").unwrap();
    let cfg = hilewm::model::load::ModelSource::read(&lewm).unwrap().config;
    // 2 solves x 2 iterations x 16 candidates, each one 5-block rollout.
    let want = 2.0 * 2.0 * 16.0 * hilewm::eval::bench::rollout_flops(&cfg, 5, hilewm::model::predictor::Savings::ALL) / 1e9;
    let (lr, sr) = (rows.iter().find(|r| r[0] == "learned").unwrap(), rows.iter().find(|r| r[0] == "simulator").unwrap());
    let got: f64 = lr[col].parse().unwrap();
    assert!((got - want).abs() <= 1e-6 + 1e-5 * want, "learned GFLOP {got} vs {want}: {csv}");
    assert_eq!(sr[col], "", "the simulator has no model FLOPs: {csv}");
    // The simulator refuses what it cannot run, before any work.
    let (ok, t) = hilewm(&["eval", "--simulator", "--dataset", &ds, "--variant", "hilewm", "--preset", "pusht-d25", "--episodes", "2"]);
    assert!(!ok && t.contains("simulator model has no high level"), "{t}");
    let (ok, t) = hilewm(&["eval", "--simulator", "--weights", &lewm, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25"]);
    assert!(!ok && t.contains("only to score end states (--latent-cost)"), "{t}");
    let (ok, t) = hilewm(&["eval", "--latent-cost", "--weights", &lewm, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25"]);
    assert!(!ok && t.contains("--simulator"), "{t}");
    // The simulator scored by the model's latent cost: its own cell, and its own report row.
    let lc = dir.join("latent-cost.jsonl");
    let mut args = vec!["eval", "--simulator", "--latent-cost", "--weights", &lewm, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "2", "--threads", "2", "--out", lc.to_str().unwrap()];
    args.extend_from_slice(cem);
    let (ok, text) = hilewm(&args);
    assert!(ok, "{text}");
    let v: serde_json::Value = serde_json::from_str(std::fs::read_to_string(&lc).unwrap().lines().nth(1).unwrap()).unwrap();
    assert_eq!(v["result"]["config"]["latent_cost"], true);
    assert_eq!(v["result"]["summary"]["low_rollout_steps"].as_u64().unwrap(), 2 * 2 * 16 * 5);
    assert_ne!(key(&lc), key(&dir.join("s3.jsonl")), "the latent cost is in the cell's key");
    let rep = dir.join("report-lc");
    let (ok, text) = hilewm(&["report", s3.to_str().unwrap(), lc.to_str().unwrap(), "--out-dir", rep.to_str().unwrap()]);
    assert!(ok, "{text}");
    let csv = std::fs::read_to_string(rep.join("success_vs_compute.csv")).unwrap();
    assert!(csv.lines().any(|l| l.starts_with("simulator (latent cost),25,flat,cem,")), "{csv}");
    let ceiling = std::fs::read_to_string(rep.join("report.md")).unwrap();
    assert!(ceiling.contains("Simulator, model's latent cost"), "{ceiling}");
    let (ok, t) = hilewm(&["eval", "--weights", &lewm, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25-icem", "--set", "low.icem.decay=0.5"]);
    assert!(!ok && t.contains("decay (gamma) must be finite and >= 1"), "{t}");
    let (ok, t) = hilewm(&["eval", "--list-presets"]);
    assert!(ok && t.lines().any(|l| l == "pusht-d50-mppi"), "{t}");
}

#[test]
fn probe_plans_branch_from_the_state_each_solve_planned_from() {
    let dir = tmp().join("probes");
    std::fs::create_dir_all(&dir).unwrap();
    let (_, lewm, ds) = setup(&dir);
    let (out, rec, probes) = (dir.join("r.jsonl"), dir.join("episodes.safetensors"), dir.join("probes.safetensors"));
    let (ok, text) = hilewm(&[
        "eval", "--weights", &lewm, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "2", "--seeds", "4",
        "--set", "low.cem.samples=16", "--set", "low.cem.iterations=4", "--set", "low.cem.topk=4", "--threads", "2",
        "--out", out.to_str().unwrap(), "--record-episodes", rec.to_str().unwrap(), "--record-probes", probes.to_str().unwrap(), "--probes", "2",
        "--record-image-size", "32",
    ]);
    // 2 solves (50 steps, 25 a plan) x 2 envs x (the plan + 2 candidates), 26 rows each.
    assert!(ok && text.contains("12 probe plans (2 per solve besides its plan), 312 rows"), "{text}");
    let (ex, got) = (hilewm::data::read_dataset(&rec).unwrap(), hilewm::data::read_dataset(&probes).unwrap());
    let eval_ds = hilewm::data::read_dataset(Path::new(&ds)).unwrap();
    let line: serde_json::Value = serde_json::from_str(std::fs::read_to_string(&out).unwrap().lines().nth(1).unwrap()).unwrap();
    let start_rows: Vec<usize> = line["result"]["records"].as_array().unwrap().iter().map(|r| r["start_row"].as_u64().unwrap() as usize).collect();
    let renderer = hilewm::env::pusht::Renderer::new(32).unwrap();
    let px = 32 * 32 * 3;
    for solve in 0..2 {
        for e in 0..2 {
            for p in 0..3 {
                let i = (solve * 2 + e) * 3 + p;
                let (off, len) = (got.ep_offset[i], got.ep_len[i]);
                assert_eq!(len, 26);
                let at = ex.ep_offset[e] + 25 * solve;
                assert_eq!(got.state(off).to_f32(), ex.state(at).to_f32(), "probe {i} starts where the env stood at its solve");
                let acts = &got.actions[off * 2..(off + 25) * 2];
                if p == 0 {
                    assert_eq!(acts, &ex.actions[at * 2..(at + 25) * 2], "the plan is what the env then executed");
                } else {
                    assert_ne!(acts, &got.actions[(off - len * p) * 2..(off - len * p + 25) * 2], "a candidate, not the plan");
                }
                if solve == 0 {
                    // At a start the env is a fresh one set there: a branch is its clone.
                    let mut set = hilewm::env::pusht::PushT::new();
                    set.set_state(&eval_ds.state(start_rows[e]));
                    let mut env = set.clone();
                    for t in 0..25 {
                        assert_eq!(env.step([acts[t * 2], acts[t * 2 + 1]]).to_f32(), got.state(off + t + 1).to_f32(), "probe {i} step {t}");
                    }
                }
                assert_eq!(&got.frames.as_ref().unwrap().data[off * px..(off + 1) * px], &renderer.render_batch(&[got.state(off)])[..]);
            }
        }
    }
    let (ok, text) = hilewm(&["eval", "--weights", &lewm, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25", "--probes", "3"]);
    assert!(!ok && text.contains("--record-probes"), "--probes needs --record-probes: {text}");
    let (ok, text) = hilewm(&["eval", "--weights", &lewm, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25", "--record-probes", probes.to_str().unwrap(), "--probes", "0"]);
    assert!(!ok && text.contains("--probes"), "{text}");
}

#[test]
fn recorded_episodes_are_the_executed_trajectories() {
    let dir = tmp().join("record");
    std::fs::create_dir_all(&dir).unwrap();
    let (_, lewm, ds) = setup(&dir);
    let (out, rec) = (dir.join("r.jsonl"), dir.join("episodes.safetensors"));
    let (ok, text) = hilewm(&[
        "eval", "--weights", &lewm, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "2", "--seeds", "4,5",
        "--set", "low.cem.samples=16", "--set", "low.cem.iterations=2", "--set", "low.cem.topk=4", "--threads", "2",
        "--out", out.to_str().unwrap(), "--record-episodes", rec.to_str().unwrap(), "--record-image-size", "32",
    ]);
    assert!(ok && text.contains("4 executed episodes, 204 rows"), "{text}");
    let got = hilewm::data::read_dataset(&rec).unwrap();
    let eval_ds = hilewm::data::read_dataset(Path::new(&ds)).unwrap();
    let frames = got.frames.as_ref().expect("frames recorded");
    let renderer = hilewm::env::pusht::Renderer::new(32).unwrap();
    assert_eq!(frames.size, 32);
    // Episode k * 2 + i is episode i of seed k; its first state is where that episode's start
    // row sets the env, and replaying its actions from there gives every recorded state.
    let lines: Vec<String> = std::fs::read_to_string(&out).unwrap().lines().skip(1).map(String::from).collect();
    for (k, line) in lines.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        for (i, r) in v["result"]["records"].as_array().unwrap().iter().enumerate() {
            let e = k * 2 + i;
            let (off, len) = (got.ep_offset[e], got.ep_len[e]);
            assert_eq!(len, 51, "the budget's 50 steps and the start");
            // (Setting a state runs one substep, as the reference's env does.)
            let mut env = hilewm::env::pusht::PushT::new();
            env.set_state(&eval_ds.state(r["start_row"].as_u64().unwrap() as usize));
            assert_eq!(got.state(off).to_f32(), env.state().to_f32(), "episode {e} starts where its start row sets the env");
            for t in 0..len - 1 {
                let a = &got.actions[(off + t) * 2..(off + t) * 2 + 2];
                assert_eq!(env.step([a[0], a[1]]).to_f32(), got.state(off + t + 1).to_f32(), "episode {e} step {t}");
            }
            assert!(got.actions[(off + len - 1) * 2].is_nan(), "the last row has no action");
            let px = 32 * 32 * 3;
            assert_eq!(&frames.data[off * px..(off + 1) * px], &renderer.render_batch(&[got.state(off)])[..], "frames are the recorded states rendered");
        }
    }
    // A seed already in --out would not run again, so it cannot be recorded.
    let (ok, text) = hilewm(&[
        "eval", "--weights", &lewm, "--dataset", &ds, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "2", "--seeds", "4,5",
        "--set", "low.cem.samples=16", "--set", "low.cem.iterations=2", "--set", "low.cem.topk=4",
        "--out", out.to_str().unwrap(), "--record-episodes", dir.join("again.safetensors").to_str().unwrap(),
    ]);
    assert!(!ok && text.contains("cannot be recorded"), "{text}");
}
