//! safetensors files: reading (f32, f16, bf16 widened to f32; u8 and i64 for inputs),
//! writing with metadata (atomically: temp file + rename), and loading model weights with a
//! validation report that names every missing, unexpected, mis-shaped, mis-typed or
//! non-finite tensor at once.
//!
//! A Hi-LeWM file is either whole (every tensor) or split: it holds the high level only and its
//! metadata names the LeWM file that is its low level (`low_level_file`, relative to its own
//! folder) and that file's sha256 (`low_level_sha256`), so a shipped LeWM and the Hi-LeWM built
//! on it store the low level once.
//!
//! Any model file may also be sharded, for repositories that cap file sizes: its metadata
//! `shard_files` lists further files beside it (JSON `[{"file", "sha256"}]`) whose tensors it
//! is made of too; each shard names its main file in `shard_of` and is refused on its own.
use crate::model::config::{Layout, ModelConfig};
use crate::model::names::{canonical_key, expected_tensors, ParamSpec};
use crate::tensor::Tensor;
use crate::{Error, Result};
use safetensors::tensor::{Dtype, SafeTensors, View};
use sha2::{Digest, Sha256};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap, HashSet};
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
        let bytes = safetensors::tensor::serialize(self.tensors.iter().map(|(k, v)| (k.clone(), v)), meta)
            .map_err(|e| Error::Format { path: path.display().to_string(), detail: format!("cannot serialize: {e}") })?;
        write_atomic(path, &bytes)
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

pub use crate::outfile::write_atomic;

/// Model weights as loaded: the config and every expected tensor as f32 (canonical names).
pub struct LoadedWeights {
    pub config: ModelConfig,
    pub params: HashMap<String, Tensor>,
    /// Stored dtype per tensor, as in the file (for `hilewm inspect`).
    pub dtypes: BTreeMap<String, Dtype>,
}

/// The model config of a file: `__metadata__["config"]`, else `config.json` beside it.
pub fn config_of(file: &TensorFile, path: &Path) -> Result<ModelConfig> {
    let text = match file.metadata.get("config") {
        Some(t) => t.clone(),
        None => {
            let beside = path.with_file_name("config.json");
            std::fs::read_to_string(&beside).map_err(|_| {
                Error::config(format!(
                    "{} has no 'config' in its metadata and there is no {} beside it",
                    path.display(),
                    beside.display()
                ))
            })?
        }
    };
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::config(format!("{}: config is not valid JSON: {e}", path.display())))?;
    ModelConfig::from_json(&v).map_err(|e| Error::config(format!("{}: {e}", path.display())))
}

impl LoadedWeights {
    /// Reads a model file (for a split Hi-LeWM file, the LeWM file it names too) and validates it.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        ModelSource::read(path)?.validate()
    }

    /// Checks every tensor of a whole `file` against what `config` expects and widens them to f32.
    pub fn from_file(file: &TensorFile, config: ModelConfig) -> Result<Self> {
        let checked = check_tensors(file, &expected_tensors(&config))?;
        if !checked.problems.is_empty() {
            return Err(Error::Validation { path: file.path.clone(), count: checked.problems.len(), report: checked.problems.join("\n") });
        }
        Ok(LoadedWeights { config, params: checked.params, dtypes: checked.dtypes })
    }
}

/// The tensors of one file checked against `expected`: those that pass, and every problem.
struct Checked {
    params: HashMap<String, Tensor>,
    dtypes: BTreeMap<String, Dtype>,
    problems: Vec<String>,
}

fn check_tensors(file: &TensorFile, expected: &[ParamSpec]) -> Result<Checked> {
    let mut canon: BTreeMap<String, (&str, &Entry)> = BTreeMap::new();
    let mut problems = Vec::new();
    for (k, e) in &file.tensors {
        let c = canonical_key(k);
        if let Some((prev, _)) = canon.insert(c.clone(), (k.as_str(), e)) {
            problems.push(format!("duplicate: '{k}' and '{prev}' are the same tensor '{c}'"));
        }
    }
    let mut params = HashMap::new();
    let mut dtypes = BTreeMap::new();
    for spec in expected {
        let Some((orig, e)) = canon.remove(&spec.name) else {
            problems.push(format!("missing: '{}' {:?}", spec.name, spec.shape));
            continue;
        };
        if !e.is_float() {
            problems.push(format!("wrong dtype: '{orig}' is {:?}, expected F32, F16 or BF16", e.dtype));
            continue;
        }
        if e.shape != spec.shape {
            problems.push(format!("wrong shape: '{orig}' is {:?}, expected {:?}", e.shape, spec.shape));
            continue;
        }
        let t = e.to_f32(orig)?;
        if let Some(i) = t.data.iter().position(|v| !v.is_finite()) {
            problems.push(format!("non-finite: '{orig}' holds {} at flat index {i}", t.data[i]));
            continue;
        }
        dtypes.insert(spec.name.clone(), e.dtype);
        params.insert(spec.name.clone(), t);
    }
    for (c, (orig, _)) in canon {
        if !c.ends_with(".num_batches_tracked") {
            problems.push(format!("unexpected: '{orig}'"));
        }
    }
    Ok(Checked { params, dtypes, problems })
}

