//! What the planner aims at, drawn (`hilewm diagnose --decoder D --pictures OUT.png`): per
//! forecast pair a row of panels, the latents made visible by the latent decoder probe
//! (`model::decoder`). Columns, left to right (`COLUMNS`):
//! 1. the start frame, 2. the goal frame (d env steps on), 3. the goal latent decoded,
//! 4. the oracle's first subgoal: the true frame one stage (d / h_h env steps) on, 5. its latent
//! decoded, 6 and on. the first waypoint of each high-level planner's CEM plan (the subgoal it
//! hands down) decoded, one column per planner (Hi-LeWM, Hi-LeWM-C) on the same pairs. Panels
//! are the model's image size (doubled below 96 px, so that a column's header fits), 2 px of
//! white between and around them; each column has its header on top and the grid a caption
//! below that says what the rows are.
use super::diagnose::ForecastLatents;
use crate::backend::Latents;
use crate::data::Dataset;
use crate::env::pusht::Renderer;
use crate::model::decoder::{to_pixels, Decoder};
use crate::{Error, Result};

/// The columns every row starts with, in order; then one per planner (`columns`).
pub const COLUMNS: [&str; 5] = ["start frame", "goal frame", "goal latent decoded", "oracle subgoal frame", "oracle subgoal latent decoded"];

/// Every column's title for planners named `plans`.
pub fn columns(plans: &[&str]) -> Vec<String> {
    COLUMNS.iter().map(|c| c.to_string()).chain(plans.iter().map(|p| format!("{p} CEM subgoal decoded"))).collect()
}

/// White pixels between and around the panels.
pub const GAP: usize = 2;

/// An RGB picture, row-major, 3 bytes a pixel.
#[derive(Clone, Debug)]
pub struct Picture {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    /// Forecast pairs drawn (rows of panels).
    pub rows: usize,
}

/// The grid of the first `rows` pairs of forecasts over `ds` (`columns`; a row per pair): the
/// frames and true latents of the first plan's, then each plan's CEM subgoal, each plan named
/// (e.g. "Hi-LeWM-C") in its column's header. Every plan must have run on the same pairs.
pub fn subgoal_grid(ds: &Dataset, named: &[(&str, &ForecastLatents)], decoder: &Decoder, rows: usize) -> Result<Picture> {
    let plans: Vec<&ForecastLatents> = named.iter().map(|(_, p)| *p).collect();
    let Some(lat) = plans.first() else {
        return Err(Error::input("a subgoal picture needs at least one planner's forecast"));
    };
    let n = rows.min(lat.rows.len());
    if n == 0 {
        return Err(Error::input("a subgoal picture needs at least one forecast pair"));
    }
    if plans.iter().any(|p| p.rows != lat.rows || p.stage_steps != lat.stage_steps) {
        return Err(Error::input("the planners of one subgoal picture must have run on the same pairs and stages"));
    }
    let (Some(goal), Some(oracle)) = (lat.truth.last(), lat.truth.get(1)) else {
        return Err(Error::input("a subgoal picture needs a forecast of at least one stage"));
    };
    let cems = plans.iter().map(|p| p.cem.first().ok_or_else(|| Error::input("a subgoal picture needs a forecast of at least one stage"))).collect::<Result<Vec<_>>>()?;
    let stages = lat.truth.len() - 1;
    let s = decoder.config.image_size;
    let renderer = Renderer::new(s)?;
    let frames = |k: usize| renderer.render_batch(&lat.rows[..n].iter().map(|r| ds.state(r + k * lat.stage_steps)).collect::<Vec<_>>());
    let decode = |z: &Latents| -> Result<Vec<u8>> { Ok(to_pixels(&decoder.forward(&z.data[..n * z.dim], n)?)) };
    let mut columns = vec![frames(0), frames(stages), decode(goal)?, frames(1), decode(oracle)?];
    for c in cems {
        columns.push(decode(c)?);
    }
    let names: Vec<&str> = named.iter().map(|(n, _)| *n).collect();
    let titles: Vec<Vec<String>> = self::columns(&names).iter().map(|t| wrap(t, (zoom(s) * s) / GLYPH)).collect();
    let caption = format!(
        "Rows: the first {n} forecast pairs at offset {} env steps, stages of {} env steps. \"Decoded\": a latent drawn by the latent decoder probe (trained apart, a picture of what the latent holds, not the model's own).",
        stages * lat.stage_steps,
        lat.stage_steps
    );
    Ok(layout(&columns, s, n, &titles, &caption))
}

/// Panels below 96 px are drawn twice as large, so that a header line holds 16 characters.
fn zoom(s: usize) -> usize {
    if s < 96 { 2 } else { 1 }
}

