//! Sizes that drive an allocation are checked before it: a corrupt config's layer counts or
//! image size, and the flags that size a benchmark or a collection, give a clear error naming
//! the field or flag (never an allocation abort, exit 134, or gigabytes taken first).
use hilewm::model::load::LoadedWeights;
use hilewm::weights::TensorFile;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    // Cleared once per process: a recycled process id may find an earlier run's files here.
    static FRESH: std::sync::Once = std::sync::Once::new();
    let dir = std::env::temp_dir().join(format!("hilewm-memory-bounds-{}", std::process::id()));
    FRESH.call_once(|| {
        let _ = std::fs::remove_dir_all(&dir);
    });
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The tiny fixture with `edit` applied to its config JSON, written to `name`.
fn with_config(name: &str, edit: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny/model.safetensors");
    let mut f = TensorFile::read(&src).unwrap();
    let mut cfg: serde_json::Value = serde_json::from_str(&f.metadata["config"]).unwrap();
    edit(&mut cfg);
    f.metadata.insert("config".into(), cfg.to_string());
    let out = tmp(name);
    f.write(&out).unwrap();
    out
}

/// Runs the binary; returns (exit code, stderr).
fn hilewm(args: &[&str]) -> (i32, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).env("RUST_BACKTRACE", "0").output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn layer_counts_beyond_the_files_tensors_are_refused_before_the_tensor_list_is_built() {
    for (field, edit) in [
        ("predictor.depth = 100000", Box::new(|c: &mut serde_json::Value| c["low_predictor"]["depth"] = 100_000u64.into()) as Box<dyn FnOnce(&mut serde_json::Value)>),
        ("encoder.num_hidden_layers = 100000", Box::new(|c| c["encoder"]["num_hidden_layers"] = 100_000u64.into())),
        ("latent_action_encoder.num_layers = 100000", Box::new(|c| c["latent_action_encoder"]["num_layers"] = 100_000u64.into())),
        ("high_predictor.depth = 100000", Box::new(|c| c["high_predictor"]["depth"] = 100_000u64.into())),
    ] {
        let path = with_config(&format!("{}.safetensors", field.split(' ').next().unwrap()), edit);
        let e = LoadedWeights::load(&path).err().expect("refused").to_string();
        assert!(e.contains(field) && e.contains("more layers than the file has tensors"), "{e}");
        let (code, err) = hilewm(&["inspect", path.to_str().unwrap()]);
        assert!(code == 1 && err.contains(field), "inspect: exit {code}: {err}");
    }
}

#[test]
fn an_image_size_past_the_frame_arithmetic_is_refused() {
    let path = with_config("huge-image.safetensors", |c| c["encoder"]["image_size"] = (7u64 << 32).into());
    let e = LoadedWeights::load(&path).err().expect("refused").to_string();
    assert!(e.contains("config sizes larger than 1048576: encoder.image_size = 30064771072"), "{e}");
    let path = with_config("big-image.safetensors", |c| c["encoder"]["image_size"] = 8190u64.into());
    let e = LoadedWeights::load(&path).err().expect("refused").to_string();
    assert!(e.contains("image_size 8190 is larger than 4096"), "{e}");
    // Any size past 2^20 is refused before shapes are computed from it (they would overflow).
    let path = with_config("huge-scale.safetensors", |c| c["action_encoder"]["mlp_scale"] = u64::MAX.into());
    let e = LoadedWeights::load(&path).err().expect("refused").to_string();
    assert!(e.contains("config sizes larger than 1048576: action_encoder.mlp_scale = 18446744073709551615"), "{e}");
}

#[test]
fn benchmark_and_collection_sizes_are_checked_against_memory_first() {
    let huge = "99999999999";
    for (args, what) in [
        (vec!["bench", "--preset", "tiny", "--envs", huge, "--samples", "10", "--iterations", "1", "--images", "1", "--threads", "1"], format!("--envs {huge}")),
        (vec!["bench", "--preset", "tiny", "--envs", "1", "--samples", huge, "--iterations", "1", "--images", "1", "--threads", "1"], format!("--samples {huge}")),
        (vec!["bench", "--preset", "tiny", "--envs", "1", "--samples", "10", "--iterations", "1", "--images", huge, "--threads", "1"], format!("--images {huge}")),
    ] {
        let (code, err) = hilewm(&args);
        assert!(code == 1 && err.contains("would need about") && err.contains(&what), "{args:?}: exit {code}: {err}");
    }
    let out = tmp("big.safetensors");
    let (code, err) = hilewm(&["collect", "--episodes", huge, "--seed", "1", "--out", out.to_str().unwrap()]);
    assert!(code == 1 && err.contains("would need about") && err.contains(&format!("{huge} episodes in one file")), "exit {code}: {err}");
    assert!(!out.exists());
    let expert = tmp("long-expert.json");
    std::fs::write(&expert, r#"{"min_steps": 50, "max_steps": 100000000}"#).unwrap();
    let (code, err) = hilewm(&["collect", "--episodes", "2", "--seed", "1", "--image-size", "64", "--expert", expert.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(code == 1 && err.contains("expert max_steps = 100000000"), "exit {code}: {err}");
}
