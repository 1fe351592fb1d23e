//! The WGSL kernel families, their parameter blocks (mirrors of the WGSL `Params` structs) and
//! the pipeline cache: each (kernel, variant) pipeline is compiled once per device.
use crate::model::constants::imagenet_mean_inv_std;
use bytemuck::{Pod, Zeroable};
use std::collections::HashMap;
use std::sync::Mutex;

const COMMON: &str = include_str!("../../../shaders/common.wgsl");

/// The element type a kernel stores in its f16-capable bindings. The WGSL sources name
/// these types by aliases (`alias WT = f32;`); an f16 variant is the same text with the alias
/// set to f16 and `enable f16;` in front, so both precisions come from one source.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Elem {
    #[default]
    F32,
    F16,
}

impl Elem {
    pub fn wgsl(self) -> &'static str {
        match self {
            Elem::F32 => "f32",
            Elem::F16 => "f16",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// `w`: weights and the staged operand tiles; `out`: the output (f16 only for q/k/v).
    Gemm { tile: GemmTile, w: Elem, out: Elem },
    Norm,
    /// `dh`: the largest head width it handles (`DH_MAX`, a private array size); `kv`: the
    /// element type of the packed q/k/v rows.
    Attention { dh: u32, kv: Elem },
    /// `a`: the element type of the gathered input (f16 when it is an f16 q/k/v cache).
    Rows { a: Elem },
    Cost,
    Patch,
    ConvCols,
    /// Nearest codebook row per latent (the VQ macro encoder, `super::vq`).
    Vq,
}

impl Kernel {
    pub fn name(&self) -> &'static str {
        let f16 = self.aliases().iter().any(|(_, e)| *e == Elem::F16);
        match (self, f16) {
            (Kernel::Gemm { tile: GemmTile::Small, .. }, false) => "gemm64",
            (Kernel::Gemm { tile: GemmTile::Small, .. }, true) => "gemm64-f16",
            (Kernel::Gemm { tile: GemmTile::Large, .. }, false) => "gemm128",
            (Kernel::Gemm { tile: GemmTile::Large, .. }, true) => "gemm128-f16",
            (Kernel::Norm, _) => "layernorm",
            (Kernel::Attention { .. }, false) => "attention",
            (Kernel::Attention { .. }, true) => "attention-f16",
            (Kernel::Rows { .. }, false) => "rows",
            (Kernel::Rows { .. }, true) => "rows-f16",
            (Kernel::Cost, _) => "cost",
            (Kernel::Patch, _) => "patch_embed",
            (Kernel::ConvCols, _) => "conv_cols",
            (Kernel::Vq, _) => "vq",
        }
    }

    /// The element-type aliases of this variant's source and what each is set to.
    fn aliases(&self) -> Vec<(&'static str, Elem)> {
        match *self {
            Kernel::Gemm { w, out, .. } => vec![("WT", w), ("OT", out)],
            Kernel::Attention { kv, .. } => vec![("KV", kv)],
            Kernel::Rows { a } => vec![("AT", a)],
            _ => vec![],
        }
    }

    /// Whether the variant needs the device's shader-f16 feature.
    pub fn needs_f16(&self) -> bool {
        self.aliases().iter().any(|(_, e)| *e == Elem::F16)
    }

    pub(crate) fn source(&self) -> String {
        let body = match self {
            Kernel::Gemm { tile: GemmTile::Small, .. } => include_str!("../../../shaders/gemm.wgsl").to_string(),
            Kernel::Gemm { tile: GemmTile::Large, .. } => {
                let src = substitute(include_str!("../../../shaders/gemm.wgsl"), "const TM: u32 = 4u;", "const TM: u32 = 8u;");
                substitute(&src, "const BK: u32 = 16u;", "const BK: u32 = 8u;")
            }
            Kernel::Norm => include_str!("../../../shaders/norm.wgsl").to_string(),
            Kernel::Attention { dh, .. } => substitute(include_str!("../../../shaders/attention.wgsl"), "const DH_MAX: u32 = 64u;", &format!("const DH_MAX: u32 = {dh}u;")),
            Kernel::Rows { .. } => include_str!("../../../shaders/rows.wgsl").to_string(),
            Kernel::Cost => include_str!("../../../shaders/cost.wgsl").to_string(),
            Kernel::Patch => include_str!("../../../shaders/patch.wgsl").to_string(),
            Kernel::ConvCols => include_str!("../../../shaders/conv_cols.wgsl").to_string(),
            Kernel::Vq => include_str!("../../../shaders/vq.wgsl").to_string(),
        };
        let mut src = format!("{COMMON}\n{body}");
        for (alias, elem) in self.aliases() {
            if elem != Elem::F32 {
                src = substitute(&src, &format!("alias {alias} = f32;"), &format!("alias {alias} = {};", elem.wgsl()));
            }
        }
        if self.needs_f16() {
            // Must precede every other declaration.
            src = format!("enable f16;\n{src}");
        }
        src
    }

