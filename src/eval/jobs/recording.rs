//! `eval --record-episodes / --record-probes`: the recorded episodes of each seed are written
//! as that seed finishes (the whole file, atomically), so a stopped run keeps the recordings
//! of its finished seeds, and a rerun on the same `--out` resumes: the file names the cells
//! it holds, and a seed already in the results file is skipped when its recording is there.
use crate::data::{read_dataset_file, write_dataset, Dataset, Frames};
use crate::env::pusht::expert::Episode;
use crate::env::pusht::Renderer;
use crate::{Error, Result, Within};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The metadata key that lists the cells whose episodes a recording holds.
const CELLS_KEY: &str = "recorded_cells";

/// One recording file being filled seed by seed.
pub struct Recording {
    path: PathBuf,
    /// What the episodes are, for the metadata and the messages.
    what: String,
    ds: Dataset,
    cells: Vec<String>,
}

impl Recording {
    /// Starts `path`. `done` are the cells already in the run's results file: their episodes
    /// must be in `path` already (a rerun), or they cannot be recorded; with none done, the
    /// file starts empty (an old file is replaced at the first seed).
    pub fn open(path: &Path, what: String, done: &[String], renderer: Option<&Renderer>, results: &str) -> Result<Self> {
        let mut r = Recording { path: path.into(), what, ds: Dataset::default(), cells: Vec::new() };
        if done.is_empty() {
            return Ok(r);
        }
        let refuse = |why: String| -> Result<Self> {
            Err(Error::input(format!("{} already in {results} would not run again, so they cannot be recorded ({why}): give another --out (or none) with --record-episodes / --record-probes", done.join(", "))))
        };
        if !path.exists() {
            return refuse(format!("{} does not exist", path.display()));
        }
        let (ds, meta) = read_dataset_file(path).within(format!("resuming the recording {}", path.display()))?;
        let cells: Vec<String> = meta.get(CELLS_KEY).map(|s| s.split(',').filter(|k| !k.is_empty()).map(String::from).collect()).unwrap_or_default();
        if let Some(missing) = done.iter().find(|k| !cells.contains(k)) {
            return refuse(format!("{} holds no recording of {missing}", path.display()));
        }
        if cells.len() != done.len() {
            return refuse(format!("{} holds recordings of other cells too ({})", path.display(), cells.join(", ")));
        }
        if ds.frames.as_ref().map(|f| f.size) != renderer.map(Renderer::size) {
            return refuse(format!("{} holds frames of another --record-image-size", path.display()));
        }
        r.ds = ds;
        r.cells = cells;
        Ok(r)
    }

    /// Adds the episodes of cell `key` (with their frames when `renderer`) and rewrites the
    /// file; returns the episodes and rows it now holds.
    pub fn add(&mut self, key: &str, eps: &[Episode], renderer: Option<&Renderer>, source: &str) -> Result<(usize, usize)> {
        let (first, first_row) = (self.ds.episodes(), self.ds.rows());
        for (i, ep) in eps.iter().enumerate() {
            self.ds.push_episode(first + i, ep);
        }
        if let Some(r) = renderer {
            let states: Vec<_> = (first_row..self.ds.rows()).map(|i| self.ds.state(i)).collect();
            let frames = self.ds.frames.get_or_insert_with(|| Frames { size: r.size(), data: Vec::new() });
            frames.data.extend(r.render_batch(&states));
        }
        self.cells.push(key.to_string());
        let extra = HashMap::from([("source".to_string(), format!("{source}: {}", self.what)), (CELLS_KEY.to_string(), self.cells.join(","))]);
        write_dataset(&self.path, &self.ds, &extra)?;
        Ok((self.ds.episodes(), self.ds.rows()))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What the episodes are ("executed episodes", "probe plans ...").
    pub fn what(&self) -> &str {
        &self.what
    }
}
