//! safetensors files: reading (f32, f16, bf16 widened to f32; u8 and i64 for inputs), writing
//! with metadata (atomically: temp file + rename), and sharded files. What a model file must
//! hold, and the validation report of one, is `model::load`.
//!
//! Any model file may be sharded, for repositories that cap file sizes: its metadata
//! `shard_files` lists further files beside it (JSON `[{"file", "sha256"}]`) whose tensors it
//! is made of too; each shard names its main file in `shard_of` and is refused on its own.
use crate::outfile::write_atomic;
use crate::tensor::Tensor;
use crate::{Error, Result};
use safetensors::tensor::{Dtype, SafeTensors, View};
use sha2::{Digest, Sha256};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// One stored tensor: dtype, shape and little-endian bytes as in the file.
#[derive(Clone, Debug)]
pub struct Entry {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub bytes: Vec<u8>,
}

impl Entry {
    pub fn from_f32(shape: Vec<usize>, data: &[f32]) -> Self {
        Entry { dtype: Dtype::F32, shape, bytes: bytemuck::cast_slice(data).to_vec() }
    }
    /// Stores f32 values as f16 (for shipped weights).
    pub fn from_f32_as_f16(shape: Vec<usize>, data: &[f32]) -> Self {
        let bytes = data.iter().flat_map(|v| half::f16::from_f32(*v).to_le_bytes()).collect();
        Entry { dtype: Dtype::F16, shape, bytes }
    }
    pub fn from_u8(shape: Vec<usize>, data: Vec<u8>) -> Self {
        Entry { dtype: Dtype::U8, shape, bytes: data }
    }
    pub fn from_i64(shape: Vec<usize>, data: &[i64]) -> Self {
        Entry { dtype: Dtype::I64, shape, bytes: bytemuck::cast_slice(data).to_vec() }
    }
    pub fn is_float(&self) -> bool {
        matches!(self.dtype, Dtype::F32 | Dtype::F16 | Dtype::BF16)
    }
    /// Widens any float dtype to f32; other dtypes are an error naming `name`.
    pub fn to_f32(&self, name: &str) -> Result<Tensor> {
        let data: Vec<f32> = match self.dtype {
            Dtype::F32 => self.bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
            Dtype::F16 => self.bytes.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
            Dtype::BF16 => self.bytes.chunks_exact(2).map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
            d => return Err(Error::input(format!("tensor '{name}' has dtype {d:?}, expected a float (F32, F16 or BF16)"))),
        };
        Tensor::new(self.shape.clone(), data)
    }
    pub fn to_u8(&self, name: &str) -> Result<Vec<u8>> {
        match self.dtype {
            Dtype::U8 => Ok(self.bytes.clone()),
            d => Err(Error::input(format!("tensor '{name}' has dtype {d:?}, expected U8"))),
        }
    }
    /// Integer tensors (I64, I32, U32...) as i64.
    pub fn to_i64(&self, name: &str) -> Result<Vec<i64>> {
        match self.dtype {
            Dtype::I64 => Ok(self.bytes.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes"))).collect()),
            Dtype::I32 => Ok(self.bytes.chunks_exact(4).map(|c| i32::from_le_bytes(c.try_into().expect("4 bytes")) as i64).collect()),
            Dtype::U32 => Ok(self.bytes.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")) as i64).collect()),
            d => Err(Error::input(format!("tensor '{name}' has dtype {d:?}, expected an integer (I64 or I32)"))),
        }
    }
}

impl View for &Entry {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// The whole content of a safetensors file.
#[derive(Clone, Debug, Default)]
pub struct TensorFile {
    pub path: String,
    pub metadata: HashMap<String, String>,
    pub tensors: BTreeMap<String, Entry>,
}

impl TensorFile {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::parse(path, &bytes)
    }

    /// The content of `bytes`, read from `path` (named in errors).
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<Self> {
        let p = path.display().to_string();
        let fmt = |detail: String| Error::Format { path: p.clone(), detail };
        if bytes.len() < 8 {
            return Err(fmt(format!("{} bytes is too short for a safetensors file (truncated or not safetensors)", bytes.len())));
        }
        let st = SafeTensors::deserialize(bytes).map_err(|e| fmt(format!("not a valid safetensors file: {e}")))?;
        let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| fmt(format!("bad safetensors header: {e}")))?;
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            tensors.insert(name, Entry { dtype: view.dtype(), shape: view.shape().to_vec(), bytes: view.data().to_vec() });
        }
        Ok(TensorFile { path: p, metadata: meta.metadata().clone().unwrap_or_default(), tensors })
    }

