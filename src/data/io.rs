//! Dataset files: safetensors with a checksum per tensor in the metadata, written atomically
//! (temp file in the same folder, fsync, rename), validated on read.
use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use super::dataset::{Dataset, Frames};
use crate::{Error, Result};

pub const FORMAT: &str = "hilewm-pusht-dataset";
pub const VERSION: &str = "1";

pub use crate::outfile::{checksum, write_atomic};

fn i64_bytes(v: &[usize]) -> Vec<u8> {
    v.iter().flat_map(|x| (*x as i64).to_le_bytes()).collect()
}

/// Serialises a dataset (validated first) with `extra` metadata entries.
pub fn dataset_bytes(ds: &Dataset, extra: &HashMap<String, String>) -> Result<Vec<u8>> {
    ds.validate("dataset to write")?;
    let n = ds.rows();
    let stats = ds.action_stats().ok();
    let mean: Vec<f32> = stats.map_or(vec![f32::NAN; 2], |s| s.mean.to_vec());
    let std: Vec<f32> = stats.map_or(vec![f32::NAN; 2], |s| s.std.to_vec());
    use std::borrow::Cow;
    /// Name, dtype, shape and bytes of one stored tensor.
    type Column<'a> = (&'static str, Dtype, Vec<usize>, Cow<'a, [u8]>);
    let mut cols: Vec<Column> = vec![
        ("state", Dtype::F32, vec![n, 7], Cow::Borrowed(bytemuck::cast_slice(&ds.states))),
        ("action", Dtype::F32, vec![n, 2], Cow::Borrowed(bytemuck::cast_slice(&ds.actions))),
        ("episode_idx", Dtype::I64, vec![n], Cow::Owned(i64_bytes(&ds.episode_idx))),
        ("step_idx", Dtype::I64, vec![n], Cow::Owned(i64_bytes(&ds.step_idx))),
        ("ep_len", Dtype::I64, vec![ds.episodes()], Cow::Owned(i64_bytes(&ds.ep_len))),
        ("ep_offset", Dtype::I64, vec![ds.episodes()], Cow::Owned(i64_bytes(&ds.ep_offset))),
        ("action_mean", Dtype::F32, vec![2], Cow::Owned(bytemuck::cast_slice(&mean).to_vec())),
        ("action_std", Dtype::F32, vec![2], Cow::Owned(bytemuck::cast_slice(&std).to_vec())),
    ];
    if let Some(f) = &ds.frames {
        cols.push(("pixels", Dtype::U8, vec![n, f.size, f.size, 3], Cow::Borrowed(&f.data)));
    }
    let mut meta = extra.clone();
    meta.insert("format".into(), FORMAT.into());
    meta.insert("version".into(), VERSION.into());
    for (name, _, _, bytes) in &cols {
        meta.insert(format!("checksum.{name}"), format!("{:016x}", checksum(bytes)));
    }
    let views = cols
        .iter()
        .map(|(name, dt, shape, bytes)| {
            TensorView::new(*dt, shape.clone(), bytes.as_ref()).map(|v| (name.to_string(), v))
        })
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| Error::input(format!("dataset tensors: {e}")))?;
    let bytes = safetensors::serialize(views, Some(meta)).map_err(|e| Error::input(format!("serialising dataset: {e}")))?;
    crate::weights::sorted_header(bytes).map_err(|e| Error::input(format!("serialising dataset: {e}")))
}

/// Writes one dataset file atomically.
pub fn write_dataset(path: &Path, ds: &Dataset, extra: &HashMap<String, String>) -> Result<()> {
    write_atomic(path, &dataset_bytes(ds, extra)?)
}

fn fmt_err(path: &Path, detail: impl Into<String>) -> Error {
    Error::Format { path: path.display().to_string(), detail: detail.into() }
}

/// Reads one dataset file (every shape, type and checksum checked); returns its metadata too.
pub fn read_dataset_file(path: &Path) -> Result<(Dataset, HashMap<String, String>)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_dataset(path, &bytes)
}

