//! Library errors as Python exceptions, and the one way a binding runs Rust work: with the GIL
//! released and behind `catch_unwind`, so a panic (a bug) becomes a `RuntimeError` naming the
//! call instead of unwinding into the interpreter.
use hilewm::Error;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// `what: message`, as the exception type the error's kind calls for: a bad argument, file
/// content or config is a `ValueError`, a missing file `FileNotFoundError`, other I/O an
/// `OSError`, a GPU failure a `RuntimeError`.
pub fn to_py(what: &str, e: Error) -> PyErr {
    let msg = format!("{what}: {e}");
    match &e {
        Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
        Error::Io { .. } => PyOSError::new_err(msg),
        Error::Gpu(_) => PyRuntimeError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// Runs `f` without the GIL; a library error becomes the matching exception, a panic a
/// `RuntimeError` (so a bug never takes the interpreter down or surfaces as PanicException).
pub fn compute<T: Send>(py: Python<'_>, what: &str, f: impl FnOnce() -> PyResult<T> + Send) -> PyResult<T> {
    py.detach(|| catch_unwind(AssertUnwindSafe(f))).unwrap_or_else(|p| {
        let detail = p
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| p.downcast_ref::<&str>().copied())
            .unwrap_or("(no message)");
        Err(PyRuntimeError::new_err(format!("{what}: internal error (a hilewm bug, please report it): {detail}")))
    })
}

/// A library result as a Python one, prefixed with the call's name.
pub fn lib<T>(what: &str, r: hilewm::Result<T>) -> PyResult<T> {
    r.map_err(|e| to_py(what, e))
}
