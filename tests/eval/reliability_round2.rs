//! Reliability, second round (issue 33, classes 1, 3, 5 and 6), each tested as a class:
//! every value that reaches a generated script is validated or quoted; finished work survives
//! a missing newline, a stop between seeds and SIGHUP; outputs stay atomic when the disk fills
//! up or a name is long; messages name the value at fault, and a closed pipe ends a run quietly.
use super::reliability::{eval, fresh, hilewm, setup, sweep, swept};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_hilewm");

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

/// A fresh empty folder.
fn folder(name: &str) -> PathBuf {
    let d = fresh(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn lines(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p).unwrap().lines().map(String::from).collect()
}

// 1. Nothing reaches a generated script unvalidated or unquoted.

fn slurm(args: &[&str]) -> (bool, String) {
    hilewm(&[&["slurm"][..], args].concat())
}

/// Every file whose name contains `INJECTED` under `dir`.
fn injected(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.file_name().unwrap().to_string_lossy() == "INJECTED" {
            found.push(p.clone());
        }
        if p.is_dir() {
            found.extend(injected(&p));
        }
    }
    found
}

#[test]
fn hostile_values_never_reach_a_generated_script_as_commands() {
    let s = setup();
    let dir = folder("slurm injection");
    // A model file whose name holds a newline and command substitutions: legal, and quoted.
    let model = dir.join("m $(touch INJECTED) `touch INJECTED`\ntouch INJECTED #.safetensors");
    std::fs::copy(&s.model, &model).unwrap();
    let model = model.to_str().unwrap().to_string();
    let out = dir.join("run 5 \"%x\" $(touch INJECTED)");
    let stub = dir.join("stub hilewm");
    std::fs::write(&stub, "#!/bin/bash\nprintf '%s\\0' \"$@\" > \"$STUB_ARGS\"\n").unwrap();
    Command::new("chmod").arg("755").arg(&stub).status().unwrap();
    let base = [&s.grid, "--out", out.to_str().unwrap(), "--shards", "1"];
    let with_stub = ["--hilewm", stub.to_str().unwrap()];
    let after = ["--", "--weights", model.as_str(), "--dataset", &s.dataset];

    // Values sbatch would misread are refused before anything is written.
    for (bad, names_it) in [
        (&["--job-name", "x\nid"][..], "--job-name"),
        (&["--job-name", "a b"], "--job-name"),
        (&["--cpus", "0"], "--cpus 0"),
        (&["--mem", ""], "--mem"),
        (&["--partition", ""], "--partition"),
        (&["--time", "banana"], "--time \"banana\""),
        (&["--time", "1:00:00", "--warn-seconds", "99999999"], "--warn-seconds 99999999"),
        (&["--sbatch=--account=a\ntouch INJECTED"], "--sbatch"),
        (&["--hilewm", "/nope"], "--hilewm /nope"),
    ] {
        let binary: &[&str] = if bad[0] == "--hilewm" { &[] } else { &with_stub };
        let (ok, t) = slurm(&[&base[..], binary, bad, &after].concat());
        assert!(!ok && t.contains(names_it), "{bad:?}: {t}");
        assert!(!out.join("plan.json").exists() && !out.join("sweep.sbatch").exists(), "{bad:?} left files: {t}");
    }
    // A grid name with a newline is refused as a grid name.
    let grid = dir.join("hostile.toml");
    std::fs::write(&grid, std::fs::read_to_string(&s.grid).unwrap().replace("name = \"one\"", "name = \"x\\ntouch INJECTED #\"")).unwrap();
    let (ok, t) = slurm(&[grid.to_str().unwrap(), "--out", out.to_str().unwrap(), "--shards", "1", "--", "--weights", &model, "--dataset", &s.dataset]);
    assert!(!ok && t.contains("grid name"), "{t}");

    // Accepted: the run after the refused ones is written in the same folder.
    let (ok, t) = slurm(&[&base[..], &with_stub, &["--job-name", "j", "--time", "1:00:00", "--warn-seconds", "60", "--mem", "2G"], &after].concat());
    assert!(ok, "{t}");
    let script_path = out.join("sweep.sbatch");
    let script = std::fs::read_to_string(&script_path).unwrap();
    // Every #SBATCH line before the first command; no line is a command someone injected.
    let first_command = script.lines().position(|l| !l.starts_with('#') && !l.trim().is_empty()).unwrap();
    let sbatch: Vec<usize> = script.lines().enumerate().filter(|(_, l)| l.starts_with("#SBATCH")).map(|(i, _)| i).collect();
    assert!(sbatch.len() >= 8 && sbatch.iter().all(|&i| i < first_command), "{script}");
    assert!(!script.lines().any(|l| l.trim_start().starts_with("touch")), "{script}");
    let dir_c = out.canonicalize().unwrap().display().to_string();
    let want = format!("#SBATCH --output=\"{}/logs/shard-%a.log\"", dir_c.replace('%', "%%").replace('\\', "\\\\").replace('"', "\\\""));
    assert!(script.lines().any(|l| l == want), "missing {want} in\n{script}");
    assert!(Command::new("bash").arg("-n").arg(&script_path).status().unwrap().success(), "{script}");
    // Run as an array task would: the stub receives the hostile values as single arguments,
    // and nothing else ran.
    let cwd = folder("slurm injection cwd");
    let args_file = dir.join("args");
    let o = Command::new("bash").arg(&script_path).current_dir(&cwd).env("SLURM_ARRAY_TASK_ID", "0").env("STUB_ARGS", &args_file).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got: Vec<String> = std::fs::read_to_string(&args_file).unwrap().split('\0').filter(|a| !a.is_empty()).map(String::from).collect();
    let at = |flag: &str| got.iter().position(|a| a == flag).map(|i| got[i + 1].clone());
    assert_eq!(got[0], "sweep");
    assert_eq!(at("--weights").as_deref(), Some(model.as_str()));
    assert_eq!(at("--out"), Some(format!("{dir_c}/shard-0.jsonl")));
    assert_eq!(at("--shard").as_deref(), Some("0/1"));
    assert_eq!(injected(&dir), Vec::<PathBuf>::new());
    assert_eq!(injected(&cwd), Vec::<PathBuf>::new());
}

