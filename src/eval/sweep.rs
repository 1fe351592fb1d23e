//! Sweeps: a grid of cells (built in, or a TOML file) run one cell at a time into an
//! append-only results file.
//!
//! The results file is JSON lines: a header naming the grid (name and a hash of every resolved
//! cell), then one record per finished cell, each written with a single `write` and fsync'd.
//! A killed run therefore leaves at most one partial last line, which the next run cuts off;
//! a rerun skips every cell whose key is already recorded. Shards (`--shard i/n`) take every
//! n-th cell of the grid, each into its own file; `hilewm report` merges the files.
use super::cell::{CellConfig, Variant};
use super::identity::Identity;
use super::presets::{self, best_flat, Preset, FLAT_ROWS, HIER_ROWS};
use super::run::{check_cell, run_cell, CellResult, EvalData};
use crate::backend::WorldModel;
use crate::data::checksum;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The paper's evaluation seeds.
pub const PAPER_SEEDS: [u64; 3] = [42, 123, 321];
pub const RESULTS_FORMAT: &str = "hilewm-sweep-results";
/// Version 2 added the producer's identity to the header; version 1 files are still read.
pub const RESULTS_VERSION: u32 = 2;

/// Built-in grids, with what they hold.
pub const BUILTIN_GRIDS: &[(&str, &str)] = &[
    ("pusht-paper", "every PushT row of the paper: flat LeWM rows, every Hi-LeWM and Hi-LeWM-C sweep row (online and staged), oracle subgoals at d = 50; seeds 42, 123, 321"),
    ("pusht-paper-best", "the cells of the paper's PushT figure: the best flat row, the best online and staged row of each solver per offset, oracle subgoals at d = 50; seeds 42, 123, 321"),
];

/// One cell of a grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridCell {
    pub key: String,
    /// The preset the cell was built from ("" when unknown); the report looks the paper's
    /// number up by it.
    pub preset: String,
    pub config: CellConfig,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    pub name: String,
    pub cells: Vec<GridCell>,
}

/// Changes applied to every cell of a grid (command-line flags; they beat the grid file).
#[derive(Clone, Debug, Default)]
pub struct GridOptions {
    pub episodes: Option<usize>,
    pub seeds: Option<Vec<u64>>,
    pub overrides: toml::Table,
}

/// A JSON value with object keys sorted, so the hash does not depend on field order.
fn canonical(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            let parts: Vec<String> = keys.iter().map(|k| format!("{}:{}", serde_json::Value::String((*k).clone()), canonical(&m[*k]))).collect();
            format!("{{{}}}", parts.join(","))
        }
        serde_json::Value::Array(a) => format!("[{}]", a.iter().map(canonical).collect::<Vec<_>>().join(",")),
        other => other.to_string(),
    }
}

/// A stable hash of a cell config (FNV-1a of its canonical JSON).
pub fn config_hash(cfg: &CellConfig) -> u64 {
    let v = serde_json::to_value(cfg).expect("cell configs serialize");
    checksum(canonical(&v).as_bytes())
}

/// The hash of a config with its seed cleared: the same for every seed of one table row.
pub fn row_hash(cfg: &CellConfig) -> u64 {
    config_hash(&CellConfig { seed: 0, ..cfg.clone() })
}

/// A cell's key: variant (and "staged"), offset, seed and episodes readable, then the
/// resolved config's hash, which alone tells cells apart.
pub fn cell_key(cfg: &CellConfig) -> String {
    let staged = if cfg.staged && cfg.variant != Variant::Oracle { "-staged" } else { "" };
    format!("{}{staged}-d{}-s{}-e{}-{:016x}", cfg.variant.name(), cfg.offset, cfg.seed, cfg.episodes, config_hash(cfg))
}

