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
    /// Items (images or macro chunks) one chunk holds.
    pub cap_items: usize,
    /// im2col blocks of the patch (or conv) GEMM.
    patches: wgpu::Buffer,
    /// Patch embeddings (the conv encoder's feature maps, overwritten layer by layer).
    tokens: wgpu::Buffer,
    /// The transformer's residual stream and its layer norm.
    residual: wgpu::Buffer,
    normed: wgpu::Buffer,
    qkv: wgpu::Buffer,
    attention: wgpu::Buffer,
    mlp_hidden: wgpu::Buffer,
    /// The item's embedding (the normed CLS token, or the conv encoder's pooled map).
    embedding: wgpu::Buffer,
    /// The projector's hidden layer, and the chunk's outputs before the copy out.
    head_hidden: wgpu::Buffer,
    chunk_out: wgpu::Buffer,
}

/// Floats per item (image or chunk) of each arena buffer.
pub fn vit_rows(v: &GVit, proj: &GProj) -> Vec<usize> {
    let c = &v.cfg;
    let (t, np, hid) = (c.tokens(), c.tokens() - 1, c.hidden);
    vec![np * 3 * c.patch_size * c.patch_size, np * hid, t * hid, t * hid, t * 3 * hid, t * hid, t * c.mlp, hid, proj.fc1.dout, proj.fc2.dout]
}

/// Floats per image of each arena buffer for the conv encoder: the largest im2col block
/// (`patches`), the largest feature map (`tokens`, which every conv GEMM overwrites in place of its
/// input once the im2col has read it), the embedding (`embedding`) and the head; the transformer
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
    pub fn new(ctx: &GpuContext, rows: &[usize], cap_items: usize) -> Self {
        let buffer = |i: usize, l: &str| ctx.buffer(l, (rows[i] * cap_items * 4) as u64);
        EncoderArena {
            cap_items,
            patches: buffer(0, "patches"),
            tokens: buffer(1, "tokens"),
            residual: buffer(2, "residual"),
            normed: buffer(3, "residual 2"),
            qkv: buffer(4, "qkv"),
            attention: buffer(5, "attention"),
            mlp_hidden: buffer(6, "mlp hidden"),
            embedding: buffer(7, "cls"),
            head_hidden: buffer(8, "head hidden"),
            chunk_out: buffer(9, "chunk out"),
        }
    }
}

