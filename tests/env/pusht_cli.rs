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
    // One 32 px frame per state of episode 1, each the renderer's frame of that state (up to
    // the GIF's palette: the scene has few colours, so within a level or two per channel).
    let data = hilewm::data::read_dataset(&ds).unwrap();
    let (off, len) = (data.ep_offset[1], data.ep_len[1]);
    let frames = image::AnimationDecoder::into_frames(image::codecs::gif::GifDecoder::new(std::io::BufReader::new(std::fs::File::open(&gif).unwrap())).unwrap()).collect_frames().unwrap();
    assert_eq!(frames.len(), len, "one frame per state");
    let r = hilewm::env::pusht::Renderer::new(32).unwrap();
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.buffer().dimensions(), (32, 32));
        let want = r.render(&data.state(off + i));
        let worst = f.buffer().pixels().flat_map(|p| p.0[..3].to_vec()).zip(&want).map(|(g, w)| (g as i32 - *w as i32).abs()).max().unwrap();
        assert!(worst <= 8, "frame {i}: a pixel is {worst} levels off the rendered state");
    }
    let o = hilewm(&["replay", ds.to_str().unwrap(), "--episode", "2", "--out", gif.to_str().unwrap()]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("episode 2 out of range (the dataset has 2)"), "{e}");
    // expert-stats: one row per offset, the statistics of the same expert episodes computed by
    // the library (pairs = every start d rows before an episode's end).
    let o = hilewm(&["expert-stats", "--episodes", "3", "--offsets", "5,10"]);
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    use hilewm::env::pusht::expert::{expert_episode, offset_stats, ExpertConfig};
    let eps: Vec<Vec<State>> = (0..3).map(|e| expert_episode(hilewm::data::episode_seed(0, e), &ExpertConfig::default()).unwrap().states).collect();
    let refs: Vec<&[State]> = eps.iter().map(|e| e.as_slice()).collect();
    for d in [5, 10] {
        let st = offset_stats(&refs, d).unwrap();
        assert_eq!(st.pairs, eps.iter().map(|e| e.len().saturating_sub(d)).sum::<usize>());
        assert!(st.disp_median <= st.disp_p90 && st.rot_median_deg <= st.rot_p90_deg);
        let row = format!("| {d} | {} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} / {:.1} | {:.1} % |", st.pairs, st.disp_mean, st.disp_median, st.disp_p90, st.rot_mean_deg, st.rot_median_deg, st.rot_p90_deg, 100.0 * st.already_success);
        assert!(out.lines().any(|l| l == row), "no row {row} in\n{out}");
    }
    // No episode, or an offset longer than every episode: an error, not a table of NaN.
    let o = hilewm(&["expert-stats", "--episodes", "0"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("--episodes 0: expert-stats needs at least one episode"), "{e}");
    let o = hilewm(&["expert-stats", "--episodes", "1", "--offsets", "100000"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("offset 100000: no start has a state 100000 steps after it"), "{e}");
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
