//! Kernels as values. A `Program` is a list of ops (a dispatch: cached pipeline + bind group +
//! grid; or a buffer copy), built once per shape class and replayed: recording it is just
//! walking the list into one command encoder. Every op's parameter block lives in one uniform
//! buffer owned by the program, at its own aligned offset, so replaying writes nothing.
use super::kernels::*;
use super::profile::Profiler;
use super::GpuContext;
use bytemuck::Pod;

pub enum Op {
    Dispatch { pipeline: wgpu::ComputePipeline, bind_group: wgpu::BindGroup, groups: [u32; 3], kernel: &'static str, stage: String },
    Copy { src: wgpu::Buffer, src_off: u64, dst: wgpu::Buffer, dst_off: u64, bytes: u64 },
}

pub struct Program {
    pub ops: Vec<Op>,
    _params: Option<wgpu::Buffer>,
}

impl Program {
    pub fn dispatches(&self) -> usize {
        self.ops.iter().filter(|o| matches!(o, Op::Dispatch { .. })).count()
    }

    /// Records every op. Without a profiler, consecutive dispatches share one compute pass;
    /// with one, each dispatch gets its own pass with begin/end timestamps.
    pub fn record(&self, enc: &mut wgpu::CommandEncoder, mut prof: Option<&mut Profiler>) {
        let mut i = 0;
        while i < self.ops.len() {
            match &self.ops[i] {
                Op::Copy { src, src_off, dst, dst_off, bytes } => {
                    enc.copy_buffer_to_buffer(src, *src_off, dst, *dst_off, *bytes);
                    i += 1;
                }
                Op::Dispatch { .. } => {
                    if let Some(p) = prof.as_deref_mut() {
                        if let Op::Dispatch { pipeline, bind_group, groups, kernel, stage } = &self.ops[i] {
                            let tw = p.next(kernel, stage);
                            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                                label: Some(kernel),
                                timestamp_writes: tw.as_ref().map(|(qs, a, b)| wgpu::ComputePassTimestampWrites {
                                    query_set: qs,
                                    beginning_of_pass_write_index: Some(*a),
                                    end_of_pass_write_index: Some(*b),
                                }),
                            });
                            pass.set_pipeline(pipeline);
                            pass.set_bind_group(0, bind_group, &[]);
                            pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
                        }
                        i += 1;
                        continue;
                    }
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("hilewm"), timestamp_writes: None });
                    while let Some(Op::Dispatch { pipeline, bind_group, groups, .. }) = self.ops.get(i) {
                        pass.set_pipeline(pipeline);
                        pass.set_bind_group(0, bind_group, &[]);
                        pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
                        i += 1;
                    }
                }
            }
        }
    }
}

enum Pending {
    Dispatch { kernel: Kernel, buffers: Vec<wgpu::Buffer>, param_off: u64, param_len: u64, groups: [u32; 3], stage: String },
    Copy { src: wgpu::Buffer, src_off: u64, dst: wgpu::Buffer, dst_off: u64, bytes: u64 },
}

/// Collects ops; `finish` creates the parameter buffer and the bind groups.
pub struct ProgramBuilder<'a> {
    ctx: &'a GpuContext,
    params: Vec<u8>,
    ops: Vec<Pending>,
    align: usize,
    stage: String,
    /// The operand type: of every GEMM's weights (as uploaded) and of the q/k/v rows that
    /// `gemm_qkv` writes and `attention` / `rows_qkv` read. Every other buffer is f32.
    operands: Elem,
}

impl<'a> ProgramBuilder<'a> {
    /// A builder of f32 programs.
    pub fn new(ctx: &'a GpuContext) -> Self {
        Self::with_operands(ctx, Elem::F32)
    }

    /// A builder whose GEMM weights and q/k/v rows are `operands` (f16 needs shader-f16).
    pub fn with_operands(ctx: &'a GpuContext, operands: Elem) -> Self {
        let align = ctx.dev.limits.min_uniform_buffer_offset_alignment.max(16) as usize;
        ProgramBuilder { ctx, params: Vec::new(), ops: Vec::new(), align, stage: "other".into(), operands }
    }

