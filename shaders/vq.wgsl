// Nearest code per latent row (the VQ macro encoder): the squared distance summed in
// coordinate order, ties to the lower index (as the CPU reference and torch.argmin). Writes
// the code's row to O at row `first + r` and its index, as f32 (exact below 2^24 codes), at
// O[idx_off + first + r], so one read-back returns both.
struct Params {
    rows: u32, k: u32, d: u32, first: u32,
    idx_off: u32, _p0: u32, _p1: u32, _p2: u32,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> Z: array<f32>;
@group(0) @binding(2) var<storage, read> CB: array<f32>;
@group(0) @binding(3) var<storage, read_write> O: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_id(wid, nwg, lid);
    if r >= P.rows { return; }
    let zb = r * P.d;
    var best = 0u;
    var best_d = 0.0;
    for (var i = 0u; i < P.k; i++) {
        var s = 0.0;
        for (var c = 0u; c < P.d; c++) { let e = Z[zb + c] - CB[i * P.d + c]; s += e * e; }
        if i == 0u || s < best_d { best = i; best_d = s; }
    }
    let o = (P.first + r) * P.d;
    for (var c = 0u; c < P.d; c++) { O[o + c] = CB[best * P.d + c]; }
    O[P.idx_off + P.first + r] = f32(best);
}
