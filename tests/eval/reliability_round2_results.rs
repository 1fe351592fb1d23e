//! Reliability, second round (issue 33), class 2: no silent wrong result. A re-run for a video
//! uses the very files its records came from (or is refused), a shard plan splits its grid
//! into shards each cell once (or is refused), and a report counts the per-episode records,
//! refusing a record whose summary disagrees with them.
use super::reliability::{fresh, hilewm, setup, sweep, swept};
use std::path::{Path, PathBuf};

fn folder(name: &str) -> PathBuf {
    let d = fresh(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn lines(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p).unwrap().lines().map(String::from).collect()
}

/// The key of the first record of results file `r`.
fn first_key(r: &Path) -> String {
    let rec: serde_json::Value = serde_json::from_str(&lines(r)[1]).unwrap();
    rec["key"].as_str().unwrap().to_string()
}

fn report(r: &Path, dir: &Path, extra: &[&str]) -> (bool, String) {
    hilewm(&[&["report", r.to_str().unwrap(), "--out-dir", dir.to_str().unwrap()][..], extra].concat())
}

fn gifs(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).filter(|n| n.ends_with(".gif")).collect();
    v.sort();
    v
}

#[test]
fn a_rerun_must_use_the_files_its_records_came_from() {
    let s = setup();
    let r = swept("rerun.jsonl");
    let video = format!("{}:0", first_key(&r));
    let d = folder("rerun-report");
    // Another model, another dataset (same name length, other bytes), or the model left out:
    // each refused, naming the file and the header's fingerprint, before anything is written.
    let other_ds = s.dir.join("other-ds.safetensors");
    let mut bytes = std::fs::read(&s.dataset).unwrap();
    bytes.push(b' ');
    std::fs::write(&other_ds, bytes).unwrap();
    let cases: [(&[&str], &str); 3] = [
        (&["--weights", &s.other_model, "--dataset", &s.dataset], "tiny-other.safetensors"),
        (&["--weights", &s.model, "--dataset", other_ds.to_str().unwrap()], "other-ds.safetensors"),
        (&["--dataset", &s.dataset], "results header"),
    ];
    for (args, names) in cases {
        let (ok, t) = report(&r, &d, &[&["--video", &video, "--video-size", "32"][..], args].concat());
        assert!(!ok && t.contains(names) && t.contains("results header") && !t.contains("the re-run differs"), "{args:?}: {t}");
        assert!(std::fs::read_dir(&d).unwrap().next().is_none(), "{args:?} wrote files");
    }
    let (ok, t) = report(&r, &d, &["--video", &video, "--video-size", "32", "--weights", &s.model, "--dataset", &s.dataset]);
    assert!(ok && t.contains("(as recorded)"), "{t}");
    let first = gifs(&d);
    assert_eq!(first.len(), 1, "{first:?}");
    // The same cell key run with another model: its GIF is another file, never the kept one.
    let r2 = fresh("rerun-other.jsonl");
    let (ok, t) = sweep(&r2, &s.other_model, &[]);
    assert!(ok, "{t}");
    assert_eq!(first_key(&r2), first_key(&r), "one grid, one key");
    let (ok, t) = report(&r2, &d, &["--video", &video, "--video-size", "32", "--weights", &s.other_model, "--dataset", &s.dataset, "--keep-videos"]);
    assert!(ok && !t.contains("kept (") && t.contains("(as recorded)"), "{t}");
    assert_eq!(gifs(&d).len(), 2, "{:?}", gifs(&d));
    let (ok, t) = report(&r, &d, &["--video", &video, "--video-size", "32", "--weights", &s.model, "--dataset", &s.dataset, "--keep-videos"]);
    assert!(ok && t.contains(&format!("{}: kept", first[0])), "{t}");
}

/// A grid of three one-cell seeds, and its two-shard plan in a fresh run folder.
fn planned(name: &str) -> (PathBuf, PathBuf) {
    let s = setup();
    let grid = s.dir.join(format!("{name}.toml"));
    let text = std::fs::read_to_string(&s.grid).unwrap().replace("seeds = [42]", "seeds = [1, 2, 3]");
    std::fs::write(&grid, text).unwrap();
    let run = fresh(name);
    let (ok, t) = hilewm(&["slurm", grid.to_str().unwrap(), "--out", run.to_str().unwrap(), "--shards", "2", "--", "--weights", &s.model, "--dataset", &s.dataset]);
    assert!(ok, "{t}");
    (grid, run)
}

