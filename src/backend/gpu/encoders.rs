//! The ViT image encoder (+ projector) and the macro-action encoder g as programs, chunked
//! over images / action chunks like the rollouts.
use super::kernels::*;
use super::program::{Program, ProgramBuilder};
use super::weights::{GCnn, GLinear, GMacro, GProj, GVit};
use super::vq::VqParams;
use super::GpuContext;

fn lin(pb: &mut ProgramBuilder, l: &GLinear, rows: usize, act: Act, res: Residual, x: &wgpu::Buffer, out: &wgpu::Buffer) {
    let p = GemmParams::new(rows, l.dout, l.din).with_flags(l.b.is_some(), act, res);
    pb.gemm(p, x, &l.w, l.b.as_ref(), None, out);
}

/// As `lin`, into packed q/k/v rows stored in the program's operand type.
fn lin_qkv(pb: &mut ProgramBuilder, l: &GLinear, rows: usize, x: &wgpu::Buffer, out: &wgpu::Buffer) {
    let p = GemmParams::new(rows, l.dout, l.din).with_flags(l.b.is_some(), Act::None, Residual::None);
    pb.gemm_qkv(p, x, &l.w, l.b.as_ref(), out);
}

/// As `lin`, writing (and accumulating into) output rows `omap(r)`.
#[allow(clippy::too_many_arguments)]
fn lin_mapped(pb: &mut ProgramBuilder, l: &GLinear, rows: usize, act: Act, res: Residual, x: &wgpu::Buffer, out: &wgpu::Buffer, omap: RowMap) {
    let mut p = GemmParams::new(rows, l.dout, l.din).with_flags(l.b.is_some(), act, res);
    p.omap = omap;
    pb.gemm(p, x, &l.w, l.b.as_ref(), None, out);
}

/// Chunk-sized activations of one transformer encoder (either one).
pub struct EncoderArena {
    pub cap: usize,
    cols: wgpu::Buffer,
    pe: wgpu::Buffer,
    x: wgpu::Buffer,
    x2: wgpu::Buffer,
    qkv: wgpu::Buffer,
    att: wgpu::Buffer,
    mh: wgpu::Buffer,
    cls: wgpu::Buffer,
    ph: wgpu::Buffer,
    outc: wgpu::Buffer,
}

/// Floats per item (image or chunk) of each arena buffer.
pub fn vit_rows(v: &GVit, proj: &GProj) -> Vec<usize> {
    let c = &v.cfg;
    let (t, np, hid) = (c.tokens(), c.tokens() - 1, c.hidden);
    vec![np * 3 * c.patch_size * c.patch_size, np * hid, t * hid, t * hid, t * 3 * hid, t * hid, t * c.mlp, hid, proj.fc1.dout, proj.fc2.dout]
}

/// Floats per image of each arena buffer for the conv encoder: the largest im2col block
/// (`cols`), the largest feature map (`pe`, which every conv GEMM overwrites in place of its
/// input once the im2col has read it), the embedding (`cls`) and the head; the transformer
/// slots stay empty.
pub fn cnn_rows(v: &GCnn, proj: &GProj) -> Vec<usize> {
    let c = &v.cfg;
    let layers = 0..c.channels.len();
    let cols = layers.clone().map(|i| c.size_after(i).pow(2) * c.kernels[i].pow(2) * c.in_channels(i)).max().unwrap_or(0);
    let map = layers.map(|i| c.size_after(i).pow(2) * c.channels[i]).max().unwrap_or(0);
    vec![cols, map, 0, 0, 0, 0, 0, c.hidden, proj.fc1.dout, proj.fc2.dout]
}

pub fn macro_rows(g: &GMacro, max_len: usize) -> Vec<usize> {
    let c = &g.cfg;
    let (t, md) = (max_len + 1, c.model_dim);
    vec![1, max_len * md, t * md, t * md, t * 3 * md, t * md, t * c.mlp_dim, md, 1, c.latent_dim]
}

impl EncoderArena {
    pub fn new(ctx: &GpuContext, rows: &[usize], cap: usize) -> Self {
        let b = |i: usize, l: &str| ctx.buffer(l, (rows[i] * cap * 4) as u64);
        EncoderArena {
            cap,
            cols: b(0, "patches"),
            pe: b(1, "tokens"),
            x: b(2, "residual"),
            x2: b(3, "residual 2"),
            qkv: b(4, "qkv"),
            att: b(5, "attention"),
            mh: b(6, "mlp hidden"),
            cls: b(7, "cls"),
            ph: b(8, "head hidden"),
            outc: b(9, "chunk out"),
        }
    }
}