    /// Every variant the backend compiles, for the tests that check each source.
    pub fn all_variants() -> Vec<Kernel> {
        let elems = [Elem::F32, Elem::F16];
        let mut v = vec![Kernel::Norm, Kernel::Cost, Kernel::Patch, Kernel::ConvCols];
        for tile in [GemmTile::Small, GemmTile::Large] {
            for (w, out) in elems.iter().flat_map(|&w| elems.map(|o| (w, o))) {
                v.push(Kernel::Gemm { tile, w, out });
            }
        }
        for kv in elems {
            v.push(Kernel::Rows { a: kv });
            v.extend([16, 32, 64, 128].map(|dh| Kernel::Attention { dh, kv }));
        }
        v
    }
}

/// `src` with its one declaration `from` replaced by `to`. The variants are text edits of one
/// source; a shader reformatted so that `from` no longer matches (or matches twice) would
/// silently compile the default variant, so the match is asserted here, and a unit test
/// builds every variant's source (no device needed), making a broken edit a failing test.
fn substitute(src: &str, from: &str, to: &str) -> String {
    let found = src.matches(from).count();
    assert_eq!(found, 1, "shader variant: `{from}` occurs {found} times in the source (expected once); the shader changed, update Kernel::source");
    src.replacen(from, to, 1)
}

/// GEMM output tile per workgroup: 64x64 (4x4 per thread) or 128x128 (8x8 per thread).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GemmTile {
    Small,
    Large,
}

impl GemmTile {
    pub fn edge(self) -> u32 {
        match self {
            GemmTile::Small => 64,
            GemmTile::Large => 128,
        }
    }
    /// Large tiles halve workgroup-memory traffic per FMA but need enough tiles to fill a big
    /// GPU (~100+ compute units, two workgroups each); narrow problems (N = 192) stay small.
    pub fn for_shape(m: u32, n: u32) -> Self {
        if m.div_ceil(128) * n.div_ceil(128) >= 264 {
            GemmTile::Large
        } else {
            GemmTile::Small
        }
    }
}

/// Attention variants are compiled for head widths rounded up to a multiple of 16.
pub fn attention_variant(dim_head: usize, kv: Elem) -> Kernel {
    Kernel::Attention { dh: (dim_head.max(1).div_ceil(16) * 16) as u32, kv }
}

/// Compiled pipelines, created on first use and kept for the device's lifetime.
#[derive(Default)]
pub struct PipelineCache {
    map: Mutex<HashMap<Kernel, wgpu::ComputePipeline>>,
}