    /// Writes atomically: a temp file beside the target, then a rename, so an interrupted write
    /// never leaves a file that looks valid.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let meta = if self.metadata.is_empty() { None } else { Some(self.metadata.clone()) };
        let fmt = |detail: String| Error::Format { path: path.display().to_string(), detail };
        let bytes = safetensors::tensor::serialize(self.tensors.iter().map(|(k, v)| (k.clone(), v)), meta).map_err(|e| fmt(format!("cannot serialize: {e}")))?;
        write_atomic(path, &sorted_header(bytes).map_err(fmt)?)
    }

    pub fn insert(&mut self, name: impl Into<String>, e: Entry) {
        self.tensors.insert(name.into(), e);
    }

    pub fn get(&self, name: &str) -> Option<&Entry> {
        self.tensors.get(name)
    }

    pub fn require(&self, name: &str) -> Result<&Entry> {
        self.tensors.get(name).ok_or_else(|| Error::input(format!("{}: no tensor named '{name}'", self.path)))
    }

    pub fn f32(&self, name: &str) -> Result<Tensor> {
        self.require(name)?.to_f32(name)
    }
}

/// `bytes` (a serialized safetensors file) with its JSON header's keys in sorted order: the
/// metadata is a hash map, whose order differs between runs, so the same data would otherwise
/// give files (and fingerprints) that differ. Data offsets are relative to the data, so only the
/// header's length changes; it stays padded with spaces to a multiple of 8.
pub fn sorted_header(bytes: Vec<u8>) -> std::result::Result<Vec<u8>, String> {
    fn sort(v: serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Object(m) => {
                let sorted: BTreeMap<String, serde_json::Value> = m.into_iter().map(|(k, v)| (k, sort(v))).collect();
                serde_json::Value::Object(sorted.into_iter().collect())
            }
            other => other,
        }
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().map_err(|_| "short header".to_string())?) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).map_err(|e| format!("cannot re-read the header: {e}"))?;
    let mut text = serde_json::to_vec(&sort(header)).map_err(|e| e.to_string())?;
    text.resize(text.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

/// Metadata key of a sharded model file: its other files, `[{"file": NAME, "sha256": HEX}]`.
pub const SHARD_FILES: &str = "shard_files";
/// Metadata key of a shard: the file name of the main file it belongs to.
pub const SHARD_OF: &str = "shard_of";

#[derive(serde::Deserialize)]
struct ShardRef {
    file: String,
    sha256: String,
}

impl TensorFile {
    /// A model file read from `bytes` (from `path`) with the tensors of its shards merged in,
    /// each shard checked against its recorded sha256; and the shards' paths.
    pub fn parse_model(path: &Path, bytes: &[u8]) -> Result<(Self, Vec<PathBuf>)> {
        let mut file = Self::parse(path, bytes)?;
        if let Some(main) = file.metadata.get(SHARD_OF) {
            return Err(format_error(path, format!("is a shard of {main}; load that file")));
        }
        let Some(list) = file.metadata.get(SHARD_FILES) else {
            return Ok((file, vec![]));
        };
        let refs: Vec<ShardRef> = serde_json::from_str(list)
            .map_err(|e| format_error(path, format!("'{SHARD_FILES}' is not a list of {{file, sha256}}: {e}")))?;
        let own_name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let mut shards = Vec::with_capacity(refs.len());
        for r in refs {
            let sp = path.parent().unwrap_or(Path::new("")).join(&r.file);
            let sb = std::fs::read(&sp).map_err(|e| format_error(path, format!("its shard {} cannot be read: {e}", sp.display())))?;
            let got = sha256_hex(&sb);
            if !got.eq_ignore_ascii_case(&r.sha256) {
                return Err(format_error(path, format!("its shard {} has sha256 {got}, not the recorded {}: the shard was changed or replaced", sp.display(), r.sha256)));
            }
            let shard = Self::parse(&sp, &sb)?;
            if shard.metadata.get(SHARD_OF) != Some(&own_name) {
                return Err(format_error(&sp, format!("is not a shard of {} (its '{SHARD_OF}' differs)", path.display())));
            }
            for (k, v) in shard.tensors {
                if file.tensors.contains_key(&k) {
                    return Err(format_error(path, format!("tensor {k} is in more than one of its files (again in {})", sp.display())));
                }
                file.tensors.insert(k, v);
            }
            shards.push(sp);
        }
        Ok((file, shards))
    }

    /// `parse_model` of the file at `path`.
    pub fn read_model(path: impl AsRef<Path>) -> Result<(Self, Vec<PathBuf>)> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::parse_model(path, &bytes)
    }
}

/// Lowercase hex sha256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// A malformed file, named with what is wrong.
pub(crate) fn format_error(path: &Path, detail: String) -> Error {
    Error::Format { path: path.display().to_string(), detail }
}