impl Grid {
    /// Builds the cells from (preset, base config) pairs, applying the options and one cell
    /// per seed; a repeated cell (same key) is kept once.
    fn from_bases(name: &str, bases: Vec<(String, CellConfig)>, default_seeds: &[u64], opts: &GridOptions) -> Result<Self> {
        let seeds = opts.seeds.clone().unwrap_or_else(|| default_seeds.to_vec());
        if seeds.is_empty() {
            return Err(Error::config(format!("grid '{name}' has no seeds")));
        }
        check_seeds(&seeds)?;
        let mut cells = Vec::new();
        let mut seen = HashSet::new();
        for (preset, base) in bases {
            let mut c = base.with_overrides(&opts.overrides).map_err(|e| Error::config(format!("grid '{name}', preset '{preset}' ({}): {e}", base.variant.name())))?;
            if let Some(n) = opts.episodes {
                c.episodes = n;
            }
            c.validate().map_err(|e| Error::config(format!("grid '{name}', preset '{preset}' ({}): {e}", c.variant.name())))?;
            for &s in &seeds {
                let config = CellConfig { seed: s, ..c.clone() };
                let key = cell_key(&config);
                if seen.insert(key.clone()) {
                    cells.push(GridCell { key, preset: preset.clone(), config });
                }
            }
        }
        if cells.is_empty() {
            return Err(Error::config(format!("grid '{name}' has no cells")));
        }
        Ok(Grid { name: name.to_string(), cells })
    }

    /// A hash of the whole grid (names, keys and configs of every cell in order).
    pub fn hash(&self) -> String {
        let v = serde_json::to_value(&self.cells).expect("grid cells serialize");
        format!("{:016x}", checksum(format!("{}\n{}", self.name, canonical(&v)).as_bytes()))
    }

    /// Cells of shard `index` of `count`: every `count`-th cell starting at `index` (0-based).
    /// Round robin spreads the expensive long-offset cells over all shards.
    pub fn shard(&self, index: usize, count: usize) -> Result<Vec<GridCell>> {
        if count == 0 || index >= count {
            return Err(Error::config(format!("shard {index}/{count}: need 0 <= i < n (shards are numbered from 0)")));
        }
        Ok(self.cells.iter().enumerate().filter(|(i, _)| i % count == index).map(|(_, c)| c.clone()).collect())
    }
}

/// Seeds must differ: a repeated seed would run (and count) the same cell twice.
pub fn check_seeds(seeds: &[u64]) -> Result<()> {
    let mut seen = HashSet::new();
    match seeds.iter().find(|s| !seen.insert(**s)) {
        Some(s) => Err(Error::config(format!("seed {s} is listed twice (seeds {seeds:?}); each seed is one run of a cell"))),
        None => Ok(()),
    }
}

/// Parses `i/n`.
pub fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let bad = || Error::config(format!("--shard '{s}' is not i/n (e.g. 0/4; shards are numbered from 0)"));
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if n == 0 || i >= n {
        return Err(Error::config(format!("shard {i}/{n}: need 0 <= i < n (shards are numbered from 0)")));
    }
    Ok((i, n))
}

/// The hierarchical and oracle rows, then flat rows, of the paper's PushT tables.
fn paper_bases(best_only: bool) -> Result<Vec<(String, CellConfig)>> {
    let mut out = Vec::new();
    let mut push = |name: String, v: Variant| -> Result<()> {
        let cfg = presets::find(&name)?.cell(v)?;
        out.push((name, cfg));
        Ok(())
    };
    for d in [25, 50, 75] {
        if best_only {
            let f = best_flat(d).ok_or_else(|| Error::config(format!("no flat row for d = {d}")))?;
            push(f.name(), Variant::Flat)?;
            for v in [Variant::Hilewm, Variant::HilewmC] {
                for staged in [false, true] {
                    let best = HIER_ROWS
                        .iter()
                        .filter(|r| r.d == d && r.staged == staged)
                        .max_by(|a, b| if v == Variant::Hilewm { a.paper.0.total_cmp(&b.paper.0) } else { a.paper.1.total_cmp(&b.paper.1) });
                    if let Some(r) = best {
                        push(r.name(), v)?;
                    }
                }
            }
        } else {
            for r in FLAT_ROWS.iter().filter(|r| r.d == d) {
                push(r.name(), Variant::Flat)?;
            }
            for v in [Variant::Hilewm, Variant::HilewmC] {
                for r in HIER_ROWS.iter().filter(|r| r.d == d) {
                    push(r.name(), v)?;
                }
            }
        }
        if d == 50 {
            // Oracle acting uses the staged d = 50 row's schedule (h_h 2, ceil(50 / 2) steps).
            push("pusht-d50-staged".into(), Variant::Oracle)?;
        }
    }
    Ok(out)
}

