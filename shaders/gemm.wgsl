// y = x W^T (+ bias) (-> activation) (+ residual | + gate * y), W in PyTorch [out, in] layout.
// Register-tiled: a 16x16 workgroup computes a (16*TM)x(16*TM) output tile, TMxTM per
// thread, staging (16*TM)xBK slices of x and W in workgroup memory. Two variants are
// compiled from this one source (TM, BK substituted): 4x4 per thread with BK 16 (64x64
// tiles: small or narrow problems), and 8x8 with BK 8 (128x128 tiles: twice the FMAs per
// workgroup-memory load, for large problems). Any M, N, K (edges zero-filled / masked).
// Element types (aliases substituted at pipeline creation, `kernels.rs`): WT is the type of
// the weights and of the staged x / W tiles, OT of the output. The f32 program has both f32;
// the f16 one stores W as f16, rounds x to f16 as it is staged, and multiplies the f16
// operands into f32 accumulators (their products are exact in f32); bias, activation and
// residual stay f32, and OT is f16 only where the output is an attention input (q, k, v).
struct Params {
    m: u32, n: u32, k: u32, flags: u32,     // flags: bit0 bias, bits1-2 act, bits3-4 residual (1 add, 2 gated)
    ldx: u32, ldw: u32, ldo: u32, ldg: u32, // row strides in elements
    x_col: u32, o_col: u32, g_col: u32, _p: u32,
    xmap: Map, omap: Map, gmap: Map,
}

alias WT = f32;
alias OT = f32;

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> X: array<f32>;
@group(0) @binding(2) var<storage, read> W: array<WT>;
@group(0) @binding(3) var<storage, read> B: array<f32>;
@group(0) @binding(4) var<storage, read> G: array<f32>;
@group(0) @binding(5) var<storage, read_write> O: array<OT>;

const TM: u32 = 4u;
const BK: u32 = 16u;
const BM: u32 = 16u * TM;
const V: u32 = TM / 4u;        // vec4 blocks per thread and dimension
const LPR: u32 = BK / 4u;      // loader threads per tile row (each loads 4 consecutive k)

// [BK][BM/4]: a vec4 holds 4 consecutive rows (columns), so one load feeds 4 of a
// thread's rows. A thread's row blocks are 16 vec4 apart (fewer bank conflicts).
var<workgroup> As: array<vec4<WT>, BK * BM / 4u>;
var<workgroup> Bs: array<vec4<WT>, BK * BM / 4u>;

@compute @workgroup_size(16, 16)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tx = lid.x;
    let ty = lid.y;
    let tid = ty * 16u + tx;
    let row0 = wid.y * BM;
    let col0 = wid.x * BM;

    // Loader role: 256 threads cover BM rows x BK k of each tile in one pass.
    let lr = tid / LPR;
    let lk = (tid % LPR) * 4u;
    let arow = row0 + lr;
    let a_ok = arow < P.m;
    var abase = 0u;
    if a_ok { abase = map_row(P.xmap, arow) * P.ldx + P.x_col; }
    let brow = col0 + lr;
    let b_ok = brow < P.n;
    let bbase = brow * P.ldw;

    var acc: array<vec4<f32>, TM * V>;
    for (var i = 0u; i < TM * V; i++) { acc[i] = vec4<f32>(0.0); }
    var a: array<vec4<WT>, V>;
    var b: array<vec4<WT>, V>;

    for (var k0 = 0u; k0 < P.k; k0 += BK) {
        for (var j = 0u; j < 4u; j++) {
            let kk = k0 + lk + j;
            var av = 0.0;
            var bv: WT = 0.0;
            if a_ok && kk < P.k { av = X[abase + kk]; }
            if b_ok && kk < P.k { bv = W[bbase + kk]; }
            let s = (lk + j) * (BM / 4u) + lr / 4u;
            As[s][lr % 4u] = WT(av);
            Bs[s][lr % 4u] = bv;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk++) {
            for (var v = 0u; v < V; v++) {
                a[v] = As[kk * (BM / 4u) + v * 16u + ty];
                b[v] = Bs[kk * (BM / 4u) + v * 16u + tx];
            }
            for (var v = 0u; v < V; v++) {
                for (var r = 0u; r < 4u; r++) {
                    for (var u = 0u; u < V; u++) {
                        acc[(v * 4u + r) * V + u] += f32(a[v][r]) * vec4<f32>(b[u]);
                    }
                }
            }
        }
        workgroupBarrier();
    }

    let has_bias = (P.flags & 1u) != 0u;
    let act = (P.flags >> 1u) & 3u;
    let res = (P.flags >> 3u) & 3u;
    for (var v = 0u; v < V; v++) {
        for (var r = 0u; r < 4u; r++) {
            let row = row0 + (v * 16u + ty) * 4u + r;
            if row >= P.m { continue; }
            let obase = map_row(P.omap, row) * P.ldo + P.o_col;
            var gbase = 0u;
            if res == 2u { gbase = map_row(P.gmap, row) * P.ldg + P.g_col; }
            for (var u = 0u; u < V; u++) {
                for (var c4 = 0u; c4 < 4u; c4++) {
                    let c = col0 + (u * 16u + tx) * 4u + c4;
                    if c >= P.n { continue; }
                    var y = acc[(v * 4u + r) * V + u][c4];
                    if has_bias { y += B[c]; }
                    y = activate(y, act);
                    let o = obase + c;
                    if res == 1u { y = f32(O[o]) + y; }
                    if res == 2u { y = f32(O[o]) + G[gbase + c] * y; }
                    O[o] = OT(y);
                }
            }
        }
    }
}