/// Lays out `columns` of `n` panels of `s` pixels (each `[n, s, s, 3]`) under their wrapped
/// `titles`, with `caption` wrapped below.
fn layout(columns: &[Vec<u8>], s: usize, n: usize, titles: &[Vec<String>], caption: &str) -> Picture {
    let z = zoom(s);
    let p = s * z;
    let width = columns.len() * (p + GAP) + GAP;
    let header = titles.iter().map(Vec::len).max().unwrap_or(0) * LINE + 4;
    let caption = wrap(caption, (width - 2 * GAP) / GLYPH);
    let grid = n * (p + GAP) + GAP;
    let height = header + grid + caption.len() * LINE + 4;
    let mut rgb = vec![255u8; width * height * 3];
    for (c, panels) in columns.iter().enumerate() {
        let x0 = GAP + c * (p + GAP);
        for (k, line) in titles[c].iter().enumerate() {
            draw_text(&mut rgb, width, x0, 2 + k * LINE, line, [0, 0, 0]);
        }
        for i in 0..n {
            let y0 = header + GAP + i * (p + GAP);
            for y in 0..p {
                for x in 0..p {
                    let src = ((i * s + y / z) * s + x / z) * 3;
                    let dst = ((y0 + y) * width + x0 + x) * 3;
                    rgb[dst..dst + 3].copy_from_slice(&panels[src..src + 3]);
                }
            }
        }
    }
    for (k, line) in caption.iter().enumerate() {
        draw_text(&mut rgb, width, GAP, header + grid + 2 + k * LINE, line, [60, 60, 60]);
    }
    Picture { width, height, rgb, rows: n }
}

/// Pixels a character of `draw_text` advances (font8x8's glyphs are 8 x 8).
pub const GLYPH: usize = 8;
/// Pixels from one text line to the next.
pub const LINE: usize = 10;

/// Draws `text` (ASCII; anything else as '?') into an RGB buffer `width` pixels wide with its
/// top left at (x, y), clipped to the buffer; returns the x after its last character.
pub fn draw_text(rgb: &mut [u8], width: usize, x: usize, y: usize, text: &str, color: [u8; 3]) -> usize {
    let height = rgb.len() / (3 * width.max(1));
    let mut cx = x;
    for ch in text.chars() {
        let glyph = font8x8::legacy::BASIC_LEGACY[if ch.is_ascii() { ch as usize } else { '?' as usize }];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..GLYPH {
                let (px, py) = (cx + col, y + row);
                if bits >> col & 1 == 1 && px < width && py < height {
                    rgb[(py * width + px) * 3..][..3].copy_from_slice(&color);
                }
            }
        }
        cx += GLYPH;
    }
    cx
}

/// `text` broken at spaces into lines of at most `chars` characters (a longer word is broken
/// into pieces of that length).
pub fn wrap(text: &str, chars: usize) -> Vec<String> {
    let chars = chars.max(1);
    let mut lines: Vec<String> = Vec::new();
    for word in text.split_whitespace() {
        let letters: Vec<char> = word.chars().collect();
        for piece in letters.chunks(chars).map(|c| c.iter().collect::<String>()) {
            match lines.last_mut() {
                Some(l) if l.chars().count() + 1 + piece.chars().count() <= chars => {
                    l.push(' ');
                    l.push_str(&piece);
                }
                _ => lines.push(piece),
            }
        }
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_drawn_clipped_and_wrapped() {
        let (w, h) = (20, 12);
        let mut rgb = vec![255u8; w * h * 3];
        // Two glyphs, the second cut at the right edge; nothing drawn past the buffer.
        assert_eq!(draw_text(&mut rgb, w, 0, 6, "T1", [0, 0, 0]), 16);
        let dark = |x: usize, y: usize| rgb[(y * w + x) * 3] == 0;
        // font8x8's 'T': its top row is the bar, drawn from column 0.
        assert!(dark(0, 6) && dark(5, 6) && !dark(0, 5));
        assert_eq!(wrap("oracle subgoal latent decoded", 8), vec!["oracle", "subgoal", "latent", "decoded"]);
        assert_eq!(wrap("goal frame", 12), vec!["goal frame"]);
        assert_eq!(wrap("Hi-LeWM-C CEM", 8), vec!["Hi-LeWM-", "C CEM"]);
    }

    #[test]
    fn a_grid_has_headers_over_its_columns_and_a_caption_below() {
        // Two columns of one 4-px panel each: zoomed to 8 px, headers of one line at most.
        let red = [200u8, 0, 0].repeat(16);
        let blue = [0u8, 0, 200].repeat(16);
        let titles = vec![vec!["a".to_string()], vec!["b".to_string()]];
        let pic = layout(&[red, blue], 4, 1, &titles, "rows: one");
        let header = LINE + 4;
        assert_eq!((pic.width, pic.rows), (2 * (8 + GAP) + GAP, 1));
        let at = |x: usize, y: usize| &pic.rgb[(y * pic.width + x) * 3..][..3];
        assert_eq!(at(GAP, header + GAP), &[200, 0, 0]);
        assert_eq!(at(GAP + 8 + GAP + 7, header + GAP + 7), &[0, 0, 200]);
        // The header row and the caption row hold dark text pixels; the gaps stay white.
        let dark = |y0: usize, y1: usize| (y0..y1).any(|y| (0..pic.width).any(|x| at(x, y)[0] < 100 && at(x, y)[2] < 100));
        assert!(dark(0, header) && dark(header + 8 + 2 * GAP, pic.height));
        assert_eq!(at(GAP + 8, header + GAP), &[255, 255, 255]);
    }
}