/// A built-in grid by name.
pub fn builtin(name: &str, opts: &GridOptions) -> Result<Grid> {
    let bases = match name {
        "pusht-paper" => paper_bases(false)?,
        "pusht-paper-best" => paper_bases(true)?,
        o => {
            let known: Vec<&str> = BUILTIN_GRIDS.iter().map(|g| g.0).collect();
            return Err(Error::config(format!("unknown grid '{o}': neither a built-in grid ({}) nor a .toml file", known.join(", "))));
        }
    };
    Grid::from_bases(name, bases, &PAPER_SEEDS, opts)
}

#[derive(Deserialize)]
#[serde(untagged)]
enum OneOrMany {
    One(String),
    Many(Vec<String>),
}

/// A grid file: `name`, default `seeds` / `episodes`, and `[[cell]]` entries, each expanding to
/// every (preset, variant, seed) combination it lists.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    name: Option<String>,
    #[serde(default)]
    seeds: Option<Vec<u64>>,
    #[serde(default)]
    episodes: Option<usize>,
    #[serde(default, rename = "cell")]
    cells: Vec<GridEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GridEntry {
    #[serde(alias = "presets")]
    preset: OneOrMany,
    #[serde(alias = "variants")]
    variant: OneOrMany,
    #[serde(default)]
    seeds: Option<Vec<u64>>,
    #[serde(default)]
    episodes: Option<usize>,
    /// Any cell-config fields, as in `hilewm eval --config`.
    #[serde(default)]
    overrides: toml::Table,
    /// `key.path=value` strings, as in `hilewm eval --set`.
    #[serde(default)]
    set: Vec<String>,
}

/// A grid from TOML text; `default_name` when the file names none.
pub fn from_toml(text: &str, default_name: &str, opts: &GridOptions) -> Result<Grid> {
    let f: GridFile = toml::from_str(text).map_err(|e| Error::config(format!("grid file: {}", e.message())))?;
    let name = f.name.unwrap_or_else(|| default_name.to_string());
    if f.cells.is_empty() {
        return Err(Error::config(format!("grid '{name}' lists no [[cell]] entries")));
    }
    let mut cells = Vec::new();
    let mut seen = HashSet::new();
    for (i, e) in f.cells.into_iter().enumerate() {
        let sets = CellConfig::parse_sets(&e.set)?;
        let mut bases = Vec::new();
        for p in e.preset.clone_list() {
            let preset = presets::find(&p)?;
            for v in e.variant.clone_list() {
                let v = Variant::parse(&v)?;
                let mut c = preset.cell(v)?.with_overrides(&e.overrides)?.with_overrides(&sets)?;
                if let Some(n) = e.episodes.or(f.episodes) {
                    c.episodes = n;
                }
                bases.push((p.clone(), c));
            }
        }
        let seeds = e.seeds.or_else(|| f.seeds.clone()).unwrap_or_else(|| PAPER_SEEDS.to_vec());
        let g = Grid::from_bases(&name, bases, &seeds, opts).map_err(|err| Error::config(format!("grid '{name}', [[cell]] {}: {err}", i + 1)))?;
        for c in g.cells {
            if seen.insert(c.key.clone()) {
                cells.push(c);
            }
        }
    }
    Ok(Grid { name, cells })
}

impl OneOrMany {
    fn clone_list(&self) -> Vec<String> {
        match self {
            OneOrMany::One(s) => vec![s.clone()],
            OneOrMany::Many(v) => v.clone(),
        }
    }
}

/// A built-in grid name, or a path to a TOML grid file.
pub fn load(spec: &str, opts: &GridOptions) -> Result<Grid> {
    let path = Path::new(spec);
    if spec.ends_with(".toml") || path.is_file() {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| spec.to_string());
        return from_toml(&text, &stem, opts).map_err(|e| match e {
            Error::Config(m) => Error::Config(format!("{}: {m}", path.display())),
            o => o,
        });
    }
    builtin(spec, opts)
}