    /// Stage name that the following dispatches are attributed to in profiles.
    pub fn stage(&mut self, name: impl Into<String>) -> &mut Self {
        self.stage = name.into();
        self
    }

    pub(super) fn push<P: Pod>(&mut self, kernel: Kernel, params: &P, buffers: Vec<wgpu::Buffer>, groups: [u32; 3]) {
        let off = self.params.len().div_ceil(self.align) * self.align;
        self.params.resize(off, 0);
        self.params.extend_from_slice(bytemuck::bytes_of(params));
        let len = std::mem::size_of::<P>() as u64;
        self.ops.push(Pending::Dispatch { kernel, buffers, param_off: off as u64, param_len: len, groups, stage: self.stage.clone() });
    }

    /// `out = epilogue(x W^T)`; `bias` required iff the params say so, `gate` iff gated.
    /// Picks the tile by problem size (`GemmTile::for_shape`).
    pub fn gemm(&mut self, p: GemmParams, x: &wgpu::Buffer, w: &wgpu::Buffer, bias: Option<&wgpu::Buffer>, gate: Option<&wgpu::Buffer>, out: &wgpu::Buffer) {
        self.gemm_tiled(GemmTile::for_shape(p.m, p.n), p, x, w, bias, gate, out);
    }

    #[allow(clippy::too_many_arguments)]
    pub fn gemm_tiled(&mut self, tile: GemmTile, p: GemmParams, x: &wgpu::Buffer, w: &wgpu::Buffer, bias: Option<&wgpu::Buffer>, gate: Option<&wgpu::Buffer>, out: &wgpu::Buffer) {
        self.gemm_into(tile, Elem::F32, p, x, w, bias, gate, out);
    }

    /// A GEMM whose output is the packed q/k/v rows an attention reads: stored in the operand
    /// type (no residual: the f16 output is never read back into an epilogue).
    pub fn gemm_qkv(&mut self, p: GemmParams, x: &wgpu::Buffer, w: &wgpu::Buffer, bias: Option<&wgpu::Buffer>, out: &wgpu::Buffer) {
        debug_assert_eq!(p.residual(), 0);
        let tile = GemmTile::for_shape(p.m, p.n);
        self.gemm_into(tile, self.operands, p, x, w, bias, None, out);
    }

    #[allow(clippy::too_many_arguments)]
    fn gemm_into(&mut self, tile: GemmTile, out_elem: Elem, p: GemmParams, x: &wgpu::Buffer, w: &wgpu::Buffer, bias: Option<&wgpu::Buffer>, gate: Option<&wgpu::Buffer>, out: &wgpu::Buffer) {
        debug_assert_eq!(p.has_bias(), bias.is_some());
        debug_assert_eq!(p.residual() == 2, gate.is_some());
        let d = &self.ctx.dummy;
        let g = p.groups(tile);
        self.push(Kernel::Gemm { tile, w: self.operands, out: out_elem }, &p, vec![x.clone(), w.clone(), bias.unwrap_or(d).clone(), gate.unwrap_or(d).clone(), out.clone()], g);
    }

    /// LayerNorm (+affine / modulation / second affine norm, per the params' flags).
    pub fn norm(&mut self, p: NormParams, x: &wgpu::Buffer, gb1: Option<&wgpu::Buffer>, modu: Option<&wgpu::Buffer>, gb2: Option<&wgpu::Buffer>, out: &wgpu::Buffer) {
        let d = &self.ctx.dummy;
        let g = p.groups();
        self.push(Kernel::Norm, &p, vec![x.clone(), gb1.unwrap_or(d).clone(), modu.unwrap_or(d).clone(), gb2.unwrap_or(d).clone(), out.clone()], g);
    }

