//! Episode videos: chosen episodes of a recorded cell are re-run from the cell's config (same
//! starts, same per-episode random streams) with every state kept, and written as GIFs with
//! the goal beside the scene.
//!
//! A frame says what it shows: a header with the method, offset, seed and episode, the step of
//! the budget and the success once it passes; the episode's goal pose outlined in red on both
//! panels (the green T of every PushT frame is the environment's fixed marking, drawn for the
//! models, not this episode's goal), and a footer naming the panels.
use super::{run_batch_with, CellConfig, EnvBatch, GoalStatus, RunOptions};
use super::pictures::{draw_text, GLYPH, LINE};
use super::pusht::PushtBatch;
use super::run::{check_cell, prepare, EvalData};
use crate::backend::cpu_precision::{check, Bf16Support};
use crate::model::gemm_bf16::BF16_ENV;
use crate::backend::{Frames, Precision, WorldModel};
use crate::env::pusht::geometry::{block_world_parts, AGENT_RADIUS, WORLD_SIZE};
use crate::env::pusht::{Renderer, State};
use crate::{Error, Result};
use std::path::Path;

/// One re-run episode.
#[derive(Clone, Debug)]
pub struct EpisodeTrace {
    /// What the header names: method, offset, seed and episode.
    pub title: String,
    /// The episode's env step budget.
    pub budget: usize,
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
            let title = format!("{} d={} seed {} episode {p}", super::report::method(cfg).0, cfg.offset, cfg.seed);
            EpisodeTrace { title, budget: cfg.budget(), episode: p, goal: ep.goal, states, first_success_step: o.first_success_step, final_pos_error: o.last.pos_error }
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

/// Whether `path` is a GIF of panels of `size` pixels already written (`--keep-videos` keeps it).
pub fn is_written(path: &Path, size: usize) -> bool {
    let (w, h) = gif_size(size);
    image::image_dimensions(path).is_ok_and(|d| d == (w as u32, h as u32))
}

/// Why this process cannot re-run an episode of a cell that ran at `precision` (None: it can).
/// A re-run plans at its cell's precision, so a bf16 cell re-runs only on a CPU with
/// AVX512-BF16; its GIF is then described in words, not drawn.
pub fn rerun_refusal(precision: Precision) -> Option<String> {
    if precision != Precision::Bf16 {
        return None;
    }
    let cpu = Bf16Support::detect();
    check(precision, cpu).err().map(|_| {
        // report.md keeps the reason: it names the machine that wrote it, not the reader's.
        let why = if cpu.avx512_bf16 { format!("{BF16_ENV}=off turned that kernel off") } else { cpu.describe().replacen("this CPU", "the CPU that wrote this report", 1) };
        format!("its cell ran in bf16, and a re-run plans at its cell's precision, which the CPU backend runs only with AVX512-BF16 ({why})")
    })
}

/// The frame around and between a GIF's two panels, in pixels.
const BORDER: usize = 4;
/// The header's two text lines and the footer's one, in pixels.
const HEADER: usize = 2 * LINE + 6;
const FOOTER: usize = 2 * LINE + 4;
/// The episode's goal, outlined on the panels.
const GOAL_OUTLINE: [u8; 3] = [220, 30, 30];
const SUCCESS_GREEN: [u8; 3] = [20, 130, 40];

/// Width and height of the GIF `write_gif` writes for panels of `size` pixels.
pub fn gif_size(size: usize) -> (usize, usize) {
    (2 * size + 3 * BORDER, HEADER + size + 2 * BORDER + FOOTER)
}

/// A 2-px line from a to b (panel pixels) into a `size`-wide RGB panel, clipped.
fn line(px: &mut [u8], size: usize, a: (f64, f64), b: (f64, f64), color: [u8; 3]) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
            let (xi, yi) = ((x + dx - 0.5).floor(), (y + dy - 0.5).floor());
            if xi >= 0.0 && yi >= 0.0 && (xi as usize) < size && (yi as usize) < size {
                px[(yi as usize * size + xi as usize) * 3..][..3].copy_from_slice(&color);
            }
        }
    }
}

/// Outlines `goal` on a rendered panel: the block's two parts and a ring where the agent must be.
fn outline_goal(px: &mut [u8], size: usize, goal: &State) {
    let k = size as f64 / WORLD_SIZE;
    let at = |v: glam::DVec2| (v.x * k, v.y * k);
    let (b, ang) = (goal.block(), goal.block_angle());
    for part in block_world_parts(glam::DVec2::new(b[0], b[1]), ang) {
        for i in 0..4 {
            line(px, size, at(part[i]), at(part[(i + 1) % 4]), GOAL_OUTLINE);
        }
    }
    let a = goal.agent();
    let ring: Vec<(f64, f64)> = (0..=24).map(|i| {
        let t = i as f64 / 24.0 * std::f64::consts::TAU;
        ((a[0] + AGENT_RADIUS * t.cos()) * k, (a[1] + AGENT_RADIUS * t.sin()) * k)
    }).collect();
    for w in ring.windows(2) {
        line(px, size, w[0], w[1], GOAL_OUTLINE);
    }
}

