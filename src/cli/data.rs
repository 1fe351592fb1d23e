//! Where evaluation data and models come from when the flags do not say: the shipped files
//! of `weights/pusht/` (held-out episodes, the training split's macro bank).
use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use hilewm::data::read_dataset;
use hilewm::eval::run::EvalData;
use super::shipped;
use hilewm::eval::Variant;
use hilewm::backend::Precision;
use hilewm::eval::identity::{binary, fingerprint, Identity};
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Split {
    /// Episodes never trained on (weights/pusht/trajectories-heldout.safetensors).
    Heldout,
    /// Training episodes (weights/pusht/trajectories-train.safetensors), as the reference does.
    Train,
}

#[derive(Args, Clone, Debug)]
pub struct DataArgs {
    /// Trajectories the episodes come from (starts, goals; action statistics when the model
    /// has none). Default: the shipped split chosen by --split.
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Which shipped trajectories the episodes come from, when --dataset is not given
    /// [default: heldout].
    #[arg(long, value_enum)]
    pub split: Option<Split>,
    /// Trajectories the empirical macro bank (hilewm-c) is built from. Default: the shipped
    /// training split when the episodes are shipped ones, else the --dataset itself.
    #[arg(long)]
    pub bank: Option<PathBuf>,
}

impl DataArgs {
    /// The trajectory files the episodes and (when not the same) the macro bank come from.
    pub fn paths(&self) -> Result<(PathBuf, Option<PathBuf>)> {
        if self.dataset.is_some() && self.split.is_some() {
            bail!("--split picks one of the shipped trajectory files; with --dataset it has no meaning (give one or the other)");
        }
        let (episodes, shipped_eps) = match (&self.dataset, self.split.unwrap_or(Split::Heldout)) {
            (Some(p), _) => (p.clone(), false),
            (None, Split::Heldout) => (shipped::require(shipped::HELDOUT, "--dataset")?, true),
            (None, Split::Train) => (shipped::require(shipped::TRAIN, "--dataset")?, true),
        };
        let bank = match &self.bank {
            Some(p) => Some(p.clone()),
            None if shipped_eps => Some(shipped::require(shipped::TRAIN, "--bank")?),
            None => None,
        };
        Ok((episodes.clone(), bank.filter(|b| *b != episodes)))
    }

    pub fn load(&self) -> Result<EvalData> {
        let (episodes, bank) = self.paths()?;
        let data = EvalData::new(read_dataset(&episodes)?);
        Ok(match bank {
            Some(b) => data.with_bank(read_dataset(&b)?),
            None => data,
        })
    }
}

/// The inputs of an evaluation run, for checking outputs against and for its identity.
pub struct RunInputs {
    pub weights: Option<PathBuf>,
    pub flat_weights: Option<PathBuf>,
    pub dataset: PathBuf,
    pub bank: Option<PathBuf>,
    /// Other files read (a grid or config file).
    pub others: Vec<(&'static str, PathBuf)>,
}

impl RunInputs {
    /// `(what, path)` of every input.
    pub fn list(&self) -> Vec<(&str, &Path)> {
        let mut v: Vec<(&str, &Path)> = Vec::new();
        if let Some(p) = &self.weights {
            v.push(("weights file", p));
        }
        if let Some(p) = &self.flat_weights {
            v.push(("flat weights file", p));
        }
        v.push(("dataset", &self.dataset));
        if let Some(p) = &self.bank {
            v.push(("bank dataset", p));
        }
        v.extend(self.others.iter().map(|(w, p)| (*w, p.as_path())));
        v
    }

    /// Checks `out` is a usable output and none of these inputs.
    pub fn check_output(&self, out: &Path) -> Result<()> {
        Ok(hilewm::outfile::check_output(out, &self.list())?)
    }

    /// The identity of a run on these inputs with a backend of kind `backend` at `precision`.
    pub fn identity(&self, backend: &str, precision: Precision) -> Result<Identity> {
        let fp = |p: &Option<PathBuf>| p.as_deref().map(fingerprint).transpose();
        Ok(Identity {
            weights: fp(&self.weights)?,
            flat_weights: fp(&self.flat_weights)?,
            dataset: fingerprint(&self.dataset)?,
            bank: fp(&self.bank)?,
            binary: binary(),
            precision: precision.name().into(),
            backend: backend.into(),
        })
    }
}

/// The model files of a sweep (main, flat): the flags', else the shipped ones that exist. A
/// `--weights` given without `--flat-weights` serves the flat cells too (as the flag says), so
/// the shipped LeWM fills in only when neither flag names a file.
pub fn shipped_models(main: Option<PathBuf>, flat: Option<PathBuf>) -> (Option<PathBuf>, Option<PathBuf>) {
    match main {
        Some(m) => (Some(m), flat),
        None => (shipped::existing(shipped::HILEWM), flat.or_else(|| shipped::existing(shipped::LEWM))),
    }
}

/// The model file of a variant: the flag's, else the shipped one (LeWM for flat, Hi-LeWM
/// otherwise; flat falls back to the Hi-LeWM file's low level when no LeWM is shipped).
pub fn weights_for(flag: Option<PathBuf>, variant: Variant) -> Result<PathBuf> {
    if let Some(p) = flag {
        return Ok(p);
    }
    if variant == Variant::Flat && !shipped::path(shipped::LEWM).exists() && shipped::path(shipped::HILEWM).exists() {
        return Ok(shipped::path(shipped::HILEWM));
    }
    let name = if variant == Variant::Flat { shipped::LEWM } else { shipped::HILEWM };
    Ok(shipped::require(name, "--weights")?)
}
