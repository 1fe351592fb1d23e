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
