// Patch extraction (im2col) for the ViT's stride-p conv, with the u8 -> ImageNet-normalised
// conversion fused in. Output [B * grid^2, 3 * p * p], columns ordered (channel, ky, kx) like
// the flattened conv weight [out, 3, p, p]; patches row-major over (row, col).
struct Params {
    images: u32, height: u32, width: u32, psize: u32,
    grid: u32, first: u32, _p1: u32, _p2: u32,   // first: image index of this chunk in PIX
    mean: vec4<f32>,
    inv_std: vec4<f32>,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> PIX: array<u32>;   // packed u8 RGB, 4 bytes per word
@group(0) @binding(2) var<storage, read_write> O: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let id = linear_id(wid, nwg, lid);
    let pp = P.psize * P.psize;
    let cols = 3u * pp;
    let np = P.grid * P.grid;
    if id >= P.images * np * cols { return; }
    let col = id % cols;
    let row = id / cols;
    let b = row / np;
    let pi = row % np;
    let ch = col / pp;
    let ky = (col % pp) / P.psize;
    let kx = col % P.psize;
    let y = (pi / P.grid) * P.psize + ky;
    let x = (pi % P.grid) * P.psize + kx;
    let byte = (((P.first + b) * P.height + y) * P.width + x) * 3u + ch;
    let v = f32((PIX[byte / 4u] >> ((byte % 4u) * 8u)) & 255u);
    O[id] = (v / 255.0 - P.mean[ch]) * P.inv_std[ch];
}