#[test]
fn a_failed_submission_leaves_no_plan_to_block_the_corrected_rerun() {
    let s = setup();
    let out = fresh("slurm-resubmit");
    // An sbatch that refuses the job (a wrong partition, say), first on PATH.
    let bin = folder("slurm-fake-bin");
    std::fs::write(bin.join("sbatch"), "#!/bin/sh\necho 'sbatch: error: invalid partition specified' >&2\nexit 1\n").unwrap();
    Command::new("chmod").arg("755").arg(bin.join("sbatch")).status().unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let o = Command::new(BIN)
        .args(["slurm", &s.grid, "--out", out.to_str().unwrap(), "--shards", "1", "--partition", "nope", "--submit", "--", "--weights", &s.model, "--dataset", &s.dataset])
        .env("PATH", &path)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("invalid partition"), "{err}");
    assert!(!out.join("plan.json").exists() && !out.join("sweep.sbatch").exists(), "{:?}", names(&out));
    // The corrected run, with other options and so another plan, is not blocked.
    let (ok, t) = slurm(&[&s.grid, "--out", out.to_str().unwrap(), "--shards", "1", "--", "--weights", &s.other_model, "--dataset", &s.dataset, "--set", "low.cem.samples=16"]);
    assert!(ok, "{t}");
}

// 3. Finished work is never lost.

/// Small CEM settings for a fast eval.
const FAST: [&str; 6] = ["--set", "low.cem.samples=8", "--set", "low.cem.iterations=1", "--set", "low.cem.topk=2"];

#[test]
fn a_whole_last_record_without_its_newline_is_kept_not_rerun() {
    let s = setup();
    let out = swept("unended.jsonl");
    let whole = std::fs::read(&out).unwrap();
    std::fs::write(&out, &whole[..whole.len() - 1]).unwrap();
    let (ok, t) = sweep(&out, &s.model, &[]);
    assert!(ok && t.contains("nothing to run") && !t.contains("cut off"), "{t}");
    assert_eq!(std::fs::read(&out).unwrap(), whole, "the newline is added, the record kept as it was");
    // eval --out: the same file format, the same rule.
    let r = fresh("unended-eval.jsonl");
    let (ok, t) = eval(&[&["--seeds", "1,2", "--out", r.to_str().unwrap()][..], &FAST].concat());
    assert!(ok, "{t}");
    let whole = std::fs::read(&r).unwrap();
    std::fs::write(&r, &whole[..whole.len() - 1]).unwrap();
    let (ok, t) = eval(&[&["--seeds", "1,2", "--out", r.to_str().unwrap()][..], &FAST].concat());
    assert!(ok && t.contains("seed 2: already in"), "{t}");
    assert_eq!(std::fs::read(&r).unwrap(), whole);
}

