// LayerNorm of one row per workgroup, fused with what the models put around it:
//   y = LN(x; eps1) [* g1 + b1]            (affine optional: LN0 of AdaLN blocks has none)
//   y = y * (1 + scale) + shift            (optional AdaLN modulation, per-row from MOD)
//   y = LN(y; eps2) * g2 + b2              (optional second, affine norm: attn.norm / mlp.net.0)
// Mean, then centred variance (two passes) for precision; biased variance like PyTorch.
struct Params {
    rows: u32, d: u32, flags: u32, ldx: u32,   // flags: bit0 affine1, bit1 modulate, bit2 second LN
    eps1: f32, eps2: f32, ldm: u32, shift_col: u32,
    scale_col: u32, x_col: u32, _p0: u32, _p1: u32,
    xmap: Map, mmap: Map,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> X: array<f32>;
@group(0) @binding(2) var<storage, read> GB1: array<f32>;  // [gamma; beta]
@group(0) @binding(3) var<storage, read> MOD: array<f32>;
@group(0) @binding(4) var<storage, read> GB2: array<f32>;
@group(0) @binding(5) var<storage, read_write> O: array<f32>;

const WG: u32 = 64u;
var<workgroup> red: array<f32, 64>;

fn wg_sum(v: f32, t: u32) -> f32 {
    red[t] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s / 2u) {
        if t < s { red[t] += red[t + s]; }
        workgroupBarrier();
    }
    let total = red[0];
    workgroupBarrier();
    return total;
}

@compute @workgroup_size(64)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = wid.y * nwg.x + wid.x;
    if r >= P.rows { return; }  // uniform per workgroup, so barriers stay uniform
    let t = lid.x;
    let d = P.d;
    let fd = f32(d);
    let xb = map_row(P.xmap, r) * P.ldx + P.x_col;
    let ob = r * d;

    var s = 0.0;
    for (var c = t; c < d; c += WG) { s += X[xb + c]; }
    let mean = wg_sum(s, t) / fd;
    var q = 0.0;
    for (var c = t; c < d; c += WG) { let e = X[xb + c] - mean; q += e * e; }
    let inv = inverseSqrt(wg_sum(q, t) / fd + P.eps1);

    let affine1 = (P.flags & 1u) != 0u;
    let modulate = (P.flags & 2u) != 0u;
    let second = (P.flags & 4u) != 0u;
    var mb = 0u;
    if modulate { mb = map_row(P.mmap, r) * P.ldm; }
    for (var c = t; c < d; c += WG) {
        var y = (X[xb + c] - mean) * inv;
        if affine1 { y = y * GB1[c] + GB1[d + c]; }
        if modulate { y = y * (1.0 + MOD[mb + P.scale_col + c]) + MOD[mb + P.shift_col + c]; }
        O[ob + c] = y;
    }
    if !second { return; }
    // Each thread re-reads only the columns it wrote, so no cross-thread visibility is needed.
    var s2 = 0.0;
    for (var c = t; c < d; c += WG) { s2 += O[ob + c]; }
    let mean2 = wg_sum(s2, t) / fd;
    var q2 = 0.0;
    for (var c = t; c < d; c += WG) { let e = O[ob + c] - mean2; q2 += e * e; }
    let inv2 = inverseSqrt(wg_sum(q2, t) / fd + P.eps2);
    for (var c = t; c < d; c += WG) {
        O[ob + c] = (O[ob + c] - mean2) * inv2 * GB2[c] + GB2[d + c];
    }
}
