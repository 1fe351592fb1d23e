//! The VQ codebook of a VQ macro encoder (the paper's VQ macro-actions): after the output
//! projection, each latent is replaced by its nearest code (squared Euclidean distance, ties
//! to the lower index, as `torch.argmin` picks). The high predictor reads the code itself, so
//! a quantized latent is bit-for-bit a codebook row on every backend.

/// `size` codes of `dim` values each, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Codebook {
    pub size: usize,
    pub dim: usize,
    pub codes: Vec<f32>,
}

/// The nearest code per latent and those codes' rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Quantized {
    /// `[rows, dim]`: codebook rows.
    pub latents: Vec<f32>,
    /// `[rows]`: code indices.
    pub codes: Vec<u32>,
}

/// What the macro encoder hands on: latents `[b, d_l]` (codebook rows for a VQ encoder) and,
/// for a VQ encoder, the chosen code of each.
#[derive(Clone, Debug, PartialEq)]
pub struct MacroOut {
    pub latents: Vec<f32>,
    pub codes: Option<Vec<u32>>,
}

impl Codebook {
    /// Panics unless `codes` holds `size * dim` values (the loader checked the tensor shape).
    pub fn new(size: usize, dim: usize, codes: Vec<f32>) -> Self {
        assert_eq!(codes.len(), size * dim, "codebook shape");
        Codebook { size, dim, codes }
    }

    pub fn code(&self, i: usize) -> &[f32] {
        &self.codes[i * self.dim..(i + 1) * self.dim]
    }

    /// Index of the code nearest to `z` (`dim` values). The distance is summed directly as
    /// sum (z - c)^2 in f32, in coordinate order, the same sum the WGSL kernel forms, so both
    /// backends pick the same code whenever the two nearest differ by more than rounding.
    pub fn nearest(&self, z: &[f32]) -> u32 {
        let mut best = (0usize, f32::INFINITY);
        for i in 0..self.size {
            let d: f32 = z.iter().zip(self.code(i)).map(|(a, c)| (a - c) * (a - c)).sum();
            if d < best.1 {
                best = (i, d);
            }
        }
        best.0 as u32
    }

    /// Nearest codes of `latents` (`[rows, dim]`) and their rows.
    pub fn quantize(&self, latents: &[f32]) -> Quantized {
        let codes: Vec<u32> = latents.chunks(self.dim).map(|z| self.nearest(z)).collect();
        Quantized { latents: self.rows(&codes), codes }
    }

    /// The rows `[codes.len(), dim]` of `codes` (each < `size`).
    pub fn rows(&self, codes: &[u32]) -> Vec<f32> {
        codes.iter().flat_map(|&c| self.code(c as usize).iter().copied()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_code_by_hand_with_ties_to_the_lower_index() {
        // Codes (0,0), (2,0), (0,2), (2,0) again: (1.2, 0) is nearer (2,0) (0.64) than (0,0) (1.44).
        let cb = Codebook::new(4, 2, vec![0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 2.0, 0.0]);
        let q = cb.quantize(&[1.2, 0.0, -1.0, 0.1, 0.1, 5.0, 1.0, 1.0]);
        // (1, 1) is equidistant from codes 1, 2 and 3 and from 0: the lowest index, 0, wins.
        assert_eq!(q.codes, vec![1, 0, 2, 0]);
        assert_eq!(q.latents, vec![2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0]);
    }
}