#[test]
fn recordings_are_written_per_seed_and_a_rerun_resumes_them() {
    let run = |seeds: &str, out: &Path, rec: &Path| eval(&[&["--seeds", seeds, "--out", out.to_str().unwrap(), "--record-episodes", rec.to_str().unwrap()][..], &FAST].concat());
    let (one, one_rec) = (fresh("rec-one.jsonl"), fresh("rec-one.safetensors"));
    let (ok, t) = run("1", &one, &one_rec);
    assert!(ok, "{t}");
    let (both, both_rec) = (fresh("rec-both.jsonl"), fresh("rec-both.safetensors"));
    let (ok, t) = run("1,2", &both, &both_rec);
    assert!(ok, "{t}");
    // Seed 1's recording is on disk before seed 2 runs.
    let written = t.find("2 executed episodes").expect("written after seed 1");
    assert!(written < t.find("seed 2: success").unwrap(), "{t}");
    // A run stopped after seed 1: its results and recording as they were then.
    let (stopped, stopped_rec) = (fresh("rec-stopped.jsonl"), fresh("rec-stopped.safetensors"));
    std::fs::write(&stopped, lines(&both)[..2].join("\n") + "\n").unwrap();
    std::fs::copy(&one_rec, &stopped_rec).unwrap();
    let (ok, t) = run("1,2", &stopped, &stopped_rec);
    assert!(ok && t.contains("seed 1: already in"), "{t}");
    assert_eq!(lines(&stopped).len(), 3);
    let (a, b) = (hilewm::data::read_dataset(&stopped_rec).unwrap(), hilewm::data::read_dataset(&both_rec).unwrap());
    assert!(a == b && a.episodes() == 4, "the resumed recording is the uninterrupted one");
    // Seeds already in --out without their recording still cannot be recorded.
    let (ok, t) = run("1,2", &stopped, &fresh("rec-none.safetensors"));
    assert!(!ok && t.contains("cannot be recorded"), "{t}");
}