/// The first line of a results file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub format: String,
    pub version: u32,
    pub grid: String,
    pub grid_hash: String,
    /// Cells in the whole grid (all shards).
    pub cells: usize,
    /// What produced the records (absent in version 1 files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identity: Option<Identity>,
}

impl Header {
    /// The header of `grid`'s results, without an identity.
    pub fn of(grid: &Grid) -> Self {
        Header { format: RESULTS_FORMAT.into(), version: RESULTS_VERSION, grid: grid.name.clone(), grid_hash: grid.hash(), cells: grid.cells.len(), identity: None }
    }

    /// The header a run of `grid` by `identity` writes.
    pub fn of_run(grid: &Grid, identity: Identity) -> Self {
        Header { identity: Some(identity), ..Self::of(grid) }
    }
}

/// One finished cell.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepRecord {
    pub key: String,
    pub preset: String,
    pub result: CellResult,
}

/// What a results file holds.
#[derive(Clone, Debug)]
pub struct ResultsFile {
    pub path: PathBuf,
    /// None only for a file cut short inside its header line (a run killed creating it).
    pub header: Option<Header>,
    pub records: Vec<SweepRecord>,
    /// Bytes of complete lines (where an append continues).
    pub valid_len: u64,
    /// Bytes after them: a partial last line left by a killed run (0 when clean).
    pub partial_tail: u64,
}

fn format_err(path: &Path, detail: String) -> Error {
    Error::Format { path: path.display().to_string(), detail }
}

/// Reads a results file. The first line must be a results header (any other file is refused,
/// so nothing else is ever taken for results or appended to); every line but the last must
/// parse; a last line that is cut short (no newline, or not valid JSON) is reported in
/// `partial_tail` and left out.
pub fn read_results(path: &Path) -> Result<ResultsFile> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut header = None;
    let mut records = Vec::new();
    let mut pos = 0usize;
    let mut line_no = 0usize;
    while pos < bytes.len() {
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map(|i| pos + i);
        let line = &bytes[pos..end.unwrap_or(bytes.len())];
        line_no += 1;
        let is_last = end.is_none_or(|e| e + 1 >= bytes.len());
        let text = std::str::from_utf8(line).ok().map(str::trim);
        let parsed: Option<serde_json::Value> = text.and_then(|t| serde_json::from_str(t).ok());
        let Some(v) = parsed.filter(|_| end.is_some()) else {
            if let (Some(e), Some("")) = (end, text) {
                pos = e + 1;
                continue;
            }
            if is_last {
                return Ok(ResultsFile { path: path.into(), header, records, valid_len: pos as u64, partial_tail: (bytes.len() - pos) as u64 });
            }
            return Err(format_err(path, format!("line {line_no} is not a JSON record (only the last line may be cut short)")));
        };
        if header.is_none() && v.get("format").is_none() {
            return Err(format_err(path, format!("not a hilewm results file: line {line_no} is not a '{RESULTS_FORMAT}' header; give a results file (or a new file name)")));
        }
        if v.get("format").is_some() {
            if line_no != 1 {
                return Err(format_err(path, format!("line {line_no}: a header after the first line (two results files concatenated?)")));
            }
            let h: Header = serde_json::from_value(v).map_err(|e| format_err(path, format!("header: {e}")))?;
            if h.format != RESULTS_FORMAT || !(1..=RESULTS_VERSION).contains(&h.version) {
                return Err(format_err(path, format!("header says format '{}' version {}, expected '{RESULTS_FORMAT}' version {RESULTS_VERSION}", h.format, h.version)));
            }
            header = Some(h);
        } else {
            records.push(serde_json::from_value(v).map_err(|e| format_err(path, format!("line {line_no} is not a results record: {e}")))?);
        }
        pos = end.expect("complete line") + 1;
    }
    Ok(ResultsFile { path: path.into(), header, records, valid_len: pos as u64, partial_tail: 0 })
}

