//! Model weights: a safetensors file checked against what its config expects, with a
//! validation report that names every missing, unexpected, mis-shaped, mis-typed or non-finite
//! tensor at once.
//!
//! A Hi-LeWM file is either whole (every tensor) or split: it holds the high level only and its
//! metadata names the LeWM file that is its low level (`low_level_file`, relative to its own
//! folder) and that file's sha256 (`low_level_sha256`), so a shipped LeWM and the Hi-LeWM built
//! on it store the low level once. Either file may be sharded (`crate::weights`).
use super::config::{Layout, ModelConfig};
use super::names::{canonical_key, expected_tensors, ParamSpec};
use crate::tensor::Tensor;
use crate::weights::{format_error, sha256_hex, Entry, TensorFile};
use crate::{Error, Result};
use safetensors::tensor::Dtype;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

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
    if v.get("kind").and_then(|k| k.as_str()) == Some(super::constants::DECODER_KIND) {
        return Err(Error::config(format!("{} is a latent decoder file (train/train_decoder.py), not a world model; it goes to --decoder", path.display())));
    }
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
pub(crate) struct Checked {
    pub(crate) params: HashMap<String, Tensor>,
    pub(crate) dtypes: BTreeMap<String, Dtype>,
    pub(crate) problems: Vec<String>,
}

/// Every tensor of `file` against `expected` (world models, and the latent decoder probe).
pub(crate) fn check_tensors(file: &TensorFile, expected: &[ParamSpec]) -> Result<Checked> {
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
        let tensors = file.tensors.len() + low_level.as_ref().map_or(0, |l| l.file.tensors.len());
        config.check_layer_counts(tensors, &path.display().to_string())?;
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

/// Metadata key of a model file whose weights are random (`hilewm init-random` writes it, with
/// the preset and seed): results on it are no model's, and get no paper number.
pub const RANDOM_INIT: &str = "hilewm_init_random";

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
