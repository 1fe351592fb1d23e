//! numpy in and out. The Python layer (`hilewm/_checks.py`) has already converted arguments to
//! C-contiguous arrays of the right dtype, naming the argument when it could not; here they
//! are borrowed without a copy, and a non-contiguous one is refused again (never trusted).
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{Element, IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// The data of `a` as one slice, and its shape; `name` is the Python argument.
pub fn slice<'a, T: Element>(name: &str, a: &'a PyReadonlyArrayDyn<'_, T>) -> PyResult<(&'a [T], Vec<usize>)> {
    let shape = a.shape().to_vec();
    let s = a.as_slice().map_err(|_| PyValueError::new_err(format!("{name}: expected a C-contiguous array, got strides {:?}", a.strides())))?;
    Ok((s, shape))
}

/// `name` must have `ndim` dimensions.
pub fn dims(name: &str, shape: &[usize], ndim: usize, layout: &str) -> PyResult<()> {
    if shape.len() != ndim {
        return Err(PyValueError::new_err(format!("{name}: expected shape {layout}, got {shape:?}")));
    }
    Ok(())
}

/// A new numpy array of `shape` owning `data`.
pub fn out<'py, T: Element>(py: Python<'py>, shape: Vec<usize>, data: Vec<T>) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let a = ArrayD::from_shape_vec(IxDyn(&shape), data).map_err(|e| PyValueError::new_err(format!("output of shape {shape:?}: {e}")))?;
    Ok(a.into_pyarray(py))
}