/// Metadata key of a split Hi-LeWM file: its LeWM file, relative to the Hi-LeWM file's folder.
pub const LOW_LEVEL_FILE: &str = "low_level_file";
/// Metadata key of a split Hi-LeWM file: the sha256 (lowercase hex) of that LeWM file's bytes.
pub const LOW_LEVEL_SHA256: &str = "low_level_sha256";

/// The LeWM file a split Hi-LeWM file names, read, its digest and config checked.
#[derive(Clone, Debug)]
pub struct LowLevel {
    pub path: PathBuf,
    pub sha256: String,
    pub file: TensorFile,
    pub shards: Vec<PathBuf>,
}

/// A model file as read from disk, before its tensors are validated: the config, the file and,
/// for a split Hi-LeWM file, the LeWM file that completes it.
#[derive(Clone, Debug)]
pub struct ModelSource {
    pub path: PathBuf,
    pub config: ModelConfig,
    pub file: TensorFile,
    /// The shards the file's tensors come from besides itself.
    pub shards: Vec<PathBuf>,
    pub low_level: Option<LowLevel>,
}

impl ModelSource {
    /// Reads `path`; for a split Hi-LeWM file also the LeWM file it names, which must have the
    /// recorded sha256 and a config equal to the Hi-LeWM config's low level.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let (file, shards) = TensorFile::read_model(path)?;
        let config = config_of(&file, path)?;
        let low_level = match file.metadata.get(LOW_LEVEL_FILE) {
            Some(name) => Some(read_low_level(path, &file, &config, name)?),
            None if file.metadata.contains_key(LOW_LEVEL_SHA256) => {
                return Err(format_error(path, format!("has '{LOW_LEVEL_SHA256}' but no '{LOW_LEVEL_FILE}' in its metadata")));
            }
            None => None,
        };
        Ok(ModelSource { path: path.to_path_buf(), config, file, shards, low_level })
    }

    /// Every file the model is made of: the file itself and its shards, then the LeWM file it
    /// names and its shards, if any (what a record of which weights were used has to cover).
    pub fn files(&self) -> Vec<&Path> {
        let mut v: Vec<&Path> = std::iter::once(self.path.as_path()).chain(self.shards.iter().map(|p| p.as_path())).collect();
        if let Some(l) = &self.low_level {
            v.push(l.path.as_path());
            v.extend(l.shards.iter().map(|p| p.as_path()));
        }
        v
    }

    /// Checks every tensor against the config (a split file: its high level here, its low level
    /// in the LeWM file, under LeWM names) and widens them to f32; every problem is reported.
    pub fn validate(&self) -> Result<LoadedWeights> {
        let Some(low) = &self.low_level else {
            return LoadedWeights::from_file(&self.file, self.config.clone());
        };
        let low_specs = expected_tensors(&lewm_only(&self.config));
        let low_names: HashSet<String> = low_specs.iter().map(|s| hilewm_name(&s.name)).collect();
        let high_specs: Vec<ParamSpec> = expected_tensors(&self.config).into_iter().filter(|s| !low_names.contains(&s.name)).collect();
        let l = check_tensors(&low.file, &low_specs)?;
        let h = check_tensors(&self.file, &high_specs)?;
        let problems: Vec<String> = (l.problems.iter().map(|p| format!("{}: {p}", low.file.path)))
            .chain(h.problems.iter().map(|p| format!("{}: {p}", self.file.path)))
            .collect();
        if !problems.is_empty() {
            let path = format!("{} + {}", self.file.path, low.file.path);
            return Err(Error::Validation { path, count: problems.len(), report: problems.join("\n") });
        }
        let mut params = h.params;
        let mut dtypes = h.dtypes;
        params.extend(l.params.into_iter().map(|(k, t)| (hilewm_name(&k), t)));
        dtypes.extend(l.dtypes.into_iter().map(|(k, d)| (hilewm_name(&k), d)));
        Ok(LoadedWeights { config: self.config.clone(), params, dtypes })
    }
}

