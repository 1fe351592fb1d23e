//! Host tensors: a shape and row-major f32 data. Everything numeric in hilewm is f32 on the host.
use crate::{Error, Result};

#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Tensor {
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Result<Self> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(Error::Shape { what: "tensor data".into(), expected: shape, got: vec![data.len()] });
        }
        Ok(Tensor { shape, data })
    }
    pub fn zeros(shape: Vec<usize>) -> Self {
        let n = shape.iter().product();
        Tensor { shape, data: vec![0.0; n] }
    }
    /// Fails naming `what` unless the shape is exactly `expected`.
    pub fn expect_shape(&self, what: &str, expected: &[usize]) -> Result<()> {
        if self.shape != expected {
            return Err(Error::Shape { what: what.into(), expected: expected.to_vec(), got: self.shape.clone() });
        }
        Ok(())
    }
}

/// Largest relative error `|a-b| / max(|b|, floor)` over two slices; `floor` keeps
/// near-zero references from dominating. Used by parity tests and `hilewm` checks.
pub fn max_rel_err(a: &[f32], b: &[f32], floor: f32) -> f32 {
    assert_eq!(a.len(), b.len(), "max_rel_err on slices of different lengths");
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / y.abs().max(floor)).fold(0.0, f32::max)
}

/// Relative error of whole vectors: ||a-b|| / ||b||.
pub fn rel_l2_err(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "rel_l2_err on slices of different lengths");
    let num: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
    let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
    (num.sqrt() / den.sqrt().max(1e-30)) as f32
}