#[test]
fn sighup_stops_a_sweep_as_cleanly_as_sigterm() {
    let s = setup();
    let out = fresh("sighup.jsonl");
    let marker = PathBuf::from(format!("{}.inflight", out.display()));
    let args = ["sweep", &s.grid, "--weights", &s.model, "--dataset", &s.dataset, "--threads", "1", "--episodes", "20", "--set", "low.cem.samples=256", "--out", out.to_str().unwrap()];
    let child = Command::new(BIN).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    // Wait (bounded) for the cell in flight.
    let t = std::time::Instant::now();
    while !marker.exists() {
        assert!(t.elapsed().as_secs() < 300, "no cell in flight");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(Command::new("kill").args(["-HUP", &child.id().to_string()]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(129), "{err}");
    assert!(err.contains("SIGHUP: abandoned cell"), "{err}");
    let left: Vec<String> = names(out.parent().unwrap()).into_iter().filter(|n| n.contains("sighup.jsonl.")).collect();
    assert_eq!(left, Vec::<String>::new(), "no marker or temporary left");
}

// 5. Atomic outputs stay atomic on a full disk and with long names.

/// Runs hilewm with a file size limit of `kib` KiB (writes beyond it fail with EFBIG, as on a
/// full disk; SIGXFSZ is ignored so the write returns the error).
fn limited(kib: u32, args: &[&str]) -> (bool, String) {
    let o = Command::new("bash").args(["-c", "trap '' XFSZ; ulimit -f \"$1\"; shift; exec \"$@\"", "bash", &kib.to_string(), BIN]).args(args).env("RUST_BACKTRACE", "0").output().unwrap();
    (o.status.success(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

/// A failed write: an error naming the user's file, the old file untouched, no temporary.
fn assert_failed_cleanly(dir: &Path, target: &str, (ok, t): (bool, String)) {
    assert!(!ok && t.contains(target) && !t.contains("panicked"), "{t}");
    assert_eq!(std::fs::read(dir.join(target)).unwrap(), b"old", "{t}");
    assert_eq!(names(dir).into_iter().filter(|n| n.contains("partial")).collect::<Vec<_>>(), Vec::<String>::new(), "{t}");
}

#[test]
fn a_write_that_runs_out_of_space_leaves_the_old_file_and_no_temporary() {
    let d = folder("full-disk");
    let path = |n: &str| d.join(n).to_str().unwrap().to_string();
    for n in ["x.png", "m.safetensors"] {
        std::fs::write(d.join(n), b"old").unwrap();
    }
    let state = "200,200,300,300,0.5,0,0";
    // A PNG below the write buffer fails in the commit's flush; a model above it in the write.
    assert_failed_cleanly(&d, "x.png", limited(1, &["render", "--state", state, "--out", &path("x.png")]));
    assert_failed_cleanly(&d, "m.safetensors", limited(16, &["init-random", "--preset", "tiny", "--out", &path("m.safetensors")]));
    // The same on a real 2 MiB tmpfs, filled up, where mounting one is allowed.
    let mnt = folder("tmpfs");
    let mounted = Command::new("mount").args(["-t", "tmpfs", "-o", "size=2m", "tmpfs"]).arg(&mnt).stderr(Stdio::null()).status().is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("SKIPPED (loudly): cannot mount a tmpfs here (needs root); the full-disk case ran through the file size limit only");
        return;
    }
    std::fs::write(mnt.join("x.png"), b"old").unwrap();
    let _ = Command::new("dd").args(["if=/dev/zero", "bs=64k"]).arg(format!("of={}", mnt.join("filler").display())).stderr(Stdio::null()).status();
    let r = hilewm(&["render", "--state", state, "--out", mnt.join("x.png").to_str().unwrap()]);
    let listing = names(&mnt);
    Command::new("umount").arg(&mnt).status().unwrap();
    assert!(!r.0 && r.1.contains("x.png") && r.1.contains("No space left"), "{}", r.1);
    assert_eq!(listing, vec!["filler", "x.png"], "{}", r.1);
}

#[test]
fn a_legal_250_byte_name_works_and_leaves_only_itself() {
    let s = setup();
    let d = folder("long-names");
    let png = format!("{}.png", "p".repeat(246));
    let (ok, t) = hilewm(&["render", "--state", "200,200,300,300,0.5,0,0", "--out", d.join(&png).to_str().unwrap()]);
    assert!(ok, "{t}");
    let results = format!("{}.jsonl", "r".repeat(244));
    let (ok, t) = sweep(&d.join(&results), &s.model, &[]);
    assert!(ok, "{t}");
    assert_eq!(names(&d), vec![png, results], "no lock, marker or temporary left after success");
}

#[test]
fn report_md_is_written_only_after_its_gifs() {
    let s = setup();
    let r = swept("video.jsonl");
    let rec: serde_json::Value = serde_json::from_str(&lines(&r)[1]).unwrap();
    let video = format!("{}:0", rec["key"].as_str().unwrap());
    let d = folder("video-report");
    // The re-run fails (its dataset is missing): no report.md links GIFs that do not exist.
    let (ok, t) = hilewm(&["report", r.to_str().unwrap(), "--out-dir", d.to_str().unwrap(), "--video", &video, "--weights", &s.model, "--dataset", "/nonexistent/ds.safetensors"]);
    assert!(!ok, "{t}");
    assert!(!names(&d).iter().any(|n| n.ends_with(".md") || n.contains("partial")), "{:?}: {t}", names(&d));
}

// 6. Messages name the value at fault; a closed pipe ends a run quietly.

#[test]
fn messages_name_the_value_at_fault() {
    let d = folder("messages");
    let grid = d.join("bad.toml");
    std::fs::write(&grid, "name = \"a\"\n[[cell]]\npreset = 3 4\n").unwrap();
    let (ok, t) = hilewm(&["sweep", grid.to_str().unwrap(), "--dry-run"]);
    assert!(!ok && t.contains("line 3, column"), "{t}");
    let (ok, t) = hilewm(&["render", "--state", "1,2,nan,4,5,6,7", "--out", d.join("x.png").to_str().unwrap()]);
    assert!(!ok && t.contains("value 3 (block_x) is NaN"), "{t}");
    for v in ["18446744073709551615", "-99999999999999999999"] {
        let (ok, t) = eval(&["--set", &format!("budget={v}"), "--dry-run"]);
        assert!(!ok && t.contains(&format!("{v} is out of range")) && !t.contains("invalid type"), "{t}");
    }
    // --expert: named fields only, and every range refused reversed alike.
    let expert = |json: &str| {
        let p = d.join("e.json");
        std::fs::write(&p, json).unwrap();
        hilewm(&["collect", "--episodes", "1", "--expert", p.to_str().unwrap(), "--out", d.join("c.safetensors").to_str().unwrap()])
    };
    let (ok, t) = expert("[50, 250, 0.05]");
    assert!(!ok && t.contains("JSON object of named fields"), "{t}");
    for field in ["push_steps", "explore_steps"] {
        let (ok, t) = expert(&format!("{{\"{field}\": [30, 8]}}"));
        assert!(!ok && t.contains(&format!("{field} range [30, 8] is reversed")), "{t}");
    }
    let (ok, t) = expert("{\"min_steps\": 90, \"max_steps\": 60}");
    assert!(!ok && t.contains("range [90, 60] is reversed"), "{t}");
    assert!(!d.join("c.safetensors").exists());
}

#[test]
fn a_closed_pipe_ends_a_run_quietly() {
    let s = setup();
    for args in [&["eval", "--list-presets"][..], &["inspect", &s.model], &["sweep", &s.grid, "--dry-run"]] {
        // The reader is gone before the first write: every write meets a closed pipe.
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let o = Command::new(BIN).args(args).stdout(writer).stderr(Stdio::piped()).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(141), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}
