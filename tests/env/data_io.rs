//! Dataset files: round trips, rejection of corrupt and truncated files, resumable collection.
use std::collections::HashMap;
use std::path::PathBuf;

use hilewm::data::{self, read_dataset, write_dataset, CollectOptions, Dataset};
use hilewm::env::pusht::expert::{expert_episode, ExpertConfig};
use hilewm::Error;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hilewm-data-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_file(&d);
    d
}

fn short() -> ExpertConfig {
    ExpertConfig { min_steps: 12, max_steps: 20, ..ExpertConfig::default() }
}

fn small_dataset(episodes: usize) -> Dataset {
    let mut ds = Dataset::default();
    for e in 0..episodes {
        ds.push_episode(e, &expert_episode(e as u64, &short()).unwrap());
    }
    ds
}

fn opts(episodes: usize, shard: usize, image_size: Option<usize>) -> CollectOptions {
    CollectOptions { episodes, seed: 9, image_size, shard_episodes: shard, expert: short(), progress: false }
}

#[test]
fn round_trip_with_and_without_frames() {
    let mut ds = small_dataset(3);
    ds.validate("test").unwrap();
    let p = tmp("rt.safetensors");
    write_dataset(&p, &ds, &HashMap::new()).unwrap();
    assert_eq!(read_dataset(&p).unwrap(), ds);
    let r = hilewm::env::pusht::Renderer::new(16).unwrap();
    let states: Vec<_> = (0..ds.rows()).map(|i| ds.state(i)).collect();
    ds.frames = Some(data::Frames { size: 16, data: r.render_batch(&states) });
    write_dataset(&p, &ds, &HashMap::new()).unwrap();
    let back = read_dataset(&p).unwrap();
    assert_eq!(back, ds);
    assert_eq!(back.frame(3).unwrap(), r.render(&ds.state(3)).as_slice());
    // No temp file is left beside the output.
    let dir = p.parent().unwrap();
    let stray = std::fs::read_dir(dir).unwrap().flatten().any(|e| e.file_name().to_string_lossy().contains("rt.safetensors.tmp"));
    assert!(!stray);
    std::fs::remove_file(&p).unwrap();
}

#[test]
fn truncated_and_corrupt_files_are_rejected() {
    let ds = small_dataset(2);
    let p = tmp("bad.safetensors");
    write_dataset(&p, &ds, &HashMap::new()).unwrap();
    let bytes = std::fs::read(&p).unwrap();

    std::fs::write(&p, &bytes[..bytes.len() - 100]).unwrap();
    let e = read_dataset(&p).unwrap_err();
    assert!(matches!(e, Error::Format { .. }) && e.to_string().contains("truncated"), "{e}");

    std::fs::write(&p, &bytes[..5]).unwrap();
    assert!(matches!(read_dataset(&p).unwrap_err(), Error::Format { .. }));

    let mut flipped = bytes.clone();
    let n = flipped.len();
    flipped[n - 40] ^= 0x10;
    std::fs::write(&p, &flipped).unwrap();
    let e = read_dataset(&p).unwrap_err();
    assert!(e.to_string().contains("checksum"), "{e}");

    std::fs::write(&p, b"definitely not safetensors").unwrap();
    let e = read_dataset(&p).err().unwrap().to_string();
    assert!(e.contains("bad.safetensors: not a complete safetensors file"), "{e}");
    assert!(matches!(read_dataset(&tmp("missing.safetensors")).unwrap_err(), Error::Io { .. }));
    std::fs::remove_file(&p).unwrap();
}

#[test]
fn wrong_shapes_and_broken_episodes_are_rejected() {
    let mut ds = small_dataset(2);
    ds.step_idx[3] = 7;
    let e = ds.validate("x").unwrap_err();
    assert!(e.to_string().contains("not step 3"), "{e}");
    let mut ds = small_dataset(2);
    ds.states.pop();
    let e = write_dataset(&tmp("never.safetensors"), &ds, &HashMap::new()).err().unwrap().to_string();
    assert!(e.contains("column lengths disagree"), "{e}");

    // A file with a state tensor of the wrong width.
    let n = 4usize;
    let st = vec![0u8; n * 6 * 4];
    let views = vec![("state".to_string(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![n, 6], &st).unwrap())];
    let meta = HashMap::from([("format".to_string(), "hilewm-pusht-dataset".to_string()), ("version".to_string(), "1".to_string()), (
        "checksum.state".to_string(),
        format!("{:016x}", hilewm::data::checksum(&st)),
    )]);
    let p = tmp("shape.safetensors");
    std::fs::write(&p, safetensors::serialize(views, Some(meta)).unwrap()).unwrap();
    let e = read_dataset(&p).unwrap_err();
    assert!(matches!(e, Error::Shape { .. }), "{e}");
    std::fs::remove_file(&p).unwrap();
}