/// Where a sweep stands against an existing results file.
#[derive(Clone, Debug, Default)]
pub struct Resume {
    pub exists: bool,
    /// The file's header (None for a new file).
    pub header: Option<Header>,
    /// Records already there, in file order.
    pub records: Vec<SweepRecord>,
    /// Keys already recorded.
    pub done: HashSet<String>,
    pub valid_len: u64,
    pub partial_tail: u64,
}

/// Checks `path` belongs to `grid` and lists its finished cells; writes nothing.
pub fn inspect(path: &Path, grid: &Grid) -> Result<Resume> {
    if !path.exists() || std::fs::metadata(path).map(|m| m.len() == 0).unwrap_or(false) {
        return Ok(Resume::default());
    }
    let f = read_results(path)?;
    let want = Header::of(grid);
    let h = match f.header {
        Some(h) => h,
        None if is_header_prefix(path)? => {
            // Only a partial header line: a run killed while creating the file.
            return Ok(Resume { exists: true, partial_tail: f.partial_tail, ..Default::default() });
        }
        None => return Err(format_err(path, format!("not a hilewm results file (it does not start with a '{RESULTS_FORMAT}' header): refusing to write to it; give a new --out file"))),
    };
    if h.grid != want.grid || h.grid_hash != want.grid_hash {
        return Err(format_err(
            path,
            format!(
                "results of another grid: the file holds grid '{}' (hash {}, {} cells), this run is grid '{}' (hash {}, {} cells); \
                 a changed --episodes, --seeds or --set makes a different grid: use another --out file",
                h.grid, h.grid_hash, h.cells, want.grid, want.grid_hash, want.cells
            ),
        ));
    }
    let keys: HashSet<&str> = grid.cells.iter().map(|c| c.key.as_str()).collect();
    if let Some(r) = f.records.iter().find(|r| !keys.contains(r.key.as_str())) {
        return Err(format_err(path, format!("record '{}' is not a cell of grid '{}'", r.key, grid.name)));
    }
    Ok(Resume { exists: true, done: f.records.iter().map(|r| r.key.clone()).collect(), records: f.records, header: Some(h), valid_len: f.valid_len, partial_tail: f.partial_tail })
}

/// Whether a file holding one unfinished line is the start of a results header (headers are
/// written with `format` first), not some other file.
fn is_header_prefix(path: &Path) -> Result<bool> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let start = format!("{{\"format\":\"{RESULTS_FORMAT}\"");
    let n = bytes.len().min(start.len());
    Ok(bytes[..n] == start.as_bytes()[..n] && !bytes.contains(&b'\n'))
}

/// Refuses to add `identity`'s records to a file another identity produced, naming both.
pub fn check_identity(path: &Path, resume: &Resume, identity: &Identity) -> Result<()> {
    let Some(h) = &resume.header else { return Ok(()) };
    let detail = match &h.identity {
        Some(had) if had == identity => return Ok(()),
        Some(had) => format!(
            "its records were produced by another model, data, build or backend ({}): file {}, this run {}",
            had.differences(identity).join("; "),
            serde_json::to_string(had).expect("identities serialize"),
            serde_json::to_string(identity).expect("identities serialize")
        ),
        None => format!(
            "it records no identity (a version 1 file), so its records cannot be shown to come from this run's {}",
            serde_json::to_string(identity).expect("identities serialize")
        ),
    };
    Err(format_err(path, format!("cannot resume: {detail}; use another --out file")))
}

/// Cuts a partial last line (a killed run's) off the file, so it is never read again.
pub fn cut_tail(path: &Path, resume: &Resume) -> Result<()> {
    if resume.partial_tail == 0 {
        return Ok(());
    }
    let f = std::fs::OpenOptions::new().write(true).open(path).map_err(|e| Error::io(path, e))?;
    f.set_len(resume.valid_len).map_err(|e| Error::io(path, e))?;
    file_sync(&f, path)
}

/// Appends records to a results file, one fsync'd line each.
pub struct Appender {
    file: std::fs::File,
    path: PathBuf,
}

