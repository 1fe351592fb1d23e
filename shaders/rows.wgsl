// Row gathers and element-wise sums: out[omap(r), c] = act(A[amap(r), c] (+ B[bmap(r), c])).
// Assembles predictor windows (latents + positions), ViT / g token sequences (CLS + pos),
// broadcasts context latents over candidates, and applies SiLU to conditions.
// AT, the element type of A, is f16 in the variant that copies value rows out of an f16
// q/k/v cache (substituted at pipeline creation); everything else is f32.
struct Params {
    rows: u32, cols: u32, flags: u32, lda: u32,   // flags: bit0 add B, bits1-2 act
    ldb: u32, ldo: u32, a_col: u32, b_col: u32,
    o_col: u32, _p0: u32, _p1: u32, _p2: u32,
    amap: Map, bmap: Map, omap: Map,
}

alias AT = f32;

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> A: array<AT>;
@group(0) @binding(2) var<storage, read> B: array<f32>;
@group(0) @binding(3) var<storage, read_write> O: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let id = linear_id(wid, nwg, lid);
    if id >= P.rows * P.cols { return; }
    let r = id / P.cols;
    let c = id % P.cols;
    var v = f32(A[map_row(P.amap, r) * P.lda + P.a_col + c]);
    if (P.flags & 1u) != 0u { v += B[map_row(P.bmap, r) * P.ldb + P.b_col + c]; }
    v = activate(v, (P.flags >> 1u) & 3u);
    O[map_row(P.omap, r) * P.ldo + P.o_col + c] = v;
}
