//! The packed GEMM's geometry and the arguments of one microkernel call, shared by the kernels.

/// Columns per packed panel: two 16-lane AVX-512 vectors (four 8-lane AVX2 ones).
pub const NR: usize = 32;
/// Rows per call of the AVX-512 microkernel (12 x 2 accumulators + 2 weight vectors fit its 32
/// registers); the AVX2 and portable kernels take the same row blocks.
pub const MR: usize = 12;

/// One microkernel call: `R` rows x one panel.
#[derive(Clone, Copy)]
pub(crate) struct Args {
    pub(crate) x: *const f32,
    pub(crate) xs: usize,
    pub(crate) k: usize,
    pub(crate) b: *const f32,
    pub(crate) bias: *const f32,
    pub(crate) accumulate: bool,
    pub(crate) out: *mut f32,
    pub(crate) os: usize,
    pub(crate) ncols: usize,
}
