//! Episode videos: chosen episodes of a recorded cell are re-run from the cell's config (same
//! starts, same per-episode random streams) with every state kept, and written as GIFs with
//! the goal beside the scene.
use super::{run_batch_with, CellConfig, EnvBatch, GoalStatus, RunOptions};
use super::pusht::PushtBatch;
use super::run::{check_cell, prepare, EvalData};
use crate::backend::{Frames, WorldModel};
use crate::env::pusht::{Renderer, State};
use crate::{Error, Result};
use std::path::Path;

/// One re-run episode.
#[derive(Clone, Debug)]
pub struct EpisodeTrace {
    pub episode: usize,
    pub goal: State,
    /// The start state, then the state after every env step.
    pub states: Vec<State>,
    pub first_success_step: Option<usize>,
    /// Position error to the goal after the last step (the record's `final_pos_error`).
    pub final_pos_error: f64,
}

/// A PushT batch that keeps every state.
struct Recording {
    inner: PushtBatch,
    states: Vec<Vec<State>>,
}

impl EnvBatch for Recording {
    fn envs(&self) -> usize {
        self.inner.envs()
    }
    fn observe(&mut self) -> Result<Frames> {
        self.inner.observe()
    }
    fn step(&mut self, actions: &[f32]) -> Result<()> {
        self.inner.step(actions)?;
        for (t, s) in self.states.iter_mut().zip(self.inner.states()) {
            t.push(*s);
        }
        Ok(())
    }
    fn status(&self) -> Vec<GoalStatus> {
        self.inner.status()
    }
}

/// Re-runs episodes `picks` (positions in the cell's start list) of the cell `cfg`. Each
/// episode's random streams are keyed by its position, so it plans as it did in the full
/// batch; the backend's sums may still differ in the last bits with the batch size.
pub fn replay(cfg: &CellConfig, wm: &mut dyn WorldModel, data: &EvalData, picks: &[usize]) -> Result<Vec<EpisodeTrace>> {
    let all = check_cell(cfg, wm, data)?;
    if picks.is_empty() {
        return Err(Error::input("no episodes chosen for the video"));
    }
    if let Some(&p) = picks.iter().find(|&&p| p >= all.len()) {
        return Err(Error::input(format!("episode {p} out of range: the cell has {} episodes (0..{})", all.len(), all.len())));
    }
    let eps: Vec<_> = picks.iter().map(|&p| all[p]).collect();
    let (mut pol, episodes) = prepare(cfg, wm, data, &eps, picks.iter().map(|&p| p as u64).collect())?;
    let inner = PushtBatch::new(&eps, wm.config().encoder.image_size())?;
    let states = inner.states().iter().map(|s| vec![*s]).collect();
    let mut env = Recording { inner, states };
    // A cell that retired its solved episodes recorded each at its first success: so does the
    // re-run, and its trace ends there.
    let opts = RunOptions { retire_solved: cfg.retire_solved, ..Default::default() };
    let (out, _) = run_batch_with(wm, pol.as_mut(), &mut env, &episodes, cfg.budget(), opts, &mut |_, _| {})?;
    Ok(picks
        .iter()
        .zip(&eps)
        .zip(out)
        .zip(env.states)
        .map(|(((&p, ep), o), mut states)| {
            if let (true, Some(f)) = (cfg.retire_solved, o.first_success_step) {
                states.truncate(f + 1);
            }
            EpisodeTrace { episode: p, goal: ep.goal, states, first_success_step: o.first_success_step, final_pos_error: o.last.pos_error }
        })
        .collect())
}

/// The file name of a cell's episode GIF in the report directory: the report links it, and
/// `--keep-videos` finds it, by this name. `drawn_from` is the tag of the model and data
/// files of the re-run ([`Identity::check_rerun`](super::identity::Identity::check_rerun)):
/// one cell key run with another model is another GIF, never kept in place of this one.
pub fn gif_name(key: &str, drawn_from: &str, episode: usize) -> String {
    format!("{key}-{drawn_from}-ep{episode}.gif")
}

/// The frame around and between a GIF's two panels, in pixels.
const BORDER: usize = 4;

/// Width and height of the GIF `write_gif` writes for panels of `size` pixels.
pub fn gif_size(size: usize) -> (usize, usize) {
    (2 * size + 3 * BORDER, size + 2 * BORDER)
}

/// Writes a trace as a GIF at 10 frames per second (the env's rate): the scene on the left,
/// the goal on the right, framed grey until the success test first passes, then green.
pub fn write_gif(path: &Path, trace: &EpisodeTrace, size: usize) -> Result<()> {
    let r = Renderer::new(size)?;
    let goal = r.render(&trace.goal);
    let ((w, h), border) = (gif_size(size), BORDER);
    // Encoded in memory (the trailer is written when the encoder drops), then written whole.
    let mut bytes = Vec::new();
    let gif_err = |e: image::ImageError| Error::Format { path: path.display().to_string(), detail: format!("GIF encoding: {e}") };
    let mut enc = image::codecs::gif::GifEncoder::new_with_speed(&mut bytes, 10);
    enc.set_repeat(image::codecs::gif::Repeat::Infinite).map_err(gif_err)?;
    for (t, s) in trace.states.iter().enumerate() {
        let done = trace.first_success_step.is_some_and(|f| t >= f);
        let frame_color = if done { [40u8, 170, 60] } else { [150u8, 150, 150] };
        let mut img = image::RgbaImage::from_pixel(w as u32, h as u32, image::Rgba([frame_color[0], frame_color[1], frame_color[2], 255]));
        for (i, px) in [r.render(s), goal.clone()].iter().enumerate() {
            let x0 = border + i * (size + border);
            for y in 0..size {
                for x in 0..size {
                    let o = (y * size + x) * 3;
                    img.put_pixel((x0 + x) as u32, (border + y) as u32, image::Rgba([px[o], px[o + 1], px[o + 2], 255]));
                }
            }
        }
        enc.encode_frame(image::Frame::from_parts(img, 0, 0, image::Delay::from_numer_denom_ms(100, 1))).map_err(gif_err)?;
    }
    drop(enc);
    crate::outfile::write_atomic(path, &bytes)
}
