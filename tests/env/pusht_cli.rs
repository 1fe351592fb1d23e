//! The env subcommands end to end: sim, render, collect, replay, expert-stats.
use std::path::PathBuf;
use std::process::Command;

use hilewm::env::pusht::{PushT, State};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("hilewm-cli-test-{}-{name}", std::process::id()))
}

fn hilewm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).output().expect("run hilewm")
}

#[test]
fn sim_replays_actions_like_the_library() {
    let acts: Vec<f32> = vec![0.3, 0.1, -0.2, 0.5, 0.0, 0.0, 1.0, -1.0];
    let bytes: Vec<u8> = bytemuck::cast_slice(&acts).to_vec();
    let view = TensorView::new(Dtype::F32, vec![4, 2], &bytes).unwrap();
    let a = tmp("acts.safetensors");
    std::fs::write(&a, safetensors::serialize([("actions", view)], None).unwrap()).unwrap();
    let out = tmp("sim.safetensors");
    let st = "200,300,250,250,0.7,10,-5";
    let o = hilewm(&["sim", "--state", st, "--actions", a.to_str().unwrap(), "--out", out.to_str().unwrap(), "--frames", "16"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let file = std::fs::read(&out).unwrap();
    let t = SafeTensors::deserialize(&file).unwrap();
    let states = t.tensor("states").unwrap();
    assert_eq!(states.shape(), &[5, 7]);
    assert_eq!(t.tensor("frames").unwrap().shape(), &[5, 16, 16, 3]);
    let got: Vec<f64> = states.data().chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap())).collect();
    let mut env = PushT::new();
    env.set_state(&State([200.0, 300.0, 250.0, 250.0, 0.7, 10.0, -5.0]));
    let mut want = vec![env.state()];
    for a in acts.chunks_exact(2) {
        want.push(env.step([a[0], a[1]]));
    }
    let want: Vec<f64> = want.iter().flat_map(|s| s.0).collect();
    assert_eq!(got, want);
    for p in [a, out] {
        std::fs::remove_file(p).unwrap();
    }
}

#[test]
fn render_writes_a_png_and_bad_states_are_refused() {
    let out = tmp("frame.png");
    let o = hilewm(&["render", "--state", "256,400,256,300,-0.5,0,0", "--size", "32", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(image::open(&out).unwrap().to_rgb8().dimensions(), (32, 32));
    std::fs::remove_file(&out).unwrap();
    let o = hilewm(&["render", "--state", "1,2,3", "--out", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--state needs 7"));
}

#[test]
fn collect_then_replay_and_expert_stats() {
    let ds = tmp("ds.safetensors");
    let o = hilewm(&["collect", "--episodes", "2", "--seed", "3", "--out", ds.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let gif = tmp("ep.gif");
    let o = hilewm(&["replay", ds.to_str().unwrap(), "--episode", "1", "--size", "32", "--out", gif.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::metadata(&gif).unwrap().len() > 100);
    let o = hilewm(&["replay", ds.to_str().unwrap(), "--episode", "2", "--out", gif.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("out of range"));
    let o = hilewm(&["expert-stats", "--episodes", "3", "--offsets", "5,10"]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("| 10 |"));
    for p in [ds, gif] {
        std::fs::remove_file(p).unwrap();
    }
}

#[test]
fn collect_takes_the_expert_from_json_and_names_a_bad_file() {
    let cfg = tmp("expert.json");
    let ds = tmp("explore.safetensors");
    std::fs::write(&cfg, r#"{"explore": 1.0, "min_steps": 30, "max_steps": 40}"#).unwrap();
    let o = hilewm(&["collect", "--episodes", "2", "--seed", "3", "--expert", cfg.to_str().unwrap(), "--out", ds.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let d = hilewm::data::read_dataset(&ds).unwrap();
    assert!(d.ep_len.iter().all(|l| (31..=41).contains(l)), "{:?}", d.ep_len);
    for (text, want) in [(r#"{"explore": 1.0, "speed": 2}"#, "unknown field `speed`"), (r#"{"explore": 2.0}"#, "explore must be a probability")] {
        std::fs::write(&cfg, text).unwrap();
        let o = hilewm(&["expert-stats", "--episodes", "2", "--expert", cfg.to_str().unwrap()]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(want), "{text}: {e}");
    }
    let o = hilewm(&["expert-stats", "--episodes", "2", "--expert", "/nonexistent/expert.json"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--expert /nonexistent/expert.json"));
    for p in [cfg, ds] {
        std::fs::remove_file(p).unwrap();
    }
}