/// `[count, S, S, 3]` u8 (packed in u32 words) -> projected CLS latents, copied to `out`.
pub fn build_vit(ctx: &GpuContext, v: &GVit, proj: &GProj, a: &EncoderArena, pixels: &wgpu::Buffer, out: &wgpu::Buffer, count: usize) -> Program {
    let c = &v.cfg;
    let (t, np, hid) = (c.tokens(), c.tokens() - 1, c.hidden);
    let dout = proj.fc2.dout;
    let mut pb = ProgramBuilder::with_operands(ctx, v.elem);
    let mut first = 0;
    while first < count {
        let items = a.cap_items.min(count - first);
        pb.stage("encode.embed");
        let mut pp = PatchParams::new(items, c.image_size, c.image_size, c.patch_size);
        pp.first = first as u32;
        pb.patch(pp, pixels, &a.patches);
        lin(&mut pb, &v.patch, items * np, Act::None, Residual::None, &a.patches, &a.tokens);
        let mut tp = RowsParams::new(items * np, hid).add_b(RowMap::grouped(np, 0, 1), hid);
        tp.omap = RowMap::grouped(np, t, 1);
        pb.rows(tp, &a.tokens, Some(&v.pos), &a.residual);
        let mut cp = RowsParams::new(items, hid).add_b(RowMap::new(0, 1, 0, 0, 0), hid);
        cp.amap = RowMap::new(0, 1, 0, 0, 0);
        cp.omap = RowMap::affine(t, 0);
        pb.rows(cp, &v.cls, Some(&v.pos), &a.residual);
        let rows = items * t;
        let nl = v.layers.len();
        for (li, l) in v.layers.iter().enumerate() {
            pb.stage(format!("encode.layer{li}"));
            pb.norm(NormParams::new(rows, hid, l.ln1.eps).affine(), &a.residual, Some(&l.ln1.gb), None, None, &a.normed);
            lin_qkv(&mut pb, &l.qkv, rows, &a.normed, &a.qkv);
            // After the last layer's attention only the CLS row matters (as on the CPU).
            let last = li + 1 == nl;
            let mut ap = AttnParams::packed(items, t, c.heads, hid / c.heads);
            if last {
                ap.tq = 1;
            }
            pb.attention(ap, &a.qkv, None, &a.attention);
            let (qrows, cls) = if last { (items, RowMap::affine(t, 0)) } else { (rows, RowMap::IDENTITY) };
            lin_mapped(&mut pb, &l.o, qrows, Act::None, Residual::Add, &a.attention, &a.residual, cls);
            let mut n2 = NormParams::new(qrows, hid, l.ln2.eps).affine();
            n2.xmap = cls;
            pb.norm(n2, &a.residual, Some(&l.ln2.gb), None, None, &a.normed);
            lin(&mut pb, &l.fc1, qrows, Act::Gelu, Residual::None, &a.normed, &a.mlp_hidden);
            lin_mapped(&mut pb, &l.fc2, qrows, Act::None, Residual::Add, &a.mlp_hidden, &a.residual, cls);
        }
        pb.stage("encode.head");
        let mut np_ = NormParams::new(items, hid, v.norm.eps).affine();
        np_.xmap = RowMap::affine(t, 0);
        pb.norm(np_, &a.residual, Some(&v.norm.gb), None, None, &a.embedding);
        lin(&mut pb, &proj.fc1, items, Act::Gelu, Residual::None, &a.embedding, &a.head_hidden);
        lin(&mut pb, &proj.fc2, items, Act::None, Residual::None, &a.head_hidden, &a.chunk_out);
        pb.copy(&a.chunk_out, 0, out, (first * dout * 4) as u64, (items * dout * 4) as u64);
        first += items;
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
    let mut first = 0;
    while first < count {
        let items = a.cap_items.min(count - first);
        let mut side = c.image_size;
        for (li, conv) in v.convs.iter().enumerate() {
            pb.stage(format!("encode.conv{li}"));
            let cp = ConvColsParams::new(items, side, c.in_channels(li), c.kernels[li]);
            if li == 0 {
                pb.conv_cols(cp.from_pixels(first), pixels, &a.patches);
            } else {
                pb.conv_cols(cp, &a.tokens, &a.patches);
            }
            side /= 2;
            lin(&mut pb, conv, items * side * side, Act::Gelu, Residual::None, &a.patches, &a.tokens);
        }
        pb.stage("encode.head");
        lin(&mut pb, &v.fc, items, Act::None, Residual::None, &a.tokens, &a.embedding);
        lin(&mut pb, &proj.fc1, items, Act::Gelu, Residual::None, &a.embedding, &a.head_hidden);
        lin(&mut pb, &proj.fc2, items, Act::None, Residual::None, &a.head_hidden, &a.chunk_out);
        pb.copy(&a.chunk_out, 0, out, (first * dout * 4) as u64, (items * dout * 4) as u64);
        first += items;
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
    let mut first = 0;
    while first < count {
        let items = a.cap_items.min(count - first);
        let mut ip = GemmParams::new(items * max_len, md, g.input.din).with_flags(true, Act::None, Residual::None);
        ip.xmap = RowMap::affine(1, first * max_len);
        pb.gemm(ip, chunks, &g.input.w, g.input.b.as_ref(), None, &a.tokens);
        let mut tp = RowsParams::new(items * max_len, md).add_b(RowMap::grouped(max_len, 0, 1), md);
        tp.omap = RowMap::grouped(max_len, t, 1);
        pb.rows(tp, &a.tokens, Some(&g.pos), &a.residual);
        let mut cp = RowsParams::new(items, md).add_b(RowMap::new(0, 1, 0, 0, 0), md);
        cp.amap = RowMap::new(0, 1, 0, 0, 0);
        cp.omap = RowMap::affine(t, 0);
        pb.rows(cp, &g.cls, Some(&g.pos), &a.residual);
        let rows = items * t;
        for l in &g.layers {
            // post-norm: x = norm1(x + SA(x)); x = norm2(x + FF(x))
            lin_qkv(&mut pb, &l.in_proj, rows, &a.residual, &a.qkv);
            let mut ap = AttnParams::packed(items, t, c.num_heads, md / c.num_heads).key_lengths();
            ap.lens_off = first as u32;
            pb.attention(ap, &a.qkv, Some(keys), &a.attention);
            lin(&mut pb, &l.out_proj, rows, Act::None, Residual::Add, &a.attention, &a.residual);
            pb.norm(NormParams::new(rows, md, l.norm1.eps).affine(), &a.residual, Some(&l.norm1.gb), None, None, &a.normed);
            lin(&mut pb, &l.fc1, rows, Act::Gelu, Residual::None, &a.normed, &a.mlp_hidden);
            lin(&mut pb, &l.fc2, rows, Act::None, Residual::Add, &a.mlp_hidden, &a.normed);
            pb.norm(NormParams::new(rows, md, l.norm2.eps).affine(), &a.normed, Some(&l.norm2.gb), None, None, &a.residual);
        }
        let mut op = GemmParams::new(items, dl, md).with_flags(g.output.b.is_some(), Act::None, Residual::None);
        op.xmap = RowMap::affine(t, 0);
        pb.gemm(op, &a.residual, &g.output.w, g.output.b.as_ref(), None, &a.chunk_out);
        match (&g.codebook, &c.vq) {
            (Some((cb, _)), Some(q)) => pb.vq(VqParams::new(items, q.codebook_size, dl, first, count), &a.chunk_out, cb, out),
            _ => pb.copy(&a.chunk_out, 0, out, (first * dl * 4) as u64, (items * dl * 4) as u64),
        }
        first += items;
    }
    pb.finish()
}
