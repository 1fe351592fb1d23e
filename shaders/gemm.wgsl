// y = x W^T (+ bias) (-> activation) (+ residual | + gate * y), W in PyTorch [out, in] layout.
// Register-tiled: a 16x16 workgroup computes a 64x64 output tile, 4x4 per thread, staging
// 64x16 slices of x and W in workgroup memory. Any M, N, K (edges are zero-filled / masked).
struct Params {
    m: u32, n: u32, k: u32, flags: u32,     // flags: bit0 bias, bits1-2 act, bits3-4 residual (1 add, 2 gated)
    ldx: u32, ldw: u32, ldo: u32, ldg: u32, // row strides in elements
    x_col: u32, o_col: u32, g_col: u32, _p: u32,
    xmap: Map, omap: Map, gmap: Map,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> X: array<f32>;
@group(0) @binding(2) var<storage, read> W: array<f32>;
@group(0) @binding(3) var<storage, read> B: array<f32>;
@group(0) @binding(4) var<storage, read> G: array<f32>;
@group(0) @binding(5) var<storage, read_write> O: array<f32>;

const BM: u32 = 64u;
const BN: u32 = 64u;
const BK: u32 = 16u;

// [BK][BM/4]: a vec4 holds 4 consecutive rows, so one load feeds a thread's 4 rows.
var<workgroup> As: array<vec4<f32>, 256>;
var<workgroup> Bs: array<vec4<f32>, 256>;

@compute @workgroup_size(16, 16)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tx = lid.x;
    let ty = lid.y;
    let tid = ty * 16u + tx;
    let row0 = wid.y * BM;
    let col0 = wid.x * BN;

    // Loader role: thread loads 4 consecutive k of one row of each tile.
    let lr = tid / 4u;
    let lk = (tid % 4u) * 4u;
    let arow = row0 + lr;
    let a_ok = arow < P.m;
    var abase = 0u;
    if a_ok { abase = map_row(P.xmap, arow) * P.ldx + P.x_col; }
    let brow = col0 + lr;
    let b_ok = brow < P.n;
    let bbase = brow * P.ldw;

    var acc: array<vec4<f32>, 4>;
    for (var i = 0u; i < 4u; i++) { acc[i] = vec4<f32>(0.0); }

    for (var k0 = 0u; k0 < P.k; k0 += BK) {
        for (var j = 0u; j < 4u; j++) {
            let kk = k0 + lk + j;
            var a = 0.0;
            var b = 0.0;
            if a_ok && kk < P.k { a = X[abase + kk]; }
            if b_ok && kk < P.k { b = W[bbase + kk]; }
            let s = (lk + j) * 16u + lr / 4u;
            As[s][lr % 4u] = a;
            Bs[s][lr % 4u] = b;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk++) {
            let a = As[kk * 16u + ty];
            let b = Bs[kk * 16u + tx];
            acc[0] += a.x * b;
            acc[1] += a.y * b;
            acc[2] += a.z * b;
            acc[3] += a.w * b;
        }
        workgroupBarrier();
    }

    let has_bias = (P.flags & 1u) != 0u;
    let act = (P.flags >> 1u) & 3u;
    let res = (P.flags >> 3u) & 3u;
    for (var i = 0u; i < 4u; i++) {
        let r = row0 + ty * 4u + i;
        if r >= P.m { continue; }
        let obase = map_row(P.omap, r) * P.ldo + P.o_col;
        var gbase = 0u;
        if res == 2u { gbase = map_row(P.gmap, r) * P.ldg + P.g_col; }
        for (var j = 0u; j < 4u; j++) {
            let c = col0 + tx * 4u + j;
            if c >= P.n { continue; }
            var v = acc[i][j];
            if has_bias { v += B[c]; }
            v = activate(v, act);
            let o = obase + c;
            if res == 1u { v = O[o] + v; }
            if res == 2u { v = O[o] + G[gbase + c] * v; }
            O[o] = v;
        }
    }
}
