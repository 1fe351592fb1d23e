//! The PushT observation renderer (docs/pusht.md, rendering): a 512x512 scene rasterised without
//! anti-aliasing (pixel i covers [i, i+1) and is filled when its centre is inside a shape, as
//! pygame fills hard-edged), then a bilinear resize with half-pixel centres (cv2.INTER_LINEAR).
//!
//! Speed: the white canvas, goal T and walls never change, so they are drawn once (and resized
//! once per output size); a frame draws only the agent and block into a scratch copy of the
//! scene and re-samples just the output pixels whose taps fall in that dirty box.
use std::cell::RefCell;
use std::sync::OnceLock;

use glam::DVec2;
use rayon::prelude::*;

use super::geometry::*;
use super::state::State;

pub const SCENE: usize = 512;
pub const WHITE: [u8; 3] = [255, 255, 255];
pub const GOAL_COLOR: [u8; 3] = [144, 238, 144];
pub const WALL_COLOR: [u8; 3] = [211, 211, 211];
pub const AGENT_COLOR: [u8; 3] = [65, 105, 225];
pub const AGENT_INNER_COLOR: [u8; 3] = [78, 126, 255];
pub const AGENT_INNER_RADIUS: f64 = 11.0;
pub const BLOCK_FILL: [u8; 3] = [143, 163, 184];
pub const BLOCK_EDGE: [u8; 3] = [119, 136, 153];
/// Half the block's 4-px edge width.
pub const BLOCK_EDGE_RADIUS: f64 = 2.0;

/// Inclusive-exclusive pixel box [x0, x1) x [y0, y1) of the scene.
#[derive(Clone, Copy, Debug)]
struct PixBox {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

impl PixBox {
    const EMPTY: PixBox = PixBox { x0: SCENE, x1: 0, y0: SCENE, y1: 0 };
    fn union(self, o: PixBox) -> PixBox {
        PixBox { x0: self.x0.min(o.x0), x1: self.x1.max(o.x1), y0: self.y0.min(o.y0), y1: self.y1.max(o.y1) }
    }
    fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }
}

/// A convex shape that can report where a horizontal line crosses it.
trait Convex {
    /// World-space y extent.
    fn y_range(&self) -> (f64, f64);
    /// The x interval of the line at height `y`, if it meets the shape.
    fn span(&self, y: f64) -> Option<(f64, f64)>;
}

struct Polygon<'a>(&'a [DVec2]);

impl Convex for Polygon<'_> {
    fn y_range(&self) -> (f64, f64) {
        self.0.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v.y), hi.max(v.y)))
    }
    fn span(&self, y: f64) -> Option<(f64, f64)> {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let n = self.0.len();
        for i in 0..n {
            let (p, q) = (self.0[i], self.0[(i + 1) % n]);
            if (p.y <= y && y <= q.y) || (q.y <= y && y <= p.y) {
                let (a, b) = if q.y == p.y {
                    (p.x.min(q.x), p.x.max(q.x))
                } else {
                    let x = p.x + (y - p.y) * (q.x - p.x) / (q.y - p.y);
                    (x, x)
                };
                lo = lo.min(a);
                hi = hi.max(b);
            }
        }
        (lo <= hi).then_some((lo, hi))
    }
}

struct Disc {
    c: DVec2,
    r: f64,
}

impl Convex for Disc {
    fn y_range(&self) -> (f64, f64) {
        (self.c.y - self.r, self.c.y + self.r)
    }
    fn span(&self, y: f64) -> Option<(f64, f64)> {
        let h = self.r * self.r - (y - self.c.y).powi(2);
        (h >= 0.0).then(|| (self.c.x - h.sqrt(), self.c.x + h.sqrt()))
    }
}

/// Points within `r` of segment ab (a fat line with round caps), convex.
struct Capsule {
    a: DVec2,
    b: DVec2,
    r: f64,
}

impl Convex for Capsule {
    fn y_range(&self) -> (f64, f64) {
        (self.a.y.min(self.b.y) - self.r, self.a.y.max(self.b.y) + self.r)
    }
    fn span(&self, y: f64) -> Option<(f64, f64)> {
        // The union of the rectangle and the two end discs is convex, so the line's interval
        // is the hull of the parts' intervals.
        let d = self.b - self.a;
        let n = if d.length() > 0.0 { d.perp().normalize() * self.r } else { DVec2::ZERO };
        let quad = [self.a + n, self.b + n, self.b - n, self.a - n];
        [Polygon(&quad).span(y), Disc { c: self.a, r: self.r }.span(y), Disc { c: self.b, r: self.r }.span(y)]
            .into_iter()
            .flatten()
            .reduce(|(l0, h0), (l1, h1)| (l0.min(l1), h0.max(h1)))
    }
}

