//! The results file: JSON lines, a header naming the grid (name and a hash of every resolved
//! cell), then one record per finished cell, each written with a single `write` and fsync'd.
//! A killed run therefore leaves at most one partial last line, which the next run cuts off;
//! a rerun skips every cell whose key is already recorded.
use super::grid::Grid;
use crate::{Error, Result};
use crate::eval::identity::Identity;
use crate::eval::records::CellResult;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

pub const RESULTS_FORMAT: &str = "hilewm-sweep-results";

/// Version 2 added the producer's identity to the header; version 1 files are still read.
pub const RESULTS_VERSION: u32 = 2;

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
    let f = read_lines::<SweepRecord>(path, RESULTS_FORMAT, "results")?;
    for r in &f.items {
        check_record(path, &r.key, &r.result)?;
    }
    Ok(ResultsFile { path: path.into(), header: f.header, records: f.items, valid_len: f.valid_len, partial_tail: f.partial_tail })
}

/// Refuses a record whose summary disagrees with its per-episode records, naming the cell.
pub(super) fn check_record(path: &Path, key: &str, result: &CellResult) -> Result<()> {
    match result.disagreement() {
        Some(why) => Err(format_err(path, format!("record '{key}': {why}; the line was edited or corrupted (reports count the per-episode records): fix or remove it"))),
        None => Ok(()),
    }
}

/// A JSON-lines file of this module's layout: a header of format `format`, then items.
pub(super) struct Lines<T> {
    pub header: Option<Header>,
    pub items: Vec<T>,
    pub valid_len: u64,
    pub partial_tail: u64,
}

/// Reads a file of header `format` and items of type `T` (`what` names them in errors), as
/// [`read_results`] describes.
pub(super) fn read_lines<T: serde::de::DeserializeOwned>(path: &Path, format: &str, what: &str) -> Result<Lines<T>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut header = None;
    let mut items = Vec::new();
    let mut pos = 0usize;
    let mut line_no = 0usize;
    while pos < bytes.len() {
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map(|i| pos + i);
        let line = &bytes[pos..end.unwrap_or(bytes.len())];
        line_no += 1;
        let is_last = end.is_none_or(|e| e + 1 >= bytes.len());
        let text = std::str::from_utf8(line).ok().map(str::trim);
        let parsed: Option<serde_json::Value> = text.and_then(|t| serde_json::from_str(t).ok());
        // What follows the last good line, when it is no whole line: a killed run's tail.
        let tail = Lines { header: header.clone(), items: Vec::new(), valid_len: pos as u64, partial_tail: (bytes.len() - pos) as u64 };
        let Some(v) = parsed else {
            if let (Some(e), Some("")) = (end, text) {
                pos = e + 1;
                continue;
            }
            if is_last {
                return Ok(Lines { items, ..tail });
            }
            return Err(format_err(path, format!("line {line_no} is not a JSON record (only the last line may be cut short)")));
        };
        // A last line without its newline that parses as a whole header or record is kept
        // (its run was stopped between the two writes); the newline is added by the next
        // append or cut (see `end_line`). One that does not parse as one is a partial tail.
        let unended = end.is_none();
        if header.is_none() && v.get("format").is_none() {
            if unended {
                return Ok(Lines { items, ..tail });
            }
            return Err(format_err(path, format!("not a hilewm {what} file: line {line_no} is not a '{format}' header; give a {what} file (or a new file name)")));
        }
        if v.get("format").is_some() {
            if line_no != 1 {
                return Err(format_err(path, format!("line {line_no}: a header after the first line (two {what} files concatenated?)")));
            }
            let h: Header = match serde_json::from_value(v) {
                Ok(h) => h,
                Err(_) if unended => return Ok(Lines { items, ..tail }),
                Err(e) => return Err(format_err(path, format!("header: {e}"))),
            };
            if h.format != format || !(1..=RESULTS_VERSION).contains(&h.version) {
                return Err(format_err(path, format!("header says format '{}' version {}, expected '{format}' version {RESULTS_VERSION}", h.format, h.version)));
            }
            header = Some(h);
        } else {
            match serde_json::from_value(v) {
                Ok(item) => items.push(item),
                Err(_) if unended => return Ok(Lines { items, ..tail }),
                Err(e) => return Err(format_err(path, format!("line {line_no} is not a {what} record: {e}"))),
            }
        }
        pos = end.map_or(bytes.len(), |e| e + 1);
    }
    Ok(Lines { header, items, valid_len: pos as u64, partial_tail: 0 })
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
                 a changed --episodes, --seeds or --set makes a different grid: use another --out file (to add a seed, run it into a file of its own \
                 and give both files to `hilewm report`, which merges them into one row)",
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

/// Cuts a partial last line (a killed run's) off the file, so it is never read again, and
/// ends a whole last record that lacks its newline.
pub fn cut_tail(path: &Path, resume: &Resume) -> Result<()> {
    if !resume.exists || resume.valid_len == 0 {
        return Ok(());
    }
    let mut f = std::fs::OpenOptions::new().read(true).write(true).open(path).map_err(|e| Error::io(path, e))?;
    if resume.partial_tail > 0 {
        f.set_len(resume.valid_len).map_err(|e| Error::io(path, e))?;
    }
    if end_line(&mut f, path)? || resume.partial_tail > 0 {
        file_sync(&f, path)?;
    }
    Ok(())
}

/// Adds the newline a file's last line lacks (a whole record whose run stopped before it);
/// true when it wrote one. Leaves the file positioned at its end.
fn end_line(f: &mut std::fs::File, path: &Path) -> Result<bool> {
    let io = |e| Error::io(path, e);
    let len = f.seek(SeekFrom::End(0)).map_err(io)?;
    if len == 0 {
        return Ok(false);
    }
    f.seek(SeekFrom::End(-1)).map_err(io)?;
    let mut last = [0u8];
    f.read_exact(&mut last).map_err(io)?;
    if last[0] == b'\n' {
        return Ok(false);
    }
    f.write_all(b"\n").map_err(io)?;
    Ok(true)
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
        Self::open_at(path, header, resume.valid_len)
    }

    /// Opens `path` for appending after its first `valid_len` bytes (cutting off what follows),
    /// writing `header` first when `valid_len` is 0.
    pub(super) fn open_at(path: &Path, header: &Header, valid_len: u64) -> Result<Self> {
        let io = |e| Error::io(path, e);
        let mut file = std::fs::OpenOptions::new().create(true).truncate(false).read(true).write(true).open(path).map_err(io)?;
        let fresh = valid_len == 0;
        file.set_len(valid_len).map_err(io)?;
        end_line(&mut file, path)?;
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
        self.append_item(&rec.key, rec)
    }

    /// Appends one item (the record or part of cell `key`) as a line.
    pub(super) fn append_item<T: Serialize>(&mut self, key: &str, item: &T) -> Result<()> {
        let text = serde_json::to_string(item).map_err(|e| Error::input(format!("cannot serialize the record of {key}: {e}")))?;
        self.line(&text)
    }
}

fn file_sync(f: &std::fs::File, path: &Path) -> Result<()> {
    f.sync_data().map_err(|e| Error::io(path, e))
}
