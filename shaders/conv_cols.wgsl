// im2col for the conv encoder's stride-2, padding k/2 convolutions over channels-last maps.
// Output [images * so^2, k*k*ch], columns ordered (ky, kx, channel) like the conv weights the
// loader permutes to [out, ky, kx, in]; rows (image, oy, ox). Taps outside the map are 0 (the
// conv's zero padding). Layer 0 reads the u8 RGB frames (packed 4 per word) and applies the
// ImageNet normalisation on the fly; later layers read the previous GEMM's f32 output,
// bound here as raw words and bitcast.
struct Params {
    images: u32, side: u32, ch: u32, k: u32,
    so: u32, first: u32, flags: u32, _p: u32,   // first: image index of this chunk in X; flags bit0: X is u8 pixels
    mean: vec4<f32>,
    inv_std: vec4<f32>,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> X: array<u32>;
@group(0) @binding(2) var<storage, read_write> O: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let id = linear_id(wid, nwg, lid);
    let cols = P.k * P.k * P.ch;
    let cells = P.so * P.so;
    if id >= P.images * cells * cols { return; }
    let col = id % cols;
    let row = id / cols;
    let b = row / cells;
    let cell = row % cells;
    let c = col % P.ch;
    let tap = col / P.ch;
    let pad = P.k / 2u;
    // Unsigned: a tap left of / above the map wraps to a huge index and fails the bound.
    let iy = 2u * (cell / P.so) + tap / P.k - pad;
    let ix = 2u * (cell % P.so) + tap % P.k - pad;
    var v = 0.0;
    if iy < P.side && ix < P.side {
        let e = (((P.first + b) * P.side + iy) * P.side + ix) * P.ch + c;
        if (P.flags & 1u) != 0u {
            let px = f32((X[e / 4u] >> ((e % 4u) * 8u)) & 255u);
            v = (px / 255.0 - P.mean[c]) * P.inv_std[c];
        } else {
            v = bitcast<f32>(X[e]);
        }
    }
    O[id] = v;
}
