//! `hilewm diagnose` as a library call: the high-level forecast errors of one or more
//! high-level solvers on the same dataset pairs, optionally as JSON and as a PNG grid of the
//! subgoals they select, decoded.
use super::inputs::{same_file, DataSource};
use super::event::Event;
use crate::backend::select::Engine;
use crate::data::read_dataset;
use crate::eval::cell::{CellConfig, Variant};
use crate::eval::diagnose::{forecast_latents, Forecast, ForecastSpec};
use crate::eval::pictures::{self, Picture};
use crate::eval::{presets, shipped};
use crate::model::decoder::Decoder;
use crate::model::load::LoadedWeights;
use crate::plan::config::HighConfig;
use crate::{Error, Result, Within};
use std::path::{Path, PathBuf};

/// One diagnostic run.
#[derive(Clone, Debug)]
pub struct DiagnoseRequest {
    /// A Hi-LeWM model file.
    pub weights: PathBuf,
    /// The pairs' trajectories and hilewm-c's bank (the shipped training split when the pairs
    /// are the shipped held-out ones).
    pub data: DataSource,
    /// Offset d (env steps) of the final state.
    pub offset: usize,
    /// Stages h_h (each d / h_h env steps).
    pub stages: usize,
    pub pairs: usize,
    pub seed: u64,
    /// High-level solvers: hilewm (Gaussian CEM) and / or hilewm-c (empirical-macro CEM).
    pub variants: Vec<Variant>,
    /// The preset whose high-level budget is used; None: pusht-d{offset}, else pusht-d50.
    pub preset: Option<String>,
    /// `field=value` overrides of the cell, e.g. `high.solver.samples=64`.
    pub sets: Vec<String>,
    pub engine: Engine,
    /// The numbers as JSON (with several variants, an object of them by variant).
    pub out: Option<PathBuf>,
    /// A latent decoder probe for `pictures`.
    pub decoder: Option<PathBuf>,
    /// A PNG grid of what the planner aims at, a row per pair.
    pub pictures: Option<PathBuf>,
    pub picture_rows: usize,
}

/// The diagnostic of each variant, in request order, and the picture when asked for.
pub struct DiagnoseOutcome {
    pub runs: Vec<(Variant, Forecast)>,
    /// The picture as written to `pictures`, and the number of its rows.
    pub picture: Option<(Picture, usize)>,
}

impl DiagnoseOutcome {
    /// What `hilewm diagnose` prints: each variant's table, then the picture's rows (when one
    /// was written to `pictures`).
    pub fn text(&self, pictures: Option<&Path>) -> String {
        let mut t: String = self.runs.iter().map(|(_, f)| crate::eval::diagnose::markdown(f)).collect();
        if let (Some(p), Some((_, rows))) = (pictures, &self.picture) {
            let names: Vec<&str> = self.runs.iter().map(|(v, _)| v.name()).collect();
            t += &format!("{}: {rows} rows of {}\n", p.display(), crate::eval::pictures::columns(&names).join(" | "));
        }
        t
    }
}

impl DiagnoseRequest {
    fn check(&self) -> Result<()> {
        if self.pairs == 0 {
            return Err(Error::input("--pairs must be >= 1 (trajectory pairs the errors are averaged over)"));
        }
        if self.pictures.is_some() && self.picture_rows == 0 {
            return Err(Error::input("--picture-rows must be >= 1"));
        }
        if self.pictures.is_some() != self.decoder.is_some() {
            return Err(Error::input("--pictures and --decoder go together (the decoder draws the picture's latents)"));
        }
        for (i, v) in self.variants.iter().enumerate() {
            if !matches!(v, Variant::Hilewm | Variant::HilewmC) {
                return Err(Error::input(format!("--variant must be hilewm or hilewm-c (the high-level solver to diagnose), got {}", v.name())));
            }
            if self.variants[..i].contains(v) {
                return Err(Error::input(format!("--variant lists {} twice", v.name())));
            }
        }
        Ok(())
    }

    /// The pairs' dataset and the bank's (the same file when none other applies).
    fn data_paths(&self) -> Result<(PathBuf, PathBuf)> {
        // Pairs given as the shipped held-out file still draw their bank from the training split.
        let train = shipped::path(shipped::TRAIN);
        if let (Some(d), None) = (&self.data.dataset, &self.data.bank) {
            let bank = if same_file(&shipped::path(shipped::HELDOUT), d) && train.exists() { train } else { d.clone() };
            return Ok((d.clone(), bank));
        }
        let (dataset, bank) = self.data.paths()?;
        Ok((dataset.clone(), bank.unwrap_or(dataset)))
    }