impl PipelineCache {
    pub fn get(&self, device: &wgpu::Device, k: Kernel) -> wgpu::ComputePipeline {
        let mut m = self.map.lock().unwrap_or_else(|p| p.into_inner());
        m.entry(k)
            .or_insert_with(|| {
                let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(k.name()),
                    source: wgpu::ShaderSource::Wgsl(k.source().into()),
                });
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(k.name()),
                    layout: None,
                    module: &module,
                    entry_point: Some("main"),
                    compilation_options: Default::default(),
                    cache: None,
                })
            })
            .clone()
    }
    pub fn len(&self) -> usize {
        self.map.lock().map(|m| m.len()).unwrap_or(0)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// f32 values as IEEE half-precision bits (round to nearest even; beyond +-65504 they become
/// infinite): the one conversion the f16 path uses on the host, at weight upload.
pub fn to_f16_bits(v: &[f32]) -> Vec<u16> {
    v.iter().map(|&x| half::f16::from_f32(x).to_bits()).collect()
}

/// `map(r) = ((r + pre) / div) * mul + ((r + pre) % div) * mm + add` (see common.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq, Eq)]
pub struct RowMap {
    pub pre: u32,
    pub div: u32,
    pub mul: u32,
    pub mm: u32,
    pub add: u32,
    pub _pad: [u32; 3],
}

impl RowMap {
    pub const IDENTITY: RowMap = RowMap { pre: 0, div: 1, mul: 1, mm: 0, add: 0, _pad: [0; 3] };
    pub fn new(pre: usize, div: usize, mul: usize, mm: usize, add: usize) -> Self {
        RowMap { pre: pre as u32, div: div.max(1) as u32, mul: mul as u32, mm: mm as u32, add: add as u32, _pad: [0; 3] }
    }
    /// r -> r * stride + add.
    pub fn affine(stride: usize, add: usize) -> Self {
        Self::new(0, 1, stride, 0, add)
    }
    /// r -> (r / group) * stride + r % group + add: rows in groups, groups `stride` apart.
    pub fn grouped(group: usize, stride: usize, add: usize) -> Self {
        Self::new(0, group, stride, 1, add)
    }
    /// r -> (r + pre) / group: every row of a group reads the same row (broadcast).
    pub fn broadcast(group: usize, pre: usize) -> Self {
        Self::new(pre, group, 1, 0, 0)
    }
    /// Reference implementation, for tests and planning sizes on the host.
    pub fn apply(&self, r: usize) -> usize {
        let q = r + self.pre as usize;
        (q / self.div as usize) * self.mul as usize + (q % self.div as usize) * self.mm as usize + self.add as usize
    }
}

impl Default for RowMap {
    fn default() -> Self {
        Self::IDENTITY
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Act {
    #[default]
    None = 0,
    Gelu = 1,
    Silu = 2,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Residual {
    /// out = y
    #[default]
    None = 0,
    /// out = out + y
    Add = 1,
    /// out = out + gate * y
    Gated = 2,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GemmParams {
    pub m: u32,
    pub n: u32,
    pub k: u32,
    pub flags: u32,
    pub ldx: u32,
    pub ldw: u32,
    pub ldo: u32,
    pub ldg: u32,
    pub x_col: u32,
    pub o_col: u32,
    pub g_col: u32,
    pub _p: u32,
    pub xmap: RowMap,
    pub omap: RowMap,
    pub gmap: RowMap,
}

impl GemmParams {
    /// Contiguous `[m,k] x [n,k]^T -> [m,n]`.
    pub fn new(m: usize, n: usize, k: usize) -> Self {
        GemmParams {
            m: m as u32,
            n: n as u32,
            k: k as u32,
            flags: 0,
            ldx: k as u32,
            ldw: k as u32,
            ldo: n as u32,
            ldg: 0,
            x_col: 0,
            o_col: 0,
            g_col: 0,
            _p: 0,
            xmap: RowMap::IDENTITY,
            omap: RowMap::IDENTITY,
            gmap: RowMap::IDENTITY,
        }
    }
    pub fn with_flags(mut self, bias: bool, act: Act, res: Residual) -> Self {
        self.flags = bias as u32 | (act as u32) << 1 | (res as u32) << 3;
        self
    }
    pub fn has_bias(&self) -> bool {
        self.flags & 1 != 0
    }
    pub fn residual(&self) -> u32 {
        (self.flags >> 3) & 3
    }
    pub fn groups(&self, tile: GemmTile) -> [u32; 3] {
        let e = tile.edge();
        [self.n.div_ceil(e), self.m.div_ceil(e), 1]
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct NormParams {
    pub rows: u32,
    pub d: u32,
    pub flags: u32,
    pub ldx: u32,
    pub eps1: f32,
    pub eps2: f32,
    pub ldm: u32,
    pub shift_col: u32,
    pub scale_col: u32,
    pub x_col: u32,
    pub _p: [u32; 2],
    pub xmap: RowMap,
    pub mmap: RowMap,
}

impl NormParams {
    pub fn new(rows: usize, d: usize, eps: f32) -> Self {
        NormParams {
            rows: rows as u32,
            d: d as u32,
            flags: 0,
            ldx: d as u32,
            eps1: eps,
            eps2: 0.0,
            ldm: 0,
            shift_col: 0,
            scale_col: 0,
            x_col: 0,
            _p: [0; 2],
            xmap: RowMap::IDENTITY,
            mmap: RowMap::IDENTITY,
        }
    }
    pub fn affine(mut self) -> Self {
        self.flags |= 1;
        self
    }
    /// y*(1+scale)+shift with scale/shift at columns of a `[.., ldm]` modulation row.
    pub fn modulate(mut self, ldm: usize, shift_col: usize, scale_col: usize, mmap: RowMap) -> Self {
        self.flags |= 2;
        self.ldm = ldm as u32;
        self.shift_col = shift_col as u32;
        self.scale_col = scale_col as u32;
        self.mmap = mmap;
        self
    }
    pub fn then_affine(mut self, eps2: f32) -> Self {
        self.flags |= 4;
        self.eps2 = eps2;
        self
    }
    pub fn groups(&self) -> [u32; 3] {
        grid(self.rows as usize, 1)
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct AttnParams {
    pub seqs: u32,
    pub heads: u32,
    pub dh: u32,
    pub tq: u32,
    pub tk: u32,
    pub ld: u32,
    pub q_col: u32,
    pub k_col: u32,
    pub v_col: u32,
    pub q_rows: u32,
    pub q_off: u32,
    pub kv_rows: u32,
    pub kv_off: u32,
    pub flags: u32,
    pub scale: f32,
    pub ldo: u32,
    /// Index of sequence 0 in the key-length buffer.
    pub lens_off: u32,
    /// Output rows per sequence before the first query's, left to another op (a query whose
    /// output is its own value row): query i of sequence s lands in row
    /// `s * (tq + o_skip) + o_skip + i`.
    pub o_skip: u32,
    pub _p: [u32; 2],
}

impl AttnParams {
    /// Self-attention over `seqs` sequences of `t` rows packed `[q | k | v]` (each heads*dh wide).
    pub fn packed(seqs: usize, t: usize, heads: usize, dh: usize) -> Self {
        let inner = heads * dh;
        AttnParams {
            seqs: seqs as u32,
            heads: heads as u32,
            dh: dh as u32,
            tq: t as u32,
            tk: t as u32,
            ld: (3 * inner) as u32,
            q_col: 0,
            k_col: inner as u32,
            v_col: (2 * inner) as u32,
            q_rows: t as u32,
            q_off: 0,
            kv_rows: t as u32,
            kv_off: 0,
            flags: 0,
            scale: 1.0 / (dh as f32).sqrt(),
            ldo: inner as u32,
            lens_off: 0,
            o_skip: 0,
            _p: [0; 2],
        }
    }
    pub fn causal(mut self) -> Self {
        self.flags |= 1;
        self
    }
    pub fn key_lengths(mut self) -> Self {
        self.flags |= 2;
        self
    }
    pub fn groups(&self) -> [u32; 3] {
        grid((self.seqs * self.heads * self.tq) as usize, 256)
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct RowsParams {
    pub rows: u32,
    pub cols: u32,
    pub flags: u32,
    pub lda: u32,
    pub ldb: u32,
    pub ldo: u32,
    pub a_col: u32,
    pub b_col: u32,
    pub o_col: u32,
    pub _p: [u32; 3],
    pub amap: RowMap,
    pub bmap: RowMap,
    pub omap: RowMap,
}

impl RowsParams {
    pub fn new(rows: usize, cols: usize) -> Self {
        RowsParams {
            rows: rows as u32,
            cols: cols as u32,
            flags: 0,
            lda: cols as u32,
            ldb: cols as u32,
            ldo: cols as u32,
            a_col: 0,
            b_col: 0,
            o_col: 0,
            _p: [0; 3],
            amap: RowMap::IDENTITY,
            bmap: RowMap::IDENTITY,
            omap: RowMap::IDENTITY,
        }
    }
    pub fn add_b(mut self, bmap: RowMap, ldb: usize) -> Self {
        self.flags |= 1;
        self.bmap = bmap;
        self.ldb = ldb as u32;
        self
    }
    pub fn act(mut self, a: Act) -> Self {
        self.flags = (self.flags & 1) | (a as u32) << 1;
        self
    }
    pub fn has_b(&self) -> bool {
        self.flags & 1 != 0
    }
    pub fn groups(&self) -> [u32; 3] {
        grid((self.rows * self.cols) as usize, 256)
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct CostParams {
    pub rows: u32,
    pub d: u32,
    pub ldz: u32,
    pub ldg: u32,
    pub o_off: u32,
    pub _p: [u32; 3],
    pub zmap: RowMap,
    pub gmap: RowMap,
}

impl CostParams {
    pub fn new(rows: usize, d: usize, zmap: RowMap, gmap: RowMap) -> Self {
        CostParams { rows: rows as u32, d: d as u32, ldz: d as u32, ldg: d as u32, o_off: 0, _p: [0; 3], zmap, gmap }
    }
    pub fn groups(&self) -> [u32; 3] {
        grid(self.rows as usize, 256)
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct PatchParams {
    pub images: u32,
    pub height: u32,
    pub width: u32,
    pub patch: u32,
    pub grid: u32,
    /// Image index of this chunk's first image in the pixel buffer.
    pub first: u32,
    pub _p: [u32; 2],
    pub mean: [f32; 4],
    pub inv_std: [f32; 4],
}

impl PatchParams {
    pub fn new(images: usize, height: usize, width: usize, patch: usize) -> Self {
        let (mean, inv_std) = imagenet_mean_inv_std();
        PatchParams {
            images: images as u32,
            height: height as u32,
            width: width as u32,
            patch: patch as u32,
            grid: (height / patch.max(1)) as u32,
            first: 0,
            _p: [0; 2],
            mean,
            inv_std,
        }
    }
    pub fn groups(&self) -> [u32; 3] {
        let n = (self.images * self.grid * self.grid * 3 * self.patch * self.patch) as usize;
        grid(n, 256)
    }
}

/// im2col of one stride-2 conv layer (shaders/conv_cols.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct ConvColsParams {
    pub images: u32,
    /// Side of the input map.
    pub side: u32,
    /// Channels of the input map.
    pub ch: u32,
    pub k: u32,
    /// Side of the output map (`side / 2`).
    pub so: u32,
    /// Image index of this chunk's first image in the input buffer.
    pub first: u32,
    /// Bit 0: the input is the u8 RGB frames (normalised on the fly), else an f32 map.
    pub flags: u32,
    pub _p: u32,
    pub mean: [f32; 4],
    pub inv_std: [f32; 4],
}

impl ConvColsParams {
    /// A layer over f32 channels-last maps `[images, side, side, ch]`.
    pub fn new(images: usize, side: usize, ch: usize, k: usize) -> Self {
        let (mean, inv_std) = imagenet_mean_inv_std();
        ConvColsParams {
            images: images as u32,
            side: side as u32,
            ch: ch as u32,
            k: k as u32,
            so: (side / 2) as u32,
            first: 0,
            flags: 0,
            _p: 0,
            mean,
            inv_std,
        }
    }
    /// The first layer: the input is the u8 frames from image `first` on.
    pub fn from_pixels(mut self, first: usize) -> Self {
        self.flags |= 1;
        self.first = first as u32;
        self
    }
    pub fn groups(&self) -> [u32; 3] {
        let n = (self.images * self.so * self.so * self.k * self.k * self.ch) as usize;
        grid(n, 256)
    }
}

/// Workgroup grid for `items` work items of `per_group` each: a 2-D grid whose x is capped
/// at 65535 (the WebGPU minimum per-dimension limit); kernels linearise it.
pub fn grid(items: usize, per_group: usize) -> [u32; 3] {
    let g = items.div_ceil(per_group.max(1)).max(1);
    let x = g.min(65535);
    [x as u32, g.div_ceil(x) as u32, 1]
}

/// Each Rust `*Params` block is a hand copy of its shader's `struct Params`: these tests parse
/// every variant's source with naga (the compiler wgpu runs) and hold the two layouts together,
/// so that a field added, moved or retyped on one side fails here instead of reading garbage.
#[cfg(test)]
mod layout {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// A field's name on the WGSL side: its own, or the one after `as` (`patch` is a WGSL
    /// keyword, so the shader says `psize`).
    macro_rules! wgsl_name {
        ($f:ident) => {
            stringify!($f)
        };
        ($f:ident $w:ident) => {
            stringify!($w)
        };
    }

    /// A Rust struct's size and its named fields' offsets (padding fields left out, as the
    /// WGSL side's `_p` members are).
    macro_rules! rust_layout {
        ($t:ty; $($f:ident $(as $w:ident)?),* $(,)?) => {
            (size_of::<$t>(), vec![$((wgsl_name!($f $($w)?).to_string(), offset_of!($t, $f))),*])
        };
    }

    fn module(k: Kernel) -> naga::Module {
        let src = k.source();
        let m = naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| panic!("{}: {}", k.name(), e.emit_to_string(&src)));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&m)
            .unwrap_or_else(|e| panic!("{}: {e:?}", k.name()));
        m
    }

    /// The WGSL struct `name`'s size and its named members' offsets.
    fn wgsl_layout(m: &naga::Module, name: &str) -> (usize, Vec<(String, usize)>) {
        let ty = m.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("no struct {name}")).1;
        let naga::TypeInner::Struct { members, span } = &ty.inner else { panic!("{name} is not a struct") };
        let named = members.iter().filter_map(|mb| mb.name.clone().filter(|n| !n.starts_with('_')).map(|n| (n, mb.offset as usize))).collect();
        (*span as usize, named)
    }

    #[test]
    fn every_variant_source_parses_validates_and_is_the_variant_it_names() {
        for k in Kernel::all_variants() {
            let m = module(k);
            let src = k.source();
            let has = |decl: &str| src.contains(decl);
            match k {
                Kernel::Gemm { tile: GemmTile::Large, .. } => assert!(has("const TM: u32 = 8u;") && has("const BK: u32 = 8u;"), "{}", k.name()),
                Kernel::Gemm { tile: GemmTile::Small, .. } => assert!(has("const TM: u32 = 4u;") && has("const BK: u32 = 16u;"), "{}", k.name()),
                Kernel::Attention { dh, .. } => assert!(has(&format!("const DH_MAX: u32 = {dh}u;")), "{}", k.name()),
                _ => {}
            }
            for (alias, elem) in k.aliases() {
                assert!(has(&format!("alias {alias} = {};", elem.wgsl())), "{}: alias {alias}", k.name());
            }
            assert!(m.entry_points.iter().any(|e| e.name == "main"), "{}", k.name());
        }
    }

    #[test]
    fn a_changed_declaration_is_refused_not_silently_skipped() {
        let r = std::panic::catch_unwind(|| substitute("const TM: u32 = 4u; // reformatted", "const TM: u32 =  4u;", "const TM: u32 = 8u;"));
        assert!(r.is_err());
        let r = std::panic::catch_unwind(|| substitute("alias WT = f32;\nalias WT = f32;", "alias WT = f32;", "alias WT = f16;"));
        assert!(r.is_err());
        assert_eq!(substitute("a\nconst X: u32 = 1u;\nb", "const X: u32 = 1u;", "const X: u32 = 2u;"), "a\nconst X: u32 = 2u;\nb");
    }

    #[test]
    fn every_uniform_params_block_has_the_layout_of_its_rust_twin() {
        let map = rust_layout!(RowMap; pre, div, mul, mm, add);
        let twins = [
            (Kernel::Gemm { tile: GemmTile::Small, w: Elem::F32, out: Elem::F32 }, rust_layout!(GemmParams; m, n, k, flags, ldx, ldw, ldo, ldg, x_col, o_col, g_col, xmap, omap, gmap)),
            (Kernel::Norm, rust_layout!(NormParams; rows, d, flags, ldx, eps1, eps2, ldm, shift_col, scale_col, x_col, xmap, mmap)),
            (
                Kernel::Attention { dh: 64, kv: Elem::F32 },
                rust_layout!(AttnParams; seqs, heads, dh, tq, tk, ld, q_col, k_col, v_col, q_rows, q_off, kv_rows, kv_off, flags, scale, ldo, lens_off, o_skip),
            ),
            (Kernel::Rows { a: Elem::F32 }, rust_layout!(RowsParams; rows, cols, flags, lda, ldb, ldo, a_col, b_col, o_col, amap, bmap, omap)),
            (Kernel::Cost, rust_layout!(CostParams; rows, d, ldz, ldg, o_off, zmap, gmap)),
            (Kernel::Patch, rust_layout!(PatchParams; images, height, width, patch as psize, grid, first, mean, inv_std)),
            (Kernel::ConvCols, rust_layout!(ConvColsParams; images, side, ch, k, so, first, flags, mean, inv_std)),
        ];
        for (k, rust) in twins {
            let m = module(k);
            assert_eq!(wgsl_layout(&m, "Params"), rust, "{}: WGSL struct Params against its Rust twin (size, named fields' offsets)", k.name());
            if m.types.iter().any(|(_, t)| t.name.as_deref() == Some("Map")) {
                assert_eq!(wgsl_layout(&m, "Map"), map, "{}: WGSL struct Map against RowMap", k.name());
            }
        }
    }
}
