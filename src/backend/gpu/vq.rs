//! The VQ macro encoder's last step on the device: the nearest codebook row per latent
//! (`shaders/vq.wgsl`), written with its index beside the latents so one read-back returns
//! both (`[count, d_l]` latents, then `count` indices as f32).
use super::kernels::{grid, Kernel};
use super::program::ProgramBuilder;
use bytemuck::{Pod, Zeroable};

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct VqParams {
    pub rows: u32,
    pub k: u32,
    pub d: u32,
    /// Output row of the first latent (the chunk's offset in the call).
    pub first: u32,
    /// Where the indices start in the output (`count * d` for the whole call).
    pub idx_off: u32,
    pub _p: [u32; 3],
}

impl VqParams {
    pub fn new(rows: usize, codes: usize, dim: usize, first: usize, count: usize) -> Self {
        VqParams { rows: rows as u32, k: codes as u32, d: dim as u32, first: first as u32, idx_off: (count * dim) as u32, _p: [0; 3] }
    }
}

impl ProgramBuilder<'_> {
    /// Nearest codes of the latents `z` (`p.rows` x `p.d`) in `codebook` into `out`.
    pub fn vq(&mut self, p: VqParams, z: &wgpu::Buffer, codebook: &wgpu::Buffer, out: &wgpu::Buffer) {
        let g = grid(p.rows as usize, 256);
        self.push(Kernel::Vq, &p, vec![z.clone(), codebook.clone(), out.clone()], g);
    }
}

/// Splits a VQ read-back (`count * dim` latents, then `count` indices) into its two parts.
pub fn split(mut out: Vec<f32>, count: usize, dim: usize) -> (Vec<f32>, Vec<u32>) {
    let codes = out.split_off(count * dim).iter().map(|&c| c as u32).collect();
    (out, codes)
}
