//! Progress in logs: where stderr is not a terminal (as here, a pipe) the runs write plain
//! progress lines with an ETA every HILEWM_PROGRESS_SECONDS (0: at every step).
use super::reliability::{hilewm_env, setup};

#[test]
fn eval_and_sweep_write_plain_progress_lines_when_not_on_a_terminal() {
    let s = setup();
    let args = ["eval", "--weights", &s.model, "--dataset", &s.dataset, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "2", "--threads", "1",
        "--set", "low.cem.samples=8", "--set", "low.cem.iterations=1", "--set", "low.cem.topk=2"];
    let (ok, t) = hilewm_env(&args, &[("HILEWM_PROGRESS_SECONDS", "0")]);
    assert!(ok, "{t}");
    let lines: Vec<&str> = t.lines().filter(|l| l.starts_with("flat pusht-d25 seed 42: ") && l.contains("/50 steps (")).collect();
    assert!(!lines.is_empty() && lines.iter().all(|l| l.contains("elapsed, eta ") && l.contains("success ")), "{t}");
    assert!(lines.iter().any(|l| l.contains(" 1/50 steps (2 %)")), "{t}");
    let out = s.dir.join("progress-sweep.jsonl");
    let _ = std::fs::remove_file(&out);
    let (ok, t) = hilewm_env(&["sweep", &s.grid, "--weights", &s.model, "--dataset", &s.dataset, "--threads", "1", "--out", out.to_str().unwrap()], &[("HILEWM_PROGRESS_SECONDS", "0")]);
    assert!(ok && t.lines().any(|l| l.starts_with("[1/1] ") && l.contains(" steps (") && l.contains("eta ")), "{t}");
    let (ok, t) = hilewm_env(&args, &[("HILEWM_PROGRESS_SECONDS", "soon")]);
    assert!(!ok && t.contains("HILEWM_PROGRESS_SECONDS=\"soon\": expected seconds"), "{t}");
}
