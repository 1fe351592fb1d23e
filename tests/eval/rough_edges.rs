//! The rough edges a new user met (issue 35, item 6), each fixed or refused with a message:
//! ignored solver settings, a closed pipe, flag spelling and defaults, inline JSON, the one
//! overwrite rule, and errors that say their cause once.
use super::reliability::{hilewm, setup};
use hilewm::eval::{presets, CellConfig, Variant};
use hilewm::plan::SolverConfig;
use std::process::{Command, Stdio};

#[test]
fn settings_of_a_solver_the_cell_does_not_run_are_refused() {
    let mppi = presets::find("pusht-d25-mppi").unwrap().cell(Variant::Flat).unwrap();
    let e = mppi.with_overrides(&CellConfig::parse_sets(&["low.cem.samples=40".into()]).unwrap()).unwrap_err().to_string();
    assert!(e.contains("low.cem.samples would have no effect: this cell's low-level solver is mppi"), "{e}");
    // Its own solver's settings, and switching the solver, still apply.
    let c = mppi.with_overrides(&CellConfig::parse_sets(&["low.mppi.samples=40".into()]).unwrap()).unwrap();
    assert_eq!(c.low.mppi.unwrap().samples, 40);
    let cem = mppi.with_overrides(&CellConfig::parse_sets(&["low.solver=\"cem\"".into(), "low.cem.samples=40".into()]).unwrap()).unwrap();
    assert_eq!(cem.low.cem.samples, 40);
}

#[test]
fn switching_the_high_solver_kind_replaces_the_presets_solver_settings() {
    let gaussian = presets::find("pusht-d25").unwrap().cell(Variant::Hilewm).unwrap();
    let sets = ["high.solver.kind=discrete", "high.solver.samples=20", "high.solver.iterations=2", "high.solver.topk=4"];
    let c = gaussian.with_overrides(&CellConfig::parse_sets(&sets.map(String::from)).unwrap()).unwrap();
    let Some(SolverConfig::Discrete(d)) = c.high.map(|h| h.solver) else { panic!("not discrete") };
    assert_eq!((d.samples, d.iterations, d.topk), (20, 2, 4));
    // Without a budget the new kind keeps the preset's (samples, iterations, top-k), only.
    let c = gaussian.with_overrides(&CellConfig::parse_sets(&["high.solver.kind=discrete".into()]).unwrap()).unwrap();
    let (Some(SolverConfig::Discrete(d)), Some(SolverConfig::Gaussian(g))) = (c.high.map(|h| h.solver), gaussian.high.clone().map(|h| h.solver)) else {
        panic!("not discrete over gaussian")
    };
    assert_eq!((d.samples, d.iterations, d.topk), (g.samples, g.iterations, g.topk));
    // The same kind merges as before.
    let c = gaussian.with_overrides(&CellConfig::parse_sets(&["high.solver.kind=gaussian".into(), "high.solver.samples=7".into()]).unwrap()).unwrap();
    let Some(SolverConfig::Gaussian(g)) = c.high.map(|h| h.solver) else { panic!("not gaussian") };
    assert_eq!((g.samples, g.iterations), (7, gaussian_iterations()));
}

fn gaussian_iterations() -> usize {
    match presets::find("pusht-d25").unwrap().cell(Variant::Hilewm).unwrap().high.unwrap().solver {
        SolverConfig::Gaussian(g) => g.iterations,
        other => panic!("pusht-d25's hilewm solver is {other:?}"),
    }
}

#[test]
fn a_reader_that_stops_early_ends_the_run_quietly() {
    // A pipe whose reader is gone before the first line (`| head -0`, or `| head -1` once the
    // listing outgrows the pipe): every print hits the closed pipe, deterministically.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(["sweep", "pusht-paper", "--dry-run"]).stdout(writer).stderr(Stdio::piped()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{err}");
    assert_eq!(out.status.code(), Some(141), "{err}");
}

#[test]
fn flags_are_kebab_case_and_say_their_defaults() {
    let (ok, t) = hilewm(&["diagnose", "--help"]);
    assert!(ok && t.contains("--h-h <H_H>") && !t.contains("--h_h <"), "{t}");
    let (ok, t) = hilewm(&["eval", "--help"]);
    assert!(ok && t.contains("Episodes per seed [default: the preset's, 50]") && t.contains("[default: 42]"), "{t}");
    let (ok, t) = hilewm(&["sweep", "--help"]);
    assert!(ok && t.contains("[default: each cell's own") && t.contains("42, 123, 321"), "{t}");
    let (ok, t) = hilewm(&["collect", "--help"]);
    assert!(ok && t.contains("inline (`--expert '{\"explore\": 0.5}'`) or in a file"), "{t}");
}

#[test]
fn the_expert_takes_inline_json_as_its_help_says() {
    let s = setup();
    let out = s.dir.join("inline-expert.safetensors");
    let (ok, t) = hilewm(&["collect", "--episodes", "2", "--seed", "1", "--expert", "{\"explore\": 0.5}", "--out", out.to_str().unwrap()]);
    assert!(ok && out.exists(), "{t}");
    let (ok, t) = hilewm(&["collect", "--episodes", "2", "--seed", "1", "--expert", "{\"explore\": \"lots\"}", "--out", out.to_str().unwrap()]);
    assert!(!ok && t.contains("not a scripted-expert config"), "{t}");
    let (ok, t) = hilewm(&["collect", "--episodes", "2", "--seed", "1", "--expert", "/nonexistent/expert.json", "--out", out.to_str().unwrap()]);
    assert!(!ok && t.contains("a JSON file, or inline JSON"), "{t}");
}

/// docs/reliability.md's rule: a single-file output replaces an existing file of its name
/// whole (never half-written), and is refused when it is one of the run's inputs.
#[test]
fn single_file_outputs_replace_whole_and_never_an_input() {
    let s = setup();
    let png = s.dir.join("state.png");
    let state = "100,100,200,200,0.5,0,0";
    for size in ["32", "48"] {
        let (ok, t) = hilewm(&["render", "--state", state, "--size", size, "--out", png.to_str().unwrap()]);
        assert!(ok, "{t}");
    }
    assert_eq!(image::image_dimensions(&png).unwrap(), (48, 48), "the second render replaced the first");
    let model = s.dir.join("random.safetensors");
    for seed in ["1", "2"] {
        let (ok, t) = hilewm(&["init-random", "--preset", "tiny", "--seed", seed, "--out", model.to_str().unwrap()]);
        assert!(ok, "{t}");
    }
    let (ok, t) = hilewm(&["forward", "--weights", &s.model, "--inputs", &s.model, "--out", &s.model]);
    assert!(!ok && t.contains("weights file"), "{t}");
}

#[test]
fn a_cause_is_said_once() {
    let (ok, t) = hilewm(&["inspect", "/nonexistent/model.safetensors"]);
    assert!(!ok, "{t}");
    let cause_lines: Vec<&str> = t.lines().skip_while(|l| !l.starts_with("Caused by")).skip(1).collect();
    let first = t.lines().next().unwrap_or("");
    for c in cause_lines.iter().map(|l| l.trim()).filter(|l| !l.is_empty()) {
        assert!(!first.contains(c), "the cause repeats the message: {t}");
    }
}
