//! The index of a dataset folder (`index.json`): the collection's parameters, its shards and
//! action statistics. `collect` writes it last; readers accept a folder only once it exists.
use std::path::Path;

use super::dataset::ActionStats;
use crate::{Error, Result};

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CollectParams {
    pub format: String,
    pub version: String,
    pub episodes: usize,
    pub seed: u64,
    /// Side of the stored frames; `None` stores no frames (render them from states).
    pub image_size: Option<usize>,
    pub shard_episodes: usize,
    pub expert: ExpertConfigJson,
}

/// The expert's config as stored (JSON text, so the comparison is exact).
pub type ExpertConfigJson = serde_json::Value;

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Index {
    pub params: CollectParams,
    pub shards: Vec<String>,
    pub rows: usize,
    pub episodes: usize,
    pub action_stats: ActionStats,
}

/// The index of a finished collection folder.
pub fn read_index(dir: &Path) -> Result<Index> {
    let path = dir.join("index.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::Data { path: dir.display().to_string(), detail: "no index.json: not a dataset folder, or its collection did not finish (re-run collect to resume)".into() }
        } else {
            Error::io(&path, e)
        }
    })?;
    let index: Index = serde_json::from_str(&text).map_err(|e| Error::Format { path: path.display().to_string(), detail: e.to_string() })?;
    // A shard is a visible file of the folder itself (what collect writes): the folder is then
    // the whole dataset, and its fingerprint (every visible file in it) covers every shard.
    if let Some(bad) = index.shards.iter().find(|s| s.starts_with('.') || Path::new(s.as_str()).file_name().and_then(|f| f.to_str()) != Some(s.as_str())) {
        return Err(Error::Format { path: path.display().to_string(), detail: format!("shard {bad:?} is not a file name inside the folder (no paths, no hidden names)") });
    }
    Ok(index)
}