/// The same low level in the LeWM layout: what the LeWM file of a split Hi-LeWM file holds.
fn lewm_only(c: &ModelConfig) -> ModelConfig {
    ModelConfig { layout: Layout::Lewm, high: None, ..c.clone() }
}

/// A LeWM tensor's name in a Hi-LeWM file (`predictor.*` -> `low_predictor.*`, `pred_proj.*`
/// -> `low_pred_proj.*`; the encoder, projector and action encoder keep theirs).
fn hilewm_name(lewm: &str) -> String {
    for (from, to) in [("predictor.", "low_predictor."), ("pred_proj.", "low_pred_proj.")] {
        if let Some(rest) = lewm.strip_prefix(from) {
            return format!("{to}{rest}");
        }
    }
    lewm.to_string()
}

/// Lowercase hex sha256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

fn format_error(path: &Path, detail: String) -> Error {
    Error::Format { path: path.display().to_string(), detail }
}

fn read_low_level(path: &Path, file: &TensorFile, config: &ModelConfig, name: &str) -> Result<LowLevel> {
    if config.high.is_none() {
        return Err(format_error(path, format!("is a LeWM file but names a low-level file ('{LOW_LEVEL_FILE}': '{name}'); only a Hi-LeWM file can")));
    }
    let want = file.metadata.get(LOW_LEVEL_SHA256).ok_or_else(|| {
        format_error(path, format!("names its low level '{name}' but has no '{LOW_LEVEL_SHA256}' in its metadata to check it by"))
    })?;
    let low_path = path.parent().unwrap_or(Path::new("")).join(name);
    let bytes = std::fs::read(&low_path).map_err(|e| {
        format_error(path, format!("its low level is the LeWM file {} ('{LOW_LEVEL_FILE}': '{name}'), which cannot be read: {e}", low_path.display()))
    })?;
    let got = sha256_hex(&bytes);
    if !got.eq_ignore_ascii_case(want) {
        return Err(format_error(
            path,
            format!(
                "its low level {} has sha256 {got}, but it was made for a LeWM file with sha256 {want}: the LeWM file was changed \
                 or replaced, so this high level may not fit it (rewrite the Hi-LeWM file against the new one)",
                low_path.display()
            ),
        ));
    }
    let (low, low_shards) = TensorFile::parse_model(&low_path, &bytes)?;
    if low.metadata.contains_key(LOW_LEVEL_FILE) {
        return Err(format_error(&low_path, format!("is the low level of {} but names a low-level file itself", path.display())));
    }
    let low_cfg = config_of(&low, &low_path)?;
    if low_cfg.layout != Layout::Lewm {
        return Err(Error::config(format!("{} is a Hi-LeWM file; the low level of {} must be a LeWM file", low_path.display(), path.display())));
    }
    let expected = lewm_only(config);
    if low_cfg != expected {
        return Err(Error::config(format!(
            "{} is not the low level of {}: its config differs in {}",
            low_path.display(),
            path.display(),
            differing_keys(&low_cfg.to_json(), &expected.to_json())
        )));
    }
    Ok(LowLevel { path: low_path, sha256: got, file: low, shards: low_shards })
}

/// The top-level config keys whose values differ, e.g. "history_size, predictor".
fn differing_keys(a: &serde_json::Value, b: &serde_json::Value) -> String {
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        return "its whole form".into();
    };
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let diff: Vec<&str> = keys.into_iter().filter(|k| a.get(*k) != b.get(*k)).map(|k| k.as_str()).collect();
    if diff.is_empty() {
        "values its JSON form does not show".into()
    } else {
        diff.join(", ")
    }
}

/// A weight file for `config` holding `params` (canonical names), f32 or f16.
pub fn model_file(config: &ModelConfig, params: &HashMap<String, Tensor>, f16: bool) -> Result<TensorFile> {
    let mut f = TensorFile::new();
    for spec in expected_tensors(config) {
        let t = params.get(&spec.name).ok_or_else(|| Error::input(format!("no parameter '{}' to write", spec.name)))?;
        t.expect_shape(&spec.name, &spec.shape)?;
        let e = if f16 { Entry::from_f32_as_f16(t.shape.clone(), &t.data) } else { Entry::from_f32(t.shape.clone(), &t.data) };
        f.insert(spec.name, e);
    }
    f.metadata.insert("config".into(), config.to_json().to_string());
    f.metadata.insert("format".into(), "pt".into());
    Ok(f)
}