    /// Attention over q/k/v rows in the operand type (as `gemm_qkv` wrote them); f32 output.
    pub fn attention(&mut self, p: AttnParams, qkv: &wgpu::Buffer, lens: Option<&wgpu::Buffer>, out: &wgpu::Buffer) {
        let k = attention_variant(p.dh as usize, self.operands);
        let d = &self.ctx.dummy;
        let g = p.groups();
        self.push(k, &p, vec![qkv.clone(), lens.unwrap_or(d).clone(), out.clone()], g);
    }

    pub fn rows(&mut self, p: RowsParams, a: &wgpu::Buffer, b: Option<&wgpu::Buffer>, out: &wgpu::Buffer) {
        self.rows_of(Elem::F32, p, a, b, out);
    }

    /// `rows` reading q/k/v rows (in the operand type) into f32 rows.
    pub fn rows_qkv(&mut self, p: RowsParams, qkv: &wgpu::Buffer, out: &wgpu::Buffer) {
        self.rows_of(self.operands, p, qkv, None, out);
    }

    fn rows_of(&mut self, a_elem: Elem, p: RowsParams, a: &wgpu::Buffer, b: Option<&wgpu::Buffer>, out: &wgpu::Buffer) {
        debug_assert_eq!(p.has_b(), b.is_some());
        let d = &self.ctx.dummy;
        let g = p.groups();
        self.push(Kernel::Rows { a: a_elem }, &p, vec![a.clone(), b.unwrap_or(d).clone(), out.clone()], g);
    }

    pub fn cost(&mut self, p: CostParams, z: &wgpu::Buffer, goal: &wgpu::Buffer, out: &wgpu::Buffer) {
        let g = p.groups();
        self.push(Kernel::Cost, &p, vec![z.clone(), goal.clone(), out.clone()], g);
    }

    pub fn patch(&mut self, p: PatchParams, pixels: &wgpu::Buffer, out: &wgpu::Buffer) {
        let g = p.groups();
        self.push(Kernel::Patch, &p, vec![pixels.clone(), out.clone()], g);
    }

    pub fn conv_cols(&mut self, p: ConvColsParams, input: &wgpu::Buffer, out: &wgpu::Buffer) {
        let g = p.groups();
        self.push(Kernel::ConvCols, &p, vec![input.clone(), out.clone()], g);
    }

    pub fn copy(&mut self, src: &wgpu::Buffer, src_off: u64, dst: &wgpu::Buffer, dst_off: u64, bytes: u64) {
        if bytes > 0 {
            self.ops.push(Pending::Copy { src: src.clone(), src_off, dst: dst.clone(), dst_off, bytes });
        }
    }

    pub fn finish(self) -> Program {
        let dev = &self.ctx.dev.device;
        let pbuf = (!self.params.is_empty()).then(|| {
            use wgpu::util::DeviceExt;
            dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("params"),
                contents: &self.params,
                usage: wgpu::BufferUsages::UNIFORM,
            })
        });
        let mut ops = Vec::with_capacity(self.ops.len());
        for op in self.ops {
            match op {
                Pending::Copy { src, src_off, dst, dst_off, bytes } => ops.push(Op::Copy { src, src_off, dst, dst_off, bytes }),
                Pending::Dispatch { kernel, buffers, param_off, param_len, groups, stage } => {
                    let pipeline = self.ctx.pipelines.get(dev, kernel);
                    let layout = pipeline.get_bind_group_layout(0);
                    let pb = pbuf.as_ref().expect("a dispatch always has params");
                    let mut entries = vec![wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: pb,
                            offset: param_off,
                            size: wgpu::BufferSize::new(param_len),
                        }),
                    }];
                    for (i, b) in buffers.iter().enumerate() {
                        entries.push(wgpu::BindGroupEntry { binding: i as u32 + 1, resource: b.as_entire_binding() });
                    }
                    let bind_group = dev.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(kernel.name()), layout: &layout, entries: &entries });
                    ops.push(Op::Dispatch { pipeline, bind_group, groups, kernel: kernel.name(), stage });
                }
            }
        }
        Program { ops, _params: pbuf }
    }
}
