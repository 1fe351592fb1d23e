//! The one library error type. Every variant names what was wrong (file, key, shape, value),
//! so a user can fix the input without reading the code.
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// A file that is not what it claims to be (truncated, bad header, wrong format).
    #[error("{path}: {detail}")]
    Format { path: String, detail: String },
    /// Weights that parse but do not match the model: every problem, one per line.
    #[error("weights {path} do not match the model config ({count} problems):\n{report}")]
    Validation { path: String, count: usize, report: String },
    #[error("config: {0}")]
    Config(String),
    /// A tensor or buffer of the wrong shape handed to a library call.
    #[error("{what}: expected shape {expected:?}, got {got:?}")]
    Shape { what: String, expected: Vec<usize>, got: Vec<usize> },
    /// Any other bad argument (empty batch, out-of-range value, inconsistent options).
    #[error("invalid input: {0}")]
    Input(String),
    /// Dataset content that fails validation.
    #[error("dataset {path}: {detail}")]
    Data { path: String, detail: String },
    #[error("GPU: {0}")]
    Gpu(String),
    /// `source` while handling `what` (a request field such as `--out`, a file): shown as
    /// `what`, with `source` as its cause, so a front prints both.
    #[error("{what}")]
    Context { what: String, source: Box<Error> },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
    pub fn input(msg: impl Into<String>) -> Self {
        Error::Input(msg.into())
    }
    pub fn config(msg: impl Into<String>) -> Self {
        Error::Config(msg.into())
    }
}

/// `.within(what)` on a library result: its error becomes the cause of [`Error::Context`].
pub trait Within<T> {
    fn within(self, what: impl Into<String>) -> Result<T>;
}

impl<T> Within<T> for Result<T> {
    fn within(self, what: impl Into<String>) -> Result<T> {
        self.map_err(|source| Error::Context { what: what.into(), source: Box::new(source) })
    }
}
