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

/// How each entry's error is scaled in [`compare`]: `|got - want| / max(|want|, floor)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Floor {
    /// A fixed floor, so entries of the reference near zero do not dominate.
    Abs(f64),
    /// A fraction of the reference's scale `max |want|`: `OfScale(1.0)` gives the per-tensor
    /// measure `max |got - want| / max |want|`; `OfScale(0.01)` judges entries that cancel to
    /// ~0 against 1 % of the data's scale.
    OfScale(f64),
}

/// The worst entry of a comparison that found every value finite.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Worst {
    /// Its relative error (0 when the slices are empty or equal).
    pub err: f64,
    pub index: usize,
    pub got: f64,
    pub want: f64,
}

/// Compares `got` with the reference `want` entry by entry (in f64). NaN never compares: a
/// `fold(0.0, f32::max)` would drop it and score an all-NaN output as error 0, so instead the
/// first non-finite value of either slice is an error naming its position, as is a length
/// mismatch. Used by every numeric test and by `hilewm gpu parity`.
pub fn compare<W: Copy + Into<f64>>(got: &[f32], want: &[W], floor: Floor) -> std::result::Result<Worst, String> {
    if got.len() != want.len() {
        return Err(format!("{} values, the reference has {}", got.len(), want.len()));
    }
    let want: Vec<f64> = want.iter().map(|&w| w.into()).collect();
    if let Some(i) = got.iter().position(|g| !g.is_finite()) {
        return Err(format!("value {i} of {} is {} (the reference has {})", got.len(), got[i], want[i]));
    }
    if let Some(i) = want.iter().position(|w| !w.is_finite()) {
        return Err(format!("reference value {i} of {} is {}", want.len(), want[i]));
    }
    let floor = match floor {
        Floor::Abs(f) => f,
        Floor::OfScale(frac) => frac * want.iter().fold(0.0f64, |m, w| m.max(w.abs())),
    }
    .max(1e-30);
    let mut worst = Worst { err: 0.0, index: 0, got: 0.0, want: 0.0 };
    for (i, (&g, &w)) in got.iter().zip(&want).enumerate() {
        let err = (g as f64 - w).abs() / w.abs().max(floor);
        if err > worst.err || i == 0 {
            worst = Worst { err, index: i, got: g as f64, want: w };
        }
    }
    Ok(worst)
}

/// [`compare`] within `tol`, returning the error; otherwise a panic naming `what`, the worst
/// entry and its position, or the non-finite value. For tests and checks only.
#[track_caller]
pub fn assert_close<W: Copy + Into<f64>>(what: &str, got: &[f32], want: &[W], floor: Floor, tol: f64) -> f64 {
    match compare(got, want, floor) {
        Err(e) => panic!("{what}: {e}"),
        Ok(w) if !(w.err <= tol) => {
            panic!("{what}: relative error {:.3e} > {tol:.1e} at value {} of {} ({} vs {})", w.err, w.index, got.len(), w.got, w.want)
        }
        Ok(w) => w.err,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compare_finds_the_worst_entry_and_its_position() {
        let w = compare(&[1.0, 2.5, -3.0], &[1.0f32, 2.0, -3.0], Floor::OfScale(1.0)).unwrap();
        assert_eq!((w.index, w.got, w.want), (1, 2.5, 2.0));
        assert!((w.err - 0.5 / 3.0).abs() < 1e-12);
        // An absolute floor scales each entry by its own size.
        assert!((compare(&[1.0, 2.5], &[1.0f64, 2.0], Floor::Abs(1e-3)).unwrap().err - 0.25).abs() < 1e-12);
        assert_eq!(compare::<f32>(&[], &[], Floor::OfScale(1.0)).unwrap().err, 0.0);
    }

    #[test]
    fn nan_and_infinity_fail_with_their_position_where_a_max_fold_scored_zero() {
        let nan = [f32::NAN; 4];
        // The old measure: an all-NaN output had error 0.
        assert_eq!(nan.iter().map(|x| (x - 1.0).abs()).fold(0.0, f32::max), 0.0);
        let e = compare(&nan, &[1.0f32; 4], Floor::OfScale(1.0)).unwrap_err();
        assert!(e.contains("value 0 of 4 is NaN"), "{e}");
        let e = compare(&[0.0, 1.0, f32::INFINITY], &[0.0f64, 1.0, 2.0], Floor::Abs(1e-3)).unwrap_err();
        assert!(e.contains("value 2 of 3 is inf"), "{e}");
        let e = compare(&[0.0, 1.0], &[0.0f32, f32::NAN], Floor::Abs(1e-3)).unwrap_err();
        assert!(e.contains("reference value 1 of 2 is NaN"), "{e}");
        assert!(compare(&[0.0], &[0.0f32, 1.0], Floor::Abs(1.0)).unwrap_err().contains("1 values, the reference has 2"));
        let caught = std::panic::catch_unwind(|| assert_close("emb", &[1.0, f32::NAN], &[1.0f32, 1.0], Floor::OfScale(1.0), 1e-6));
        let msg = *caught.unwrap_err().downcast::<String>().unwrap();
        assert!(msg.contains("emb: value 1 of 2 is NaN"), "{msg}");
        let caught = std::panic::catch_unwind(|| assert_close("emb", &[1.0, 1.5], &[1.0f32, 1.0], Floor::OfScale(1.0), 1e-6));
        let msg = *caught.unwrap_err().downcast::<String>().unwrap();
        assert!(msg.contains("emb: relative error 5.000e-1 > 1.0e-6 at value 1 of 2 (1.5 vs 1)"), "{msg}");
    }
}