/// `[count, S, S, 3]` u8 (packed in u32 words) -> projected CLS latents, copied to `out`.
pub fn build_vit(ctx: &GpuContext, v: &GVit, proj: &GProj, a: &EncoderArena, pixels: &wgpu::Buffer, out: &wgpu::Buffer, count: usize) -> Program {
    let c = &v.cfg;
    let (t, np, hid) = (c.tokens(), c.tokens() - 1, c.hidden);
    let dout = proj.fc2.dout;
    let mut pb = ProgramBuilder::with_operands(ctx, v.elem);
    let mut i0 = 0;
    while i0 < count {
        let b = a.cap.min(count - i0);
        pb.stage("encode.embed");
        let mut pp = PatchParams::new(b, c.image_size, c.image_size, c.patch_size);
        pp.first = i0 as u32;
        pb.patch(pp, pixels, &a.cols);
        lin(&mut pb, &v.patch, b * np, Act::None, Residual::None, &a.cols, &a.pe);
        let mut tp = RowsParams::new(b * np, hid).add_b(RowMap::grouped(np, 0, 1), hid);
        tp.omap = RowMap::grouped(np, t, 1);
        pb.rows(tp, &a.pe, Some(&v.pos), &a.x);
        let mut cp = RowsParams::new(b, hid).add_b(RowMap::new(0, 1, 0, 0, 0), hid);
        cp.amap = RowMap::new(0, 1, 0, 0, 0);
        cp.omap = RowMap::affine(t, 0);
        pb.rows(cp, &v.cls, Some(&v.pos), &a.x);
        let rows = b * t;
        let nl = v.layers.len();
        for (li, l) in v.layers.iter().enumerate() {
            pb.stage(format!("encode.layer{li}"));
            pb.norm(NormParams::new(rows, hid, l.ln1.eps).affine(), &a.x, Some(&l.ln1.gb), None, None, &a.x2);
            lin_qkv(&mut pb, &l.qkv, rows, &a.x2, &a.qkv);
            // After the last layer's attention only the CLS row matters (as on the CPU).
            let last = li + 1 == nl;
            let mut ap = AttnParams::packed(b, t, c.heads, hid / c.heads);
            if last {
                ap.tq = 1;
            }
            pb.attention(ap, &a.qkv, None, &a.att);
            let (qrows, cls) = if last { (b, RowMap::affine(t, 0)) } else { (rows, RowMap::IDENTITY) };
            lin_mapped(&mut pb, &l.o, qrows, Act::None, Residual::Add, &a.att, &a.x, cls);
            let mut n2 = NormParams::new(qrows, hid, l.ln2.eps).affine();
            n2.xmap = cls;
            pb.norm(n2, &a.x, Some(&l.ln2.gb), None, None, &a.x2);
            lin(&mut pb, &l.fc1, qrows, Act::Gelu, Residual::None, &a.x2, &a.mh);
            lin_mapped(&mut pb, &l.fc2, qrows, Act::None, Residual::Add, &a.mh, &a.x, cls);
        }
        pb.stage("encode.head");
        let mut np_ = NormParams::new(b, hid, v.norm.eps).affine();
        np_.xmap = RowMap::affine(t, 0);
        pb.norm(np_, &a.x, Some(&v.norm.gb), None, None, &a.cls);
        lin(&mut pb, &proj.fc1, b, Act::Gelu, Residual::None, &a.cls, &a.ph);
        lin(&mut pb, &proj.fc2, b, Act::None, Residual::None, &a.ph, &a.outc);
        pb.copy(&a.outc, 0, out, (i0 * dout * 4) as u64, (b * dout * 4) as u64);
        i0 += b;
    }
    pb.finish()
}

