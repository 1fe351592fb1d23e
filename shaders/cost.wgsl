// Terminal cost per candidate: sum over dims of (z - goal)^2 (a sum, not a mean).
struct Params {
    rows: u32, d: u32, ldz: u32, ldg: u32,
    o_off: u32, _p0: u32, _p1: u32, _p2: u32,
    zmap: Map, gmap: Map,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> Z: array<f32>;
@group(0) @binding(2) var<storage, read> GOAL: array<f32>;
@group(0) @binding(3) var<storage, read_write> O: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_id(wid, nwg, lid);
    if r >= P.rows { return; }
    let zb = map_row(P.zmap, r) * P.ldz;
    let gb = map_row(P.gmap, r) * P.ldg;
    var s = 0.0;
    for (var c = 0u; c < P.d; c++) { let e = Z[zb + c] - GOAL[gb + c]; s += e * e; }
    O[P.o_off + r] = s;
}
