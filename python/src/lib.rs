//! The native half of the `hilewm` Python package (python/hilewm/ is the other): thin PyO3
//! classes over the library. Arguments arrive already checked and converted by the Python
//! layer; everything is checked again here, and every call runs without the GIL behind
//! `catch_unwind` (`errors::compute`).
mod arrays;
mod errors;
mod interrupt;
mod library;
mod model;
mod planner;
mod solve;
mod tensors;

use pyo3::prelude::*;

/// Where the shipped PushT files are in the source tree this package was built from.
#[pyfunction]
fn shipped_dir() -> &'static str {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../weights/pusht")
}

/// Whether this build has the GPU backend (the `gpu` feature).
#[pyfunction]
fn has_gpu() -> bool {
    cfg!(feature = "gpu")
}

/// Panics inside a binding call, for the test that a panic reaches Python as a RuntimeError.
#[pyfunction]
fn _panic_in_rust(py: Python<'_>, message: String) -> PyResult<()> {
    errors::compute(py, "_panic_in_rust", || panic!("{message}"))
}

#[pymodule]
fn _hilewm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<model::Model>()?;
    m.add_class::<solve::Solver>()?;
    m.add_function(wrap_pyfunction!(tensors::read_tensors, m)?)?;
    m.add_class::<library::PushT>()?;
    m.add_class::<planner::Planner>()?;
    m.add_function(wrap_pyfunction!(library::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(shipped_dir, m)?)?;
    m.add_function(wrap_pyfunction!(has_gpu, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_in_rust, m)?)?;
    Ok(())
}
