//! Results a researcher can trust (issue 35): what a report says where it cannot draw a GIF,
//! and that a random model's rows get no paper number.
use super::reliability::{fresh, hilewm_env, setup, swept};

/// A report asked for a GIF of a bf16 cell on a machine that cannot re-run bf16 (here forced
/// with HILEWM_BF16=off, so the test holds on any CPU) says so in report.md instead of
/// linking a picture that is not there, and still writes the report.
#[test]
fn a_gif_this_machine_cannot_rerun_is_described_in_words() {
    let s = setup();
    let r = swept("bf16-cell.jsonl");
    // The header's and the cell's precision made bf16 (an f32 config leaves the field out).
    let text = std::fs::read_to_string(&r).unwrap().replace("\"precision\":\"f32\"", "\"precision\":\"bf16\"").replace("\"config\":{", "\"config\":{\"precision\":\"bf16\",");
    std::fs::write(&r, text).unwrap();
    let d = fresh("bf16-report");
    let args = ["report", r.to_str().unwrap(), "--out-dir", d.to_str().unwrap(), "--video", "pusht-d25-flat-h5-r5/flat/42:0", "--video-size", "32", "--weights", &s.model, "--dataset", &s.dataset, "--keep-videos"];
    let (ok, t) = hilewm_env(&args, &[("HILEWM_BF16", "off")]);
    assert!(ok, "{t}");
    assert!(t.contains(":0: no GIF, report.md says why"), "{t}");
    let md = std::fs::read_to_string(d.join("report.md")).unwrap();
    assert!(md.contains("No GIF: its cell ran in bf16") && !md.contains(".gif)"), "{md}");
    assert!(!std::fs::read_dir(&d).unwrap().any(|e| e.unwrap().file_name().to_string_lossy().ends_with(".gif")));
}

/// `init-random` marks its file, the results header's model fingerprint carries the mark, and
/// neither `eval`'s summary nor the report's table puts the paper's number beside a row on it;
/// the same config on an unmarked model (the parity fixture) is compared as before.
#[test]
fn rows_on_random_weights_get_no_paper_number() {
    let s = setup();
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/tiny/model.safetensors");
    let small = ["--set", "low.cem.samples=4", "--set", "low.cem.iterations=1", "--set", "low.cem.topk=2", "--set", "budget=2"];
    for (model, random) in [(s.model.as_str(), true), (fixture, false)] {
        let out = fresh(if random { "random-eval.jsonl" } else { "fixture-eval.jsonl" });
        let args = [&["eval", "--weights", model, "--dataset", &s.dataset, "--variant", "flat", "--preset", "pusht-d25", "--episodes", "1", "--threads", "1", "--out", out.to_str().unwrap()][..], &small].concat();
        let (ok, t) = hilewm_env(&args, &[]);
        assert!(ok, "{t}");
        let summary = t.lines().last().unwrap();
        assert_eq!(summary.contains("random weights (init-random): no paper number"), random, "{t}");
        assert!(summary.contains("(differs from the paper's preset: budget=2 low.cem.iterations=1 low.cem.samples=4 low.cem.topk=2") && !summary.contains("(paper "), "{t}");
        let header = std::fs::read_to_string(&out).unwrap().lines().next().unwrap().to_string();
        assert_eq!(header.contains("-random\""), random, "{header}");
        let d = fresh(if random { "random-report" } else { "fixture-report" });
        let (ok, t) = hilewm_env(&["report", out.to_str().unwrap(), "--out-dir", d.to_str().unwrap()], &[]);
        assert!(ok, "{t}");
        let md = std::fs::read_to_string(d.join("report.md")).unwrap();
        assert_eq!(md.contains("low.cem.topk=2; random weights (init-random): no paper number |"), random, "{md}");
    }
}