/// Fills every scene pixel whose centre lies in `shape`, on the rows `rows` marks (the rows a
/// resize samples); returns the touched box.
fn fill(canvas: &mut [u8], shape: &dyn Convex, color: [u8; 3], rows: &[bool]) -> PixBox {
    let (ylo, yhi) = shape.y_range();
    let y0 = (ylo - 0.5).ceil().max(0.0) as usize;
    let y1 = ((yhi - 0.5).floor() + 1.0).clamp(0.0, SCENE as f64) as usize;
    let mut bx = PixBox::EMPTY;
    for y in y0..y1 {
        if !rows[y] {
            continue;
        }
        let Some((lo, hi)) = shape.span(y as f64 + 0.5) else { continue };
        let x0 = (lo - 0.5).ceil().max(0.0) as usize;
        let x1 = ((hi - 0.5).floor() + 1.0).clamp(0.0, SCENE as f64) as usize;
        if x0 >= x1 {
            continue;
        }
        let row = &mut canvas[(y * SCENE + x0) * 3..(y * SCENE + x1) * 3];
        for px in row.chunks_exact_mut(3) {
            px.copy_from_slice(&color);
        }
        bx = bx.union(PixBox { x0, x1, y0: y, y1: y + 1 });
    }
    bx
}

fn draw_block(canvas: &mut [u8], pos: DVec2, theta: f64, fill_color: Option<[u8; 3]>, edge: Option<[u8; 3]>, rows: &[bool]) -> PixBox {
    let mut bx = PixBox::EMPTY;
    for part in block_world_parts(pos, theta) {
        if let Some(c) = fill_color {
            bx = bx.union(fill(canvas, &Polygon(&part), c, rows));
        }
        if let Some(c) = edge {
            for i in 0..4 {
                let cap = Capsule { a: part[i], b: part[(i + 1) % 4], r: BLOCK_EDGE_RADIUS };
                bx = bx.union(fill(canvas, &cap, c, rows));
            }
        }
    }
    bx
}

/// The unchanging part of every frame: white, the goal T, the walls.
fn background() -> &'static [u8] {
    static BG: OnceLock<Vec<u8>> = OnceLock::new();
    BG.get_or_init(|| {
        let mut c = vec![255u8; SCENE * SCENE * 3];
        let g = GOAL_POSE;
        let all = [true; SCENE];
        draw_block(&mut c, DVec2::new(g[0], g[1]), g[2], Some(GOAL_COLOR), None, &all);
        for [a, b] in WALLS {
            fill(&mut c, &Capsule { a: DVec2::from(a), b: DVec2::from(b), r: WALL_RADIUS }, WALL_COLOR, &all);
        }
        c
    })
}

/// Draws the moving bodies into a canvas that holds the background; returns the dirty box.
fn draw_bodies(canvas: &mut [u8], s: &State, rows: &[bool]) -> PixBox {
    let v = s.0;
    if !s.is_finite() {
        return PixBox::EMPTY;
    }
    let agent = DVec2::new(v[0], v[1]);
    let mut bx = fill(canvas, &Disc { c: agent, r: AGENT_RADIUS }, AGENT_COLOR, rows);
    bx = bx.union(fill(canvas, &Disc { c: agent, r: AGENT_INNER_RADIUS }, AGENT_INNER_COLOR, rows));
    bx.union(draw_block(canvas, DVec2::new(v[2], v[3]), v[4], Some(BLOCK_FILL), Some(BLOCK_EDGE), rows))
}

/// The full 512x512 RGB scene of one state.
pub fn render_scene(s: &State) -> Vec<u8> {
    let mut c = background().to_vec();
    draw_bodies(&mut c, s, &[true; SCENE]);
    c
}

/// Bilinear taps along one axis: for output index o, source indices (i0, i1) and weight of i1.
#[derive(Clone)]
struct Taps {
    i0: Vec<u16>,
    i1: Vec<u16>,
    w: Vec<f32>,
}

impl Taps {
    fn new(size: usize) -> Taps {
        let scale = SCENE as f64 / size as f64;
        let (mut i0, mut i1, mut w) = (Vec::new(), Vec::new(), Vec::new());
        for o in 0..size {
            let src = ((o as f64 + 0.5) * scale - 0.5).max(0.0);
            let f = src.floor();
            let a = (f as usize).min(SCENE - 1);
            i0.push(a as u16);
            i1.push((a + 1).min(SCENE - 1) as u16);
            w.push((src - f) as f32);
        }
        Taps { i0, i1, w }
    }
    /// Output indices whose taps touch source range [lo, hi).
    fn touching(&self, lo: usize, hi: usize) -> std::ops::Range<usize> {
        let hit = |o: &usize| (self.i0[*o] as usize) < hi && (self.i1[*o] as usize) >= lo;
        let first = (0..self.w.len()).find(hit).unwrap_or(self.w.len());
        let last = (first..self.w.len()).rev().find(hit).map_or(first, |o| o + 1);
        first..last
    }
}