/// Edits `run`'s plan.json with `edit`.
fn edit_plan(run: &Path, edit: impl Fn(&mut serde_json::Value)) {
    let p = run.join("plan.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

#[test]
fn a_plan_must_hold_every_cell_of_its_grid_once() {
    let s = setup();
    let (grid, run) = planned("plan-cover");
    let shard = |i: &str| {
        let out = run.join(format!("shard-{i}.jsonl"));
        let plan = run.join("plan.json");
        hilewm(&["sweep", grid.to_str().unwrap(), "--plan", plan.to_str().unwrap(), "--shard", &format!("{i}/2"), "--out", out.to_str().unwrap(), "--weights", &s.model, "--dataset", &s.dataset, "--threads", "1", "--dry-run"])
    };
    let status = || hilewm(&["sweep-status", run.to_str().unwrap()]);
    let (ok, t) = shard("1");
    assert!(ok, "the plan as written runs: {t}");
    let original = std::fs::read_to_string(run.join("plan.json")).unwrap();
    let key = |v: &serde_json::Value, s: usize| v["shards"][s]["cells"][0]["key"].as_str().unwrap().to_string();
    let v: serde_json::Value = serde_json::from_str(&original).unwrap();
    let (k0, k1) = (key(&v, 0), key(&v, 1));
    // A cell of shard 0 copied into shard 1: it would run twice.
    edit_plan(&run, |v| {
        let c = v["shards"][0]["cells"][0].clone();
        v["shards"][1]["cells"].as_array_mut().unwrap().push(c);
    });
    for (ok, t) in [shard("1"), shard("0"), status()] {
        assert!(!ok && t.contains("in more than one shard") && t.contains(&format!("'{k0}' (shards [0, 1])")), "{t}");
    }
    // Shard 1 emptied: its cells would never run.
    std::fs::write(run.join("plan.json"), &original).unwrap();
    edit_plan(&run, |v| v["shards"][1]["cells"] = serde_json::json!([]));
    let (ok, t) = shard("1");
    assert!(!ok && t.contains("in no shard") && t.contains(&k1) && !t.contains("every cell of this shard"), "{t}");
    let (ok, t) = status();
    assert!(!ok && t.contains("have no cells") && t.contains("distinct cells, the plan's grid has 3"), "{t}");
    // A key that is no cell of the grid.
    std::fs::write(run.join("plan.json"), &original).unwrap();
    edit_plan(&run, |v| v["shards"][1]["cells"][0]["key"] = serde_json::json!("not-a-cell"));
    let (ok, t) = shard("0");
    assert!(!ok && t.contains("not cells of grid") && t.contains("'not-a-cell'") && t.contains(&k1), "{t}");
    std::fs::write(run.join("plan.json"), &original).unwrap();
    let (ok, t) = status();
    assert!(ok, "{t}");
}

#[test]
fn a_report_counts_the_episode_records_and_refuses_a_summary_that_disagrees() {
    let s = setup();
    let r = swept("summary.jsonl");
    let d = folder("summary-report");
    let (ok, t) = report(&r, &d, &[]);
    assert!(ok, "{t}");
    let csv = std::fs::read_to_string(d.join("cells.csv")).unwrap();
    let table = std::fs::read_to_string(d.join("report.md")).unwrap();
    let original = lines(&r);
    let key = first_key(&r);
    let edited = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut rec: serde_json::Value = serde_json::from_str(&original[1]).unwrap();
        edit(&mut rec);
        let mut l = original.clone();
        l[1] = serde_json::to_string(&rec).unwrap();
        std::fs::write(&r, l.join("\n") + "\n").unwrap();
    };
    // A summary's rate, first-success step and position error are not what a report shows.
    edited(&|v| {
        v["result"]["summary"]["success_rate"] = serde_json::json!(77.0);
        v["result"]["summary"]["mean_final_pos_error"] = serde_json::json!(0.5);
    });
    let (ok, t) = report(&r, &d, &[]);
    assert!(ok, "{t}");
    assert_eq!(std::fs::read_to_string(d.join("cells.csv")).unwrap(), csv);
    assert_eq!(std::fs::read_to_string(d.join("report.md")).unwrap(), table);
    // Counts that disagree with the records, or a record that contradicts itself: refused.
    let n = serde_json::from_str::<serde_json::Value>(&original[1]).unwrap()["result"]["summary"]["successes"].as_u64().unwrap();
    edited(&|v| v["result"]["summary"]["successes"] = serde_json::json!(n + 1));
    let (ok, t) = report(&r, &d, &[]);
    assert!(!ok && t.contains(&format!("record '{key}'")) && t.contains(&format!("says {} successes, its per-episode records hold {n}", n + 1)), "{t}");
    edited(&|v| v["result"]["summary"]["episodes"] = serde_json::json!(7));
    let (ok, t) = report(&r, &d, &[]);
    assert!(!ok && t.contains("says 7 episodes, its per-episode records are 2"), "{t}");
    edited(&|v| {
        let e = &mut v["result"]["records"][0];
        let ok = e["success"].as_bool().unwrap();
        e["success"] = serde_json::json!(!ok);
    });
    let (ok, t) = report(&r, &d, &[]);
    assert!(!ok && t.contains("episode 0 says success"), "{t}");
    // A sweep resuming the file refuses it as well (it reads records the same way).
    let (ok, t) = sweep(&r, &s.model, &[]);
    assert!(!ok && t.contains(&format!("record '{key}'")), "{t}");
}