impl Appender {
    /// Opens `path` for appending after `resume` (from [`inspect`]): cuts a partial last line
    /// off, and writes `header` to a new file. The caller holds the file's
    /// [`WriterLock`](crate::outfile::WriterLock).
    pub fn open(path: &Path, header: &Header, resume: &Resume) -> Result<Self> {
        let io = |e| Error::io(path, e);
        let mut file = std::fs::OpenOptions::new().create(true).truncate(false).read(true).write(true).open(path).map_err(io)?;
        let fresh = resume.valid_len == 0;
        file.set_len(resume.valid_len).map_err(io)?;
        file.seek(SeekFrom::End(0)).map_err(io)?;
        let mut a = Appender { file, path: path.into() };
        if fresh {
            let h = serde_json::to_string(header).expect("header serializes");
            a.line(&h)?;
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                // Makes the new file's directory entry durable too.
                if let Ok(d) = std::fs::File::open(dir) {
                    let _ = d.sync_all();
                }
            }
        } else {
            file_sync(&a.file, path)?;
        }
        Ok(a)
    }

    fn line(&mut self, text: &str) -> Result<()> {
        let io = |e| Error::io(&self.path, e);
        let mut buf = Vec::with_capacity(text.len() + 1);
        buf.extend_from_slice(text.as_bytes());
        buf.push(b'\n');
        self.file.write_all(&buf).map_err(io)?;
        file_sync(&self.file, &self.path)
    }

    pub fn append(&mut self, rec: &SweepRecord) -> Result<()> {
        let text = serde_json::to_string(rec).map_err(|e| Error::input(format!("cannot serialize the record of {}: {e}", rec.key)))?;
        self.line(&text)
    }
}

fn file_sync(f: &std::fs::File, path: &Path) -> Result<()> {
    f.sync_data().map_err(|e| Error::io(path, e))
}

/// The backends of a sweep: the flat cells may run on their own (LeWM) model.
pub struct Models {
    pub main: Option<Box<dyn WorldModel>>,
    pub flat: Option<Box<dyn WorldModel>>,
}

impl Models {
    /// "cpu" or "gpu": the backend the models run on.
    pub fn backend_kind(&self) -> String {
        self.main.as_ref().or(self.flat.as_ref()).map_or_else(|| "none".into(), |m| m.describe().backend)
    }

    pub fn for_variant(&mut self, v: Variant) -> Result<&mut (dyn WorldModel + 'static)> {
        let m = if v == Variant::Flat && self.flat.is_some() { &mut self.flat } else { &mut self.main };
        match m {
            Some(b) => Ok(b.as_mut()),
            None => Err(Error::input(format!("no model for variant {} (give --weights)", v.name()))),
        }
    }
}

/// The cells of `cells` not yet in `resume`, in grid order.
pub fn pending(cells: &[GridCell], resume: &Resume) -> Vec<GridCell> {
    cells.iter().filter(|c| !resume.done.contains(&c.key)).cloned().collect()
}

/// Checks every cell against its model and the dataset before any work starts.
pub fn check_all(cells: &[GridCell], models: &mut Models, data: &EvalData) -> Result<()> {
    for c in cells {
        let wm = models.for_variant(c.config.variant)?;
        check_cell(&c.config, wm, data).map_err(|e| Error::config(format!("cell {} (preset {}): {e}", c.key, c.preset)))?;
    }
    Ok(())
}

/// Runs `cells` in order, appending each record as it finishes.
/// `progress(cell index, step, budget, successes)` after every env step; `done(index, record)`
/// after each cell.
pub fn run_cells(
    cells: &[GridCell],
    models: &mut Models,
    data: &EvalData,
    out: &mut Appender,
    progress: &mut dyn FnMut(usize, usize, usize, usize),
    done: &mut dyn FnMut(usize, &SweepRecord),
) -> Result<()> {
    for (i, c) in cells.iter().enumerate() {
        let wm = models.for_variant(c.config.variant)?;
        let result = run_cell(&c.config, wm, data, &mut |s, b, k| progress(i, s, b, k))?;
        let rec = SweepRecord { key: c.key.clone(), preset: c.preset.clone(), result };
        out.append(&rec)?;
        done(i, &rec);
    }
    Ok(())
}

/// The preset of a name, if it is one.
pub fn preset_of(name: &str) -> Option<Preset> {
    if name.is_empty() {
        None
    } else {
        presets::find(name).ok()
    }
}
