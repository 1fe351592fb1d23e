// Multi-head softmax(q k^T * scale) v, one invocation per (sequence, head, query), online
// softmax over the keys (no score matrix). q, k, v are column ranges of one packed row
// ([q | k | v], as to_qkv / in_proj produce). Keys of sequence s are rows
// s*kv_rows + kv_off + j; query i is row s*q_rows + q_off + i. Causal: key j is visible to
// query i iff j <= q_off + i. Key padding: only the first LENS[lens_off + s] keys are visible.
// KV, the element type of the packed rows, is substituted at pipeline creation: f16 in the
// f16 program (q, k, v stored by the qkv GEMM as f16), read into f32 arithmetic: dot
// products, softmax and the weighted sum of values all accumulate in f32.
struct Params {
    seqs: u32, heads: u32, dh: u32, tq: u32,
    tk: u32, ld: u32, q_col: u32, k_col: u32,
    v_col: u32, q_rows: u32, q_off: u32, kv_rows: u32,
    kv_off: u32, flags: u32, scale: f32, ldo: u32,   // flags: bit0 causal, bit1 key lengths
    lens_off: u32, o_skip: u32, _p1: u32, _p2: u32,   // o_skip: output rows per sequence left to another op
}

alias KV = f32;

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> QKV: array<KV>;
@group(0) @binding(2) var<storage, read> LENS: array<u32>;
@group(0) @binding(3) var<storage, read_write> O: array<f32>;

const DH_MAX: u32 = 64u;

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let id = linear_id(wid, nwg, lid);
    if id >= P.seqs * P.heads * P.tq { return; }
    let i = id % P.tq;
    let h = (id / P.tq) % P.heads;
    let s = id / (P.tq * P.heads);
    var nk = P.tk;
    if (P.flags & 2u) != 0u { nk = min(nk, LENS[P.lens_off + s]); }
    if (P.flags & 1u) != 0u { nk = min(nk, P.q_off + i + 1u); }

    let qb = (s * P.q_rows + P.q_off + i) * P.ld + P.q_col + h * P.dh;
    var acc: array<f32, DH_MAX>;
    for (var d = 0u; d < P.dh; d++) { acc[d] = 0.0; }
    var mx = -3.0e38;
    var l = 0.0;
    for (var j = 0u; j < nk; j++) {
        let kb = (s * P.kv_rows + P.kv_off + j) * P.ld + h * P.dh;
        var dot = 0.0;
        for (var d = 0u; d < P.dh; d++) { dot += f32(QKV[qb + d]) * f32(QKV[kb + P.k_col + d]); }
        let sc = dot * P.scale;
        let m2 = max(mx, sc);
        let corr = exp(mx - m2);
        let p = exp(sc - m2);
        l = l * corr + p;
        for (var d = 0u; d < P.dh; d++) { acc[d] = acc[d] * corr + p * f32(QKV[kb + P.v_col + d]); }
        mx = m2;
    }
    let ob = (s * (P.tq + P.o_skip) + P.o_skip + i) * P.ldo + h * P.dh;
    let inv = select(0.0, 1.0 / l, l > 0.0);
    for (var d = 0u; d < P.dh; d++) { O[ob + d] = acc[d] * inv; }
}