/// `[count, S, S, 3]` u8 (packed in u32 words) -> projected conv-encoder latents, copied to
/// `out`: per layer an im2col (the first one normalising the pixels) and one GEMM with bias
/// and GELU over every cell of the chunk's images, channels-last; then fc and the projector.
pub fn build_cnn(ctx: &GpuContext, v: &GCnn, proj: &GProj, a: &EncoderArena, pixels: &wgpu::Buffer, out: &wgpu::Buffer, count: usize) -> Program {
    let c = &v.cfg;
    let dout = proj.fc2.dout;
    let mut pb = ProgramBuilder::with_operands(ctx, v.elem);
    let mut i0 = 0;
    while i0 < count {
        let b = a.cap.min(count - i0);
        let mut side = c.image_size;
        for (li, conv) in v.convs.iter().enumerate() {
            pb.stage(format!("encode.conv{li}"));
            let cp = ConvColsParams::new(b, side, c.in_channels(li), c.kernels[li]);
            if li == 0 {
                pb.conv_cols(cp.from_pixels(i0), pixels, &a.cols);
            } else {
                pb.conv_cols(cp, &a.pe, &a.cols);
            }
            side /= 2;
            lin(&mut pb, conv, b * side * side, Act::Gelu, Residual::None, &a.cols, &a.pe);
        }
        pb.stage("encode.head");
        lin(&mut pb, &v.fc, b, Act::None, Residual::None, &a.pe, &a.cls);
        lin(&mut pb, &proj.fc1, b, Act::Gelu, Residual::None, &a.cls, &a.ph);
        lin(&mut pb, &proj.fc2, b, Act::None, Residual::None, &a.ph, &a.outc);
        pb.copy(&a.outc, 0, out, (i0 * dout * 4) as u64, (b * dout * 4) as u64);
        i0 += b;
    }
    pb.finish()
}

/// Chunks `[count, max_len, A]` with key counts `keys[i] = len_i + 1` (CLS + tokens) -> `[count, d_l]`;
/// for a VQ encoder the nearest codes' rows, followed by the `count` code indices (`super::vq`).
#[allow(clippy::too_many_arguments)]
pub fn build_macro(ctx: &GpuContext, g: &GMacro, a: &EncoderArena, chunks: &wgpu::Buffer, keys: &wgpu::Buffer, out: &wgpu::Buffer, count: usize, max_len: usize) -> Program {
    let c = &g.cfg;
    let (t, md, dl) = (max_len + 1, c.model_dim, c.latent_dim);
    let mut pb = ProgramBuilder::with_operands(ctx, g.elem);
    pb.stage("macro_encoder");
    let mut i0 = 0;
    while i0 < count {
        let b = a.cap.min(count - i0);
        let mut ip = GemmParams::new(b * max_len, md, g.input.din).with_flags(true, Act::None, Residual::None);
        ip.xmap = RowMap::affine(1, i0 * max_len);
        pb.gemm(ip, chunks, &g.input.w, g.input.b.as_ref(), None, &a.pe);
        let mut tp = RowsParams::new(b * max_len, md).add_b(RowMap::grouped(max_len, 0, 1), md);
        tp.omap = RowMap::grouped(max_len, t, 1);
        pb.rows(tp, &a.pe, Some(&g.pos), &a.x);
        let mut cp = RowsParams::new(b, md).add_b(RowMap::new(0, 1, 0, 0, 0), md);
        cp.amap = RowMap::new(0, 1, 0, 0, 0);
        cp.omap = RowMap::affine(t, 0);
        pb.rows(cp, &g.cls, Some(&g.pos), &a.x);
        let rows = b * t;
        for l in &g.layers {
            // post-norm: x = norm1(x + SA(x)); x = norm2(x + FF(x))
            lin_qkv(&mut pb, &l.in_proj, rows, &a.x, &a.qkv);
            let mut ap = AttnParams::packed(b, t, c.num_heads, md / c.num_heads).key_lengths();
            ap.lens_off = i0 as u32;
            pb.attention(ap, &a.qkv, Some(keys), &a.att);
            lin(&mut pb, &l.out_proj, rows, Act::None, Residual::Add, &a.att, &a.x);
            pb.norm(NormParams::new(rows, md, l.norm1.eps).affine(), &a.x, Some(&l.norm1.gb), None, None, &a.x2);
            lin(&mut pb, &l.fc1, rows, Act::Gelu, Residual::None, &a.x2, &a.mh);
            lin(&mut pb, &l.fc2, rows, Act::None, Residual::Add, &a.mh, &a.x2);
            pb.norm(NormParams::new(rows, md, l.norm2.eps).affine(), &a.x2, Some(&l.norm2.gb), None, None, &a.x);
        }
        let mut op = GemmParams::new(b, dl, md).with_flags(g.output.b.is_some(), Act::None, Residual::None);
        op.xmap = RowMap::affine(t, 0);
        pb.gemm(op, &a.x, &g.output.w, g.output.b.as_ref(), None, &a.outc);
        match (&g.codebook, &c.vq) {
            (Some((cb, _)), Some(q)) => pb.vq(VqParams::new(b, q.codebook_size, dl, i0, count), &a.outc, cb, out),
            _ => pb.copy(&a.outc, 0, out, (i0 * dl * 4) as u64, (b * dl * 4) as u64),
        }
        i0 += b;
    }
    pb.finish()
}