/// Renders states to `[B, size, size, 3]` RGB frames. Cheap to clone; thread-safe.
#[derive(Clone)]
pub struct Renderer {
    size: usize,
    taps: Taps,
    /// The background resized to `size`.
    bg_small: Vec<u8>,
    /// Scene rows the resize reads (the only ones worth drawing).
    rows: Vec<bool>,
}

thread_local! {
    static SCRATCH: RefCell<Vec<u8>> = const { RefCell::new(Vec::new()) };
}

impl Renderer {
    pub fn new(size: usize) -> crate::Result<Renderer> {
        if size == 0 || size > 4096 {
            return Err(crate::Error::input(format!("render size {size} (expected 1..=4096)")));
        }
        let taps = Taps::new(size);
        let mut bg_small = vec![0u8; size * size * 3];
        let full = PixBox { x0: 0, x1: SCENE, y0: 0, y1: SCENE };
        resample(background(), &taps, size, full, &mut bg_small);
        let mut rows = vec![false; SCENE];
        for (a, b) in taps.i0.iter().zip(&taps.i1) {
            rows[*a as usize] = true;
            rows[*b as usize] = true;
        }
        Ok(Renderer { size, taps, bg_small, rows })
    }

    pub fn size(&self) -> usize {
        self.size
    }

    pub fn frame_len(&self) -> usize {
        self.size * self.size * 3
    }

    /// Renders one state into `out` (`size * size * 3` bytes).
    pub fn render_into(&self, s: &State, out: &mut [u8]) {
        assert_eq!(out.len(), self.frame_len(), "render_into: output buffer of the wrong length");
        out.copy_from_slice(&self.bg_small);
        SCRATCH.with(|cell| {
            let mut scratch = cell.borrow_mut();
            if scratch.len() != SCENE * SCENE * 3 {
                *scratch = background().to_vec();
            }
            let dirty = draw_bodies(&mut scratch, s, &self.rows);
            if dirty.is_empty() {
                return;
            }
            resample(&scratch, &self.taps, self.size, dirty, out);
            // Put the background back where the bodies were drawn.
            let bg = background();
            for y in (dirty.y0..dirty.y1).filter(|y| self.rows[*y]) {
                let r = (y * SCENE + dirty.x0) * 3..(y * SCENE + dirty.x1) * 3;
                scratch[r.clone()].copy_from_slice(&bg[r]);
            }
        });
    }

    pub fn render(&self, s: &State) -> Vec<u8> {
        let mut out = vec![0u8; self.frame_len()];
        self.render_into(s, &mut out);
        out
    }

    /// `[B, size, size, 3]` frames of `states`, rendered in parallel (rayon).
    pub fn render_batch(&self, states: &[State]) -> Vec<u8> {
        let mut out = vec![0u8; states.len() * self.frame_len()];
        out.par_chunks_mut(self.frame_len().max(1))
            .zip(states.par_iter())
            .for_each(|(frame, s)| self.render_into(s, frame));
        out
    }
}

/// Bilinear resize of `src` (512x512x3) into `out` (size x size x 3), only for the output
/// pixels whose taps touch `dirty` (the rest of `out` is left as it is).
fn resample(src: &[u8], taps: &Taps, size: usize, dirty: PixBox, out: &mut [u8]) {
    let rows = taps.touching(dirty.y0, dirty.y1);
    let cols = taps.touching(dirty.x0, dirty.x1);
    for oy in rows {
        let (r0, r1, wy) = (taps.i0[oy] as usize, taps.i1[oy] as usize, taps.w[oy]);
        let row0 = &src[r0 * SCENE * 3..(r0 + 1) * SCENE * 3];
        let row1 = &src[r1 * SCENE * 3..(r1 + 1) * SCENE * 3];
        let orow = &mut out[oy * size * 3..(oy + 1) * size * 3];
        for ox in cols.clone() {
            let (c0, c1, wx) = (taps.i0[ox] as usize * 3, taps.i1[ox] as usize * 3, taps.w[ox]);
            for ch in 0..3 {
                let top = row0[c0 + ch] as f32 * (1.0 - wx) + row0[c1 + ch] as f32 * wx;
                let bot = row1[c0 + ch] as f32 * (1.0 - wx) + row1[c1 + ch] as f32 * wx;
                orow[ox * 3 + ch] = (top * (1.0 - wy) + bot * wy + 0.5) as u8;
            }
        }
    }
}