/// Writes a trace as a GIF at 10 frames per second (the env's rate): the header, the scene on
/// the left and the goal state on the right (both with the goal outlined), the frame around
/// them grey until the success test first passes, then green, and the footer.
pub fn write_gif(path: &Path, trace: &EpisodeTrace, size: usize) -> Result<()> {
    let r = Renderer::new(size)?;
    let mut goal = r.render(&trace.goal);
    outline_goal(&mut goal, size, &trace.goal);
    let ((w, h), border) = (gif_size(size), BORDER);
    let chars = w / GLYPH;
    let title: String = trace.title.chars().take(chars.saturating_sub(1)).collect();
    let footer = if chars >= 48 { ["left: the scene   right: the goal state", "red: this episode's goal; green T: PushT's mark"] } else { ["scene | goal", "red: goal"] };
    let frames = trace.states.iter().enumerate().map(|(t, s)| {
        let done = trace.first_success_step.is_some_and(|f| t >= f);
        let frame_color = if done { [40u8, 170, 60] } else { [150u8, 150, 150] };
        let mut rgb = vec![255u8; w * h * 3];
        for y in HEADER..h - FOOTER {
            for x in 0..w {
                rgb[(y * w + x) * 3..][..3].copy_from_slice(&frame_color);
            }
        }
        let mut scene = r.render(s);
        outline_goal(&mut scene, size, &trace.goal);
        for (i, px) in [&scene, &goal].iter().enumerate() {
            let x0 = border + i * (size + border);
            for y in 0..size {
                let dst = ((HEADER + border + y) * w + x0) * 3;
                rgb[dst..dst + size * 3].copy_from_slice(&px[y * size * 3..][..size * 3]);
            }
        }
        draw_text(&mut rgb, w, 4, 3, &title, [0, 0, 0]);
        let x = draw_text(&mut rgb, w, 4, 3 + LINE + 2, &format!("step {t}/{}", trace.budget), [0, 0, 0]);
        let last = t + 1 == trace.states.len();
        match trace.first_success_step {
            Some(f) if done => draw_text(&mut rgb, w, x, 3 + LINE + 2, &format!("  success at step {f}"), SUCCESS_GREEN),
            None if last => draw_text(&mut rgb, w, x, 3 + LINE + 2, &format!("  failed: {:.0} px off", trace.final_pos_error), GOAL_OUTLINE),
            _ => x,
        };
        for (k, text) in footer.iter().enumerate() {
            draw_text(&mut rgb, w, 4, h - FOOTER + 3 + k * LINE, text, [60, 60, 60]);
        }
        Ok(rgb)
    });
    crate::outfile::write_gif(path, w, h, frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(path: &Path) -> Vec<image::RgbaImage> {
        use image::AnimationDecoder;
        let f = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        image::codecs::gif::GifDecoder::new(f).unwrap().into_frames().map(|f| f.unwrap().into_buffer()).collect()
    }

    /// A frame names the method and the step, outlines the goal in red, and turns its frame
    /// and its success line green from the first success on.
    #[test]
    fn frames_carry_the_method_the_step_the_goal_and_the_success() {
        let goal = State([300.0, 300.0, 200.0, 200.0, 0.5, 0.0, 0.0]);
        let start = State([100.0, 100.0, 300.0, 300.0, 0.0, 0.0, 0.0]);
        let trace = EpisodeTrace { title: "Hi-LeWM staged d=25 seed 42 episode 3".into(), budget: 50, episode: 3, goal, states: vec![start; 3], first_success_step: Some(2), final_pos_error: 1.0 };
        let dir = std::env::temp_dir().join(format!("hilewm-video-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.gif");
        write_gif(&p, &trace, 192).unwrap();
        let f = frames(&p);
        let (w, h) = gif_size(192);
        assert_eq!((f.len(), f[0].width() as usize, f[0].height() as usize), (3, w, h));
        let count = |img: &image::RgbaImage, y0: usize, y1: usize, want: [u8; 3]| {
            (y0..y1).flat_map(|y| (0..w).map(move |x| (x, y))).filter(|&(x, y)| img.get_pixel(x as u32, y as u32).0[..3] == want).count()
        };
        // Header text in black on every frame; the goal's red outline on both panels.
        let panels = (HEADER + BORDER, HEADER + BORDER + 192);
        assert!(count(&f[0], 0, HEADER, [0, 0, 0]) > 100);
        assert!(count(&f[0], panels.0, panels.1, GOAL_OUTLINE) > 100);
        let half = |img: &image::RgbaImage, right: bool| {
            (panels.0..panels.1).filter(|&y| (0..w / 2).any(|x| img.get_pixel((x + if right { w / 2 } else { 0 }) as u32, y as u32).0[..3] == GOAL_OUTLINE)).count()
        };
        assert!(half(&f[0], false) > 10 && half(&f[0], true) > 10);
        // The success line appears at the first success, not before.
        assert_eq!(count(&f[1], 0, HEADER, SUCCESS_GREEN), 0);
        assert!(count(&f[2], 0, HEADER, SUCCESS_GREEN) > 50);
        // Frames differ in their step text.
        assert_ne!(f[0].as_raw()[..w * 4 * HEADER], f[1].as_raw()[..w * 4 * HEADER]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
