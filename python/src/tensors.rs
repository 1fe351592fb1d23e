//! safetensors files and `forward` inputs as dicts of numpy arrays: u8 stays u8, integers
//! become int64, every float dtype float32 (as the library widens them).
use crate::arrays::{out, slice};
use crate::errors::lib;
use hilewm::weights::{Entry, TensorFile};
use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use safetensors::tensor::Dtype;

/// A numpy array (uint8, int64 or float32, C-contiguous) as a tensor-file entry.
pub fn entry(name: &str, v: &Bound<'_, PyAny>) -> PyResult<Entry> {
    if let Ok(a) = v.cast::<PyArrayDyn<u8>>() {
        let r = a.readonly();
        let (s, shape) = slice(name, &r)?;
        return Ok(Entry::from_u8(shape, s.to_vec()));
    }
    if let Ok(a) = v.cast::<PyArrayDyn<i64>>() {
        let r = a.readonly();
        let (s, shape) = slice(name, &r)?;
        return Ok(Entry::from_i64(shape, s));
    }
    if let Ok(a) = v.cast::<PyArrayDyn<f32>>() {
        let r: PyReadonlyArrayDyn<'_, f32> = a.readonly();
        let (s, shape) = slice(name, &r)?;
        return Ok(Entry::from_f32(shape, s));
    }
    let got = v.getattr("dtype").map(|d| d.to_string()).unwrap_or_else(|_| v.get_type().to_string());
    Err(PyTypeError::new_err(format!("inputs[{name:?}]: expected a uint8, int64 or float32 numpy array, got {got}")))
}

/// Every tensor of `file` as numpy.
pub fn to_dict<'py>(py: Python<'py>, file: &TensorFile) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, e) in &file.tensors {
        let shape = e.shape.clone();
        match e.dtype {
            Dtype::U8 => d.set_item(name, out(py, shape, e.bytes.clone())?)?,
            Dtype::I64 | Dtype::I32 | Dtype::U32 => d.set_item(name, out(py, shape, lib(name, e.to_i64(name))?)?)?,
            _ => d.set_item(name, out(py, shape, lib(name, e.to_f32(name))?.data)?)?,
        }
    }
    Ok(d)
}

/// `hilewm.read_tensors(path)`: a safetensors file as a dict of numpy arrays.
#[pyfunction]
pub fn read_tensors<'py>(py: Python<'py>, path: std::path::PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let f = crate::errors::compute(py, "read_tensors", || lib("read_tensors", TensorFile::read(&path)))?;
    to_dict(py, &f)
}
