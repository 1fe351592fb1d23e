// Shared by every kernel (prepended on the Rust side).

// A row mapping, so kernels can read/write strided sub-rows (window gathers, last-token-only
// passes, per-candidate broadcast) without copies:
//   map(r) = ((r + pre) / div) * mul + ((r + pre) % div) * mm + add
struct Map {
    pre: u32, div: u32, mul: u32, mm: u32,
    add: u32, _p0: u32, _p1: u32, _p2: u32,
}

fn map_row(m: Map, r: u32) -> u32 {
    let q = r + m.pre;
    return (q / m.div) * m.mul + (q % m.div) * m.mm + m.add;
}

// erfc(z) for z >= 0 with fractional (relative) error below 1.2e-7: a Chebyshev fit of
// erfc. Abramowitz-Stegun 7.1.26 bounds only the absolute error of erf (1.5e-7), which
// leaves 1 + erf(u) imprecise for u << 0, exactly where GELU's negative tail lives.
fn erfc_pos(z: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 + t * (-0.18628806
        + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    return t * exp(-z * z + poly);
}

// Exact-form GELU: 0.5 x (1 + erf(x / sqrt 2)). 1 + erf(u) = erfc(-u): taking it as erfc(|u|)
// for x < 0 keeps full relative precision on the negative side.
fn gelu(x: f32) -> f32 {
    let c = erfc_pos(abs(x) * 0.70710678118654752);
    return 0.5 * x * select(c, 2.0 - c, x >= 0.0);
}

fn silu(x: f32) -> f32 {
    return x / (1.0 + exp(-x));
}

// act: 0 none, 1 GELU, 2 SiLU.
fn activate(x: f32, act: u32) -> f32 {
    if act == 1u { return gelu(x); }
    if act == 2u { return silu(x); }
    return x;
}

// Linear invocation index of a 1-D problem dispatched as a 2-D grid of 256-wide groups
// (grids are capped at 65535 per dimension).
fn linear_id(wid: vec3<u32>, nwg: vec3<u32>, lid: vec3<u32>) -> u32 {
    return (wid.y * nwg.x + wid.x) * 256u + lid.x;
}