#[test]
fn action_stats_skip_nan_rows_and_use_population_std() {
    let ds = Dataset {
        states: vec![1.0; 21],
        actions: vec![1.0, 2.0, 3.0, 4.0, f32::NAN, f32::NAN],
        episode_idx: vec![0; 3],
        step_idx: vec![0, 1, 2],
        ep_len: vec![3],
        ep_offset: vec![0],
        frames: None,
    };
    let s = ds.action_stats().unwrap();
    assert_eq!((s.mean, s.std), ([2.0, 3.0], [1.0, 1.0]));
}

#[test]
fn collect_folder_resumes_and_matches_a_single_file() {
    let dir = tmp("collect-dir");
    let r = data::collect(&dir, &opts(5, 2, Some(8))).unwrap();
    assert_eq!((r.shards_written, r.shards_reused), (3, 0));
    let full = read_dataset(&dir).unwrap();
    assert_eq!(full.episodes(), 5);
    assert_eq!(full.frames.as_ref().unwrap().size, 8);
    let one = tmp("collect-one.safetensors");
    data::collect(&one, &opts(5, 2, Some(8))).unwrap();
    assert_eq!(read_dataset(&one).unwrap(), full, "content does not depend on sharding");

    // An interrupted run: one shard lost, one truncated, no index yet.
    std::fs::remove_file(dir.join("index.json")).unwrap();
    let e = read_dataset(&dir).unwrap_err();
    assert!(e.to_string().contains("did not finish"), "{e}");
    std::fs::remove_file(dir.join("shard-00001.safetensors")).unwrap();
    let s2 = dir.join("shard-00002.safetensors");
    let b = std::fs::read(&s2).unwrap();
    std::fs::write(&s2, &b[..b.len() / 2]).unwrap();
    let r = data::collect(&dir, &opts(5, 2, Some(8))).unwrap();
    assert_eq!((r.shards_written, r.shards_reused), (2, 1));
    assert_eq!(read_dataset(&dir).unwrap(), full);

    let e = data::collect(&dir, &opts(6, 2, Some(8))).unwrap_err();
    assert!(e.to_string().contains("different parameters"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::remove_file(&one).unwrap();
}

/// The same data gives the same bytes (and so the same fingerprint in a results file's
/// identity): metadata is a hash map, whose order differs from one map to the next, and
/// writers put it in sorted order.
#[test]
fn identical_data_writes_identical_bytes() {
    let ds = small_dataset(3);
    let mut meta = HashMap::new();
    for k in 0..24 {
        meta.insert(format!("key{k}"), format!("value {k}"));
    }
    let (a, b) = (tmp("same-a.safetensors"), tmp("same-b.safetensors"));
    write_dataset(&a, &ds, &meta).unwrap();
    write_dataset(&b, &ds, &meta.clone().into_iter().collect()).unwrap();
    assert!(std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(), "two writes of one dataset differ");
    let mut f = hilewm::weights::TensorFile::new();
    f.insert("w", hilewm::weights::Entry::from_f32(vec![2], &[1.0, 2.0]));
    f.metadata = meta.clone();
    let (c, d) = (tmp("same-c.safetensors"), tmp("same-d.safetensors"));
    f.write(&c).unwrap();
    f.metadata = meta.into_iter().collect();
    f.write(&d).unwrap();
    assert!(std::fs::read(&c).unwrap() == std::fs::read(&d).unwrap(), "two writes of one tensor file differ");
    assert_eq!(hilewm::weights::TensorFile::read(&d).unwrap().metadata.len(), 24);
}

/// A folder's index may name only files of the folder itself: a shard elsewhere would be read
/// but left out of the folder's fingerprint (so results on other data would look alike).
#[test]
fn an_index_naming_shards_outside_its_folder_is_refused() {
    let dir = tmp("index-outside");
    data::collect(&dir, &opts(4, 2, None)).unwrap();
    let index_path = dir.join("index.json");
    let text = std::fs::read_to_string(&index_path).unwrap();
    for bad in ["../x.safetensors", "sub/shard-00000.safetensors", ".hidden.safetensors"] {
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["shards"][0] = bad.into();
        std::fs::write(&index_path, v.to_string()).unwrap();
        let e = read_dataset(&dir).unwrap_err().to_string();
        assert!(e.contains(&format!("shard {bad:?} is not a file name inside the folder")), "{bad}: {e}");
    }
    std::fs::write(&index_path, text).unwrap();
    assert_eq!(read_dataset(&dir).unwrap().episodes(), 4);
}

/// An expert noise beyond f32 is refused instead of recording infinite actions the env ran as
/// none.
#[test]
fn an_expert_noise_beyond_f32_is_refused() {
    let cfg = ExpertConfig { noise_std: 1e308, ..short() };
    let e = expert_episode(1, &cfg).unwrap_err().to_string();
    assert!(e.contains("noise_std 1e308") && e.contains("beyond f32"), "{e}");
    let e = data::collect(&tmp("huge-noise.safetensors"), &CollectOptions { expert: cfg, ..opts(2, 2, None) }).unwrap_err().to_string();
    assert!(e.contains("beyond f32"), "{e}");
}