    /// Each variant's high-level config: the preset's, with `stages` and the overrides.
    fn highs(&self) -> Result<Vec<HighConfig>> {
        let d = self.offset;
        let name = self.preset.clone().unwrap_or_else(|| if presets::find(&format!("pusht-d{d}")).is_ok() { format!("pusht-d{d}") } else { "pusht-d50".into() });
        let sets = CellConfig::parse_sets(&self.sets)?;
        self.variants
            .iter()
            .map(|&v| {
                let mut cell = presets::find(&name)?.cell(v)?;
                if let Some(h) = cell.high.as_mut() {
                    h.horizon = self.stages;
                }
                cell = cell.with_overrides(&sets)?;
                cell.high.ok_or_else(|| Error::config("the preset has no high-level config"))
            })
            .collect()
    }
}

/// Runs the diagnostic of every variant on the same pairs, writing `out` and `pictures`.
pub fn run(req: &DiagnoseRequest, on: &mut dyn FnMut(Event)) -> Result<DiagnoseOutcome> {
    req.check()?;
    let (dataset, bank) = req.data_paths()?;
    let inputs: Vec<(&str, &Path)> = [("weights file", req.weights.as_path()), ("dataset", dataset.as_path()), ("bank dataset", bank.as_path())]
        .into_iter()
        .chain(req.decoder.as_deref().map(|p| ("decoder file", p)))
        .collect();
    if let Some(p) = &req.pictures {
        crate::outfile::require_extension(p, "png", "diagnose --pictures").within("--pictures")?;
        crate::outfile::check_output(p, &inputs).within("--pictures")?;
    }
    if let Some(p) = &req.out {
        crate::outfile::check_output(p, &inputs).within("--out")?;
    }
    let highs = req.highs()?;
    let w = LoadedWeights::load(&req.weights)?;
    let decoder = req.decoder.as_deref().map(|p| -> Result<Decoder> {
        let dec = Decoder::load(p).within(format!("--decoder {}", p.display()))?;
        dec.check_fits(w.config.latent_dim(), w.config.encoder.image_size(), &req.weights.display().to_string()).within(format!("--decoder {}", p.display()))?;
        Ok(dec)
    });
    let decoder = decoder.transpose()?;
    let mut be = req.engine.open(&w, &mut |n| on(Event::Note(n)))?;
    let ds = read_dataset(&dataset)?;
    // Only a high level that draws a macro bank (empirical, discrete over bank codes) reads one.
    let draws = highs.iter().any(|h| h.solver.macro_bank().is_some());
    let bank_ds = if bank == dataset || !draws { None } else { Some(read_dataset(&bank)?) };
    let mut runs = Vec::new();
    let mut plans = Vec::new();
    for (&v, high) in req.variants.iter().zip(highs) {
        let spec = ForecastSpec { offset: req.offset, pairs: req.pairs, seed: req.seed, high };
        let (f, lat) = forecast_latents(be.as_mut(), &ds, bank_ds.as_ref().unwrap_or(&ds), &spec)?;
        runs.push((v, f));
        plans.push(lat);
    }
    if let Some(p) = &req.out {
        let json = match runs.as_slice() {
            [(_, f)] => serde_json::to_value(f),
            _ => runs.iter().map(|(v, f)| Ok((v.name().to_string(), serde_json::to_value(f)?))).collect::<serde_json::Result<_>>().map(serde_json::Value::Object),
        };
        let text = json.and_then(|j| serde_json::to_string_pretty(&j)).map_err(|e| Error::input(format!("--out: {e}")))?;
        crate::outfile::write_atomic(p, (text + "\n").as_bytes())?;
    }
    let picture = match (&req.pictures, &decoder) {
        (Some(p), Some(dec)) => {
            let named: Vec<(&str, &_)> = runs.iter().zip(&plans).map(|((v, _), l)| (v.name(), l)).collect();
            let pic = pictures::subgoal_grid(&ds, &named, dec, req.picture_rows)?;
            crate::outfile::write_png(p, &pic.rgb, pic.width, pic.height)?;
            let rows = pic.rows;
            Some((pic, rows))
        }
        _ => None,
    };
    Ok(DiagnoseOutcome { runs, picture })
}
