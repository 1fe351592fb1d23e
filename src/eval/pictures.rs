//! What the planner aims at, drawn (`hilewm diagnose --decoder D --pictures OUT.png`): per
//! forecast pair a row of panels, the latents made visible by the latent decoder probe
//! (`model::decoder`). Columns, left to right (`COLUMNS`):
//! 1. the start frame, 2. the goal frame (d env steps on), 3. the goal latent decoded,
//! 4. the oracle's first subgoal: the true frame one stage (d / h_h env steps) on, 5. its latent
//! decoded, 6 and on. the first waypoint of each high-level planner's CEM plan (the subgoal it
//! hands down) decoded, one column per planner (Hi-LeWM, Hi-LeWM-C) on the same pairs. Panels
//! are the model's image size, 2 px of white between and around them.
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
}

/// The grid of the first `rows` pairs of forecasts over `ds` (`columns`; a row per pair): the
/// frames and true latents of the first plan's, then each plan's CEM subgoal. Every plan must
/// have run on the same pairs.
pub fn subgoal_grid(ds: &Dataset, plans: &[&ForecastLatents], decoder: &Decoder, rows: usize) -> Result<Picture> {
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
    let (width, height) = (columns.len() * (s + GAP) + GAP, n * (s + GAP) + GAP);
    let mut rgb = vec![255u8; width * height * 3];
    for (c, panels) in columns.iter().enumerate() {
        for i in 0..n {
            let (x0, y0) = (GAP + c * (s + GAP), GAP + i * (s + GAP));
            for y in 0..s {
                let src = &panels[(i * s + y) * s * 3..][..s * 3];
                let dst = ((y0 + y) * width + x0) * 3;
                rgb[dst..dst + s * 3].copy_from_slice(src);
            }
        }
    }
    Ok(Picture { width, height, rgb })
}
