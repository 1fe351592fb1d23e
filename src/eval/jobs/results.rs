//! Opening a results file for a run, in the one order every job keeps: check the path against
//! the inputs, take the writer lock (held until the run ends), read what the file holds
//! (resume), and once the models are open, check the run's identity against the file's and
//! open the appender. `eval --out` and `sweep --out` both go through here.
use super::inputs::RunInputs;
use crate::eval::identity::Identity;
use crate::eval::sweep::{self, Appender, Grid, Header, Resume};
use crate::outfile::WriterLock;
use crate::{Result, Within};
use std::path::{Path, PathBuf};

/// A results file locked for one run, and what it already holds.
pub struct ResultsTarget {
    pub path: PathBuf,
    pub resume: Resume,
    _lock: WriterLock,
}

impl ResultsTarget {
    /// Checks `path` (`flag` names it in errors) against `inputs`, locks it and reads what it
    /// holds of `grid`.
    pub fn open(path: &Path, flag: &str, grid: &Grid, inputs: &RunInputs) -> Result<Self> {
        inputs.check_output(path).within(flag)?;
        let lock = WriterLock::acquire(path)?;
        let resume = sweep::inspect(path, grid)?;
        Ok(ResultsTarget { path: path.into(), resume, _lock: lock })
    }

    /// Whether cell `key` is already in the file.
    pub fn is_done(&self, key: &str) -> bool {
        self.resume.done.contains(key)
    }

    /// The header a run of `grid` by `identity` writes, once the identity is shown to be the
    /// one of the file's records.
    pub fn header(&self, grid: &Grid, identity: Identity) -> Result<Header> {
        // A file written before headers described the high level keeps the header it has (and
        // its parts file theirs): the high level follows from the weights' fingerprint.
        let older = self.resume.header.as_ref().and_then(|h| h.identity.as_ref()).is_some_and(|had| had.high_level.is_none());
        let identity = if older { Identity { high_level: None, ..identity } } else { identity };
        sweep::check_identity(&self.path, &self.resume, &identity)?;
        Ok(Header::of_run(grid, identity))
    }

    /// The appender of the run's records after what the file holds.
    pub fn appender(&self, header: &Header) -> Result<Appender> {
        Appender::open(&self.path, header, &self.resume)
    }
}