pub fn parse_dataset(path: &Path, bytes: &[u8]) -> Result<(Dataset, HashMap<String, String>)> {
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| fmt_err(path, format!("not a complete safetensors file (truncated or corrupt header?): {e}")))?;
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| fmt_err(path, e.to_string()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    if meta.get("format").map(String::as_str) != Some(FORMAT) {
        return Err(fmt_err(path, format!("metadata format is {:?}, expected {FORMAT:?}", meta.get("format"))));
    }
    if meta.get("version").map(String::as_str) != Some(VERSION) {
        return Err(fmt_err(path, format!("dataset version {:?} (this build reads {VERSION})", meta.get("version"))));
    }
    let get = |name: &str, dt: Dtype, rank: usize| -> Result<TensorView<'_>> {
        let t = st.tensor(name).map_err(|_| fmt_err(path, format!("missing tensor {name:?}")))?;
        if t.dtype() != dt || t.shape().len() != rank {
            return Err(fmt_err(path, format!("tensor {name:?} is {:?} {:?}, expected {dt:?} of rank {rank}", t.dtype(), t.shape())));
        }
        let want = meta.get(&format!("checksum.{name}"));
        let got = format!("{:016x}", checksum(t.data()));
        if want != Some(&got) {
            return Err(fmt_err(path, format!("tensor {name:?} fails its checksum (file corrupt): stored {want:?}, computed {got}")));
        }
        Ok(t)
    };
    let f32s = |t: &TensorView| -> Vec<f32> {
        t.data().chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect()
    };
    let idx = |name: &str, t: &TensorView| -> Result<Vec<usize>> {
        t.data()
            .chunks_exact(8)
            .map(|b| {
                let v = i64::from_le_bytes(b.try_into().unwrap());
                usize::try_from(v).map_err(|_| fmt_err(path, format!("tensor {name:?} holds negative index {v}")))
            })
            .collect()
    };
    let state = get("state", Dtype::F32, 2)?;
    let n = state.shape()[0];
    let expect = |name: &str, t: &TensorView, shape: &[usize]| -> Result<()> {
        if t.shape() != shape {
            return Err(Error::Shape { what: format!("{}: tensor {name:?}", path.display()), expected: shape.to_vec(), got: t.shape().to_vec() });
        }
        Ok(())
    };
    expect("state", &state, &[n, 7])?;
    let action = get("action", Dtype::F32, 2)?;
    expect("action", &action, &[n, 2])?;
    let episode_idx = get("episode_idx", Dtype::I64, 1)?;
    expect("episode_idx", &episode_idx, &[n])?;
    let step_idx = get("step_idx", Dtype::I64, 1)?;
    expect("step_idx", &step_idx, &[n])?;
    let ep_len = get("ep_len", Dtype::I64, 1)?;
    let e = ep_len.shape()[0];
    let ep_offset = get("ep_offset", Dtype::I64, 1)?;
    expect("ep_offset", &ep_offset, &[e])?;
    let frames = if st.names().contains(&"pixels") {
        let px = get("pixels", Dtype::U8, 4)?;
        let p = px.shape()[1];
        expect("pixels", &px, &[n, p, p, 3])?;
        Some(Frames { size: p, data: px.data().to_vec() })
    } else {
        None
    };
    let ds = Dataset {
        states: f32s(&state),
        actions: f32s(&action),
        episode_idx: idx("episode_idx", &episode_idx)?,
        step_idx: idx("step_idx", &step_idx)?,
        ep_len: idx("ep_len", &ep_len)?,
        ep_offset: idx("ep_offset", &ep_offset)?,
        frames,
    };
    ds.validate(&path.display().to_string())?;
    Ok((ds, meta))
}

/// Reads a dataset: one `.safetensors` file, or a directory written by `collect` (its
/// `index.json` lists the shards; an unfinished collection is refused).
pub fn read_dataset(path: &Path) -> Result<Dataset> {
    if path.is_dir() {
        let index = super::index::read_index(path)?;
        let mut ds = Dataset::default();
        for shard in &index.shards {
            let (part, _) = read_dataset_file(&path.join(shard))?;
            ds.append(part)?;
        }
        ds.validate(&path.display().to_string())?;
        Ok(ds)
    } else {
        read_dataset_file(path).map(|(d, _)| d)
    }
}
